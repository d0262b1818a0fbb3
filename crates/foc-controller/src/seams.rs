//! The seams of the controller: where the rotor angle comes from ([`AngleSource`]), where the duties
//! go ([`PwmSink`]), and what turns a current reference into an inverter drive ([`CurrentControl`]).
//!
//! All are deliberately tiny, in the style of `embedded-hal`, so that an encoder, an observer (the
//! drive puts its EKF here), a simulator, a timer peripheral or another current-control law can stand
//! behind them without adapters inside this crate.
//!
//! # Current control
//!
//! [`CurrentControl`] has two rates. Once per control sample `Ts`, [`CurrentControl::sample`] takes
//! the measured current, the rotor state, the reference and the DC-link voltage of that instant, and
//! returns a [`CurrentCommand`] saying how the inverter is driven until the next sample:
//!
//! - [`Actuation::Duties`]: duties held for the sample (the dq PI, [`crate::CurrentController`]).
//!   The mean voltage they apply is known now and comes with the command (`v_ab`, `v_dq`).
//! - [`Actuation::Switching`]: the controller chooses the switch states itself
//!   ([`crate::HysteresisController`]). The caller then calls [`CurrentControl::tick`] at its fast
//!   rate with the phase currents of that instant and how long the returned state will be held; the
//!   holds of one sample sum to `Ts`. The mean voltage is only known afterwards, from
//!   [`CurrentControl::applied_voltage`].
//!
//! The order a drive uses every `Ts`, so that an observer predicts with the voltage really applied
//! over the period that just ended:
//!
//! 1. if the last command had no `v_ab`, read [`CurrentControl::applied_voltage`] (the mean over the
//!    ticks since that sample);
//! 2. [`CurrentControl::sample`] (which restarts that mean);
//! 3. until the next sample, if the actuation is `Switching`: [`CurrentControl::tick`].
//!
//! Errors implement [`CurrentControlError`], whose [`kind`](CurrentControlError::kind) sorts them into
//! a small [`ErrorKind`] that generic code can act on without knowing the controller.

use crate::error::{InputError, check_common, finite_input};
use pmsm_model::Real;
use pmsm_model::frames::{Abc, AlphaBeta, Dq};
use pmsm_model::inverter::SwitchState;

/// Rotor angle and speed at the sampling instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RotorState<T> {
    /// Electrical angle of the d axis from phase a (rad).
    pub theta: T,
    /// Electrical speed `dθ/dt` (rad/s).
    pub omega: T,
}

/// A source of the rotor angle and speed for the current sample: an encoder, an estimator, ...
pub trait AngleSource<T> {
    /// The rotor state at the current sampling instant.
    fn rotor(&mut self) -> RotorState<T>;
}

/// A known rotor state is its own source (a sensor reading taken elsewhere, or a test).
impl<T: Copy> AngleSource<T> for RotorState<T> {
    fn rotor(&mut self) -> RotorState<T> {
        *self
    }
}

/// Where the duties go: PWM compare registers, a simulator, a log.
pub trait PwmSink<T> {
    /// Applies the upper-switch duties (each in `[0, 1]`) from now until the next sample.
    fn set_duties(&mut self, duties: Abc<T>);
}

/// Storing into an [`Abc`] keeps the last duties (handy in tests).
impl<T> PwmSink<T> for Abc<T> {
    fn set_duties(&mut self, duties: Abc<T>) {
        *self = duties;
    }
}

/// What a current controller is given at each control sample.
///
/// ```
/// use foc_controller::CurrentSample;
/// use pmsm_model::frames::{AlphaBeta, Dq};
/// let s = CurrentSample {
///     i_ab: AlphaBeta::new(1.0, 0.0),
///     theta: 0.2,
///     omega: 0.0,
///     i_dq_ref: Dq::new(0.0, 5.0),
///     dc_voltage: 316.0_f64,
///     v_injection: Dq::new(0.0, 0.0),
/// };
/// assert!(s.check().is_ok());
/// assert_eq!(CurrentSample { theta: f64::NAN, ..s }.check().unwrap_err().field, "theta");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CurrentSample<T> {
    /// Measured stator current, αβ frame (A).
    pub i_ab: AlphaBeta<T>,
    /// Electrical rotor angle at the sampling instant (rad).
    pub theta: T,
    /// Electrical speed (rad/s).
    pub omega: T,
    /// Current reference in the rotor frame (A).
    pub i_dq_ref: Dq<T>,
    /// DC-link voltage measured at the sampling instant (V).
    pub dc_voltage: T,
    /// A voltage (V, rotor frame of `theta`) added to the command outside the loops: a high-frequency
    /// injection for saliency tracking. Zero for none; a controller that cannot add one refuses any
    /// other value.
    pub v_injection: Dq<T>,
}

