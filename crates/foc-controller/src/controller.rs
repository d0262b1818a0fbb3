//! The per-sample entry point: speed loop → current reference → current loop → SVPWM.
//!
//! Scheduling (the drive's choice, and the default here): the controller runs once per sample
//! `Ts = 500 µs`; the duties computed at a sample are applied from that instant until the next one
//! (2.5 periods of the free-running 5 kHz carrier). The rotor turns by `ω Ts` meanwhile, which the
//! current controller compensates (see [`crate::current`]).

use crate::config::FocConfig;
use crate::current::{CurrentController, CurrentStep, Decoupling};
use crate::deadtime::DeadTimeCompensator;
use crate::error::{InputError, check_common, finite_input};
use crate::reference::CurrentReference;
use crate::seams::{AngleSource, PwmSink};
use crate::speed::SpeedController;
use crate::svpwm::Svpwm;
use pmsm_model::frames::{Abc, AlphaBeta, Dq};
use pmsm_model::{FieldError, Real};

/// Inputs of one speed-controlled sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FocInput<T> {
    /// Measured stator current, αβ frame (A).
    pub i_ab: AlphaBeta<T>,
    /// Electrical rotor angle at the sampling instant (rad).
    pub theta: T,
    /// Electrical speed (rad/s).
    pub omega: T,
    /// Speed reference (electrical rad/s; mechanical rpm × 2π np / 60).
    pub speed_ref: T,
}

/// Inputs of one current-controlled sample (speed loop bypassed).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CurrentInput<T> {
    /// Measured stator current, αβ frame (A).
    pub i_ab: AlphaBeta<T>,
    /// Electrical rotor angle at the sampling instant (rad).
    pub theta: T,
    /// Electrical speed (rad/s).
    pub omega: T,
    /// Current reference in the rotor frame (A); scaled down to `Im` if larger.
    pub i_dq_ref: Dq<T>,
}

/// Outputs of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FocOutput<T> {
    /// Duties of the three legs, in `[0, 1]`, for the coming sample (dead-time compensated if configured).
    pub duties: Abc<T>,
    /// The limited αβ voltage command actually modulated (V) — the voltage an observer should use. With
    /// dead-time compensation it is still the command: the voltage the inverter is expected to produce.
    pub v_ab: AlphaBeta<T>,
    /// Mean rotor-frame voltage over the coming sample (V).
    pub v_dq: Dq<T>,
    /// Measured current in the rotor frame (A).
    pub i_dq: Dq<T>,
    /// The current reference used (A).
    pub i_dq_ref: Dq<T>,
    /// Whether the current limit `Im` acted.
    pub current_limited: bool,
    /// Whether the voltage limit acted.
    pub voltage_limited: bool,
}

/// Field-oriented controller: speed PI, current reference (`id = 0` or MTPA), decoupled dq current
/// PIs with the DC-link voltage limit, sample-and-hold compensation and SVPWM.
///
/// ```
/// use foc_controller::{FocConfig, FocController, FocInput};
/// use pmsm_model::frames::AlphaBeta;
/// let mut foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
/// let out = foc
///     .step(FocInput { i_ab: AlphaBeta::new(0.0, 0.0), theta: 0.0, omega: 0.0, speed_ref: 100.0 })
///     .unwrap();
/// assert!(out.i_dq_ref.q > 0.0 && out.i_dq_ref.d == 0.0); // accelerate with id = 0
/// assert!(out.duties.to_array().iter().all(|d| (0.0..=1.0).contains(d)));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FocController<T> {
    config: FocConfig<T>,
    speed: SpeedController<T>,
    current: CurrentController<T>,
}

