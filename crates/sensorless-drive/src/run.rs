//! Runs a [`Scenario`] on the simulated motor and records what happened.
//!
//! The plant is one `pmsm_model::sim::Simulator` (free rotor) used for everything: the pulse test at
//! standstill through `pulse_position::sim::SimProbe`, then, when [`DriveConfig::commission_resistance`]
//! is set, the resistance measurement (its samples are recorded in [`PhaseKind::Seed`]), then the
//! closed loop. Each control period: the
//! sensor samples the phase currents, [`SensorlessDrive::step`] computes the duties, the simulator
//! applies them through the inverter (switching or averaged) for `Ts` with the scenario's load. The
//! carrier runs free, so samples fall anywhere in the carrier period that the detection left them in.

use pmsm_model::frames::{Abc, angle_diff};
use pmsm_model::magnetics::{Linear, MagneticModel, SaturatingD};
use pmsm_model::mechanics::Load;
use pmsm_model::mechanics::{electrical_to_rpm, rpm_to_electrical};
use pmsm_model::params::{InverterParams, MotorParams};
use pmsm_model::sensor::CurrentSensor;
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::SimProbe;
use pulse_position::{Detector, Polarity};

use crate::commission::ResistanceCommissioning;
use crate::config::{DriveConfig, Magnetics};
use crate::drive::{FaultReason, Phase, PhaseKind, SensorlessDrive, StepOutput};
use crate::error::{ConfigError, DriveError};
use crate::scenario::{Scenario, Start};

/// Phase current (A) below which a machine held at zero voltage is taken to be at standstill (10 rpm
/// gives about 0.2 A of short-circuit current on the built-in motor).
pub const STANDSTILL_CURRENT: f64 = 0.1;

/// Angle-error band (degrees electrical) inside which the estimate counts as converged.
pub const CONVERGENCE_BAND_DEG: f64 = 2.0;

/// One control period, at its sampling instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Record {
    /// Simulated time (s), detection included.
    pub t: f64,
    /// The drive's phase.
    pub phase: PhaseKind,
    /// True electrical angle (rad, `[0, 2π)`).
    pub theta: f64,
    /// Estimated electrical angle (rad, `[0, 2π)`).
    pub theta_hat: f64,
    /// Estimation error `θ̂ − θ`, wrapped to `[−π, π)` (rad).
    pub angle_error: f64,
    /// True speed (rpm, mechanical).
    pub speed_rpm: f64,
    /// Estimated speed (rpm).
    pub speed_hat_rpm: f64,
    /// Speed reference (rpm).
    pub speed_ref_rpm: f64,
    /// Measured iα, iβ (A).
    pub i_alpha_meas: f64,
    /// Measured iβ (A).
    pub i_beta_meas: f64,
    /// True iα (A).
    pub i_alpha: f64,
    /// True iβ (A).
    pub i_beta: f64,
    /// True id, iq (rotor frame of the true angle, A).
    pub i_d: f64,
    /// True iq (A).
    pub i_q: f64,
    /// Measured current in the estimated rotor frame: id (A).
    pub i_d_meas: f64,
    /// Measured iq in the estimated frame (A).
    pub i_q_meas: f64,
    /// iq reference (A).
    pub i_q_ref: f64,
    /// id reference (A).
    pub i_d_ref: f64,
    /// Commanded αβ voltage held over the coming sample: vα (V).
    pub v_alpha: f64,
    /// vβ (V).
    pub v_beta: f64,
    /// Duty of leg a.
    pub duty_a: f64,
    /// Duty of leg b.
    pub duty_b: f64,
    /// Duty of leg c.
    pub duty_c: f64,
    /// NIS of this sample's innovation.
    pub nis: f64,
    /// Electromagnetic torque of the plant (N m).
    pub torque: f64,
    /// Load torque applied (N m).
    pub load_torque: f64,
}

/// The outcome of one pulse test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionSummary {
    /// When it started (s).
    pub t: f64,
    /// True rotor angle during the test (rad, at its start).
    pub true_angle: f64,
    /// θ modulo π (rad).
    pub angle_mod_pi: f64,
    /// Full angle (rad), `None` when the polarity was ambiguous.
    pub angle: Option<f64>,
    /// Error of the full angle, wrapped (degrees electrical).
    pub error_deg: Option<f64>,
    /// The polarity verdict.
    pub polarity: Polarity,
    /// Mean polarity margin.
    pub margin: f64,
    /// Standard deviation used to seed the EKF (degrees).
    pub seed_sigma_deg: Option<f64>,
    /// Pulses applied.
    pub pulses: u16,
    /// Test duration, decays included (s).
    pub test_time: f64,
    /// Largest rotor movement during the test (degrees mechanical).
    pub rotor_movement_mech_deg: f64,
}

