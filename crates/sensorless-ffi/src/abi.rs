//! The exported C functions of `include/sensorless.h`.
//!
//! Each is a thin shim: it checks its pointers (null, alignment), turns them into references, calls
//! the safe method of [`SlDrive`] or [`SlSettings`], and returns a status code (`SL_OK` or a negative
//! `SL_ERR_*`). Nothing here panics: every input is checked, and the core's step never panics.
//!
//! # Safety contract (the header's)
//! - A non-null pointer points to an object of the named type, valid for the call.
//! - `sl_drive_t` storage is zeroed or has been passed to `sl_drive_init` before any other call on it.
//! - Calls on one drive are not concurrent: the PWM interrupt and other contexts must not call into
//!   the same drive at the same time (set the speed reference from the interrupt, or mask it).

use core::ffi::{CStr, c_char, c_int};
use core::mem::MaybeUninit;

use crate::codes::*;
use crate::io::{SlOutput, SlSample};
use crate::settings::SlSettings;
use crate::storage::SlDrive;

/// The status code of an operation's result.
fn status(result: Result<(), Error>) -> c_int {
    result.map_or_else(Error::status, |()| SL_OK)
}

/// A status that is a non-negative value on success.
fn value_or_status(result: Result<u32, Error>) -> c_int {
    result.map_or_else(Error::status, |v| c_int::try_from(v).unwrap_or(c_int::MAX))
}

fn checked<T>(p: *const T) -> Result<(), Error> {
    if p.is_null() {
        Err(Error::NullPointer)
    } else if !p.is_aligned() {
        Err(Error::Misaligned)
    } else {
        Ok(())
    }
}

/// The object behind a pointer from C.
///
/// # Safety
/// `p` is null or points to a `T` that stays valid and unmodified for `'a`.
#[allow(unsafe_code)]
unsafe fn shared<'a, T>(p: *const T) -> Result<&'a T, Error> {
    checked(p)?;
    // SAFETY: non-null and aligned (checked); valid for `'a` by the caller's contract.
    Ok(unsafe { &*p })
}

/// The object behind a pointer from C, exclusively.
///
/// # Safety
/// `p` is null or points to a `T` that is valid and used by no one else for `'a`.
#[allow(unsafe_code)]
unsafe fn exclusive<'a, T>(p: *mut T) -> Result<&'a mut T, Error> {
    checked(p)?;
    // SAFETY: non-null and aligned (checked); exclusive and valid for `'a` by the caller's contract.
    Ok(unsafe { &mut *p })
}

/// An output pointer from C, whose target may hold anything before it is written.
///
/// # Safety
/// As [`exclusive`], except that the target need not be initialised.
#[allow(unsafe_code)]
unsafe fn output<'a, T>(p: *mut T) -> Result<&'a mut MaybeUninit<T>, Error> {
    // SAFETY: `MaybeUninit<T>` has `T`'s layout and is valid whatever the memory holds.
    unsafe { exclusive(p.cast::<MaybeUninit<T>>()) }
}

/// A byte buffer from C, which may hold anything before it is written; empty for `len` 0 whatever `p`.
///
/// # Safety
/// `p` is null or writable for `len` bytes, and used by no one else for `'a`.
#[allow(unsafe_code)]
unsafe fn output_bytes<'a>(p: *mut c_char, len: usize) -> Result<&'a mut [MaybeUninit<u8>], Error> {
    if len == 0 {
        return Ok(&mut []);
    }
    checked(p)?;
    // SAFETY: non-null (checked), writable for `len` bytes by the caller's contract; `c_char` and `u8`
    // have one layout, and `MaybeUninit` accepts whatever the bytes hold.
    Ok(unsafe { core::slice::from_raw_parts_mut(p.cast::<MaybeUninit<u8>>(), len) })
}

/// The ABI version of the library, `SL_ABI_VERSION`: compare it with the header's at start-up.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub extern "C" fn sl_abi_version() -> u32 {
    SL_ABI_VERSION
}

