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
    /// Stopped (gates off, or zero voltage without the catch); the drive restarts by itself when its
    /// restart policy allows.
    Fault = 4,
    /// Before any pulse test: short-circuit checks of whether the rotor turns, and the braking of one
    /// too slow to catch.
    Catch = 5,
    /// The alignment start in place of the pulse test, on a motor without saliency: a d current at a
    /// fixed angle turns the rotor onto it ([`crate::align`]).
    Align = 6,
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
            PhaseKind::Catch => "catch",
            PhaseKind::Align => "align",
        }
    }
}

impl fmt::Display for PhaseKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Phase names for messages.
const PHASES: [&str; 3] = ["a", "b", "c"];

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
    /// A phase current read at the end of its sensor's range: the true current may be anywhere above,
    /// so it is treated as an overcurrent.
    SensorClipped {
        /// The phase (0 = a, 1 = b, 2 = c).
        phase: u8,
        /// The reading (A).
        current: T,
    },
    /// The current sensors disagree with physics or with themselves (see [`SensorCheck`]).
    Sensor {
        /// Which check failed.
        check: SensorCheck,
        /// The phase it points at (0 = a, 1 = b, 2 = c), where one can be named.
        phase: Option<u8>,
        /// The offending value (A).
        value: T,
    },
    /// One phase carries no current while the others do: an open winding or a lost connection.
    OpenPhase {
        /// The phase (0 = a, 1 = b, 2 = c).
        phase: u8,
    },
    /// The DC link dropped below its limit.
    Undervoltage {
        /// The measured link (V).
        dc_voltage: T,
        /// The limit (V).
        limit: T,
    },
    /// The DC link rose above its limit (braking energy with nowhere to go).
    Overvoltage {
        /// The measured link (V).
        dc_voltage: T,
        /// The limit (V).
        limit: T,
    },
    /// The torque is at its limit and the speed moves away from the reference, or the rotor turns
    /// against it: the load is more than the drive can hold.
    Overload {
        /// The estimated electrical speed (rad/s).
        speed: T,
        /// The reference (electrical rad/s).
        speed_ref: T,
    },
    /// The torque has been at its limit for the stall time without bringing the speed closer to its
    /// reference: a stopped rotor, or an estimate that has lost the rotor.
    Stall {
        /// The estimated electrical speed (rad/s).
        speed: T,
    },
    /// The board could not short the winding or bring the current back after a short (the motion
    /// check).
    Catch(ProbeErrorKind),
}

/// The plausibility checks of the current sensors (see [`crate::protection`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SensorCheck {
    /// The three currents of a star winding sum to zero; theirs does not (a gain error, an inverted
    /// channel, a lost channel).
    PhaseSum,
    /// A channel has not changed for many samples while the current vector turns.
    Stuck,
    /// A channel's mean over many electrical periods is not zero.
    Offset,
}

impl SensorCheck {
    /// The check's name, as every output of the project writes it.
    pub const fn name(self) -> &'static str {
        match self {
            SensorCheck::PhaseSum => "phase-sum",
            SensorCheck::Stuck => "stuck",
            SensorCheck::Offset => "offset",
        }
    }
}

impl<T: Copy> FaultReason<T> {
    /// The kind of fault, as every output of the project writes it.
    pub const fn name(&self) -> &'static str {
        match self {
            FaultReason::Overcurrent { .. } => "overcurrent",
            FaultReason::Divergence { .. } => "divergence",
            FaultReason::AmbiguousPolarity { .. } => "ambiguous-polarity",
            FaultReason::Detection(_) => "detection",
            FaultReason::InvalidSample { .. } => "invalid-sample",
            FaultReason::Estimator(_) => "estimator",
            FaultReason::Controller(_) => "controller",
            FaultReason::ResistanceMeasurement { .. } => "resistance-measurement",
            FaultReason::HardwareTrip => "hardware-trip",
            FaultReason::SensorClipped { .. } => "sensor-clipped",
            FaultReason::Sensor { .. } => "sensor",
            FaultReason::OpenPhase { .. } => "open-phase",
            FaultReason::Undervoltage { .. } => "undervoltage",
            FaultReason::Overvoltage { .. } => "overvoltage",
            FaultReason::Overload { .. } => "overload",
            FaultReason::Stall { .. } => "stall",
            FaultReason::Catch(_) => "catch",
        }
    }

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
            FaultReason::SensorClipped { .. } => 10,
            FaultReason::Sensor { .. } => 11,
            FaultReason::OpenPhase { .. } => 12,
            FaultReason::Undervoltage { .. } => 13,
            FaultReason::Overvoltage { .. } => 14,
            FaultReason::Overload { .. } => 15,
            FaultReason::Stall { .. } => 16,
            FaultReason::Catch(_) => 17,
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
            FaultReason::SensorClipped { phase, current } => {
                write!(
                    f,
                    "current sensor of phase {} at full scale ({current} A): treated as overcurrent",
                    PHASES[usize::from(*phase) % 3]
                )
            }
            FaultReason::Sensor { check, phase, value } => match phase {
                Some(p) => write!(
                    f,
                    "current sensor check `{}` failed on phase {}: {value} A",
                    check.name(),
                    PHASES[usize::from(*p) % 3]
                ),
                None => write!(f, "current sensor check `{}` failed: {value} A", check.name()),
            },
            FaultReason::OpenPhase { phase } => {
                write!(f, "phase {} carries no current: open winding", PHASES[usize::from(*phase) % 3])
            }
            FaultReason::Undervoltage { dc_voltage, limit } => {
                write!(f, "DC link {dc_voltage:.1} V below {limit} V")
            }
            FaultReason::Overvoltage { dc_voltage, limit } => {
                write!(f, "DC link {dc_voltage:.1} V above {limit} V")
            }
            FaultReason::Overload { speed, speed_ref } => write!(
                f,
                "overload: torque at its limit, speed {speed:.1} rad/s moving away from the reference {speed_ref:.1} rad/s"
            ),
            FaultReason::Stall { speed } => {
                write!(f, "stall: torque at its limit, no progress towards the reference at {speed:.2} rad/s")
            }
            FaultReason::Catch(kind) => {
                write!(f, "motion check: the board failed to short the winding or to decay ({kind:?})")
            }
        }
    }
}