/// The outcome of one standstill resistance measurement ([`crate::commission`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommissioningSummary {
    /// When it started (s).
    pub t: f64,
    /// The measured resistance (Ω), `None` if the measurement faulted.
    pub rs: Option<f64>,
    /// The EKF's resistance before the measurement (Ω): the motor's, scaled by the scenario's mismatch.
    pub model_rs: f64,
    /// Time it took, discharge included (s).
    pub duration: f64,
    /// Largest rotor movement from the angle at its start (degrees mechanical).
    pub rotor_movement_mech_deg: f64,
}

/// A fault during the run.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultRecord {
    /// When (s).
    pub t: f64,
    /// Why.
    pub reason: FaultReason,
}

/// The figures of a run (plain fields).
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// When the closed loop started (s), if it did.
    pub run_start: Option<f64>,
    /// Time from the last seed (after a restart: the re-seed) until the angle error stays within
    /// [`CONVERGENCE_BAND_DEG`] to the end (s); `None` if it is outside at the end.
    pub convergence_time: Option<f64>,
    /// Largest |angle error| in the first 20 ms after the last seed (degrees electrical).
    pub initial_max_error_deg: Option<f64>,
    /// Mean angle error over the steady window (degrees electrical).
    pub angle_error_mean_deg: Option<f64>,
    /// Standard deviation of the angle error over the steady window (degrees electrical).
    pub angle_error_std_deg: Option<f64>,
    /// Mean speed over the steady window (rpm).
    pub speed_mean_rpm: Option<f64>,
    /// RMS of speed minus reference over the steady window (rpm).
    pub speed_error_rms_rpm: Option<f64>,
    /// Mean of estimated minus true speed over the steady window (rpm).
    pub speed_estimate_bias_rpm: Option<f64>,
    /// Largest rotation against the first commanded direction, while the reference keeps that direction
    /// (degrees mechanical).
    pub max_backward_mech_deg: f64,
    /// Speed at the end (rpm).
    pub final_speed_rpm: f64,
    /// Estimated speed at the end (rpm).
    pub final_speed_hat_rpm: f64,
    /// Mean NIS over the steady window.
    pub nis_mean: Option<f64>,
    /// Every pulse test.
    pub detections: Vec<DetectionSummary>,
    /// Every resistance measurement (none unless [`DriveConfig::commission_resistance`] is set).
    pub commissionings: Vec<CommissioningSummary>,
    /// Every fault.
    pub faults: Vec<FaultRecord>,
    /// Phase at the end.
    pub final_phase: PhaseKind,
}

/// Everything a run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Control period (s).
    pub sample_time: f64,
    /// One record per control period.
    pub records: Vec<Record>,
    /// The figures.
    pub summary: Summary,
}

/// Runs `scenario` on the drive `config`.
///
/// ```
/// use sensorless_drive::{DriveConfig, Scenario, run};
/// let mut s = Scenario::fig5();
/// s.duration = 0.05;
/// let trace = run(&DriveConfig::chbeb2009(), &s)?;
/// assert_eq!(trace.records.len(), 100);
/// assert!(trace.summary.faults.is_empty());
/// # Ok::<(), sensorless_drive::DriveError>(())
/// ```
///
/// # Errors
/// [`DriveError::Config`] naming the field of `config` or `scenario` that is out of range.
pub fn run(config: &DriveConfig, scenario: &Scenario) -> Result<Trace, DriveError> {
    config.validate()?;
    scenario.validate()?;
    match config.plant.magnetics {
        Magnetics::Linear => run_with(config, scenario, Linear::new(&config.motor)),
        Magnetics::Saturating => {
            let m = SaturatingD::with_ld_and_b(
                &config.motor,
                pmsm_model::magnetics::CHBEB2009_B,
                pmsm_model::magnetics::SATURATION_EXPONENT,
            )
            .map_err(|e| ConfigError::from(e).within("motor"))?;
            run_with(config, scenario, m)
        }
    }
}

