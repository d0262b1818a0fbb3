//! The simulated board: the `pmsm-model` plant, its inverter and current sensor behind the drive core's
//! board seam ([`PowerStage`]) and the detector's ([`Probe`]).
//!
//! It behaves as a board whose ADC is triggered by the PWM carrier: while the carrier runs (after the
//! first duties, or after the restart that follows a pulse test) every [`measure`](PowerStage::measure)
//! is a conversion through the noisy, quantising run sensor; while it is stopped (before the drive has
//! commanded anything, and during a pulse test) the board reads its currents directly, as a pulse
//! test's own decay regulator does. The pulse read-backs go through a separate sensor stream, seeded
//! anew for each test, so the run's noise does not depend on how many pulses a test took.
//!
//! Between sampling instants the runner advances the plant with [`SimBoard::hold`] (duties over `Ts`,
//! through the averaged or switching inverter) or [`SimBoard::hold_state`] (one switch state over a
//! sub-step).
//!
//! The board keeps a log of every pulse and short it applied ([`PulseRecord`]), since a whole test
//! happens inside one service call and no control period sees it; the runner takes it with
//! [`SimBoard::take_pulses`] after each period.

use std::convert::Infallible;

use pmsm_model::frames::Abc;
use pmsm_model::inverter::{PwmMode, SwitchState};
use pmsm_model::magnetics::MagneticModel;
use pmsm_model::params::InverterParams;
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::Simulator;
use pulse_position::sim::{SimProbe, SimProbeError};
use pulse_position::{PhaseCurrents, Probe, SwitchVector};
use sensorless_drive::{Measurement, PowerStage};

use crate::scenario::Injection;
use crate::trace::{PulseKind, PulseRecord};

/// The series resistance that stands for an open phase (Ω): its current is a few tenths of an ampere
/// at most while the others carry amperes.
const OPEN_PHASE_RESISTANCE: f64 = 500.0;

/// The plant's sub-step once a phase is open (s).
const OPEN_PHASE_SUBSTEP: f64 = 2e-6;

/// What the inverter holds until the runner's next [`SimBoard::hold`].
#[derive(Debug, Clone, Copy, PartialEq)]
enum Gates {
    /// Duties of the three legs.
    Duties(Abc<f64>),
    /// All gates off. The simulated inverter has no diode model; below the speed where the line
    /// back-EMF exceeds the DC link the diodes carry no current, so the board holds the current at zero
    /// (`SimProbe::hold_off`).
    Off,
}

/// The plant as a board (see the module documentation).
#[derive(Debug, Clone)]
pub struct SimBoard<M> {
    probe: SimProbe<f64, M>,
    inverter: InverterParams<f64>,
    pwm: PwmMode,
    sensor: CurrentSensor<f64>,
    sensor_spec: CurrentSensorSpec<f64>,
    /// Seed of the next pulse test's read-back stream.
    probe_seed: u64,
    dc_voltage: f64,
    carrier_running: bool,
    testing: bool,
    gates: Gates,
    faults: SensorFaults,
    /// Plant time of the last measurement: the drive's last sampling instant.
    measured_at: Option<f64>,
    /// The pulses and shorts applied since the last [`SimBoard::take_pulses`].
    pulses: Vec<PulseRecord>,
    /// The winding's resistance as a factor of the motor's `Rs` (its temperature).
    resistance_factor: f64,
    /// The phases an injected fault has opened.
    open: [bool; 3],
}

/// Faults of the current sensing, applied to each conversion of the run sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SensorFaults {
    /// The range readings clip at (A); `None`: the sensor's own.
    full_scale: Option<f64>,
    gain: [f64; 3],
    /// A channel that repeats this reading.
    stuck: [Option<f64>; 3],
    /// The last reading of each channel.
    last: [f64; 3],
    /// A reading of phase a for the next conversion only.
    glitch: Option<f64>,
}

impl Default for SensorFaults {
    fn default() -> Self {
        Self { full_scale: None, gain: [1.0; 3], stuck: [None; 3], last: [0.0; 3], glitch: None }
    }
}

impl SensorFaults {
    fn apply(&mut self, reading: Abc<f64>) -> Abc<f64> {
        let mut r = reading.to_array();
        for (k, x) in r.iter_mut().enumerate() {
            *x *= self.gain[k];
            if let Some(fs) = self.full_scale {
                *x = x.clamp(-fs, fs);
            }
            *x = self.stuck[k].unwrap_or(*x);
            self.last[k] = *x;
        }
        if let Some(g) = self.glitch.take() {
            r[0] = g;
        }
        Abc::new(r[0], r[1], r[2])
    }
}