impl<T: Real> FocController<T> {
    /// Validates `config` and builds the controller (integrators at zero).
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController};
    /// let mut cfg = FocConfig::<f64>::chbeb2009();
    /// cfg.modulation_limit = 1.5;
    /// let err = FocController::new(cfg).unwrap_err();
    /// assert_eq!(err.field, "modulation_limit");
    /// assert_eq!(err.value, 1.5);
    /// ```
    pub fn new(config: FocConfig<T>) -> Result<Self, FieldError> {
        config.validate()?;
        let c = &config;
        let m = c.machine;
        let modulator = Svpwm::new(c.dc_voltage)?;
        let v_max = c.modulation_limit * modulator.linear_limit();
        let reference = CurrentReference::new(c.strategy, m.ld, m.lq, m.psi_f);
        let model = Decoupling::new(m.rs, m.ld, m.lq, m.psi_f, c.current_d, c.current_q, c.sample_time);
        Ok(Self {
            speed: SpeedController::new(c.speed, c.sample_time, c.max_current, reference)?,
            current: CurrentController::from_parts(
                c.current_d,
                c.current_q,
                c.sample_time,
                model,
                modulator,
                v_max,
                c.angle_advance,
                c.hold_compensation,
                c.dead_time_compensation.map(DeadTimeCompensator::new).transpose()?,
            )?,
            config,
        })
    }

    /// One speed-controlled sample. Non-finite inputs are rejected and leave the state untouched.
    #[inline]
    pub fn step(&mut self, input: FocInput<T>) -> Result<FocOutput<T>, InputError> {
        check_common(input.i_ab, input.theta, input.omega)?;
        finite_input("speed_ref", input.speed_ref)?;
        let s = self.speed.step(input.speed_ref, input.omega);
        let c = self.current.step_valid(input.i_ab, input.theta, input.omega, s.i_dq_ref);
        Ok(output(c, s.i_dq_ref, s.current_limited))
    }

    /// One current-controlled sample (the speed loop is bypassed but kept bumpless: its integrator
    /// follows the commanded amplitude, so [`FocController::step`] can take over at any sample).
    #[inline]
    pub fn step_current(&mut self, input: CurrentInput<T>) -> Result<FocOutput<T>, InputError> {
        check_common(input.i_ab, input.theta, input.omega)?;
        finite_input("i_d_ref", input.i_dq_ref.d)?;
        finite_input("i_q_ref", input.i_dq_ref.q)?;
        let r = input.i_dq_ref;
        let norm = r.norm();
        let im = self.config.max_current;
        let limited = norm > im;
        let r = if limited { r * (im / norm) } else { r };
        let amplitude = if r.q < T::zero() { -norm.min(im) } else { norm.min(im) };
        self.speed.preset(amplitude);
        let c = self.current.step_valid(input.i_ab, input.theta, input.omega, r);
        Ok(output(c, r, limited))
    }

    /// One speed-controlled sample through the seams: reads the rotor state from `angle`, writes
    /// the duties to `pwm`. On an input error nothing is written.
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController, RotorState};
    /// use pmsm_model::frames::{Abc, AlphaBeta};
    /// let mut foc = FocController::new(FocConfig::<f32>::chbeb2009()).unwrap();
    /// let mut encoder = RotorState { theta: 1.0, omega: 0.0 };
    /// let mut duties = Abc::new(0.0, 0.0, 0.0);
    /// foc.run(AlphaBeta::new(0.0, 0.0), 50.0, &mut encoder, &mut duties).unwrap();
    /// assert!(duties.a > 0.0);
    /// ```
    pub fn run<A: AngleSource<T>, P: PwmSink<T>>(
        &mut self,
        i_ab: AlphaBeta<T>,
        speed_ref: T,
        angle: &mut A,
        pwm: &mut P,
    ) -> Result<FocOutput<T>, InputError> {
        let r = angle.rotor();
        let out = self.step(FocInput { i_ab, theta: r.theta, omega: r.omega, speed_ref })?;
        pwm.set_duties(out.duties);
        Ok(out)
    }

    /// The validated configuration.
    pub fn config(&self) -> &FocConfig<T> {
        &self.config
    }

    /// The speed loop (for inspection).
    pub fn speed_controller(&self) -> &SpeedController<T> {
        &self.speed
    }

    /// The current loop (for inspection).
    pub fn current_controller(&self) -> &CurrentController<T> {
        &self.current
    }

    /// Clears all integrators.
    pub fn reset(&mut self) {
        self.speed.reset();
        self.current.reset();
    }
}

#[inline]
fn output<T: Real>(c: CurrentStep<T>, i_dq_ref: Dq<T>, current_limited: bool) -> FocOutput<T> {
    FocOutput {
        duties: c.duties,
        v_ab: c.v_ab,
        v_dq: c.v_dq,
        i_dq: c.i_dq,
        i_dq_ref,
        current_limited,
        voltage_limited: c.voltage_limited,
    }
}
