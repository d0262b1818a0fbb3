//! Commissioning of a configured motor in simulation: the drive core's
//! [`Commissioning`] sequence run against the plant.
//!
//! The configured motor and inverter are the plant's truth; the sequence is told only what a user knows
//! ([`Nameplate`]: pole pairs, current limit — the controller's `max_current` —, speed limit, control and
//! carrier periods, the sensor's noise and step) and sees only the board's measurements. The rotor starts
//! at rest at the given angle, unloaded. [`commission`] returns what it identified with its
//! uncertainties, the time each stage took, the rotor's movement during the electrical (standstill)
//! tests, and a trace for a figure.

use pmsm_model::frames::Abc;
use pmsm_model::magnetics::{Linear, MagneticModel};
use pmsm_model::mechanics::electrical_to_rpm;
use pmsm_model::params::MotorParams;
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::{Probe, ProbeError};
use sensorless_drive::commission::{
    CommissionFailure, CommissionReport, CommissionStage, Commissioning, Nameplate,
};
use sensorless_drive::{Command, PowerStage, PulseResponse, Sample};

use crate::board::SimBoard;
use crate::config::{Identified, Magnetics, SimConfig};
use crate::error::{ConfigError, SimError};

/// The longest a commissioning may take before the harness gives up (s of motor time).
pub const COMMISSION_TIMEOUT: f64 = 10.0;

/// One control period of a commissioning, for the figure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommissionSample {
    /// Plant time (s).
    pub t: f64,
    /// The stage that commanded this period.
    pub stage: CommissionStage,
    /// The rotor's true speed (rpm).
    pub speed_rpm: f64,
    /// The true phase-current amplitude (A).
    pub current: f64,
}

/// What a simulated commissioning gave.
#[derive(Debug, Clone, PartialEq)]
pub struct CommissionRun {
    /// The identified values, when the sequence finished.
    pub report: Option<CommissionReport<f64>>,
    /// Why it stopped, when it did not.
    pub failure: Option<CommissionFailure<f64>>,
    /// Time of each stage of [`CommissionStage::MEASURING`] (s).
    pub stage_times: [(CommissionStage, f64); 6],
    /// Total motor time (s).
    pub duration: f64,
    /// The largest rotor movement from its initial angle during the standstill stages (mechanical
    /// degrees).
    pub standstill_movement_mech_deg: f64,
    /// The plant's truth.
    pub truth: MotorParams<f64>,
    /// The plant's dead time (s).
    pub dead_time: f64,
    /// One sample per control period (pulses and shorts are inside a period).
    pub trace: Vec<CommissionSample>,
}

impl CommissionRun {
    /// What the drive is told after this commissioning ([`SimConfig::with_identified`]): the
    /// identified motor and dead time, when the sequence finished with values the motor model accepts.
    pub fn identified(&self) -> Option<Identified> {
        let r = self.report.as_ref()?;
        let inductance_sigma = (r.ld.1 / r.ld.0).max(r.lq.1 / r.lq.0);
        Some(Identified { motor: r.motor().ok()?, dead_time: r.dead_time.0, inductance_sigma })
    }
}

/// The nameplate of `config`'s motor with speed limit `max_speed_rpm`: what [`commission`] tells the
/// sequence.
pub fn nameplate(config: &SimConfig, max_speed_rpm: f64) -> Nameplate<f64> {
    Nameplate {
        pole_pairs: config.motor.pole_pairs(),
        max_current: config.foc.max_current,
        max_speed_rpm,
        sample_time: config.sample_time(),
        pwm_frequency: config.inverter.pwm_frequency(),
        noise_rms: config.sensor.noise_rms,
        lsb: config.sensor.lsb(),
    }
}