impl<M: MagneticModel<f64>> SimBoard<M> {
    /// A board around `sim` on `inverter`, modulating with `pwm`, sampling through `sensor` (a stream
    /// seeded with `seed`; the pulse tests' read-backs use streams derived from it). With
    /// `carrier_running`, the PWM carrier (and so the triggered ADC) runs from the start.
    ///
    /// # Errors
    /// The sensor's [`pmsm_model::FieldError`].
    pub fn new(
        sim: Simulator<f64, M>,
        inverter: InverterParams<f64>,
        pwm: PwmMode,
        sensor: CurrentSensorSpec<f64>,
        seed: u64,
        carrier_running: bool,
    ) -> Result<Self, pmsm_model::FieldError> {
        let probe = SimProbe::new(sim, inverter.dc_voltage());
        Ok(Self {
            probe,
            inverter,
            pwm,
            sensor: CurrentSensor::new(sensor, seed)?,
            sensor_spec: sensor,
            probe_seed: seed ^ 0x9e37_79b9_7f4a_7c15,
            dc_voltage: inverter.dc_voltage(),
            carrier_running,
            testing: false,
            gates: Gates::Duties(Abc::new(0.5, 0.5, 0.5)),
            faults: SensorFaults::default(),
            measured_at: None,
            pulses: Vec::new(),
            resistance_factor: 1.0,
            open: [false; 3],
        })
    }

    /// Injects `fault` from now on.
    pub fn inject(&mut self, fault: Injection) {
        let f = &mut self.faults;
        match fault {
            Injection::SensorRange { full_scale } => f.full_scale = Some(full_scale),
            Injection::SensorGain { phase, gain } => f.gain[usize::from(phase) % 3] = gain,
            Injection::SensorStuck { phase } => {
                let k = usize::from(phase) % 3;
                f.stuck[k] = Some(f.last[k]);
            }
            Injection::OpenPhase { phase } => {
                self.open[usize::from(phase) % 3] = true;
                self.set_resistances();
                // L/R of the open phase is 11 µs on the built-in motor: RK4 needs sub-steps below it.
                self.simulator_mut().set_max_substep(OPEN_PHASE_SUBSTEP);
            }
            Injection::SensorGlitch { current } => f.glitch = Some(current),
        }
    }

    /// The DC link is at `voltage` (V) from now on: the inverter switches it and the board reports it.
    /// A voltage the inverter refuses (not finite and positive; [`crate::Scenario::validate`] rejects
    /// those first) leaves the link as it was.
    pub fn set_dc_voltage(&mut self, voltage: f64) {
        if let Ok(i) = InverterParams::new(voltage, self.inverter.pwm_frequency(), self.inverter.dead_time())
        {
            self.inverter = i;
            self.dc_voltage = voltage;
        }
    }

    /// Scales the resistance of every phase to `factor` times the motor's `Rs` (the winding's
    /// temperature); a phase a fault has opened stays open. A factor that is not finite and positive
    /// is ignored.
    pub fn set_resistance_factor(&mut self, factor: f64) {
        if factor.is_finite() && factor > 0.0 {
            self.resistance_factor = factor;
            self.set_resistances();
        }
    }

    /// Gives the plant the phase resistances of the winding's temperature and the open phases.
    fn set_resistances(&mut self) {
        let rs = self.simulator().params().rs();
        let r = self.open.map(|open| if open { OPEN_PHASE_RESISTANCE } else { rs * self.resistance_factor });
        // The plant's own `Rs` in every phase is its path without per-phase resistances.
        let per_phase = (r != [rs; 3]).then(|| Abc::new(r[0], r[1], r[2]));
        self.simulator_mut().set_phase_resistances(per_phase);
    }

    /// The plant.
    pub fn simulator(&self) -> &Simulator<f64, M> {
        self.probe.simulator()
    }

    /// The plant, mutably (to set the load, for instance).
    pub fn simulator_mut(&mut self) -> &mut Simulator<f64, M> {
        self.probe.simulator_mut()
    }

    /// Plant time of the last measurement, the drive's last sampling instant (s); `None` before the first.
    pub fn measured_at(&self) -> Option<f64> {
        self.measured_at
    }