fn run_with<M: MagneticModel<f64> + Clone>(
    config: &DriveConfig,
    scenario: &Scenario,
    magnetics: M,
) -> Result<Trace, DriveError> {
    let ts = config.sample_time();
    let motor = &config.motor;
    let mut drive = SensorlessDrive::new(config.controller(&scenario.mismatch)?)?;
    let detector = Detector::new(config.detector).map_err(|e| ConfigError::from(e).within("detector"))?;
    let sensor_err = |e| ConfigError::from(e).within("sensor");
    let mut sensor = CurrentSensor::new(config.sensor, config.seed).map_err(sensor_err)?;
    // The probe's read-back noise is independent of the run's (another stream of the same sensor spec).
    let mut probe_seed = config.seed ^ 0x9e37_79b9_7f4a_7c15;

    let mut sim = Simulator::new(*motor, magnetics, RotorMode::Free);
    sim.set_max_substep(config.plant.max_substep);
    sim.set_angle(scenario.initial_angle);
    let theta_start = sim.angle_unwrapped();

    let n_samples = (scenario.duration / ts).round() as usize;
    let mut records = Vec::with_capacity(n_samples);
    let mut detections = Vec::new();
    let mut commissionings: Vec<CommissioningSummary> = Vec::new();
    // The measurement of the current detection, if one is running, and whether it has been done.
    let mut commissioning: Option<(ResistanceCommissioning<f64>, f64)> = None;
    let mut commissioned = false;
    let mut faults: Vec<FaultRecord> = Vec::new();
    let mut run_start: Option<f64> = None;
    let mut seed_time: Option<f64> = None;
    let mut restarts = 0;
    let mut fault_since: Option<f64> = None;
    let direction = scenario.speed_profile.iter().map(|p| p.1).find(|n| *n != 0.0).unwrap_or(1.0).signum();
    let mut same_direction = true;
    let mut max_backward: f64 = 0.0;

    if let Start::Seeded { offset, sigma } = scenario.start {
        drive.seed(sim.angle() + offset, sigma)?;
    }

    while sim.time() < scenario.duration - 0.5 * ts {
        match drive.phase().clone() {
            Phase::Detect => {
                let t = sim.time();
                let true_angle = sim.angle();
                let before = sim.angle_unwrapped();
                let probe_sensor = CurrentSensor::new(config.sensor, probe_seed).map_err(sensor_err)?;
                probe_seed = probe_seed.wrapping_add(1);
                let mut probe = SimProbe::new(sim, config.inverter.dc_voltage()).with_sensor(probe_sensor);
                drive.detect(&detector, &mut probe, config.sensor.noise_rms)?;
                commissioned = false;
                sim = probe.into_simulator();
                align_to_carrier(&mut sim, &config.inverter);
                let moved = (sim.angle_unwrapped() - before).abs().to_degrees() / motor.np();
                if let Some(d) = drive.detection() {
                    let angle = d.angle();
                    let seed_sigma = match drive.phase() {
                        Phase::Seed { sigma, .. } => Some(sigma.to_degrees()),
                        _ => None,
                    };
                    detections.push(DetectionSummary {
                        t,
                        true_angle,
                        angle_mod_pi: d.angle_mod_pi,
                        angle,
                        error_deg: angle.map(|a| angle_diff(a, true_angle).to_degrees()),
                        polarity: d.polarity.polarity,
                        margin: d.polarity.margin,
                        seed_sigma_deg: seed_sigma,
                        pulses: d.pulses,
                        test_time: d.test_time,
                        rotor_movement_mech_deg: moved,
                    });
                }
                if let Phase::Fault(reason) = drive.phase() {
                    faults.push(FaultRecord { t: sim.time(), reason: reason.clone() });
                    fault_since = Some(sim.time());
                }
            }
            Phase::Seed { .. } => match config.commission_resistance.filter(|_| !commissioned) {
                None => drive.seed_detected()?,
                Some(settings) => {
                    let (c, start_angle) = match &mut commissioning {
                        Some(c) => c,
                        None => {
                            commissionings.push(CommissioningSummary {
                                t: sim.time(),
                                rs: None,
                                model_rs: drive.config().model.rs(),
                                duration: 0.0,
                                rotor_movement_mech_deg: 0.0,
                            });
                            commissioning.insert((drive.commissioning(settings)?, sim.angle_unwrapped()))
                        }
                    };
                    let t = sim.time();
                    // Before the closed loop the references of t = 0 hold, as in the fault state.
                    let (speed_ref, load) = (scenario.speed_ref_rpm(0.0), scenario.load(0.0));
                    sim.set_load(load);
                    let measured = sensor.measure(sim.currents());
                    let out = c.step(measured).unwrap_or_else(|reason| {
                        faults.push(FaultRecord { t, reason: reason.clone() });
                        fault_since = Some(t);
                        drive.trip(reason);
                        StepOutput { i_ab: measured.to_alpha_beta(), ..StepOutput::safe() }
                    });
                    records.push(record(t, drive.phase().kind(), &sim, &out, speed_ref, load, motor));
                    sim.step_pwm(out.duties, &config.inverter, config.plant.pwm, ts);
                    let moved = (sim.angle_unwrapped() - *start_angle).abs().to_degrees() / motor.np();
                    let rs = c.estimate().filter(|_| c.is_complete()).map(|e| e.rs);
                    if let Some(summary) = commissionings.last_mut() {
                        summary.rotor_movement_mech_deg = summary.rotor_movement_mech_deg.max(moved);
                        summary.duration = sim.time() - summary.t;
                        summary.rs = rs;
                    }
                    if let Some(rs) = rs {
                        drive.set_model_resistance(rs)?;
                        commissioned = true;
                    }
                    if commissioned || drive.phase().kind() == PhaseKind::Fault {
                        commissioning = None;
                    }
                }
            },
            Phase::Run | Phase::Fault(_) => {
                let t = sim.time();
                let running = drive.phase().kind() == PhaseKind::Run;
                if running && seed_time.is_none() {
                    seed_time = Some(t);
                }
                if running && run_start.is_none() {
                    run_start = Some(t);
                }
                // The profiles start with the first closed loop; until then the references of t = 0 hold.
                let tr = run_start.map_or(0.0, |t0| t - t0);
                let speed_ref = scenario.speed_ref_rpm(tr);
                if speed_ref * direction < 0.0 {
                    same_direction = false;
                }
                let load = scenario.load(tr);
                sim.set_load(load);
                let i_true = sim.currents();
                let measured = sensor.measure(i_true);
                let was_running = running;
                let out = drive.step(measured, rpm_to_electrical(motor, speed_ref));
                if was_running && let Phase::Fault(reason) = drive.phase() {
                    faults.push(FaultRecord { t, reason: reason.clone() });
                    fault_since = Some(t);
                }
                records.push(record(t, drive.phase().kind(), &sim, &out, speed_ref, load, motor));
                sim.step_pwm(out.duties, &config.inverter, config.plant.pwm, ts);
                // A restart needs a stopped machine: at zero voltage a turning rotor drives current, so
                // wait until the measured current has stayed below STANDSTILL_CURRENT for the delay.
                if measured.to_array().iter().any(|i| i.abs() > STANDSTILL_CURRENT) {
                    fault_since = Some(sim.time());
                }
                if let (Phase::Fault(_), Some(since)) = (drive.phase(), fault_since)
                    && restarts < config.max_restarts
                    && sim.time() - since >= config.restart_delay
                {
                    drive.restart()?;
                    restarts += 1;
                    seed_time = None;
                }
            }
        }
        if same_direction {
            let back = direction * (theta_start - sim.angle_unwrapped());
            max_backward = max_backward.max(back.to_degrees() / motor.np());
        }
    }

    let events = Events { detections, commissionings, faults };
    let summary = summarise(scenario, &records, run_start, seed_time, max_backward, events, drive.phase());
    Ok(Trace { sample_time: ts, records, summary })
}

