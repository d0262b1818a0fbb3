//! Typed errors of the filter.
//!
//! Every error names the quantity at fault and, where one exists, the offending entry and its value, so a
//! log line is enough to find the bad sensor sample or the mistyped noise matrix. Values are reported as
//! `f64` whatever the filter's scalar type, which keeps [`Error`] independent of it.

use core::fmt;

/// The quantity an [`Error`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Quantity {
    /// The state estimate `x` given by the user.
    State,
    /// The state covariance `P` given by the user.
    Covariance,
    /// The process noise covariance `Q`.
    ProcessNoise,
    /// The measurement noise covariance `R`.
    MeasurementNoise,
    /// The input vector `u` passed to a prediction.
    Input,
    /// The time step `dt` passed to a prediction.
    TimeStep,
    /// The measurement vector `z` passed to an update.
    Measurement,
    /// The state returned by the process model.
    PredictedState,
    /// The Jacobian returned by the process model.
    ProcessJacobian,
    /// The measurement predicted by the measurement model.
    PredictedMeasurement,
    /// The Jacobian returned by the measurement model.
    MeasurementJacobian,
    /// The innovation covariance `S = H P Hᵀ + R`.
    InnovationCovariance,
    /// The covariance computed by a prediction or an update (before it would be committed).
    UpdatedCovariance,
    /// A chi-square confidence level or degree-of-freedom count.
    ConsistencyParameter,
    /// The factors of a covariance scaling ([`Ekf::scale_covariance`](crate::Ekf::scale_covariance)).
    Scaling,
}

impl Quantity {
    /// A short human-readable name, as used by [`Error`]'s `Display`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::State => "state",
            Self::Covariance => "state covariance",
            Self::ProcessNoise => "process noise covariance",
            Self::MeasurementNoise => "measurement noise covariance",
            Self::Input => "input",
            Self::TimeStep => "time step",
            Self::Measurement => "measurement",
            Self::PredictedState => "predicted state",
            Self::ProcessJacobian => "process Jacobian",
            Self::PredictedMeasurement => "predicted measurement",
            Self::MeasurementJacobian => "measurement Jacobian",
            Self::InnovationCovariance => "innovation covariance",
            Self::UpdatedCovariance => "updated covariance",
            Self::ConsistencyParameter => "consistency-monitor parameter",
            Self::Scaling => "covariance scaling",
        }
    }
}

impl fmt::Display for Quantity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a filter operation or a construction was refused.
///
/// When a filter method returns an error, the filter's state, covariance and last innovation are exactly
/// what they were before the call.
///
/// ```
/// use ekf::{Error, Quantity};
/// let e = Error::NonFinite { what: Quantity::Measurement, index: 1, value: f64::NAN };
/// assert_eq!(e.to_string(), "measurement[1] is not finite (NaN)");
/// assert_eq!(e.quantity(), Quantity::Measurement);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// An entry is NaN or infinite. For matrices `index` is the column-major position.
    NonFinite {
        /// The quantity holding the entry.
        what: Quantity,
        /// Position of the entry (column-major for matrices).
        index: usize,
        /// The entry itself.
        value: f64,
    },
    /// A covariance is not symmetric: entry (`row`, `col`) differs from its transpose by more than
    /// round-off.
    NotSymmetric {
        /// The matrix.
        what: Quantity,
        /// Row of the worst entry.
        row: usize,
        /// Column of the worst entry.
        col: usize,
        /// `|A[row, col] − A[col, row]|`.
        difference: f64,
    },
    /// A matrix that must be positive definite (or semidefinite, for `Q`) is not.
    NotPositiveDefinite {
        /// The matrix.
        what: Quantity,
        /// The most negative eigenvalue or diagonal entry found, or the Cholesky pivot that failed.
        value: f64,
    },
    /// A dimension does not match what the filter expects (dynamic-size backend only).
    DimensionMismatch {
        /// The quantity whose size is wrong.
        what: Quantity,
        /// The expected size.
        expected: usize,
        /// The size received.
        found: usize,
    },
    /// A model's Jacobian contradicts the structure it declares ([`Pattern`](crate::Pattern)): entry
    /// (`row`, `col`) is declared zero or one but is `value`. Reported only while the filter checks
    /// declarations ([`Ekf::set_pattern_check`](crate::Ekf::set_pattern_check)).
    PatternViolation {
        /// The Jacobian ([`Quantity::ProcessJacobian`] or [`Quantity::MeasurementJacobian`]).
        what: Quantity,
        /// Row of the first contradicting entry (column-major order).
        row: usize,
        /// Column of that entry.
        col: usize,
        /// The entry itself.
        value: f64,
    },
    /// A parameter is outside its valid range.
    OutOfRange {
        /// The parameter.
        what: Quantity,
        /// The value received.
        value: f64,
    },
}

impl Error {
    /// The quantity the error is about.
    pub const fn quantity(&self) -> Quantity {
        match *self {
            Self::NonFinite { what, .. }
            | Self::NotSymmetric { what, .. }
            | Self::NotPositiveDefinite { what, .. }
            | Self::DimensionMismatch { what, .. }
            | Self::PatternViolation { what, .. }
            | Self::OutOfRange { what, .. } => what,
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::NonFinite { what, index, value } => write!(f, "{what}[{index}] is not finite ({value})"),
            Self::NotSymmetric { what, row, col, difference } => write!(
                f,
                "{what} is not symmetric: entries ({row}, {col}) and ({col}, {row}) differ by {difference:e}"
            ),
            Self::NotPositiveDefinite { what, value } => {
                write!(f, "{what} is not positive definite (offending value {value:e})")
            }
            Self::DimensionMismatch { what, expected, found } => {
                write!(f, "{what} has dimension {found}, expected {expected}")
            }
            Self::PatternViolation { what, row, col, value } => {
                write!(f, "{what} contradicts its declared pattern: entry ({row}, {col}) is {value:e}")
            }
            Self::OutOfRange { what, value } => write!(f, "{what} {value} is out of range"),
        }
    }
}

impl core::error::Error for Error {}