    /// The DC-link voltage the board holds and reports (V).
    pub fn dc_voltage(&self) -> f64 {
        self.dc_voltage
    }

    /// Holds what the drive last commanded for `dt` seconds.
    pub fn hold(&mut self, dt: f64) {
        match self.gates {
            Gates::Duties(d) => {
                let inverter = self.inverter;
                let pwm = self.pwm;
                self.simulator_mut().step_pwm(d, &inverter, pwm, dt);
            }
            Gates::Off => self.probe.hold_off(dt),
        }
    }

    /// Holds switch state `state` for `dt` seconds (a current controller that switches itself).
    pub fn hold_state(&mut self, state: SwitchState, dt: f64) {
        let vdc = self.dc_voltage;
        self.simulator_mut().step_switch_state(state, vdc, dt);
    }

    /// The pulses and shorts applied since the previous call, in order; the board forgets them.
    pub fn take_pulses(&mut self) -> Vec<PulseRecord> {
        std::mem::take(&mut self.pulses)
    }

    /// The phase currents through a sensor stream of the run's specification seeded with `seed` (a
    /// fast-loop ADC, for instance).
    ///
    /// # Errors
    /// The sensor's [`pmsm_model::FieldError`].
    pub fn sensor_stream(&self, seed: u64) -> Result<CurrentSensor<f64>, pmsm_model::FieldError> {
        CurrentSensor::new(self.sensor_spec, seed)
    }
}

impl<M: MagneticModel<f64>> PowerStage<f64> for SimBoard<M> {
    type Error = Infallible;

    fn measure(&mut self) -> Result<Measurement<f64>, Infallible> {
        self.measured_at = Some(self.simulator().time());
        let i = self.simulator().currents();
        let currents =
            if self.carrier_running && !self.testing { self.faults.apply(self.sensor.measure(i)) } else { i };
        Ok(Measurement { currents, dc_voltage: self.dc_voltage, fault_input: false })
    }

    fn set_duties(&mut self, duties: Abc<f64>) -> Result<(), Infallible> {
        self.gates = Gates::Duties(duties);
        self.carrier_running = true;
        self.testing = false;
        Ok(())
    }

    fn disable(&mut self) -> Result<(), Infallible> {
        self.gates = Gates::Off;
        Ok(())
    }

    /// Waits with the gates off until the next zero-vector centre of the free-running carrier (a
    /// multiple of half its period). Samples taken there see no ripple, and the volt-seconds of any window of
    /// `Ts` = 2.5 periods starting there equal duty × `Ts` exactly, which is what the EKF assumes.
    fn resync(&mut self) -> Result<(), Infallible> {
        let half = 0.5 * self.inverter.pwm_period();
        let t = self.simulator().time();
        let next = (t / half - 1e-9).ceil() * half;
        if next - t > 1e-12 {
            // Gates off while the carrier restarts: a turning rotor drives no current then.
            self.probe.hold_off(next - t);
            // The regulator's steps add up to the wait only to rounding: land on the centre exactly.
            self.simulator_mut().set_time(next);
        }
        self.testing = false;
        self.carrier_running = true;
        Ok(())
    }
}

impl<M: MagneticModel<f64>> SimBoard<M> {
    /// Stops the carrier for a pulse or a short; at the first of a test, a new read-back stream.
    fn begin_test(&mut self) {
        if !self.testing {
            let sensor = CurrentSensor::new(self.sensor_spec, self.probe_seed).ok();
            self.probe_seed = self.probe_seed.wrapping_add(1);
            self.probe.set_sensor(sensor);
            self.testing = true;
        }
        self.carrier_running = false;
    }

    /// Applies a pulse or short through `apply` and logs it (a failed one is not logged: it has no
    /// currents, and the drive faults with its kind).
    fn logged(
        &mut self,
        kind: PulseKind,
        duration: f64,
        apply: impl FnOnce(&mut SimProbe<f64, M>) -> Result<PhaseCurrents<f64>, SimProbeError>,
    ) -> Result<PhaseCurrents<f64>, SimProbeError> {
        self.begin_test();
        let t = self.simulator().time();
        let measured = apply(&mut self.probe)?;
        self.pulses.push(PulseRecord {
            t,
            kind,
            duration,
            measured: Abc::new(measured.a, measured.b, measured.c),
            currents: self.simulator().currents(),
            decay_time: None,
        });
        Ok(measured)
    }
}

