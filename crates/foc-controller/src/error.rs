//! Typed errors: configuration is validated once at construction (the workspace's shared
//! [`FieldError`](pmsm_model::FieldError)), inputs at every sample and tick ([`InputError`]).
//!
//! Both name the offending field and carry its value, so a log line says what was wrong without a
//! debugger.

use core::fmt;
use pmsm_model::Real;
pub(crate) use pmsm_model::error::{check, non_negative, positive};
use pmsm_model::frames::{Abc, AlphaBeta};

/// A sample input was out of its range (not finite, or a DC-link voltage not above zero); the
/// controller state was left untouched.
///
/// ```
/// use foc_controller::{CurrentControl, CurrentSample, FocConfig, CurrentController};
/// use pmsm_model::frames::{AlphaBeta, Dq};
/// let mut c = CurrentController::new(&FocConfig::<f64>::chbeb2009()).unwrap();
/// let s = CurrentSample {
///     i_ab: AlphaBeta::new(0.0, 0.0),
///     theta: 0.0,
///     omega: 0.0,
///     i_dq_ref: Dq::new(0.0, 1.0),
///     dc_voltage: -5.0,
///     ..Default::default()
/// };
/// let e = c.sample(&s).unwrap_err();
/// assert_eq!((e.field, e.value, e.expected), ("dc_voltage", -5.0, "finite and > 0"));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputError {
    /// Name of the offending input.
    pub field: &'static str,
    /// The value given (as `f64`).
    pub value: f64,
    /// What the value must be.
    pub expected: &'static str,
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "controller input `{}` = {}: expected {}", self.field, self.value, self.expected)
    }
}

impl core::error::Error for InputError {}

/// `value` if it is finite and `ok(value)`, else an [`InputError`] naming `field`; the same rule as
/// the configuration checks, reported as an input.
#[inline]
pub(crate) fn check_input<T: Real>(
    field: &'static str,
    value: T,
    ok: impl FnOnce(T) -> bool,
    expected: &'static str,
) -> Result<T, InputError> {
    check(field, value, ok, expected).map_err(|e| InputError { field, value: e.value, expected: e.expected })
}

/// `value` if it is finite, else an [`InputError`] naming `field`.
#[inline]
pub(crate) fn finite_input<T: Real>(field: &'static str, value: T) -> Result<T, InputError> {
    check_input(field, value, |_| true, "finite")
}

/// Checks the inputs every sample has: the measured current, the angle, the speed and the DC-link
/// voltage.
#[inline]
pub(crate) fn check_common<T: Real>(
    i_ab: AlphaBeta<T>,
    theta: T,
    omega: T,
    dc_voltage: T,
) -> Result<(), InputError> {
    finite_input("i_alpha", i_ab.alpha)?;
    finite_input("i_beta", i_ab.beta)?;
    finite_input("theta", theta)?;
    finite_input("omega", omega)?;
    check_input("dc_voltage", dc_voltage, |v| v > T::zero(), "finite and > 0")?;
    Ok(())
}

/// Checks the inputs of a fast-rate tick: the phase currents and the hold.
#[inline]
pub(crate) fn check_tick<T: Real>(i_abc: Abc<T>, hold: T) -> Result<(), InputError> {
    finite_input("i_a", i_abc.a)?;
    finite_input("i_b", i_abc.b)?;
    finite_input("i_c", i_abc.c)?;
    check_input("hold", hold, |v| v >= T::zero(), "finite and >= 0")?;
    Ok(())
}
