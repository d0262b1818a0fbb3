//! Errors of the harness: a setting of the simulated drive or of a scenario out of range (named by its
//! dotted path, with indices for profile entries), or a refusal of the drive core.

use std::fmt;

use sensorless_drive::DriveError;

/// A configuration or scenario value out of range.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// Dotted path of the field, e.g. `ekf.q_speed` or `scenario.speed_profile[2].time`.
    pub field: String,
    /// The rejected value (as `f64`; NaN where there is no number, e.g. an unknown preset name).
    pub value: f64,
    /// What the value must be.
    pub expected: String,
}

impl ConfigError {
    /// An error for `field` with `value`, which should have been `expected`.
    pub fn new(field: impl Into<String>, value: f64, expected: impl Into<String>) -> Self {
        Self { field: field.into(), value, expected: expected.into() }
    }

    /// The same error with `prefix.` put before the field name.
    #[must_use]
    pub fn within(mut self, prefix: &str) -> Self {
        self.field = format!("{prefix}.{}", self.field);
        self
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid setting `{}` = {}: expected {}", self.field, self.value, self.expected)
    }
}

impl std::error::Error for ConfigError {}

impl From<pmsm_model::FieldError> for ConfigError {
    fn from(e: pmsm_model::FieldError) -> Self {
        Self::new(e.field.to_string(), e.value, e.expected)
    }
}

/// Why a simulation could not be set up. Faults *during* a run are not errors: they are recorded in the
/// trace.
#[derive(Debug, Clone, PartialEq)]
pub enum SimError {
    /// A setting of the simulated drive or the scenario is out of range.
    Config(ConfigError),
    /// The drive core refused its settings or an operation.
    Drive(DriveError),
}

impl fmt::Display for SimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SimError::Config(e) => e.fmt(f),
            SimError::Drive(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for SimError {}

impl From<ConfigError> for SimError {
    fn from(e: ConfigError) -> Self {
        SimError::Config(e)
    }
}

impl From<pmsm_model::FieldError> for SimError {
    fn from(e: pmsm_model::FieldError) -> Self {
        SimError::Config(e.into())
    }
}

impl From<DriveError> for SimError {
    fn from(e: DriveError) -> Self {
        match e {
            DriveError::Config(f) => SimError::Config(f.into()),
            other => SimError::Drive(other),
        }
    }
}