/// Fills `*out` with the built-in motor's settings ([`SlSettings::chbeb2009`]).
///
/// # Safety
/// `out` is null or points to writable `sl_settings_t` storage.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sl_settings_default(out: *mut SlSettings) -> c_int {
    // SAFETY: `out` is null or writable (this function's contract).
    let out = unsafe { output(out) };
    status(out.map(|o| {
        o.write(SlSettings::chbeb2009());
    }))
}

/// Builds a drive with `*settings` into the storage `*drive`.
///
/// Returns `SL_ERR_SETTING` when a setting is rejected; `sl_drive_rejected_field(drive)` then names it.
///
/// # Safety
/// `drive` is null or points to `sl_drive_t` storage no one else uses during the call (its content may
/// be anything); `settings` is null or valid.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sl_drive_init(drive: *mut SlDrive, settings: *const SlSettings) -> c_int {
    // SAFETY: both pointers are null or valid (this function's contract); any bytes are a valid
    // `SlDrive`.
    let args = unsafe { exclusive(drive).and_then(|d| Ok((d, shared(settings)?))) };
    status(args.and_then(|(drive, settings)| drive.init(settings)))
}

/// The name of the `sl_settings_t` field that the last `sl_drive_init` of `drive` rejected, as a
/// static C string; NULL when it succeeded, before any, or for a null or misaligned `drive`.
///
/// # Safety
/// `drive` is null or points to zeroed or initialised `sl_drive_t` storage.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sl_drive_rejected_field(drive: *const SlDrive) -> *const c_char {
    // SAFETY: `drive` is null or valid (this function's contract).
    let field = unsafe { shared(drive) }.ok().and_then(SlDrive::rejected_field);
    field.map_or(core::ptr::null(), CStr::as_ptr)
}

/// One control step: the board's sample in, what the power stage must do until the next call out.
/// Call it once per sampling instant from the PWM interrupt (and once more after each answered
/// pulse). On an error `*out` is not written.
///
/// # Safety
/// `drive` is null or points to zeroed or initialised storage no one else uses during the call;
/// `sample` is null or valid; `out` is null or writable.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sl_drive_step(
    drive: *mut SlDrive,
    sample: *const SlSample,
    out: *mut SlOutput,
) -> c_int {
    // SAFETY: every pointer is null or valid (this function's contract); all are checked before the
    // drive is stepped, so a bad `out` cannot lose a step's output.
    let args = unsafe { exclusive(drive).and_then(|d| Ok((d, shared(sample)?, output(out)?))) };
    status(args.and_then(|(drive, sample, out)| {
        out.write(drive.step(sample)?);
        Ok(())
    }))
}

/// Sets the speed reference, electrical rad/s (mechanical rpm × 2π/60 × pole pairs), for the following
/// steps. `SL_ERR_ARGUMENT` for a value that is not finite.
///
/// # Safety
/// As `sl_drive_step` for `drive`.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sl_drive_set_speed_reference(drive: *mut SlDrive, omega: f32) -> c_int {
    // SAFETY: `drive` is null or valid and exclusive (this function's contract).
    status(unsafe { exclusive(drive) }.and_then(|d| d.set_speed_reference(omega)))
}

/// Skips the pulse test: the electrical angle `angle` (rad) is known by other means, with standard
/// deviation `sigma` (rad); the drive enters the run phase. Only before the first pulse
/// (`SL_ERR_PHASE` otherwise).
///
/// # Safety
/// As `sl_drive_step` for `drive`.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sl_drive_seed(drive: *mut SlDrive, angle: f32, sigma: f32) -> c_int {
    // SAFETY: `drive` is null or valid and exclusive (this function's contract).
    status(unsafe { exclusive(drive) }.and_then(|d| d.seed(angle, sigma)))
}

/// Leaves the fault phase for a new pulse test now, whatever the restart policy says (the caller
/// knows the rotor stands still). `SL_ERR_PHASE` outside the fault phase.
///
/// # Safety
/// As `sl_drive_step` for `drive`.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sl_drive_restart(drive: *mut SlDrive) -> c_int {
    // SAFETY: `drive` is null or valid and exclusive (this function's contract).
    status(unsafe { exclusive(drive) }.and_then(SlDrive::restart))
}

