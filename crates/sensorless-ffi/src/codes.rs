//! The numbers the C side sees: status codes, and the codes of commands, phases, events, faults, pulse
//! answers and settings choices. Each is a `#define` of `include/sensorless.h` with the same name and
//! value; [`HEADER_CONSTANTS`] lists them for the test that parses the header.
//!
//! Where the core already numbers something (`PhaseKind` is `repr(u8)`, `FaultReason::code`), the
//! constant is taken from the core, so the two cannot drift apart.

use foc_controller::seams::ErrorKind as ControllerErrorKind;
use sensorless_drive::{EstimatorErrorKind, FaultReason, PhaseKind, SensorCheck};

/// Why a call was refused; its [`status`](Error::status) is the negative number the C function returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(i32)]
pub enum Error {
    /// A pointer argument was null.
    NullPointer = -1,
    /// A pointer argument was not aligned for its type.
    Misaligned = -2,
    /// The drive storage holds no drive: never initialised, or its initialisation was refused.
    NotInitialised = -3,
    /// A setting was rejected; the storage then names it (`sl_drive_rejected_field`).
    InvalidSetting = -4,
    /// A code in a sample, or a scalar argument, is out of its range.
    InvalidArgument = -5,
    /// The drive's phase does not allow the operation (seeding once the pulse test has begun,
    /// restarting outside the fault phase).
    WrongPhase = -6,
}

impl Error {
    /// The status code a C function returns for this error.
    pub const fn status(self) -> i32 {
        self as i32
    }
}

