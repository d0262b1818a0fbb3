//! The `pmsm-model` simulator behind the [`Probe`] trait (feature `sim`).
//!
//! [`SimProbe`] pulses a simulated machine — locked or free rotor, any magnetic model, an optional current
//! sensor with noise and ADC — exactly as an inverter would: the pulse is one switch state from the DC link.
//! The decay after a pulse is active, so that a whole test stays within a few milliseconds: first the
//! opposite vector until the current along the pulsed axis returns to zero (the fast part, at full voltage),
//! then a current regulator on period-averaged voltages (proportional, with an integral that learns the
//! back-EMF of a creeping rotor), limited to the inverter's linear range `Vdc/√3`, drives the remaining
//! current (the part across the pulsed axis) below a tolerance.

use crate::{PhaseCurrents, Probe, ProbeError, ProbeErrorKind, SwitchVector};
use pmsm_model::Real;
use pmsm_model::frames::{Abc, AlphaBeta};
use pmsm_model::inverter::SwitchState;
use pmsm_model::magnetics::MagneticModel;
use pmsm_model::sensor::CurrentSensor;
use pmsm_model::sim::Simulator;

/// Why a simulated pulse failed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimProbeError {
    /// A pulse or timeout that is not positive and finite (s).
    InvalidDuration {
        /// The rejected duration (s).
        value: f64,
    },
    /// The current was still above the tolerance when the timeout ran out.
    DecayTimeout {
        /// The largest phase current left (A).
        residual: f64,
    },
}

impl ProbeError for SimProbeError {
    fn kind(&self) -> ProbeErrorKind {
        match self {
            SimProbeError::InvalidDuration { .. } => ProbeErrorKind::InvalidRequest,
            SimProbeError::DecayTimeout { .. } => ProbeErrorKind::DecayTimeout,
        }
    }
}

impl core::fmt::Display for SimProbeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SimProbeError::InvalidDuration { value } => write!(f, "pulse duration {value} s is invalid"),
            SimProbeError::DecayTimeout { residual } => {
                write!(f, "{residual} A left after the decay timeout")
            }
        }
    }
}

impl core::error::Error for SimProbeError {}

/// A simulated machine on an ideal two-level inverter, seen through the [`Probe`] trait.
///
/// ```
/// use pmsm_model::magnetics::Linear;
/// use pmsm_model::params::MotorParams;
/// use pmsm_model::sim::{RotorMode, Simulator};
/// use pulse_position::sim::SimProbe;
/// use pulse_position::{Detector, DetectorConfig};
///
/// let p = MotorParams::<f64>::chbeb2009();
/// let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Locked);
/// sim.set_angle(1.0);
/// let mut probe = SimProbe::new(sim, 316.0);
/// let r = Detector::new(DetectorConfig::default()).unwrap().detect(&mut probe).unwrap();
/// assert!((r.angle_mod_pi - 1.0).abs() < 1e-3);
/// ```
#[derive(Debug, Clone)]
pub struct SimProbe<T: Real, M> {
    sim: Simulator<T, M>,
    dc_voltage: T,
    sensor: Option<CurrentSensor<T>>,
    last: Option<SwitchVector>,
    /// Whether the last operation was a short: its decay must hold the current at zero against a
    /// turning rotor's back-EMF.
    shorted: bool,
    step: T,
    tolerance: T,
    gain: T,
}

impl<T: Real, M: MagneticModel<T>> SimProbe<T, M> {
    /// Wraps `sim`, fed from a DC link of `dc_voltage` volts, with exact current read-back.
    ///
    /// The decay regulator runs at a 1 µs step with gain `Ld / 3 µs` (a closed-loop time constant of about
    /// 3 µs, stiff enough that a slowly moving rotor's back-EMF leaves well under 0.1 mA) and stops below
    /// 0.1 mA.
    pub fn new(sim: Simulator<T, M>, dc_voltage: T) -> Self {
        let gain = sim.params().ld() / T::of(3e-6);
        Self {
            sim,
            dc_voltage,
            sensor: None,
            last: None,
            shorted: false,
            step: T::of(1e-6),
            tolerance: T::of(1e-4),
            gain,
        }
    }

