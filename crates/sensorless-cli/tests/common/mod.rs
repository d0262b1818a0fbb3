//! What the integration tests share: running the program, and a scratch directory per test.

use std::path::PathBuf;
use std::process::{Command, Output};

/// The program run with `args`, to its end.
pub(crate) fn sensorless(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sensorless")).args(args).output().expect("the program runs")
}

/// An empty directory for the test `name` of this process.
pub(crate) fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sensorless-cli-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
