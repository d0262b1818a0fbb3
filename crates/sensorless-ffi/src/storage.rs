//! `sl_drive_t`: storage the caller owns (a static, a struct member), into which `sl_drive_init`
//! writes a whole `Drive<f32>`. No heap: the C side decides where the drive lives.
//!
//! The storage holds a `Slot`: a marker word, then either the drive or the name of the setting its
//! initialisation rejected. The marker lets every call refuse storage that was never initialised when
//! it is zeroed (a `static` in `.bss`) or holds anything but the marker by chance; it is a safety net
//! for a forgotten `sl_drive_init`, not a guarantee against arbitrary memory.

use core::ffi::CStr;
use core::fmt::{self, Write};
use core::mem::{MaybeUninit, align_of, needs_drop, size_of};

use sensorless_drive::{Drive, DriveError, PhaseKind};

use crate::codes::{Error, SL_DRIVE_ALIGN, SL_DRIVE_SIZE, SL_FAULT_NONE};
use crate::io::{SlOutput, SlSample};
use crate::settings::{SlSettings, rejected_field};

/// The storage of one drive (`sl_drive_t`): [`SL_DRIVE_SIZE`] bytes aligned to [`SL_DRIVE_ALIGN`].
///
/// ```
/// use sensorless_ffi::{SlDrive, SlSettings};
/// use sensorless_drive::PhaseKind;
/// let mut storage = SlDrive::new();
/// storage.init(&SlSettings::chbeb2009()).unwrap();
/// assert_eq!(storage.phase(), Ok(PhaseKind::Catch));
/// ```
#[repr(C, align(8))]
pub struct SlDrive {
    opaque: [MaybeUninit<u8>; SL_DRIVE_SIZE],
}

/// What the storage holds once `sl_drive_init` has run.
#[repr(C)]
struct Slot {
    marker: u32,
    state: State,
}

// There is no heap to box the drive into, and the storage is sized for it anyway.
#[allow(clippy::large_enum_variant)]
enum State {
    Ready(Drive<f32>),
    /// The `sl_settings_t` field that the initialisation rejected.
    Rejected(&'static CStr),
}

/// "SLDR": the first word of a storage that `sl_drive_init` has written.
const MARKER: u32 = 0x534c_4452;

// The header's size and alignment must hold the drive on every target this crate is built for; the
// header test holds the header's numbers equal to these constants.
const _: () = assert!(size_of::<Slot>() <= SL_DRIVE_SIZE);
const _: () = assert!(align_of::<Slot>() <= SL_DRIVE_ALIGN);
const _: () = assert!(align_of::<SlDrive>() == SL_DRIVE_ALIGN && size_of::<SlDrive>() == SL_DRIVE_SIZE);
// Overwriting a drive (a second `sl_drive_init`) without dropping it must leak nothing.
const _: () = assert!(!needs_drop::<Slot>());

impl SlDrive {
    /// Zeroed storage, which holds no drive (as a C `static sl_drive_t` before `sl_drive_init`).
    pub const fn new() -> Self {
        Self { opaque: [MaybeUninit::new(0); SL_DRIVE_SIZE] }
    }

    /// Builds the drive of `settings` into the storage, replacing what it held.
    ///
    /// # Errors
    /// [`Error::InvalidSetting`]; the storage then holds the rejected field's name
    /// ([`rejected_field`](Self::rejected_field)) and no drive.
    pub fn init(&mut self, settings: &SlSettings) -> Result<(), Error> {
        let built = settings.to_drive_settings().map_err(DriveError::Config).and_then(Drive::new);
        let (state, result) = match built {
            Ok(drive) => (State::Ready(drive), Ok(())),
            Err(e) => (State::Rejected(rejected_field(&e)), Err(Error::InvalidSetting)),
        };
        self.put(Slot { marker: MARKER, state });
        result
    }

    #[allow(unsafe_code)]
    fn put(&mut self, slot: Slot) {
        // SAFETY: the storage is large and aligned enough for a `Slot` (asserted above), `self` is an
        // exclusive reference to it, and what it held needs no drop.
        unsafe { self.opaque.as_mut_ptr().cast::<Slot>().write(slot) }
    }

    #[allow(unsafe_code)]
    fn slot(&self) -> Option<&Slot> {
        // SAFETY: the first word is initialised: `new` zeroes the storage, `init` writes a whole `Slot`
        // (the marker first, `repr(C)`), and a C caller passes storage that is zeroed or initialised
        // (the header's contract). The marker is only ever written as part of a whole `Slot`, so
        // when it is there the rest is a valid `Slot`; size and alignment are asserted above.
        unsafe {
            let p = self.opaque.as_ptr().cast::<Slot>();
            (p.cast::<u32>().read() == MARKER).then(|| &*p)
        }
    }