impl<M: MagneticModel<f64>> Probe<f64> for SimBoard<M> {
    type Error = SimProbeError;

    fn pulse(&mut self, vector: SwitchVector, duration: f64) -> Result<PhaseCurrents<f64>, SimProbeError> {
        self.logged(PulseKind::Pulse(vector), duration, |p| p.pulse(vector, duration))
    }

    fn decay(&mut self, timeout: f64) -> Result<f64, SimProbeError> {
        let decay_time = self.probe.decay(timeout)?;
        if let Some(last) = self.pulses.last_mut() {
            last.decay_time = Some(decay_time);
        }
        Ok(decay_time)
    }

    fn short(&mut self, duration: f64) -> Result<PhaseCurrents<f64>, SimProbeError> {
        self.logged(PulseKind::Short, duration, |p| p.short(duration))
    }
}

/// The simulated board seen by an `f32` drive (what a microcontroller runs): the plant stays in `f64`,
/// and every number crosses the seam rounded to `f32`, as an ADC reading or a timer value would.
///
/// ```
/// use pmsm_model::magnetics::SaturatingD;
/// use pmsm_model::params::{InverterParams, MotorParams};
/// use pmsm_model::inverter::PwmMode;
/// use pmsm_model::sensor::CurrentSensorSpec;
/// use pmsm_model::sim::{RotorMode, Simulator};
/// use sensorless_drive::{Drive, DriveSettings, PhaseKind};
/// use sensorless_sim::{SimBoard, SinglePrecision};
///
/// let sim = Simulator::new(MotorParams::chbeb2009(), SaturatingD::chbeb2009(), RotorMode::Free);
/// let spec = CurrentSensorSpec::adc12(0.02);
/// let board = SimBoard::new(sim, InverterParams::chbeb2009(), PwmMode::Averaged, spec, 1, false)?;
/// let mut board = SinglePrecision(board);
/// let mut drive = Drive::new(DriveSettings::<f32>::chbeb2009())?;
/// // The motion check, then the pulse test on the f64 plant, through the f32 seam.
/// while drive.service(&mut board, 500e-6).unwrap().phase != PhaseKind::Run {
///     board.0.hold(500e-6);
/// }
/// let found = drive.detection().and_then(|d| d.angle()).unwrap();
/// let error = pmsm_model::frames::angle_diff(f64::from(found), board.0.simulator().angle());
/// assert!(error.abs() < 3f64.to_radians(), "{}", error.to_degrees());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct SinglePrecision<M>(pub SimBoard<M>);

/// `i` rounded to `f32`.
fn single(i: Abc<f64>) -> Abc<f32> {
    Abc::new(i.a as f32, i.b as f32, i.c as f32)
}

/// A phase-current reading rounded to `f32`.
fn single_phases(i: PhaseCurrents<f64>) -> PhaseCurrents<f32> {
    PhaseCurrents::new(i.a as f32, i.b as f32, i.c as f32)
}

impl<M: MagneticModel<f64>> PowerStage<f32> for SinglePrecision<M> {
    type Error = Infallible;

    fn measure(&mut self) -> Result<Measurement<f32>, Infallible> {
        let m = self.0.measure()?;
        Ok(Measurement {
            currents: single(m.currents),
            dc_voltage: m.dc_voltage as f32,
            fault_input: m.fault_input,
        })
    }

    fn set_duties(&mut self, d: Abc<f32>) -> Result<(), Infallible> {
        self.0.set_duties(Abc::new(f64::from(d.a), f64::from(d.b), f64::from(d.c)))
    }

    fn disable(&mut self) -> Result<(), Infallible> {
        self.0.disable()
    }

    fn resync(&mut self) -> Result<(), Infallible> {
        self.0.resync()
    }
}

impl<M: MagneticModel<f64>> Probe<f32> for SinglePrecision<M> {
    type Error = SimProbeError;

    fn pulse(&mut self, vector: SwitchVector, duration: f32) -> Result<PhaseCurrents<f32>, SimProbeError> {
        self.0.pulse(vector, f64::from(duration)).map(single_phases)
    }

    fn decay(&mut self, timeout: f32) -> Result<f32, SimProbeError> {
        self.0.decay(f64::from(timeout)).map(|t| t as f32)
    }

    fn short(&mut self, duration: f32) -> Result<PhaseCurrents<f32>, SimProbeError> {
        self.0.short(f64::from(duration)).map(single_phases)
    }
}
