//! What the C tests share: the system C compiler, the checked-in header, the static library of this
//! very build, and a scratch directory.
#![allow(dead_code)]

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::SystemTime;
use std::{env, fs};

/// The crate's directory.
pub(crate) fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The directory of `sensorless.h`.
pub(crate) fn include_dir() -> PathBuf {
    crate_dir().join("include")
}

/// A fresh scratch directory for test `name`, `<target>/tmp/sensorless-ffi-<name>`. It stays after the
/// test, for `scripts/footprint.sh` and for a look at what failed; the next run replaces it (cargo
/// runs one test binary of a target directory at a time).
pub(crate) fn scratch(name: &str) -> PathBuf {
    let base = option_env!("CARGO_TARGET_TMPDIR").map_or_else(env::temp_dir, PathBuf::from);
    let dir = base.join(format!("sensorless-ffi-{name}"));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).expect("scratch directory");
    dir
}

/// The system C compiler: `$CC`, else `cc`, else `gcc`.
///
/// # Panics
/// When none answers `--version`: the C tests need one (CI has gcc).
pub(crate) fn c_compiler() -> String {
    let candidates = env::var("CC").into_iter().chain(["cc".to_owned(), "gcc".to_owned()]);
    let found = candidates
        .into_iter()
        .find(|cc| Command::new(cc).arg("--version").output().is_ok_and(|o| o.status.success()));
    found.expect("no C compiler found (tried $CC, cc, gcc): the C ABI tests need one; install gcc")
}

/// Runs `cc` with `args` and panics with its diagnostics if it fails.
pub(crate) fn compile<S: AsRef<OsStr>>(args: &[S]) {
    let cc = c_compiler();
    let args: Vec<&OsStr> = args.iter().map(AsRef::as_ref).collect();
    let out = Command::new(&cc).args(&args).output().expect("run the C compiler");
    assert!(
        out.status.success(),
        "{cc} {args:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// What the Rust standard library inside the static library needs from the system (as
/// `rustc --print native-static-libs` lists it for this target).
pub(crate) const NATIVE_LIBS: &[&str] = &["-lgcc_s", "-lutil", "-lrt", "-lpthread", "-lm", "-ldl", "-lc"];

/// The static library of the build this test belongs to.
///
/// Cargo builds `libsensorless_ffi-<hash>.a` next to the rlib whenever it builds the library for the
/// integration tests, in the `deps` directory this test runs from; it does not copy it up to
/// `target/<profile>/` (only `cargo build` does). Builds with other features leave their own archives
/// there; each carries its features' [`sensorless_ffi::BUILD_TAG`], so the newest archive with this
/// build's tag is this build's.
///
/// # Panics
/// When there is none (it would mean cargo stopped building the staticlib with the rlib).
pub(crate) fn static_library() -> PathBuf {
    let exe = env::current_exe().expect("the test's path");
    let deps = exe.parent().expect("the test's directory");
    let uplifted = deps.parent().map(|profile| profile.join("libsensorless_ffi.a"));
    let archives = fs::read_dir(deps)
        .expect("the deps directory")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_archive(p))
        .chain(uplifted.filter(|p| p.exists()));
    let tag = sensorless_ffi::BUILD_TAG.as_bytes();
    let ours = archives.filter(|p| contains(p, tag)).max_by_key(|p| modified(p));
    ours.unwrap_or_else(|| {
        panic!(
            "no libsensorless_ffi*.a tagged {:?} in {} or its parent: cargo builds it with the rlib \
             (crate-type staticlib); `cargo build -p sensorless-ffi` builds one too",
            sensorless_ffi::BUILD_TAG,
            deps.display()
        )
    })
}

fn is_archive(p: &Path) -> bool {
    let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
    name.starts_with("libsensorless_ffi-") && name.ends_with(".a")
}

fn contains(p: &Path, needle: &[u8]) -> bool {
    fs::read(p).is_ok_and(|bytes| bytes.windows(needle.len()).any(|w| w == needle))
}

fn modified(p: &Path) -> SystemTime {
    fs::metadata(p).and_then(|m| m.modified()).unwrap_or(SystemTime::UNIX_EPOCH)
}