    #[allow(unsafe_code)]
    fn slot_mut(&mut self) -> Option<&mut Slot> {
        // SAFETY: as in `slot`, through an exclusive reference.
        unsafe {
            let p = self.opaque.as_mut_ptr().cast::<Slot>();
            (p.cast::<u32>().read() == MARKER).then(|| &mut *p)
        }
    }

    /// The drive.
    ///
    /// # Errors
    /// [`Error::NotInitialised`] when the storage holds none.
    pub fn drive(&self) -> Result<&Drive<f32>, Error> {
        match self.slot() {
            Some(Slot { state: State::Ready(drive), .. }) => Ok(drive),
            _ => Err(Error::NotInitialised),
        }
    }

    /// The drive, mutably.
    ///
    /// # Errors
    /// [`Error::NotInitialised`] when the storage holds none.
    pub fn drive_mut(&mut self) -> Result<&mut Drive<f32>, Error> {
        match self.slot_mut() {
            Some(Slot { state: State::Ready(drive), .. }) => Ok(drive),
            _ => Err(Error::NotInitialised),
        }
    }

    /// The `sl_settings_t` field the last [`init`](Self::init) rejected; `None` after a successful one
    /// or before any.
    pub fn rejected_field(&self) -> Option<&'static CStr> {
        match self.slot() {
            Some(Slot { state: State::Rejected(field), .. }) => Some(field),
            _ => None,
        }
    }

    /// One step of the drive on `sample`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for a pulse code that names nothing (the drive is not stepped),
    /// [`Error::NotInitialised`].
    pub fn step(&mut self, sample: &SlSample) -> Result<SlOutput, Error> {
        let sample = sample.try_into().map_err(|_| Error::InvalidArgument)?;
        let drive = self.drive_mut()?;
        let out = drive.step(&sample);
        Ok(SlOutput::new(&out, drive.fault()))
    }

    /// Sets the speed reference (electrical rad/s) for the following steps.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for a reference that is not finite, [`Error::NotInitialised`].
    pub fn set_speed_reference(&mut self, omega: f32) -> Result<(), Error> {
        if !omega.is_finite() {
            return Err(Error::InvalidArgument);
        }
        self.drive_mut()?.set_speed_reference(omega);
        Ok(())
    }

    /// Skips the pulse test: seeds the estimator at electrical angle `angle` (rad) with standard
    /// deviation `sigma` (rad) and enters the run phase ([`Drive::seed`]).
    ///
    /// # Errors
    /// [`Error::WrongPhase`] once the pulse test has begun, [`Error::InvalidArgument`] for an angle the
    /// estimator refuses, [`Error::NotInitialised`].
    pub fn seed(&mut self, angle: f32, sigma: f32) -> Result<(), Error> {
        self.drive_mut()?.seed(angle, sigma).map_err(refusal)
    }

    /// Leaves the fault phase for a new pulse test now ([`Drive::restart`]).
    ///
    /// # Errors
    /// [`Error::WrongPhase`] outside the fault phase, [`Error::NotInitialised`].
    pub fn restart(&mut self) -> Result<(), Error> {
        self.drive_mut()?.restart().map_err(refusal)
    }

    /// The drive's phase.
    ///
    /// # Errors
    /// [`Error::NotInitialised`].
    pub fn phase(&self) -> Result<PhaseKind, Error> {
        Ok(self.drive()?.phase())
    }

    /// The code of the fault the drive is stopped by (`SL_FAULT_NONE` outside the fault phase).
    ///
    /// # Errors
    /// [`Error::NotInitialised`].
    pub fn fault_code(&self) -> Result<u32, Error> {
        Ok(self.drive()?.fault().map_or(SL_FAULT_NONE, |f| u32::from(f.code())))
    }

    /// Writes the drive's current fault (the core's message with its values, `none` outside the fault
    /// phase) into `buf` as a C string: what fits before the NUL, cut between characters. Returns the
    /// length of the whole message, without the NUL (as `snprintf` does).
    ///
    /// # Errors
    /// [`Error::NotInitialised`].
    pub fn describe_fault(&self, buf: &mut [MaybeUninit<u8>]) -> Result<usize, Error> {
        let fault = self.drive()?.fault();
        let mut text = CText { buf, kept: 0, total: 0 };
        // `CText` never fails; a `Display` that does leaves what it wrote.
        let _ = match fault {
            Some(f) => write!(text, "{f}"),
            None => text.write_str("none"),
        };
        Ok(text.finish())
    }
}

