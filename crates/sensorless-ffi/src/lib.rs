//! A C ABI over the sensorless drive core (`sensorless-drive`, `f32`), for existing C firmware.
//!
//! The C side owns the storage (`sl_drive_t`, [`SlDrive`]): `sl_drive_init` builds a `Drive<f32>`
//! into it from flat settings (`sl_settings_t`, [`SlSettings`]); the PWM interrupt calls
//! `sl_drive_step` with the board's sample (`sl_sample_t`, [`SlSample`]) and applies the command of
//! the output (`sl_output_t`, [`SlOutput`]), which also carries the phase, the event, the fault codes
//! and the telemetry. Every function checks its pointers and returns a status code; nothing
//! allocates and nothing panics. The header is the checked-in `include/sensorless.h`; tests hold it
//! equal to this crate (constants, struct sizes and field offsets, the drive's size) and replay a
//! start-up through a C program bit for bit (`tests/c_replay.rs`).
//!
//! - [`abi`]: the exported functions and their safety contract.
//! - [`codes`]: every `#define` of the header, and [`Error`], the typed form of a status.
//! - [`settings`], [`io`], [`storage`]: the C structs and their conversions to and from the core's
//!   types.
//! - [`layout`]: the C view of the structs (field offsets, words), for the header checks.
//!
//! ```
//! use sensorless_ffi::{SL_COMMAND_PULSE, SL_COMMAND_SHORT, SL_PHASE_DETECT, SlDrive, SlSample, SlSettings};
//! let mut storage = SlDrive::new();
//! let settings = SlSettings { catch_enabled: 0, ..SlSettings::chbeb2009() };
//! storage.init(&settings)?;
//! let idle = SlSample { dc_voltage: 316.0, dt: 500e-6, ..SlSample::default() };
//! let out = storage.step(&idle)?;
//! // Without the motion check the drive starts with the pulse test: a 30 µs pulse on (100).
//! assert_eq!((out.command, out.phase, out.pulse_vector), (SL_COMMAND_PULSE, SL_PHASE_DETECT, 0b100));
//! assert_eq!(out.pulse_duration, 30e-6);
//! // With it (the default), a 25 µs short of the winding comes first.
//! storage.init(&SlSettings::chbeb2009())?;
//! assert_eq!(storage.step(&idle)?.command, SL_COMMAND_SHORT);
//! # Ok::<(), sensorless_ffi::Error>(())
//! ```
//!
//! Without the default `std` feature (enable `libm`) the crate is `no_std`. A bare-metal build of
//! the static library needs `panic = "abort"` and a panic handler: on `target_os = "none"` this crate
//! provides one that calls the C function `void sl_panic(void)`, which the firmware defines (turn the
//! gates off, then reset); see `docs/c-api.md`.
#![cfg_attr(not(any(feature = "std", test)), no_std)]

// A host build without `std` (the no_std check) still links std's panic runtime, which a static
// library needs; bound to no name, so the crate's own code can only use `core`.
#[cfg(all(not(feature = "std"), not(test), not(target_os = "none")))]
extern crate std as _;

pub mod abi;
pub mod codes;
pub mod io;
pub mod layout;
pub mod settings;
pub mod storage;

pub use abi::fault_name;
pub use codes::*;
pub use io::{InvalidCode, SlOutput, SlSample};
pub use layout::{CStruct, FieldLayout};
pub use settings::{SlSettings, rejected_field};
pub use storage::SlDrive;

/// Identifies this build's features inside the static library, so that a test can tell its own
/// build's archive from one built with other features in the same target directory.
pub const BUILD_TAG: &str = match (cfg!(feature = "std"), cfg!(feature = "libm")) {
    (true, true) => "sensorless-ffi build [std libm]",
    (true, false) => "sensorless-ffi build [std]",
    (false, true) => "sensorless-ffi build [libm]",
    (false, false) => "sensorless-ffi build []",
};

/// Keeps [`BUILD_TAG`]'s bytes in the static library.
#[used]
static BUILD_TAG_IN_LIBRARY: &str = BUILD_TAG;

#[cfg(all(not(feature = "std"), target_os = "none"))]
#[panic_handler]
#[allow(unsafe_code)]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    unsafe extern "C" {
        /// Defined by the firmware: make the power stage safe and reset; must not return.
        fn sl_panic() -> !;
    }
    // SAFETY: `sl_panic` takes nothing and, by the documented contract, never returns.
    unsafe { sl_panic() }
}

// The README's examples run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
