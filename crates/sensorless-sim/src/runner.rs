//! Runs a [`Scenario`] on the simulated board and records what happened.
//!
//! A [`Runner`] owns the drive core and the [`SimBoard`]; one [`Runner::period`] is one sampling
//! instant: the scenario's references for the time since the closed loop started, one
//! [`Drive::service`] of the board (which runs a whole pulse test at once when the drive asks for one),
//! the record of the period, and the plant held for `Ts` with what the drive commanded — duties through
//! the inverter, or, for a current controller that switches itself, switch states decided by
//! [`Drive::tick`] at every plant sub-step. [`Runner::finish`] turns the records, the board's log of
//! pulses and shorts, and the events into a [`Trace`].
//!
//! The core sees only the board's measurements; the truth (angle, speed, currents, torque) is read from
//! the plant for the records alone.
//!
//! A scenario's [`plant_drift`](Scenario::plant_drift) is applied at every sampling instant, before the
//! control step: the board's phase resistances, and the magnet's flux with the currents kept
//! ([`Simulator::set_magnet_flux`]: a temperature drift is far too slow to induce a voltage that
//! matters).

use foc_controller::{CurrentControl, CurrentController, FocController, HysteresisController, InputError};
use pmsm_model::frames::angle_diff;
use pmsm_model::magnetics::{Linear, MagneticModel};
use pmsm_model::mechanics::{Load, electrical_to_rpm, rpm_to_electrical};
use pmsm_model::params::MotorParams;
use pmsm_model::sensor::CurrentSensor;
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::motion::Motion;
use sensorless_drive::load::LoadTorqueModel;
use sensorless_drive::{
    Command, DefaultEstimator, Drive, DriveSettings, EkfEstimator, Estimator, Event, Output, PhaseKind,
};

use crate::board::SimBoard;
use crate::config::{CurrentLoop, Magnetics, SimConfig};
use crate::error::{ConfigError, SimError};
use crate::scenario::{PlantFactors, Scenario, Start};
use crate::trace::{
    CatchSummary, CommissioningSummary, DetectionMethod, DetectionSummary, Events, FaultRecord, PulseRecord,
    Record, Trace, summarise,
};

/// Runs `scenario` on the simulated drive `config`.
///
/// ```
/// use sensorless_sim::{Scenario, SimConfig, run};
/// let mut s = Scenario::fig5();
/// s.duration = 0.05;
/// let trace = run(&SimConfig::chbeb2009(), &s)?;
/// assert_eq!(trace.records.len(), 100);
/// assert!(trace.summary.faults.is_empty());
/// # Ok::<(), sensorless_sim::SimError>(())
/// ```
///
/// # Errors
/// [`SimError::Config`] naming the field of `config` or `scenario` that is out of range.
pub fn run(config: &SimConfig, scenario: &Scenario) -> Result<Trace, SimError> {
    config.validate()?;
    scenario.validate()?;
    let mut settings = config.drive_settings(&scenario.mismatch)?;
    if scenario.ekf_alone {
        settings.injection = None;
    }
    match config.load_torque {
        Some(l) => {
            let model = LoadTorqueModel::new(&settings.motor, &settings.ekf, l)
                .map_err(|e| ConfigError::from(e).within("load_torque"))?;
            let estimator = EkfEstimator::new(model, settings.ekf)?;
            with_estimator(config, scenario, settings, estimator)
        }
        None => {
            let estimator = DefaultEstimator::new(&settings)?;
            with_estimator(config, scenario, settings, estimator)
        }
    }
}

/// [`run`] with `estimator`, on the current controller `config` names.
fn with_estimator<E>(
    config: &SimConfig,
    scenario: &Scenario,
    settings: DriveSettings<f64>,
    estimator: E,
) -> Result<Trace, SimError>
where
    E: Estimator<f64>,
{
    match config.current_loop {
        CurrentLoop::DqPi => {
            let foc = FocController::new(settings.foc).map_err(|e| ConfigError::from(e).within("foc"))?;
            run_drive(config, scenario, Drive::with_parts(settings, estimator, foc)?)
        }
        CurrentLoop::Hysteresis(h) => {
            let c = HysteresisController::new(h).map_err(|e| ConfigError::from(e).within("current_loop"))?;
            let foc = FocController::with_current_controller(settings.foc, c)
                .map_err(|e| ConfigError::from(e).within("foc"))?;
            run_drive(config, scenario, Drive::with_parts(settings, estimator, foc)?)
        }
    }
}

