//! Typed errors of the drive: a rejected setting names its field, its value and the allowed range.

use std::fmt;

/// A configuration or scenario value out of range.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// Dotted path of the field, e.g. `ekf.q_speed` or `scenario.speed_profile[2].time`.
    pub field: String,
    /// The rejected value (as `f64`).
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

impl From<crate::model::DiscretisationError> for ConfigError {
    fn from(e: crate::model::DiscretisationError) -> Self {
        Self::new(
            "discretisation.substeps",
            f64::from(e.substeps),
            format!("1 to {}", crate::model::MAX_SUBSTEPS),
        )
    }
}

/// Why a drive could not be built or a scenario could not be run. Faults *during* a run (overcurrent,
/// divergence, failed detection) are not errors: they are recorded in the trace.
#[derive(Debug, Clone, PartialEq)]
pub enum DriveError {
    /// A setting is out of range.
    Config(ConfigError),
    /// The filter rejected its initial state or noise matrices.
    Filter(ekf::Error),
    /// A step was requested in a phase that does not allow it (e.g. seeding while running).
    Phase {
        /// The operation attempted.
        operation: &'static str,
        /// The phase the drive was in.
        phase: crate::drive::PhaseKind,
    },
}

impl fmt::Display for DriveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DriveError::Config(e) => e.fmt(f),
            DriveError::Filter(e) => write!(f, "filter set-up rejected: {e}"),
            DriveError::Phase { operation, phase } => write!(f, "cannot {operation} in phase {phase:?}"),
        }
    }
}

impl std::error::Error for DriveError {}

impl From<ConfigError> for DriveError {
    fn from(e: ConfigError) -> Self {
        DriveError::Config(e)
    }
}

impl From<ekf::Error> for DriveError {
    fn from(e: ekf::Error) -> Self {
        DriveError::Filter(e)
    }
}
