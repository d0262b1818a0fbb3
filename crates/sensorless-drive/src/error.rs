//! Why a drive could not be built or an operation was refused. Faults *during* operation (overcurrent,
//! divergence, a failed detection) are not errors: they are [`FaultReason`](crate::FaultReason)s, data
//! the step reports. Both are plain data: nothing here allocates.

use core::fmt;

use pmsm_model::FieldError;

use crate::fault::PhaseKind;

/// Why a drive could not be built or an operation was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriveError {
    /// A setting is out of range; the error names it (`ekf.q_speed`, `foc.current_d.ki`, ...).
    Config(FieldError),
    /// The filter rejected its initial state or noise matrices.
    Filter(ekf::Error),
    /// An operation that the current phase does not allow (e.g. seeding while running).
    Phase {
        /// The operation attempted.
        operation: &'static str,
        /// The phase the drive was in.
        phase: PhaseKind,
    },
}

impl fmt::Display for DriveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DriveError::Config(e) => e.fmt(f),
            DriveError::Filter(e) => write!(f, "filter set-up rejected: {e}"),
            DriveError::Phase { operation, phase } => write!(f, "cannot {operation} in phase {phase}"),
        }
    }
}

impl core::error::Error for DriveError {}

impl From<FieldError> for DriveError {
    fn from(e: FieldError) -> Self {
        DriveError::Config(e)
    }
}

impl From<ekf::Error> for DriveError {
    fn from(e: ekf::Error) -> Self {
        DriveError::Filter(e)
    }
}