/// Runs `scenario` on the plant of `config` with `drive`, whatever its estimator and current controller
/// (the drive's own settings are used as they are; `config` gives the plant, sensor and seed).
///
/// # Errors
/// [`SimError::Config`] for the plant's settings or the scenario.
pub fn run_drive<E, C>(
    config: &SimConfig,
    scenario: &Scenario,
    drive: Drive<f64, E, C>,
) -> Result<Trace, SimError>
where
    E: Estimator<f64>,
    C: CurrentControl<f64>,
    C::Error: From<InputError>,
{
    scenario.validate()?;
    match config.plant.magnetics {
        Magnetics::Linear => Ok(Runner::new(config, scenario, drive, Linear::new(&config.motor))?.run()),
        Magnetics::Saturating => {
            Ok(Runner::new(config, scenario, drive, Magnetics::saturating(&config.motor)?)?.run())
        }
        Magnetics::CrossSaturating => {
            Ok(Runner::new(config, scenario, drive, Magnetics::cross_saturating(&config.motor)?)?.run())
        }
    }
}

/// The co-simulation of a drive core and the simulated board (see the module documentation).
#[derive(Debug)]
pub struct Runner<'a, M, E = DefaultEstimator<f64>, C = CurrentController<f64>> {
    scenario: &'a Scenario,
    motor: MotorParams<f64>,
    ts: f64,
    drive: Drive<f64, E, C>,
    board: SimBoard<M>,
    /// The fast loop's own sensor stream (a current controller that switches itself samples every tick).
    fast_sensor: CurrentSensor<f64>,
    /// Largest plant sub-step (s), the fast loop's tick.
    substep: f64,
    /// The scenario's drift as applied to the plant now.
    plant: PlantFactors,
    recorder: Recorder,
}

/// What the runner has seen so far.
#[derive(Debug, Default)]
struct Recorder {
    records: Vec<Record>,
    /// Every pulse and short the board applied.
    pulses: Vec<PulseRecord>,
    events: Events,
    run_start: Option<f64>,
    seed_time: Option<f64>,
    /// Time and unwrapped angle at the start of the resistance measurement in progress.
    commissioning: Option<(f64, f64)>,
    /// Time and unwrapped angle at the start of the alignment in progress.
    aligning: Option<(f64, f64)>,
    backward: BackwardTravel,
    /// Injections of the scenario applied so far.
    injected: usize,
}

/// The rotor's travel against the commanded direction (the sign of the speed reference; a zero
/// reference keeps the last sign), counted on the plant's unwrapped angle.
#[derive(Debug, Default)]
struct BackwardTravel {
    direction: f64,
    /// Unwrapped angle of the previous period (rad electrical).
    last: f64,
    /// The furthest point reached in the commanded direction since it was last set (rad electrical).
    anchor: f64,
    /// Every backward movement added up (rad electrical).
    total: f64,
    /// The largest excursion behind the anchor (rad electrical).
    largest: f64,
    /// The largest excursion before the first fault (rad electrical); `None` until then.
    before_fault: Option<f64>,
}

impl BackwardTravel {
    fn new(direction: f64, angle: f64) -> Self {
        Self { direction, last: angle, anchor: angle, ..Self::default() }
    }

    /// The rotor at unwrapped `angle` while the reference is `speed_ref`.
    fn update(&mut self, speed_ref: f64, angle: f64) {
        if speed_ref != 0.0 && speed_ref.signum() != self.direction {
            self.direction = speed_ref.signum();
            self.anchor = self.last;
        }
        let d = self.direction;
        self.total += (-d * (angle - self.last)).max(0.0);
        self.anchor = if d > 0.0 { self.anchor.max(angle) } else { self.anchor.min(angle) };
        self.largest = self.largest.max(d * (self.anchor - angle));
        self.last = angle;
    }
}