/// The record of the control period at `t`: the plant's state, the controller's output `out`.
fn record<M: MagneticModel<f64>>(
    t: f64,
    phase: PhaseKind,
    sim: &Simulator<f64, M>,
    out: &StepOutput<f64>,
    speed_ref: f64,
    load: Load<f64>,
    motor: &MotorParams<f64>,
) -> Record {
    let theta = sim.angle();
    let i_ab = sim.currents().to_alpha_beta();
    let i_dq = sim.currents_dq();
    Record {
        t,
        phase,
        theta,
        theta_hat: out.theta,
        angle_error: angle_diff(out.theta, theta),
        speed_rpm: electrical_to_rpm(motor, sim.speed()),
        speed_hat_rpm: electrical_to_rpm(motor, out.omega),
        speed_ref_rpm: speed_ref,
        i_alpha_meas: out.i_ab.alpha,
        i_beta_meas: out.i_ab.beta,
        i_alpha: i_ab.alpha,
        i_beta: i_ab.beta,
        i_d: i_dq.d,
        i_q: i_dq.q,
        i_d_meas: out.i_dq.d,
        i_q_meas: out.i_dq.q,
        i_d_ref: out.i_dq_ref.d,
        i_q_ref: out.i_dq_ref.q,
        v_alpha: out.v_ab.alpha,
        v_beta: out.v_ab.beta,
        duty_a: out.duties.a,
        duty_b: out.duties.b,
        duty_c: out.duties.c,
        nis: out.nis,
        torque: sim.torque(),
        load_torque: load.torque(sim.speed_mech()),
    }
}

