//! The checked-in header against the Rust side: every `#define` equals the crate's constant of the same
//! name, the drive storage is as large and aligned as the drive needs, and every struct has the size
//! and field offsets Rust gives it — the last checked by a C compiler, from a file of
//! `_Static_assert`s generated here.

mod common;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::PathBuf;

use sensorless_drive::Drive;
use sensorless_ffi::{
    CStruct, HEADER_CONSTANTS, SL_DRIVE_ALIGN, SL_DRIVE_SIZE, SlDrive, SlOutput, SlSample, SlSettings,
};

/// The integer `#define SL_*` lines of the header, by name.
fn header_defines() -> BTreeMap<String, i64> {
    let text = fs::read_to_string(common::include_dir().join("sensorless.h")).expect("read the header");
    text.lines()
        .filter_map(|line| {
            let mut words = line.strip_prefix("#define ")?.split_whitespace();
            let (name, value) = (words.next()?, words.next()?);
            let value = value.trim_start_matches('(').trim_end_matches(')').parse().ok()?;
            (name.starts_with("SL_") && words.next().is_none()).then(|| (name.to_owned(), value))
        })
        .collect()
}

#[test]
fn every_define_is_a_constant_of_the_crate_and_back() {
    let header = header_defines();
    let rust: BTreeMap<String, i64> = HEADER_CONSTANTS.iter().map(|(n, v)| ((*n).to_owned(), *v)).collect();
    assert_eq!(header, rust);
}

#[test]
fn the_storage_holds_the_drive() {
    let defines = header_defines();
    let size = usize::try_from(defines["SL_DRIVE_SIZE"]).unwrap();
    let align = usize::try_from(defines["SL_DRIVE_ALIGN"]).unwrap();
    assert!(size >= size_of::<Drive<f32>>(), "SL_DRIVE_SIZE {size} < {}", size_of::<Drive<f32>>());
    assert!(align >= align_of::<Drive<f32>>(), "SL_DRIVE_ALIGN {align} < {}", align_of::<Drive<f32>>());
    assert_eq!((size, align), (SL_DRIVE_SIZE, SL_DRIVE_ALIGN));
    println!(
        "Drive<f32>: {} bytes, align {}; sl_drive_t: {size} bytes",
        size_of::<Drive<f32>>(),
        align_of::<Drive<f32>>()
    );
}

/// The drive's state by part (bytes), as `docs/c-api.md` reports it; what is left over is the sensor and
/// motion monitors, the speed reference, the flags and padding.
#[test]
fn drive_state_breakdown() {
    let parts = [
        ("settings (DriveSettings<f32>)", size_of::<sensorless_drive::DriveSettings<f32>>()),
        ("estimator (adaptive EKF, 7 states)", size_of::<sensorless_drive::DefaultEstimator<f32>>()),
        ("controller (FOC, dq PI)", size_of::<foc_controller::FocController<f32>>()),
        ("pulse test in progress (DetectionSequence)", size_of::<pulse_position::DetectionSequence<f32>>()),
        ("its result (Option<Detection>)", size_of::<Option<pulse_position::Detection<f32>>>()),
        ("detector (validated config)", size_of::<pulse_position::Detector<f32>>()),
        ("NIS window (40 samples)", size_of::<ekf::NisMonitor<f32, { sensorless_drive::NIS_WINDOW }>>()),
    ];
    let total = size_of::<Drive<f32>>();
    let listed: usize = parts.iter().map(|(_, n)| n).sum();
    assert!(listed <= total, "{listed} > {total}");
    for (name, n) in parts {
        println!("{n:>6}  {name}");
    }
    println!("{:>6}  the rest (sensor and motion monitors, references, flags, padding)", total - listed);
    println!("{total:>6}  Drive<f32>");
}

/// `_Static_assert`s of one struct's size and field offsets.
fn layout_asserts<S: CStruct>(c: &mut String) {
    let name = S::C_NAME;
    writeln!(c, "_Static_assert(sizeof({name}) == {}, \"sizeof({name})\");", size_of::<S>()).unwrap();
    for f in S::FIELDS {
        let (field, offset, size) = (f.name, f.offset, f.size);
        writeln!(c, "_Static_assert(offsetof({name}, {field}) == {offset}, \"offsetof({name}, {field})\");")
            .unwrap();
        writeln!(c, "_Static_assert(sizeof((({name} *)0)->{field}) == {size}, \"sizeof({name}.{field})\");")
            .unwrap();
    }
}

#[test]
fn a_c_compiler_sees_the_rust_layout() {
    let mut c = String::from("#include <stddef.h>\n#include \"sensorless.h\"\n");
    layout_asserts::<SlSettings>(&mut c);
    layout_asserts::<SlSample>(&mut c);
    layout_asserts::<SlOutput>(&mut c);
    let (size, align) = (size_of::<SlDrive>(), align_of::<SlDrive>());
    writeln!(c, "_Static_assert(sizeof(sl_drive_t) == {size}, \"sizeof(sl_drive_t)\");").unwrap();
    writeln!(c, "_Static_assert(_Alignof(sl_drive_t) == {align}, \"_Alignof(sl_drive_t)\");").unwrap();
    let dir = common::scratch("layout");
    let file = dir.join("layout.c");
    fs::write(&file, c).unwrap();
    let (include, object) = (common::include_dir(), dir.join("layout.o"));
    let flags = ["-std=c11", "-Wall", "-Wextra", "-pedantic", "-Werror", "-c", "-I"].map(PathBuf::from);
    common::compile(&[&flags[..], &[include, file, "-o".into(), object]].concat());
}