impl<'a, M: MagneticModel<f64> + Clone, E: Estimator<f64>, C: CurrentControl<f64>> Runner<'a, M, E, C>
where
    C::Error: From<InputError>,
{
    /// The runner of `scenario` with `drive` on the plant of `config` with magnetics `magnetics`.
    ///
    /// # Errors
    /// [`SimError::Config`] for the sensor, a seeded start the drive refuses, or a drift of `ψf` on
    /// magnetics that cannot change their magnet (`scenario.plant_drift.psi_f`).
    pub fn new(
        config: &SimConfig,
        scenario: &'a Scenario,
        mut drive: Drive<f64, E, C>,
        magnetics: M,
    ) -> Result<Self, SimError> {
        if scenario.plant_drift.iter().any(|(_, f)| f.psi_f != 1.0) {
            magnetics
                .with_magnet_flux(config.motor.psi_f())
                .map_err(|e| ConfigError::from(e).within("scenario.plant_drift"))?;
        }
        let mut sim = Simulator::new(config.motor, magnetics, RotorMode::Free);
        sim.set_max_substep(config.plant.max_substep);
        sim.set_angle(scenario.initial_angle);
        sim.set_speed(rpm_to_electrical(&config.motor, scenario.initial_speed_rpm));
        let backward = BackwardTravel::new(
            scenario.speed_profile.iter().map(|p| p.1).find(|n| *n != 0.0).unwrap_or(1.0).signum(),
            sim.angle_unwrapped(),
        );
        let seeded = matches!(scenario.start, Start::Seeded { .. });
        if let Start::Seeded { offset, sigma } = scenario.start {
            drive.seed(sim.angle() + offset, sigma)?;
        }
        let sensor_err = |e| ConfigError::from(e).within("sensor");
        let board = SimBoard::new(sim, config.inverter, config.plant.pwm, config.sensor, config.seed, seeded)
            .map_err(sensor_err)?;
        let fast_sensor = board.sensor_stream(config.seed ^ 0x5851_f42d_4c95_7f2d).map_err(sensor_err)?;
        let capacity = (scenario.duration / config.sample_time()).round() as usize;
        Ok(Self {
            scenario,
            motor: config.motor,
            ts: config.sample_time(),
            drive,
            board,
            fast_sensor,
            substep: config.plant.max_substep,
            plant: PlantFactors::NONE,
            recorder: Recorder { records: Vec::with_capacity(capacity), backward, ..Recorder::default() },
        })
    }

    /// The drive core.
    pub fn drive(&self) -> &Drive<f64, E, C> {
        &self.drive
    }

    /// The simulated board.
    pub fn board(&self) -> &SimBoard<M> {
        &self.board
    }

    /// Runs the scenario to its end and returns the trace.
    pub fn run(mut self) -> Trace {
        while !self.done() {
            self.period();
        }
        self.finish()
    }

    /// Whether the scenario's duration has been simulated.
    pub fn done(&self) -> bool {
        self.board.simulator().time() >= self.scenario.duration - 0.5 * self.ts
    }

    /// One sampling instant: references, the control step, the record, the plant over `Ts`.
    pub fn period(&mut self) {
        let (speed_ref, load) = self.references();
        self.drift();
        self.inject_due();
        // The load acts from the first control period on; the first pulse test runs unloaded, and
        // one after a fault under the load of the last period.
        if self.drive.phase() != PhaseKind::Detect {
            self.board.simulator_mut().set_load(load);
        }
        let sim = self.board.simulator();
        let before = (sim.time(), sim.angle(), sim.speed());
        let moved_from = self.board.simulator().angle_unwrapped();
        let out = self.control_step(speed_ref);
        self.recorder.pulses.append(&mut self.board.take_pulses());
        self.note_events(&out, before, moved_from);
        if out.command != Command::Resync {
            self.record(&out, speed_ref, load);
            self.plant_step(out.command);
        }
        self.track_motion(speed_ref);
    }

    /// Injects the scenario's faults whose time (since the closed loop started) has come.
    fn inject_due(&mut self) {
        let Some(t0) = self.recorder.run_start else { return };
        let t = self.board.simulator().time() - t0;
        while let Some(&(at, fault)) = self.scenario.injections.get(self.recorder.injected) {
            if at > t {
                break;
            }
            self.board.inject(fault);
            self.recorder.injected += 1;
        }
    }

    /// Gives the plant the `Rs` and `ψf` of the scenario's drift for the time since the closed loop
    /// started (those of `t = 0` until then).
    fn drift(&mut self) {
        let tr = self.recorder.run_start.map_or(0.0, |t0| self.board.simulator().time() - t0);
        let Some(f) = self.scenario.plant_factors(tr) else { return };
        if f == self.plant {
            return;
        }
        if f.rs != self.plant.rs {
            self.board.set_resistance_factor(f.rs);
        }
        if f.psi_f != self.plant.psi_f {
            // `Scenario::validate` keeps the factor positive and `Runner::new` has checked that the
            // magnetics can change their magnet: this cannot fail.
            let _ = self.board.simulator_mut().set_magnet_flux(f.psi_f * self.motor.psi_f());
        }
        self.plant = f;
    }

    /// The speed reference (rpm) and the load for the time since the closed loop started (the
    /// references of `t = 0` hold until then); the DC link follows the scenario's profile.
    fn references(&mut self) -> (f64, Load<f64>) {
        let tr = self.recorder.run_start.map_or(0.0, |t0| self.board.simulator().time() - t0);
        if let Some(v) = self.scenario.dc_link(tr)
            && v != self.board.dc_voltage()
        {
            self.board.set_dc_voltage(v);
        }
        (self.scenario.speed_ref_rpm(tr), self.scenario.load(tr))
    }

    /// The drive's step on the board's measurements (the whole pulse test when the drive asks for it).
    fn control_step(&mut self, speed_ref: f64) -> Output<f64> {
        self.drive.set_speed_reference(rpm_to_electrical(&self.motor, speed_ref));
        // The time since the drive's previous sampling instant: `Ts`, but for the carrier restart after
        // a test (exactly `Ts`, not a rounded difference of clock readings, so that normal periods
        // predict over the same `Ts`).
        let now = self.board.simulator().time();
        let dt = self.board.measured_at().map_or(self.ts, |t| now - t);
        let dt = if (dt - self.ts).abs() < 1e-9 * self.ts { self.ts } else { dt };
        match self.drive.service(&mut self.board, dt) {
            Ok(out) => out,
            Err(e) => match e {},
        }
    }

    /// Holds the command over `Ts`: duties through the inverter, or the fast loop's switch states.
    fn plant_step(&mut self, command: Command<f64>) {
        match command {
            Command::Switching => {
                let n = (self.ts / self.substep).ceil().max(1.0);
                let h = self.ts / n;
                for _ in 0..n as usize {
                    let measured = self.fast_sensor.measure(self.board.simulator().currents());
                    let state = self.drive.tick(measured, h);
                    match state {
                        Some(s) => self.board.hold_state(s, h),
                        None => self.board.hold(h),
                    }
                }
            }
            // Pulses and shorts are answered within the service call; they never reach here.
            Command::Duties(_)
            | Command::Disable
            | Command::Resync
            | Command::Pulse(_)
            | Command::Short { .. } => self.board.hold(self.ts),
        }
    }

    /// Updates the summaries with what this step reported. `before` is the time, angle and speed at the
    /// start of the step, `moved_from` the unwrapped angle then.
    fn note_events(&mut self, out: &Output<f64>, before: (f64, f64, f64), moved_from: f64) {
        let sim = self.board.simulator();
        let np = self.motor.np();
        // The inductances the drive believes now, against the plant's (%); read only for a detection.
        let inductance_errors_pct = || {
            let believed = self.drive.settings().motor;
            (100.0 * (believed.ld() / self.motor.ld() - 1.0), 100.0 * (believed.lq() / self.motor.lq() - 1.0))
        };
        let r = &mut self.recorder;
        match out.event {
            Some(Event::Detected(d)) => {
                let angle = d.angle();
                r.events.detections.push(DetectionSummary {
                    t: before.0,
                    true_angle: before.1,
                    speed_rpm: electrical_to_rpm(&self.motor, before.2),
                    angle_mod_pi: d.angle_mod_pi,
                    angle,
                    error_deg: angle.map(|a| angle_diff(a, before.1).to_degrees()),
                    method: DetectionMethod::PulseTest,
                    polarity: d.polarity.polarity,
                    margin: d.polarity.margin,
                    seed_sigma_deg: None,
                    pulses: d.pulses,
                    test_time: d.test_time,
                    rotor_movement_mech_deg: (sim.angle_unwrapped() - moved_from).abs().to_degrees() / np,
                    alignment_settled: None,
                    inductance_errors_pct: inductance_errors_pct(),
                });
            }
            Some(Event::Seeded(seed)) => {
                match r
                    .events
                    .catches
                    .last_mut()
                    .filter(|c| c.verdict == "turning" && c.angle_error_deg.is_none())
                {
                    // A caught rotor: the seed, advanced to this instant, against the truth now.
                    Some(c) => c.angle_error_deg = Some(angle_diff(seed.angle, sim.angle()).to_degrees()),
                    None => {
                        if let Some(d) = r.events.detections.last_mut() {
                            d.seed_sigma_deg = Some(seed.sigma.to_degrees());
                        }
                    }
                }
            }
            Some(Event::Commissioned(estimate)) => {
                if let Some(c) = r.events.commissionings.last_mut() {
                    c.rs = Some(estimate.rs);
                }
            }
            Some(Event::Aligned(a)) => {
                if let Some(d) = r.events.detections.last_mut() {
                    d.angle = Some(a.angle);
                    d.angle_mod_pi = a.angle.rem_euclid(std::f64::consts::PI);
                    d.error_deg = Some(angle_diff(a.angle, sim.angle()).to_degrees());
                    d.test_time = a.duration;
                    d.alignment_settled = Some(a.settled);
                }
            }
            Some(Event::Restarted) => r.seed_time = None,
            Some(Event::Motion(m)) => {
                let rpm = |w: f64| electrical_to_rpm(&self.motor, w);
                let (verdict, speed_found_rpm) = match m {
                    Motion::AtRest => ("at-rest", Some(0.0)),
                    Motion::Unreadable { speed } => ("unreadable", Some(rpm(speed))),
                    Motion::Turning { speed, .. } => ("turning", Some(rpm(speed))),
                };
                r.events.catches.push(CatchSummary {
                    t: sim.time(),
                    verdict,
                    speed_rpm: rpm(sim.speed()),
                    speed_found_rpm,
                    angle_error_deg: None,
                });
            }
            None => {}
        }
        if out.fault.is_some() && r.backward.before_fault.is_none() {
            r.backward.before_fault = Some(r.backward.largest);
        }
        if let Some(reason) = out.fault {
            let t = if out.command == Command::Resync { sim.time() } else { before.0 };
            r.events.faults.push(FaultRecord { t, reason });
        }
        if out.phase == PhaseKind::Commission && out.command != Command::Resync && r.commissioning.is_none() {
            r.commissioning = Some((before.0, moved_from));
            r.events.commissionings.push(CommissioningSummary {
                t: before.0,
                rs: None,
                model_rs: self.drive.settings().motor.rs(),
                duration: 0.0,
                rotor_movement_mech_deg: 0.0,
            });
        }
        if out.phase != PhaseKind::Commission && !matches!(out.event, Some(Event::Commissioned(_))) {
            r.commissioning = None;
        }
        if out.phase == PhaseKind::Align && r.aligning.is_none() {
            r.aligning = Some((before.0, moved_from));
            r.events.detections.push(DetectionSummary {
                t: before.0,
                true_angle: before.1,
                speed_rpm: electrical_to_rpm(&self.motor, before.2),
                method: DetectionMethod::Alignment,
                angle_mod_pi: f64::NAN,
                angle: None,
                error_deg: None,
                polarity: pulse_position::Polarity::Ambiguous,
                margin: f64::NAN,
                seed_sigma_deg: None,
                pulses: 0,
                test_time: 0.0,
                rotor_movement_mech_deg: 0.0,
                alignment_settled: None,
                inductance_errors_pct: inductance_errors_pct(),
            });
        }
        if out.phase != PhaseKind::Align && !matches!(out.event, Some(Event::Aligned(_))) {
            r.aligning = None;
        }
    }

    /// The record of this control period: the plant's truth beside the drive's telemetry.
    fn record(&mut self, out: &Output<f64>, speed_ref: f64, load: Load<f64>) {
        let i_peak = self.board.simulator_mut().take_peak_current();
        let sim = self.board.simulator();
        let t = sim.time();
        let r = &mut self.recorder;
        if out.phase == PhaseKind::Run {
            r.seed_time.get_or_insert(t);
            r.run_start.get_or_insert(t);
        }
        let theta = sim.angle();
        let i_ab = sim.currents().to_alpha_beta();
        let i_dq = sim.currents_dq();
        let tel = &out.telemetry;
        let learned = self.drive.estimator().learned_parameters();
        let v_ab = tel.v_ab.unwrap_or_default();
        let duties =
            out.command.duties().unwrap_or(pmsm_model::frames::Abc::new(f64::NAN, f64::NAN, f64::NAN));
        r.records.push(Record {
            t,
            phase: out.phase,
            theta,
            theta_hat: tel.estimate.theta,
            angle_error: angle_diff(tel.estimate.theta, theta),
            speed_rpm: electrical_to_rpm(&self.motor, sim.speed()),
            speed_hat_rpm: electrical_to_rpm(&self.motor, tel.estimate.omega),
            speed_ref_rpm: speed_ref,
            i_alpha_meas: tel.i_ab.alpha,
            i_beta_meas: tel.i_ab.beta,
            i_alpha: i_ab.alpha,
            i_beta: i_ab.beta,
            i_peak,
            i_d: i_dq.d,
            i_q: i_dq.q,
            i_d_meas: tel.i_dq.d,
            i_q_meas: tel.i_dq.q,
            i_d_ref: tel.i_dq_ref.d,
            i_q_ref: tel.i_dq_ref.q,
            v_alpha: v_ab.alpha,
            v_beta: v_ab.beta,
            duty_a: duties.a,
            duty_b: duties.b,
            duty_c: duties.c,
            nis: tel.estimate.nis.unwrap_or(0.0),
            torque: sim.torque(),
            load_torque: load.torque(sim.speed_mech()),
            dc_voltage: self.board.dc_voltage(),
            rs: self.motor.rs() * self.plant.rs,
            psi_f: self.motor.psi_f() * self.plant.psi_f,
            rs_hat: learned.map_or(f64::NAN, |p| p.0),
            psi_f_hat: learned.map_or(f64::NAN, |p| p.1),
        });
    }

    /// After the plant step: the resistance measurement's duration and rotor movement, and the travel
    /// against the commanded direction.
    fn track_motion(&mut self, speed_ref: f64) {
        let sim = self.board.simulator();
        let np = self.motor.np();
        let r = &mut self.recorder;
        if let (Some((t0, angle0)), Some(c)) = (r.commissioning, r.events.commissionings.last_mut()) {
            let moved = (sim.angle_unwrapped() - angle0).abs().to_degrees() / np;
            c.rotor_movement_mech_deg = c.rotor_movement_mech_deg.max(moved);
            c.duration = sim.time() - t0;
        }
        if let (Some((_, angle0)), Some(d)) = (r.aligning, r.events.detections.last_mut()) {
            let moved = (sim.angle_unwrapped() - angle0).abs().to_degrees() / np;
            d.rotor_movement_mech_deg = d.rotor_movement_mech_deg.max(moved);
        }
        r.backward.update(speed_ref, sim.angle_unwrapped());
    }

    /// The trace of what ran.
    pub fn finish(self) -> Trace {
        let r = self.recorder;
        let np = self.motor.np();
        let b = &r.backward;
        let mech = |x: f64| x.to_degrees() / np;
        let backward = (mech(b.largest), mech(b.total), mech(b.before_fault.unwrap_or(b.largest)));
        let mut summary = summarise(
            self.scenario,
            &r.records,
            r.run_start,
            r.seed_time,
            backward,
            r.events,
            self.drive.phase(),
        );
        summary.load_jumps = self.drive.estimator().load_jumps();
        Trace { sample_time: self.ts, records: r.records, pulses: r.pulses, summary }
    }
}