impl<T: Real> CurrentSample<T> {
    /// Checks that every field is finite and the DC-link voltage above zero; the error names the
    /// first field that is not (`i_alpha`, `i_beta`, `theta`, `omega`, `dc_voltage`, `i_d_ref`,
    /// `i_q_ref`). For implementations of [`CurrentControl`] to call before touching their state.
    ///
    /// ```
    /// use foc_controller::CurrentSample;
    /// let s = CurrentSample { dc_voltage: 0.0_f32, ..Default::default() };
    /// assert_eq!(s.check().unwrap_err().expected, "finite and > 0");
    /// ```
    #[inline]
    pub fn check(&self) -> Result<(), InputError> {
        check_common(self.i_ab, self.theta, self.omega, self.dc_voltage)?;
        finite_input("i_d_ref", self.i_dq_ref.d)?;
        finite_input("i_q_ref", self.i_dq_ref.q)?;
        finite_input("v_injection_d", self.v_injection.d)?;
        finite_input("v_injection_q", self.v_injection.q)?;
        Ok(())
    }
}

/// How the inverter is driven until the next sample.
///
/// ```
/// use foc_controller::Actuation;
/// use pmsm_model::frames::Abc;
/// assert_eq!(Actuation::Duties(Abc::new(0.5, 0.4, 0.6_f64)).duties(), Some(Abc::new(0.5, 0.4, 0.6)));
/// assert_eq!(Actuation::<f64>::Switching.duties(), None);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Actuation<T> {
    /// Upper-switch duties of the three legs, each in `[0, 1]`, held until the next sample.
    Duties(Abc<T>),
    /// The controller decides the switch states itself: call [`CurrentControl::tick`] at the fast
    /// rate until the next sample and apply the states it returns.
    Switching,
}

impl<T: Copy> Actuation<T> {
    /// The duties, if the inverter is driven by duties.
    ///
    /// ```
    /// use foc_controller::Actuation;
    /// assert!(Actuation::<f32>::Switching.duties().is_none());
    /// ```
    #[inline]
    pub fn duties(&self) -> Option<Abc<T>> {
        match self {
            Actuation::Duties(d) => Some(*d),
            Actuation::Switching => None,
        }
    }
}

/// What a current controller decided at a sample.
///
/// ```
/// use foc_controller::{Actuation, CurrentControl, CurrentController, CurrentSample, FocConfig};
/// use pmsm_model::frames::{AlphaBeta, Dq};
/// let mut pi = CurrentController::new(&FocConfig::<f64>::chbeb2009()).unwrap();
/// let cmd = pi
///     .sample(&CurrentSample {
///         i_ab: AlphaBeta::new(0.0, 0.0),
///         theta: 0.0,
///         omega: 0.0,
///         i_dq_ref: Dq::new(0.0, 2.0),
///         dc_voltage: 316.0,
///         ..Default::default()
///     })
///     .unwrap();
/// assert!(matches!(cmd.actuation, Actuation::Duties(_)));
/// assert!(cmd.v_ab.is_some() && cmd.v_dq.unwrap().q > 0.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentCommand<T> {
    /// How the inverter is driven until the next sample.
    pub actuation: Actuation<T>,
    /// Mean αβ voltage over the coming sample when it is known now (duties: the voltage the inverter
    /// is expected to produce, the one an observer should be given); `None` when it is decided by
    /// ticks — read [`CurrentControl::applied_voltage`] at the end of the sample instead.
    pub v_ab: Option<AlphaBeta<T>>,
    /// Mean rotor-frame voltage over the coming sample when it is known now (V).
    pub v_dq: Option<Dq<T>>,
    /// Measured current in the rotor frame, Park of the sampled current with the sampled angle (A).
    pub i_dq: Dq<T>,
    /// Whether the controller could not give what its law asked for because the DC link ran out: the
    /// dq PI's voltage limit acted, or a hysteresis controller's current had left its band.
    pub voltage_limited: bool,
}

/// What [`CurrentControlError::kind`] sorts an error into.
///
/// ```
/// use foc_controller::InputError;
/// use foc_controller::seams::{CurrentControlError, ErrorKind};
/// let e = InputError { field: "theta", value: f64::NAN, expected: "finite" };
/// assert_eq!(e.kind(), ErrorKind::InvalidInput);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// An input was out of its range (not finite, a DC-link voltage not above zero, ...); the
    /// controller's state was left untouched, so the next valid sample continues as if this one had
    /// not been given.
    InvalidInput,
    /// Any other failure (of the hardware behind the controller, say).
    Other,
}

impl core::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            ErrorKind::InvalidInput => "invalid controller input",
            ErrorKind::Other => "current controller failure",
        })
    }
}