/// Waits at zero voltage until the next zero-vector centre of the free-running carrier (a multiple of
/// half its period). Samples taken there see no ripple, and the volt-seconds of any window of
/// `Ts` = 2.5 periods starting there equal duty × `Ts` exactly, which is what the EKF assumes.
fn align_to_carrier<M: MagneticModel<f64>>(sim: &mut Simulator<f64, M>, inverter: &InverterParams<f64>) {
    let half = 0.5 * inverter.pwm_period();
    let t = sim.time();
    let next = (t / half - 1e-9).ceil() * half;
    if next - t > 1e-12 {
        sim.step_voltages(Abc::new(0.0, 0.0, 0.0), next - t);
    }
    sim.set_time(next);
}

/// What happened besides the control periods.
struct Events {
    detections: Vec<DetectionSummary>,
    commissionings: Vec<CommissioningSummary>,
    faults: Vec<FaultRecord>,
}

fn summarise(
    scenario: &Scenario,
    records: &[Record],
    run_start: Option<f64>,
    seed_time: Option<f64>,
    max_backward_mech_deg: f64,
    events: Events,
    phase: &Phase,
) -> Summary {
    let band = CONVERGENCE_BAND_DEG.to_radians();
    let running = |r: &&Record| r.phase == PhaseKind::Run;
    let convergence_time = seed_time.and_then(|t0| {
        let run: Vec<&Record> = records.iter().filter(running).collect();
        let last_out = run.iter().rposition(|r| r.angle_error.abs() >= band);
        match last_out {
            None => run.first().map(|r| r.t - t0),
            Some(k) if k + 1 < run.len() => Some(run[k + 1].t - t0),
            Some(_) => None,
        }
    });
    let initial_max_error_deg = seed_time.map(|t0| {
        records
            .iter()
            .filter(|r| r.t >= t0 && r.t < t0 + 0.02)
            .map(|r| r.angle_error.abs().to_degrees())
            .fold(0.0, f64::max)
    });
    let window: Vec<&Record> = match (scenario.steady_window, run_start) {
        (Some((a, b)), Some(t0)) => {
            records.iter().filter(running).filter(|r| r.t - t0 >= a && r.t - t0 <= b).collect()
        }
        _ => Vec::new(),
    };
    let stat = |f: &dyn Fn(&Record) -> f64| -> Option<(f64, f64)> {
        if window.is_empty() {
            return None;
        }
        let n = window.len() as f64;
        let mean = window.iter().map(|r| f(r)).sum::<f64>() / n;
        let var = window.iter().map(|r| (f(r) - mean).powi(2)).sum::<f64>() / n;
        Some((mean, var.sqrt()))
    };
    let angle = stat(&|r| r.angle_error.to_degrees());
    let last = records.last();
    Summary {
        scenario: scenario.name.clone(),
        run_start,
        convergence_time,
        initial_max_error_deg,
        angle_error_mean_deg: angle.map(|a| a.0),
        angle_error_std_deg: angle.map(|a| a.1),
        speed_mean_rpm: stat(&|r| r.speed_rpm).map(|s| s.0),
        speed_error_rms_rpm: stat(&|r| (r.speed_rpm - r.speed_ref_rpm).powi(2)).map(|s| s.0.sqrt()),
        speed_estimate_bias_rpm: stat(&|r| r.speed_hat_rpm - r.speed_rpm).map(|s| s.0),
        max_backward_mech_deg,
        final_speed_rpm: last.map_or(0.0, |r| r.speed_rpm),
        final_speed_hat_rpm: last.map_or(0.0, |r| r.speed_hat_rpm),
        nis_mean: stat(&|r| r.nis).map(|s| s.0),
        detections: events.detections,
        commissionings: events.commissionings,
        faults: events.faults,
        final_phase: phase.kind(),
    }
}

impl Trace {
    /// Records in [`PhaseKind::Run`] whose time since the closed-loop start is in `[from, to]`.
    pub fn window(&self, from: f64, to: f64) -> impl Iterator<Item = &Record> {
        let t0 = self.summary.run_start.unwrap_or(0.0);
        self.records.iter().filter(move |r| r.phase == PhaseKind::Run && r.t - t0 >= from && r.t - t0 <= to)
    }
}