/// The drive's phase (`SL_PHASE_*`, ≥ 0), or a negative status.
///
/// # Safety
/// `drive` is null or points to zeroed or initialised storage.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sl_drive_phase(drive: *const SlDrive) -> c_int {
    // SAFETY: `drive` is null or valid (this function's contract).
    value_or_status(unsafe { shared(drive) }.and_then(|d| Ok(d.phase()? as u32)))
}

/// The code of the fault the drive is stopped by (`SL_FAULT_*`, ≥ 0; `SL_FAULT_NONE` outside the
/// fault phase), or a negative status.
///
/// # Safety
/// `drive` is null or points to zeroed or initialised storage.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sl_drive_fault_code(drive: *const SlDrive) -> c_int {
    // SAFETY: `drive` is null or valid (this function's contract).
    value_or_status(unsafe { shared(drive) }.and_then(SlDrive::fault_code))
}

/// Writes the drive's current fault with its values (`"overcurrent: 18.52 A > 18 A"`, `"none"`
/// outside the fault phase) into `buf` as a C string, cut to `len - 1` bytes, like `snprintf`: returns
/// the length of the whole text (without the NUL), or a negative status. `buf` may be NULL when `len`
/// is 0. Formatting numbers costs flash; the linker drops it when the firmware never calls this.
///
/// # Safety
/// `drive` is null or points to zeroed or initialised storage; `buf` is null or writable for `len`
/// bytes.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sl_drive_fault_describe(
    drive: *const SlDrive,
    buf: *mut c_char,
    len: usize,
) -> c_int {
    // SAFETY: `drive` is null or valid, `buf` null or writable for `len` bytes (this function's
    // contract).
    let args = unsafe { shared(drive).and_then(|d| Ok((d, output_bytes(buf, len)?))) };
    let written = args.and_then(|(drive, text)| drive.describe_fault(text));
    written.map_or_else(Error::status, |n| c_int::try_from(n).unwrap_or(c_int::MAX))
}

/// A fault code's name as a static C string ([`fault_name`]); never NULL.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub extern "C" fn sl_fault_name(code: u32) -> *const c_char {
    fault_name(code).as_ptr()
}

/// The fault codes' names: those of `FaultReason::name`, which every output of the project writes.
const FAULT_NAMES: [(u32, &CStr); 18] = [
    (SL_FAULT_NONE, c"none"),
    (SL_FAULT_OVERCURRENT, c"overcurrent"),
    (SL_FAULT_DIVERGENCE, c"divergence"),
    (SL_FAULT_AMBIGUOUS_POLARITY, c"ambiguous-polarity"),
    (SL_FAULT_DETECTION, c"detection"),
    (SL_FAULT_INVALID_SAMPLE, c"invalid-sample"),
    (SL_FAULT_ESTIMATOR, c"estimator"),
    (SL_FAULT_CONTROLLER, c"controller"),
    (SL_FAULT_RESISTANCE_MEASUREMENT, c"resistance-measurement"),
    (SL_FAULT_HARDWARE_TRIP, c"hardware-trip"),
    (SL_FAULT_SENSOR_CLIPPED, c"sensor-clipped"),
    (SL_FAULT_SENSOR, c"sensor"),
    (SL_FAULT_OPEN_PHASE, c"open-phase"),
    (SL_FAULT_UNDERVOLTAGE, c"undervoltage"),
    (SL_FAULT_OVERVOLTAGE, c"overvoltage"),
    (SL_FAULT_OVERLOAD, c"overload"),
    (SL_FAULT_STALL, c"stall"),
    (SL_FAULT_CATCH, c"catch"),
];