/// The error of a [`CurrentControl`]: anything that can say which [`ErrorKind`] it is.
///
/// ```
/// use foc_controller::seams::{CurrentControlError, ErrorKind};
/// assert_eq!(ErrorKind::Other.kind(), ErrorKind::Other);
/// ```
pub trait CurrentControlError: core::fmt::Debug {
    /// The kind of the error.
    fn kind(&self) -> ErrorKind;
}

/// A controller that cannot fail.
impl CurrentControlError for core::convert::Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

/// The kind is an error of its own kind (for controllers with nothing more to say).
impl CurrentControlError for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

impl CurrentControlError for InputError {
    fn kind(&self) -> ErrorKind {
        ErrorKind::InvalidInput
    }
}

/// A current-control law: the seam between the reference ([`crate::FocController`]'s speed loop, or
/// a caller) and the inverter. See the [module docs](self) for the two rates and the call order.
///
/// On an error an implementation must leave its state as it was, so that the next valid call
/// continues as if the failed one had not been made.
///
/// ```
/// use foc_controller::seams::{Actuation, CurrentCommand, CurrentControl, CurrentSample};
/// use pmsm_model::frames::{Abc, Rotation};
///
/// /// Zero voltage whatever is asked: 50 % duties on every leg.
/// struct Idle;
///
/// impl CurrentControl<f64> for Idle {
///     type Error = core::convert::Infallible;
///     fn sample(&mut self, s: &CurrentSample<f64>) -> Result<CurrentCommand<f64>, Self::Error> {
///         Ok(CurrentCommand {
///             actuation: Actuation::Duties(Abc::new(0.5, 0.5, 0.5)),
///             v_ab: Some(Default::default()),
///             v_dq: Some(Default::default()),
///             i_dq: Rotation::new(s.theta).park(s.i_ab),
///             voltage_limited: false,
///         })
///     }
///     fn reset(&mut self) {}
/// }
///
/// let cmd = Idle.sample(&CurrentSample { dc_voltage: 316.0, ..Default::default() }).unwrap();
/// assert_eq!(cmd.actuation.duties(), Some(Abc::new(0.5, 0.5, 0.5)));
/// assert_eq!(Idle.tick(Abc::new(0.0, 0.0, 0.0), 1e-6), Ok(None)); // duties: no switching decision
/// assert_eq!(Idle.applied_voltage(), None);
/// ```
pub trait CurrentControl<T> {
    /// What [`sample`](Self::sample) and [`tick`](Self::tick) may fail with.
    type Error: CurrentControlError;

    /// Once per control sample: decides how the inverter is driven until the next sample, and
    /// restarts the mean of [`applied_voltage`](Self::applied_voltage).
    fn sample(&mut self, s: &CurrentSample<T>) -> Result<CurrentCommand<T>, Self::Error>;

    /// Between samples, at the fast rate, while the actuation is [`Actuation::Switching`]: the phase
    /// currents measured now (A) and how long the returned state will be held (s). `Ok(None)` means
    /// the controller makes no switching decision (a duty controller — the default — or a switching
    /// one that has not been sampled since it was built or reset).
    fn tick(&mut self, i_abc: Abc<T>, hold: T) -> Result<Option<SwitchState>, Self::Error> {
        let _ = (i_abc, hold);
        Ok(None)
    }

    /// Mean αβ voltage (V) that the states chosen by [`tick`](Self::tick) applied since the last
    /// [`sample`](Self::sample); `None` for duty controllers (the default) and before any tick.
    fn applied_voltage(&self) -> Option<AlphaBeta<T>> {
        None
    }

    /// Back to the state after construction (integrators, comparator states, means).
    fn reset(&mut self);

    /// Whether [`sample`](Self::sample) adds [`CurrentSample::v_injection`] to its command; `false` (the
    /// default) for a controller that refuses any injection.
    fn injects(&self) -> bool {
        false
    }
}

impl<T, C: CurrentControl<T> + ?Sized> CurrentControl<T> for &mut C {
    type Error = C::Error;

    #[inline]
    fn sample(&mut self, s: &CurrentSample<T>) -> Result<CurrentCommand<T>, Self::Error> {
        C::sample(self, s)
    }

    #[inline]
    fn tick(&mut self, i_abc: Abc<T>, hold: T) -> Result<Option<SwitchState>, Self::Error> {
        C::tick(self, i_abc, hold)
    }

    #[inline]
    fn applied_voltage(&self) -> Option<AlphaBeta<T>> {
        C::applied_voltage(self)
    }

    fn reset(&mut self) {
        C::reset(self);
    }

    fn injects(&self) -> bool {
        C::injects(self)
    }
}
