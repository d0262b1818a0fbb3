//! Typed errors: configuration is validated once at construction (the workspace's shared
//! [`FieldError`](pmsm_model::FieldError)), inputs at every sample ([`InputError`]).
//!
//! Both name the offending field and carry its value, so a log line says what was wrong without a
//! debugger.

use core::fmt;
use pmsm_model::Real;
pub(crate) use pmsm_model::error::{check, non_negative, positive};
use pmsm_model::frames::AlphaBeta;

/// A sample input was not a finite number; the controller state was left untouched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputError {
    /// Name of the offending input.
    pub field: &'static str,
    /// The value given (as `f64`).
    pub value: f64,
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "controller input `{}` = {} is not finite", self.field, self.value)
    }
}

impl core::error::Error for InputError {}

/// `value` if it is finite, else an [`InputError`] naming `field`.
#[inline]
pub(crate) fn finite_input<T: Real>(field: &'static str, value: T) -> Result<T, InputError> {
    if value.is_finite() { Ok(value) } else { Err(InputError { field, value: value.to_f64() }) }
}

/// Checks the inputs every sample has: the measured current, the angle and the speed.
#[inline]
pub(crate) fn check_common<T: Real>(i_ab: AlphaBeta<T>, theta: T, omega: T) -> Result<(), InputError> {
    finite_input("i_alpha", i_ab.alpha)?;
    finite_input("i_beta", i_ab.beta)?;
    finite_input("theta", theta)?;
    finite_input("omega", omega)?;
    Ok(())
}