    /// Reads the currents through `sensor` (noise, offset, gain, ADC) instead of exactly.
    pub fn with_sensor(mut self, sensor: CurrentSensor<T>) -> Self {
        self.set_sensor(Some(sensor));
        self
    }

    /// Reads the currents through `sensor` from now on, or exactly with `None` (a new noise stream for
    /// the next test on the same machine, for instance).
    pub fn set_sensor(&mut self, sensor: Option<CurrentSensor<T>>) {
        self.sensor = sensor;
    }

    /// Sets the current (A) below which the decay is complete; non-positive values are ignored.
    pub fn with_decay_tolerance(mut self, tolerance: T) -> Self {
        if tolerance > T::zero() && tolerance.is_finite() {
            self.tolerance = tolerance;
        }
        self
    }

    /// The simulator (rotor angle, speed, time, currents).
    pub fn simulator(&self) -> &Simulator<T, M> {
        &self.sim
    }

    /// The simulator, mutably (to move the rotor between tests, for instance).
    pub fn simulator_mut(&mut self) -> &mut Simulator<T, M> {
        &mut self.sim
    }

    /// Unwraps the simulator.
    pub fn into_simulator(self) -> Simulator<T, M> {
        self.sim
    }

    fn state(v: SwitchVector) -> SwitchState {
        SwitchState::from_bits(v.bits())
    }

    /// Holds the phase currents at zero for `duration` seconds, as an inverter with its gates off does for
    /// a rotor whose line back-EMF stays below the DC link (the diodes then never conduct): a current
    /// regulator at the probe's step, proportional with an integral that learns the back-EMF, limited to
    /// the linear range `Vdc/√3`.
    pub fn hold_off(&mut self, duration: T) {
        let end = self.sim.time() + duration;
        let mut emf = AlphaBeta::new(T::zero(), T::zero());
        while end - self.sim.time() > T::of(1e-12) {
            let h = self.step.min(end - self.sim.time());
            self.regulate_to_zero(&mut emf, h);
        }
    }

    /// One step `h` of the zero-current regulator; `emf` is its integral state (V).
    fn regulate_to_zero(&mut self, emf: &mut AlphaBeta<T>, h: T) {
        let v_max = self.dc_voltage / T::of(3.0).sqrt();
        let i_ab = self.sim.currents_alpha_beta();
        // Integral gain for a double pole at the proportional loop's bandwidth (gain / L).
        let ki = self.gain * self.gain / (T::of(4.0) * self.sim.params().ld());
        *emf = AlphaBeta::new(emf.alpha - ki * h * i_ab.alpha, emf.beta - ki * h * i_ab.beta);
        let mut v = AlphaBeta::new(emf.alpha - self.gain * i_ab.alpha, emf.beta - self.gain * i_ab.beta);
        // The limit tested on the square: the `hypot` of the magnitude, a library call, lay between the
        // current and the next step on every step, and is needed only on the few that limit.
        if v.alpha * v.alpha + v.beta * v.beta > v_max * v_max {
            let n = v.norm();
            v = AlphaBeta::new(v.alpha * v_max / n, v.beta * v_max / n);
        }
        self.sim.step_voltages(v.to_abc(), h);
    }

    /// Applies the opposite of the pulsed vector `v` until the current along it is back to zero: the
    /// first point of the probe's step grid (from the decay's `start`) where it is, or where `timeout`
    /// has elapsed.
    ///
    /// The current along the vector falls monotonically under the opposite vector (each rotor axis
    /// decays towards a steady state beyond zero), so the grid points where it is sure to stay positive
    /// are integrated in one interval, at the simulator's sub-step rather than at the probe's step: the
    /// fall so far predicts how many remain, three quarters of them are taken, and an interval that
    /// crossed zero is undone and halved. The decay ends on the same grid point as stepping point by
    /// point (the times are summed the same way), with a state that differs only by the integration
    /// error of the longer sub-steps.
    fn reverse_to_zero(&mut self, v: SwitchVector, start: T, timeout: T) {
        let back = Self::state(v.opposite());
        let along = |sim: &Simulator<T, M>| {
            let i = sim.currents();
            v.along(PhaseCurrents::new(i.a, i.b, i.c))
        };
        let mut now = along(&self.sim);
        let mut ahead = 1usize;
        while self.sim.time() - start < timeout && now > T::zero() {
            let (mut end, mut steps) = (self.sim.time(), 0usize);
            while steps < ahead && end - start < timeout {
                end = end + self.step;
                steps += 1;
            }
            let saved = self.sim.snapshot();
            self.sim.step_switch_state(back, self.dc_voltage, end - self.sim.time());
            self.sim.set_time(end);
            let next = along(&self.sim);
            if next <= T::zero() && steps > 1 {
                self.sim.restore(&saved);
                ahead = steps / 2;
                continue;
            }
            let fall = (now - next) / T::of(steps as f64);
            let left = (T::of(0.75) * next / fall).floor();
            ahead = if left >= T::one() { left.to_usize().unwrap_or(1) } else { 1 };
            now = next;
        }
    }
}