/// A fault code's name, `"unknown"` for a code that names no fault.
///
/// ```
/// use sensorless_ffi::{SL_FAULT_OVERCURRENT, fault_name};
/// assert_eq!(fault_name(SL_FAULT_OVERCURRENT), c"overcurrent");
/// assert_eq!(fault_name(200), c"unknown");
/// ```
pub fn fault_name(code: u32) -> &'static CStr {
    FAULT_NAMES.iter().find(|(c, _)| *c == code).map_or(c"unknown", |(_, name)| name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::ptr::{null, null_mut};
    use foc_controller::seams::ErrorKind as ControllerErrorKind;
    use sensorless_drive::{EstimatorErrorKind, FaultReason, SensorCheck};

    #[test]
    #[allow(unsafe_code)]
    fn null_and_misaligned_pointers_are_refused() {
        let mut drive = SlDrive::new();
        let mut out = SlOutput::default();
        let sample = SlSample::default();
        // SAFETY: every pointer is null, misaligned (refused before use) or valid.
        unsafe {
            assert_eq!(sl_drive_init(null_mut(), &SlSettings::chbeb2009()), SL_ERR_NULL);
            assert_eq!(sl_drive_init(&mut drive, null()), SL_ERR_NULL);
            assert_eq!(sl_drive_init(&mut drive, &SlSettings::chbeb2009()), SL_OK);
            assert_eq!(sl_drive_step(&mut drive, &sample, null_mut()), SL_ERR_NULL);
            assert_eq!(sl_drive_step(&mut drive, null(), &mut out), SL_ERR_NULL);
            let odd = (&raw mut drive).cast::<u8>().wrapping_add(4).cast::<SlDrive>();
            assert_eq!(sl_drive_step(odd, &sample, &mut out), SL_ERR_MISALIGNED);
            assert_eq!(sl_drive_phase(null()), SL_ERR_NULL);
            assert_eq!(sl_drive_fault_code(null()), SL_ERR_NULL);
            assert_eq!(sl_drive_set_speed_reference(null_mut(), 1.0), SL_ERR_NULL);
            assert_eq!(sl_drive_seed(null_mut(), 1.0, 0.1), SL_ERR_NULL);
            assert_eq!(sl_drive_restart(null_mut()), SL_ERR_NULL);
            assert_eq!(sl_settings_default(null_mut()), SL_ERR_NULL);
            assert!(sl_drive_rejected_field(null()).is_null());
            // None of the refused calls stepped the drive.
            assert_eq!(sl_drive_phase(&drive), SL_PHASE_CATCH as c_int);
        }
    }

    #[test]
    #[allow(unsafe_code)]
    fn init_reports_the_rejected_field_through_the_storage() {
        let mut drive = SlDrive::new();
        let mut settings = MaybeUninit::<SlSettings>::uninit();
        // SAFETY: valid pointers; `settings` is initialised by `sl_settings_default`.
        unsafe {
            assert_eq!(sl_settings_default(settings.as_mut_ptr()), SL_OK);
            let mut s = settings.assume_init();
            assert_eq!(s, SlSettings::chbeb2009());
            s.nis_limit = f32::NAN;
            assert_eq!(sl_drive_init(&mut drive, &s), SL_ERR_SETTING);
            assert_eq!(CStr::from_ptr(sl_drive_rejected_field(&drive)), c"nis_limit");
            assert_eq!(sl_drive_phase(&drive), SL_ERR_NOT_INITIALISED);
        }
    }

    /// The constant of each kind of fault. Exhaustive: a fault the core adds stops this test from
    /// compiling until it has a constant, a name and a line in the header.
    fn constant(f: &FaultReason<f32>) -> u32 {
        match f {
            FaultReason::Overcurrent { .. } => SL_FAULT_OVERCURRENT,
            FaultReason::Divergence { .. } => SL_FAULT_DIVERGENCE,
            FaultReason::AmbiguousPolarity { .. } => SL_FAULT_AMBIGUOUS_POLARITY,
            FaultReason::Detection(_) => SL_FAULT_DETECTION,
            FaultReason::InvalidSample { .. } => SL_FAULT_INVALID_SAMPLE,
            FaultReason::Estimator(_) => SL_FAULT_ESTIMATOR,
            FaultReason::Controller(_) => SL_FAULT_CONTROLLER,
            FaultReason::ResistanceMeasurement { .. } => SL_FAULT_RESISTANCE_MEASUREMENT,
            FaultReason::HardwareTrip => SL_FAULT_HARDWARE_TRIP,
            FaultReason::SensorClipped { .. } => SL_FAULT_SENSOR_CLIPPED,
            FaultReason::Sensor { .. } => SL_FAULT_SENSOR,
            FaultReason::OpenPhase { .. } => SL_FAULT_OPEN_PHASE,
            FaultReason::Undervoltage { .. } => SL_FAULT_UNDERVOLTAGE,
            FaultReason::Overvoltage { .. } => SL_FAULT_OVERVOLTAGE,
            FaultReason::Overload { .. } => SL_FAULT_OVERLOAD,
            FaultReason::Stall { .. } => SL_FAULT_STALL,
            FaultReason::Catch(_) => SL_FAULT_CATCH,
        }
    }

    #[test]
    fn every_fault_of_the_core_has_a_distinct_code_and_a_name() {
        let faults = [
            FaultReason::Overcurrent { current: 19.0, limit: 18.0 },
            FaultReason::Divergence { mean_nis: 300.0, limit: 200.0 },
            FaultReason::AmbiguousPolarity { margin: 0.01 },
            FaultReason::Detection(pulse_position::Error::Finished),
            FaultReason::InvalidSample { input: "dt", value: 0.0 },
            FaultReason::Estimator(EstimatorErrorKind::Numerical),
            FaultReason::Controller(ControllerErrorKind::InvalidInput),
            FaultReason::ResistanceMeasurement { rs: -1.0, current_span: 0.0, commanded_span: 4.0 },
            FaultReason::HardwareTrip,
            FaultReason::SensorClipped { phase: 1, current: 20.0 },
            FaultReason::Sensor { check: SensorCheck::Stuck, phase: Some(2), value: 1.0 },
            FaultReason::OpenPhase { phase: 0 },
            FaultReason::Undervoltage { dc_voltage: 100.0, limit: 189.6 },
            FaultReason::Overvoltage { dc_voltage: 500.0, limit: 410.8 },
            FaultReason::Overload { speed: 10.0, speed_ref: 500.0 },
            FaultReason::Stall { speed: 0.1 },
            FaultReason::Catch(pulse_position::ProbeErrorKind::DecayTimeout),
        ];
        let mut codes: Vec<u32> = faults.iter().map(|f| u32::from(f.code())).collect();
        for (f, code) in faults.iter().zip(&codes) {
            assert_eq!(constant(f), *code, "{f}");
            assert_eq!(fault_name(*code).to_str(), Ok(f.name()), "{f}");
        }
        codes.sort_unstable();
        codes.dedup();
        assert_eq!(codes.len(), faults.len());
        assert_eq!(FAULT_NAMES.len(), faults.len() + 1);
        assert_eq!(fault_name(SL_FAULT_NONE), c"none");
    }

    #[test]
    #[allow(unsafe_code)]
    fn a_fault_is_described_like_snprintf() {
        let mut drive = SlDrive::new();
        drive.init(&SlSettings::chbeb2009()).unwrap();
        let mut buf = [0x55 as c_char; 12];
        // SAFETY: valid pointers, `buf` writable for its length.
        unsafe {
            assert_eq!(sl_drive_fault_describe(&drive, buf.as_mut_ptr(), buf.len()), 4);
            assert_eq!(CStr::from_ptr(buf.as_ptr()), c"none");
            let trip = SlSample { dc_voltage: 316.0, dt: 500e-6, fault_input: 1, ..SlSample::default() };
            drive.step(&trip).unwrap();
            let text = "power stage fault input active";
            assert_eq!(sl_drive_fault_describe(&drive, null_mut(), 0), text.len() as c_int);
            assert_eq!(sl_drive_fault_describe(&drive, buf.as_mut_ptr(), buf.len()), text.len() as c_int);
            assert_eq!(CStr::from_ptr(buf.as_ptr()).to_str(), Ok(&text[..11]));
            assert_eq!(sl_drive_fault_describe(&drive, null_mut(), 1), SL_ERR_NULL);
        }
    }
}