/// Commissions `config`'s motor (speed limit `max_speed_rpm`), at rest at electrical angle
/// `initial_angle` (rad), on `config`'s plant, inverter and sensor (see the module documentation).
///
/// ```no_run
/// let cfg = sensorless_sim::SimConfig::chbeb2009().with_dead_time(1e-6)?;
/// let run = sensorless_sim::commission::commission(&cfg, 4000.0, 0.7)?;
/// let r = run.report.expect("commissioned");
/// assert!((r.staircase.rs / 1.4 - 1.0).abs() < 0.01);
/// # Ok::<(), sensorless_sim::SimError>(())
/// ```
///
/// # Errors
/// [`SimError::Config`] for the plant's sub-step or sensor, or a nameplate the sequence refuses
/// (`max_speed_rpm`, `max_current`, ...).
pub fn commission(
    config: &SimConfig,
    max_speed_rpm: f64,
    initial_angle: f64,
) -> Result<CommissionRun, SimError> {
    // Not `config.validate()`: the drive settings it checks are what commissioning replaces (a motor
    // without saliency, which the drive refuses, is one commissioning must be able to tell about).
    let h = config.plant.max_substep;
    if !(h.is_finite() && h > 0.0 && h <= 1e-4) {
        return Err(ConfigError::new("plant.max_substep", h, "in (0, 1e-4] s").into());
    }
    if !initial_angle.is_finite() {
        return Err(ConfigError::new("initial_angle", initial_angle, "finite (rad)").into());
    }
    let sequence = Commissioning::new(nameplate(config, max_speed_rpm))?;
    match config.plant.magnetics {
        Magnetics::Linear => run(config, sequence, Linear::new(&config.motor), initial_angle),
        Magnetics::Saturating => run(config, sequence, Magnetics::saturating(&config.motor)?, initial_angle),
        Magnetics::CrossSaturating => {
            run(config, sequence, Magnetics::cross_saturating(&config.motor)?, initial_angle)
        }
    }
}

fn run<M: MagneticModel<f64> + Clone>(
    config: &SimConfig,
    mut sequence: Commissioning<f64>,
    magnetics: M,
    initial_angle: f64,
) -> Result<CommissionRun, SimError> {
    let motor = config.motor;
    let mut sim = Simulator::new(motor, magnetics, RotorMode::Free);
    sim.set_max_substep(config.plant.max_substep);
    sim.set_angle(initial_angle);
    let mut board = SimBoard::new(sim, config.inverter, config.plant.pwm, config.sensor, config.seed, false)
        .map_err(|e| ConfigError::from(e).within("sensor"))?;
    let ts = config.sample_time();
    let start = board.simulator().angle_unwrapped();
    let np = motor.np();
    let mut moved: f64 = 0.0;
    let mut trace = Vec::new();
    let (mut dt, mut pulse) = (0.0, None);
    while !matches!(sequence.stage(), CommissionStage::Done | CommissionStage::Failed)
        && board.simulator().time() < COMMISSION_TIMEOUT
    {
        let Ok(m) = board.measure();
        let sample = Sample { currents: m.currents, dc_voltage: m.dc_voltage, dt, pulse, fault_input: false };
        let command = sequence.step(&sample);
        let stage = sequence.stage();
        let t0 = board.simulator().time();
        pulse = None;
        match command {
            Command::Duties(d) => {
                let Ok(()) = board.set_duties(d);
                board.hold(ts);
            }
            Command::Disable | Command::Switching => {
                let Ok(()) = board.disable();
                board.hold(ts);
            }
            Command::Resync => {
                let Ok(()) = board.resync();
            }
            Command::Pulse(r) => {
                pulse = Some(probe(&mut board, |b| b.pulse(r.vector, r.duration), r.decay_timeout));
            }
            Command::Short { duration, decay_timeout } => {
                pulse = Some(probe(&mut board, |b| b.short(duration), decay_timeout));
            }
        }
        let sim = board.simulator();
        dt = sim.time() - t0;
        if stage.at_standstill() || sequence.stage().at_standstill() {
            moved = moved.max((sim.angle_unwrapped() - start).abs() / np);
        }
        let i = sim.currents();
        trace.push(CommissionSample {
            t: sim.time(),
            stage,
            speed_rpm: electrical_to_rpm(&motor, sim.speed()),
            current: Abc::new(i.a, i.b, i.c).to_alpha_beta().norm(),
        });
    }
    let times = sequence.stage_times();
    Ok(CommissionRun {
        report: sequence.report().copied(),
        failure: sequence.failure().copied(),
        stage_times: core::array::from_fn(|k| (CommissionStage::MEASURING[k], times[k])),
        duration: times.iter().sum(),
        standstill_movement_mech_deg: moved.to_degrees(),
        truth: motor,
        dead_time: config.inverter.dead_time(),
        trace,
    })
}

/// One pulse or short through `apply` and the decay after it.
fn probe<M: MagneticModel<f64>>(
    board: &mut SimBoard<M>,
    apply: impl FnOnce(
        &mut SimBoard<M>,
    ) -> Result<pulse_position::PhaseCurrents<f64>, pulse_position::sim::SimProbeError>,
    timeout: f64,
) -> PulseResponse<f64> {
    let peak = match apply(board) {
        Ok(i) => Abc::new(i.a, i.b, i.c),
        Err(e) => return PulseResponse::Failed(e.kind()),
    };
    match board.decay(timeout) {
        Ok(decay_time) => PulseResponse::Applied { peak, decay_time },
        Err(e) => PulseResponse::Failed(e.kind()),
    }
}