/// A C string written into a byte buffer: the longest prefix that fits with its NUL is kept, and the
/// length of the whole text is counted.
struct CText<'b> {
    buf: &'b mut [MaybeUninit<u8>],
    kept: usize,
    total: usize,
}

impl fmt::Write for CText<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        for c in s.chars() {
            let mut utf8 = [0u8; 4];
            let bytes = c.encode_utf8(&mut utf8).as_bytes();
            let end = self.kept + bytes.len();
            // Once a character did not fit, nothing after it is kept.
            let room = self.kept == self.total && end < self.buf.len();
            if let Some(slots) = self.buf.get_mut(self.kept..end).filter(|_| room) {
                for (slot, &b) in slots.iter_mut().zip(bytes) {
                    slot.write(b);
                }
                self.kept = end;
            }
            self.total += bytes.len();
        }
        Ok(())
    }
}

impl CText<'_> {
    fn finish(self) -> usize {
        if let Some(nul) = self.buf.get_mut(self.kept) {
            nul.write(0);
        }
        self.total
    }
}

impl Default for SlDrive {
    fn default() -> Self {
        Self::new()
    }
}

/// The status of an operation the drive refused.
fn refusal(e: DriveError) -> Error {
    match e {
        DriveError::Phase { .. } => Error::WrongPhase,
        DriveError::Config(_) | DriveError::Filter(_) => Error::InvalidArgument,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codes::*;

    #[test]
    fn zeroed_storage_holds_no_drive() {
        let mut s = SlDrive::new();
        assert_eq!(s.phase(), Err(Error::NotInitialised));
        assert_eq!(s.step(&SlSample::default()), Err(Error::NotInitialised));
        assert_eq!(s.set_speed_reference(1.0), Err(Error::NotInitialised));
        assert_eq!(s.rejected_field(), None);
    }

    #[test]
    fn a_rejected_setting_leaves_its_name_and_no_drive() {
        let mut s = SlDrive::new();
        s.init(&SlSettings::chbeb2009()).unwrap();
        let bad = SlSettings { overcurrent: -1.0, ..SlSettings::chbeb2009() };
        assert_eq!(s.init(&bad), Err(Error::InvalidSetting));
        assert_eq!(s.rejected_field(), Some(c"overcurrent"));
        assert_eq!(s.fault_code(), Err(Error::NotInitialised));
        // A new initialisation replaces it.
        s.init(&SlSettings::chbeb2009()).unwrap();
        assert_eq!((s.rejected_field(), s.phase()), (None, Ok(PhaseKind::Catch)));
    }

    #[test]
    fn operations_follow_the_phase_rules() {
        let mut s = SlDrive::new();
        s.init(&SlSettings::chbeb2009()).unwrap();
        assert_eq!(s.restart(), Err(Error::WrongPhase));
        assert_eq!(s.set_speed_reference(f32::NAN), Err(Error::InvalidArgument));
        assert_eq!(s.seed(f32::INFINITY, 0.1), Err(Error::InvalidArgument));
        s.seed(0.5, 0.05).unwrap();
        assert_eq!(s.phase(), Ok(PhaseKind::Run));
        assert_eq!(s.seed(0.5, 0.05), Err(Error::WrongPhase));
        // The gate driver trips: the drive disables the gates and reports the fault once.
        let trip = SlSample { dc_voltage: 316.0, dt: 500e-6, fault_input: 1, ..SlSample::default() };
        let out = s.step(&trip).unwrap();
        assert_eq!((out.command, out.phase), (SL_COMMAND_DISABLE, SL_PHASE_FAULT));
        assert_eq!((out.fault, out.active_fault), (SL_FAULT_HARDWARE_TRIP, SL_FAULT_HARDWARE_TRIP));
        assert_eq!(s.fault_code(), Ok(SL_FAULT_HARDWARE_TRIP));
        s.restart().unwrap();
        assert_eq!((s.phase(), s.fault_code()), (Ok(PhaseKind::Catch), Ok(SL_FAULT_NONE)));
        // A code that names nothing is refused before the drive is stepped.
        let bad = SlSample { pulse_status: 7, ..trip };
        assert_eq!(s.step(&bad), Err(Error::InvalidArgument));
        assert_eq!(s.phase(), Ok(PhaseKind::Catch));
    }
}