/// Declares each constant and the table of all of them, so the header test sees every one.
macro_rules! header_constants {
    ($($(#[$doc:meta])+ $name:ident: $ty:ty = $value:expr;)+) => {
        $($(#[$doc])+ pub const $name: $ty = $value;)+

        /// Every constant of the header, by its C name, with its value.
        pub const HEADER_CONSTANTS: &[(&str, i64)] = &[$((stringify!($name), $name as i64)),+];
    };
}

header_constants! {
    /// Version of the ABI: the header's `SL_ABI_VERSION`, returned by `sl_abi_version()`.
    SL_ABI_VERSION: u32 = 3;
    /// Bytes of `sl_drive_t`, the caller-owned storage of one drive.
    SL_DRIVE_SIZE: usize = 2816;
    /// Alignment of `sl_drive_t` (bytes).
    SL_DRIVE_ALIGN: usize = 8;

    /// Status: success.
    SL_OK: i32 = 0;
    /// Status: a pointer argument was null.
    SL_ERR_NULL: i32 = Error::NullPointer.status();
    /// Status: a pointer argument was misaligned.
    SL_ERR_MISALIGNED: i32 = Error::Misaligned.status();
    /// Status: the storage holds no drive.
    SL_ERR_NOT_INITIALISED: i32 = Error::NotInitialised.status();
    /// Status: a setting was rejected.
    SL_ERR_SETTING: i32 = Error::InvalidSetting.status();
    /// Status: a code or scalar argument is out of range.
    SL_ERR_ARGUMENT: i32 = Error::InvalidArgument.status();
    /// Status: the operation is not allowed in the drive's phase.
    SL_ERR_PHASE: i32 = Error::WrongPhase.status();

    /// Command: turn all six gates off. Zero, so that a zeroed output is the safe one.
    SL_COMMAND_DISABLE: u32 = 0;
    /// Command: hold `duty_a`, `duty_b`, `duty_c` for the coming period.
    SL_COMMAND_DUTIES: u32 = 1;
    /// Command: a current controller that switches itself (never issued by this ABI's PI controller).
    SL_COMMAND_SWITCHING: u32 = 2;
    /// Command: apply the test pulse described by the `pulse_*` fields, then answer it in the next sample.
    SL_COMMAND_PULSE: u32 = 3;
    /// Command: the pulse test or the motion check is over; restart the PWM carrier with the gates
    /// off, step again at its next sampling instant.
    SL_COMMAND_RESYNC: u32 = 4;
    /// Command: short the winding for `pulse_duration`, then answer it in the next sample (the motion
    /// check).
    SL_COMMAND_SHORT: u32 = 5;

    /// Phase: standstill pulse test.
    SL_PHASE_DETECT: u32 = PhaseKind::Detect as u32;
    /// Phase: standstill resistance measurement (not configured through this ABI).
    SL_PHASE_COMMISSION: u32 = PhaseKind::Commission as u32;
    /// Phase: the angle is known; the next step seeds the estimator and runs the loop.
    SL_PHASE_SEED: u32 = PhaseKind::Seed as u32;
    /// Phase: sensorless closed-loop speed control.
    SL_PHASE_RUN: u32 = PhaseKind::Run as u32;
    /// Phase: stopped, gates off (zero voltage without the catch).
    SL_PHASE_FAULT: u32 = PhaseKind::Fault as u32;
    /// Phase: the motion check before any pulse test, and the braking of a rotor too slow to catch.
    SL_PHASE_CATCH: u32 = PhaseKind::Catch as u32;
    /// Phase: the alignment start in place of the pulse test (not configured through this ABI).
    SL_PHASE_ALIGN: u32 = PhaseKind::Align as u32;

    /// Event: nothing happened at this step.
    SL_EVENT_NONE: u32 = 0;
    /// Event: the pulse test finished.
    SL_EVENT_DETECTED: u32 = 1;
    /// Event: the resistance measurement finished.
    SL_EVENT_COMMISSIONED: u32 = 2;
    /// Event: the estimator was seeded.
    SL_EVENT_SEEDED: u32 = 3;
    /// Event: the drive left the fault phase for a new start.
    SL_EVENT_RESTARTED: u32 = 4;
    /// Event: the motion check found what the rotor does.
    SL_EVENT_MOTION: u32 = 5;
    /// Event: the alignment start finished (not configured through this ABI).
    SL_EVENT_ALIGNED: u32 = 6;

    /// Fault: none.
    SL_FAULT_NONE: u32 = 0;
    /// Fault: a phase current above the overcurrent limit.
    SL_FAULT_OVERCURRENT: u32 = FaultReason::Overcurrent { current: 0.0f32, limit: 0.0 }.code() as u32;
    /// Fault: the estimator's windowed NIS above its limit.
    SL_FAULT_DIVERGENCE: u32 = FaultReason::Divergence { mean_nis: 0.0f32, limit: 0.0 }.code() as u32;
    /// Fault: the pulse test could not decide the magnet polarity.
    SL_FAULT_AMBIGUOUS_POLARITY: u32 = FaultReason::AmbiguousPolarity { margin: 0.0f32 }.code() as u32;
    /// Fault: the pulse test failed (no response, too little saliency, a current out of range, a
    /// failed pulse).
    SL_FAULT_DETECTION: u32 = FaultReason::Detection::<f32>(pulse_position::Error::Finished).code() as u32;
    /// Fault: a sample with a non-finite current, or a DC-link voltage or `dt` not finite and positive.
    SL_FAULT_INVALID_SAMPLE: u32 = FaultReason::InvalidSample { input: "", value: 0.0f32 }.code() as u32;
    /// Fault: the estimator refused a sample.
    SL_FAULT_ESTIMATOR: u32 = FaultReason::<f32>::Estimator(EstimatorErrorKind::Other).code() as u32;
    /// Fault: the current controller refused an input.
    SL_FAULT_CONTROLLER: u32 = FaultReason::<f32>::Controller(ControllerErrorKind::Other).code() as u32;
    /// Fault: the standstill resistance measurement failed.
    SL_FAULT_RESISTANCE_MEASUREMENT: u32 =
        FaultReason::ResistanceMeasurement { rs: 0.0f32, current_span: 0.0, commanded_span: 0.0 }.code() as u32;
    /// Fault: the power stage's fault input was active.
    SL_FAULT_HARDWARE_TRIP: u32 = FaultReason::<f32>::HardwareTrip.code() as u32;
    /// Fault: a phase current read at its sensor's full scale (treated as an overcurrent).
    SL_FAULT_SENSOR_CLIPPED: u32 = FaultReason::SensorClipped { phase: 0, current: 0.0f32 }.code() as u32;
    /// Fault: a current sensor plausibility check failed (phase sum, stuck channel, offset).
    SL_FAULT_SENSOR: u32 =
        FaultReason::Sensor { check: SensorCheck::PhaseSum, phase: None, value: 0.0f32 }.code() as u32;
    /// Fault: one phase carries no current while the others do (open winding).
    SL_FAULT_OPEN_PHASE: u32 = FaultReason::<f32>::OpenPhase { phase: 0 }.code() as u32;
    /// Fault: the DC link below `min_dc_voltage`.
    SL_FAULT_UNDERVOLTAGE: u32 = FaultReason::Undervoltage { dc_voltage: 0.0f32, limit: 0.0 }.code() as u32;
    /// Fault: the DC link above `max_dc_voltage`.
    SL_FAULT_OVERVOLTAGE: u32 = FaultReason::Overvoltage { dc_voltage: 0.0f32, limit: 0.0 }.code() as u32;
    /// Fault: the torque at its limit and the speed moving away from the reference.
    SL_FAULT_OVERLOAD: u32 = FaultReason::Overload { speed: 0.0f32, speed_ref: 0.0 }.code() as u32;
    /// Fault: the torque at its limit with the rotor stopped.
    SL_FAULT_STALL: u32 = FaultReason::Stall { speed: 0.0f32 }.code() as u32;
    /// Fault: the board could not short the winding or decay after a short (motion check).
    SL_FAULT_CATCH: u32 = FaultReason::<f32>::Catch(pulse_position::ProbeErrorKind::Other).code() as u32;

    /// Pulse answer: none in this sample.
    SL_PULSE_NONE: u32 = 0;
    /// Pulse answer: the pulse was applied; peak currents and decay time are given.
    SL_PULSE_APPLIED: u32 = 1;
    /// Pulse answer: the pulse could not be applied or the current did not decay; the kind is given.
    SL_PULSE_FAILED: u32 = 2;

    /// Pulse failure: the hardware tripped its own overcurrent protection.
    SL_PROBE_OVERCURRENT: u32 = 1;
    /// Pulse failure: the current did not decay to zero within the timeout.
    SL_PROBE_DECAY_TIMEOUT: u32 = 2;
    /// Pulse failure: a gate driver, ADC or other hardware fault.
    SL_PROBE_HARDWARE: u32 = 3;
    /// Pulse failure: the board cannot produce the requested pulse.
    SL_PROBE_INVALID_REQUEST: u32 = 4;
    /// Pulse failure: anything else.
    SL_PROBE_OTHER: u32 = 5;

    /// Current strategy: `id = 0`.
    SL_STRATEGY_ZERO_D: u32 = 0;
    /// Current strategy: maximum torque per ampere.
    SL_STRATEGY_MTPA: u32 = 1;
}