impl<T: Real, M: MagneticModel<T>> SimProbe<T, M> {
    /// The phase currents through the sensor, if any.
    fn read(&mut self) -> PhaseCurrents<T> {
        let i = self.sim.currents();
        let m = match self.sensor.as_mut() {
            Some(s) => s.measure(i),
            None => i,
        };
        PhaseCurrents::new(m.a, m.b, m.c)
    }
}

fn check<T: Real>(t: T) -> Result<(), SimProbeError> {
    if t > T::zero() && t.is_finite() {
        Ok(())
    } else {
        Err(SimProbeError::InvalidDuration { value: t.to_f64() })
    }
}

fn max_abs<T: Real>(i: Abc<T>) -> T {
    i.a.abs().max(i.b.abs()).max(i.c.abs())
}

impl<T: Real, M: MagneticModel<T>> Probe<T> for SimProbe<T, M> {
    type Error = SimProbeError;

    fn pulse(&mut self, vector: SwitchVector, duration: T) -> Result<PhaseCurrents<T>, SimProbeError> {
        check(duration)?;
        self.sim.step_switch_state(Self::state(vector), self.dc_voltage, duration);
        self.last = Some(vector);
        self.shorted = false;
        Ok(self.read())
    }

    fn short(&mut self, duration: T) -> Result<PhaseCurrents<T>, SimProbeError> {
        check(duration)?;
        self.sim.step_switch_state(SwitchState::S000, self.dc_voltage, duration);
        self.last = None;
        self.shorted = true;
        Ok(self.read())
    }

    fn decay(&mut self, timeout: T) -> Result<T, SimProbeError> {
        check(timeout)?;
        let start = self.sim.time();
        let elapsed = |sim: &Simulator<T, M>| sim.time() - start;
        if core::mem::take(&mut self.shorted) {
            // A turning rotor keeps driving current: regulate it to zero with the back-EMF learnt. The
            // integral lags a rotating back-EMF by a few mA at speed, a thousandth of what the next short
            // reads, so the tolerance is at least 5 mA here.
            let mut emf = AlphaBeta::new(T::zero(), T::zero());
            let tolerance = self.tolerance.max(T::of(5e-3));
            loop {
                let i = self.sim.currents();
                if max_abs(i) < tolerance && elapsed(&self.sim) > T::zero() {
                    return Ok(elapsed(&self.sim));
                }
                if elapsed(&self.sim) >= timeout {
                    return Err(SimProbeError::DecayTimeout { residual: max_abs(i).to_f64() });
                }
                self.regulate_to_zero(&mut emf, self.step);
            }
        }
        if let Some(v) = self.last.take() {
            self.reverse_to_zero(v, start, timeout);
        }
        // The integral learns the back-EMF of a rotor that creeps (below the motion check's rest speed),
        // which a proportional regulator alone would leave as a residual above the tolerance.
        let mut emf = AlphaBeta::new(T::zero(), T::zero());
        loop {
            let i = self.sim.currents();
            if max_abs(i) < self.tolerance {
                return Ok(elapsed(&self.sim));
            }
            if elapsed(&self.sim) >= timeout {
                return Err(SimProbeError::DecayTimeout { residual: max_abs(i).to_f64() });
            }
            self.regulate_to_zero(&mut emf, self.step);
        }
    }
}
