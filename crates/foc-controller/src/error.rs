//! Typed errors: configuration is validated once at construction, inputs at every sample.
//!
//! Both name the offending field and carry its value, so a log line says what was wrong without a
//! debugger.

use core::fmt;
use pmsm_model::Real;
use pmsm_model::frames::AlphaBeta;

/// A configuration value was rejected at construction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfigError {
    /// Name of the offending field.
    pub field: &'static str,
    /// The value given (as `f64`).
    pub value: f64,
    /// What the value must satisfy.
    pub expected: &'static str,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid configuration `{}` = {}: must be {}", self.field, self.value, self.expected)
    }
}

impl core::error::Error for ConfigError {}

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

/// `value` if it is finite and satisfies `ok`, else a [`ConfigError`].
pub(crate) fn check<T: Real>(
    field: &'static str,
    value: T,
    ok: impl FnOnce(T) -> bool,
    expected: &'static str,
) -> Result<T, ConfigError> {
    if value.is_finite() && ok(value) {
        Ok(value)
    } else {
        Err(ConfigError { field, value: value.to_f64(), expected })
    }
}

/// `value` if it is finite and strictly positive.
pub(crate) fn positive<T: Real>(field: &'static str, value: T) -> Result<T, ConfigError> {
    check(field, value, |v| v > T::zero(), "finite and > 0")
}

/// `value` if it is finite and not negative.
pub(crate) fn non_negative<T: Real>(field: &'static str, value: T) -> Result<T, ConfigError> {
    check(field, value, |v| v >= T::zero(), "finite and >= 0")
}
