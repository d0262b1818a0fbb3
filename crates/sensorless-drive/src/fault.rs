//! The drive's phases and why it stops, as plain data: what a step reports, a log records and the C ABI
//! passes out as numbers. Nothing here allocates.

use core::fmt;

use foc_controller::seams::ErrorKind as ControllerErrorKind;
use pulse_position::ProbeErrorKind;

use crate::estimator::EstimatorErrorKind;

/// The phase of the drive's state machine (see [`crate::drive`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum PhaseKind {
    /// Standstill initial-position test (voltage pulses).
    Detect = 0,
    /// Standstill measurement of the stator resistance along the detected d axis (optional).
    Commission = 1,
    /// The angle is known; the estimator is seeded at the next step, which already runs the loop.
    Seed = 2,
    /// Closed-loop sensorless speed control.
    Run = 3,
    /// Stopped at zero voltage; the drive restarts by itself when its restart policy allows.
    Fault = 4,
}

impl PhaseKind {
    /// The phase's name, as every output of the project writes it.
    pub const fn name(self) -> &'static str {
        match self {
            PhaseKind::Detect => "detect",
            PhaseKind::Commission => "commission",
            PhaseKind::Seed => "seed",
            PhaseKind::Run => "run",
            PhaseKind::Fault => "fault",
        }
    }
}

impl fmt::Display for PhaseKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why the pulse test failed: the detector's error, with a hardware failure reported by its generic kind.
pub type DetectionFailure<T> = pulse_position::Error<T, ProbeErrorKind>;

/// Why the drive stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultReason<T> {
    /// A measured phase current exceeded the overcurrent limit.
    Overcurrent {
        /// The largest absolute phase current (A).
        current: T,
        /// The limit (A).
        limit: T,
    },
    /// The windowed mean NIS exceeded its limit: the estimate no longer explains the currents.
    Divergence {
        /// Mean NIS over the window.
        mean_nis: T,
        /// The limit.
        limit: T,
    },
    /// The pulse test could not decide the magnet polarity.
    AmbiguousPolarity {
        /// Its mean polarity margin.
        margin: T,
    },
    /// The pulse test failed (no response, too little saliency, a current out of range, a probe failure).
    Detection(DetectionFailure<T>),
    /// A board measurement was not usable: a non-finite current, or a DC-link voltage or time step that
    /// is not finite and positive.
    InvalidSample {
        /// Which input (`currents`, `dc_voltage`, `dt`).
        input: &'static str,
        /// Its value (the first bad phase for `currents`).
        value: T,
    },
    /// The estimator refused a sample.
    Estimator(EstimatorErrorKind),
    /// The current controller refused an input or failed.
    Controller(ControllerErrorKind),
    /// The standstill resistance measurement failed: the d current did not follow the command (a broken
    /// phase, a tripped inverter) or the estimate is not a positive number.
    ResistanceMeasurement {
        /// The estimate (Ω; may be non-finite).
        rs: T,
        /// Measured d-current difference between the two levels (A).
        current_span: T,
        /// Commanded difference (A); at least half of it is required.
        commanded_span: T,
    },
    /// The power stage's fault input was active (gate-driver desaturation, external trip).
    HardwareTrip,
}

impl<T: Copy> FaultReason<T> {
    /// A stable number for each kind of fault (the C ABI's `status.fault`; 0 is "no fault").
    pub const fn code(&self) -> u8 {
        match self {
            FaultReason::Overcurrent { .. } => 1,
            FaultReason::Divergence { .. } => 2,
            FaultReason::AmbiguousPolarity { .. } => 3,
            FaultReason::Detection(_) => 4,
            FaultReason::InvalidSample { .. } => 5,
            FaultReason::Estimator(_) => 6,
            FaultReason::Controller(_) => 7,
            FaultReason::ResistanceMeasurement { .. } => 8,
            FaultReason::HardwareTrip => 9,
        }
    }
}

impl<T: fmt::Debug + fmt::Display> fmt::Display for FaultReason<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FaultReason::Overcurrent { current, limit } => {
                write!(f, "overcurrent: {current:.2} A > {limit} A")
            }
            FaultReason::Divergence { mean_nis, limit } => {
                write!(f, "estimator divergence: mean NIS {mean_nis:.1} > {limit}")
            }
            FaultReason::AmbiguousPolarity { margin } => write!(f, "ambiguous polarity (margin {margin:.4})"),
            FaultReason::Detection(e) => write!(f, "detection failed: {e}"),
            FaultReason::InvalidSample { input, value } => {
                write!(f, "invalid board sample: {input} = {value}")
            }
            FaultReason::Estimator(kind) => write!(f, "estimator refused the sample ({kind:?})"),
            FaultReason::Controller(kind) => write!(f, "current controller: {kind}"),
            FaultReason::ResistanceMeasurement { rs, current_span, commanded_span } => write!(
                f,
                "resistance measurement failed: Rs = {rs} ohm from a d-current span of {current_span:.3} A \
                 (commanded {commanded_span} A)"
            ),
            FaultReason::HardwareTrip => f.write_str("power stage fault input active"),
        }
    }
}
