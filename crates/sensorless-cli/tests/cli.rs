//! The `sensorless` program end to end: every subcommand on the built-in motor, short runs.

use std::path::PathBuf;
use std::process::{Command, Output};

fn sensorless(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sensorless")).args(args).output().expect("the program runs")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sensorless-cli-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn json_number(text: &str, key: &str) -> f64 {
    let start = text.find(&format!("\"{key}\": ")).unwrap_or_else(|| panic!("{key} missing")) + key.len() + 4;
    let rest = &text[start..];
    let end = rest.find([',', '\n']).unwrap_or(rest.len());
    rest[..end].trim().parse().unwrap_or_else(|_| panic!("{key}: {}", &rest[..end]))
}

#[test]
fn run_writes_trace_plots_and_summary() {
    let out = scratch("run");
    let o = sensorless(&["run", "--duration", "0.08", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "trace.csv",
        "angle_startup.svg",
        "angle.svg",
        "angle_error.svg",
        "speed.svg",
        "currents.svg",
        "summary.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    // One row per control period once the ≈ 12 ms pulse test is over: (80 − 12) ms / 500 µs ≈ 136.
    let rows = csv.lines().count() - 1;
    assert!((130..=142).contains(&rows), "{rows} rows");
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(json_number(&summary, "error_deg").abs() < 10.0, "{summary}");
    assert!(json_number(&summary, "max_backward_mech_deg") < 1.0, "{summary}");
    assert!(summary.contains("\"faults\": []"), "{summary}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn detect_sweeps_and_reports() {
    let out = scratch("detect");
    let o = sensorless(&[
        "detect",
        "--step-deg",
        "90",
        "--trials",
        "1",
        "--noise-ma",
        "0,20",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("detection.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4 * 2, "{csv}");
    assert!(csv.starts_with("theta_deg,noise_ma,model,trial,"));
    let summary = std::fs::read_to_string(out.join("detection_summary.json")).unwrap();
    assert!(json_number(&summary, "max_error_mod180_deg") < 15.0);
    assert_eq!(json_number(&summary, "wrong_polarity"), 0.0);
    assert!(out.join("detection_error.svg").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn tables_prints_twelve_sectors() {
    let o = sensorless(&["tables"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(text.lines().filter(|l| l.starts_with("| ") && l.contains(" or ")).count(), 12, "{text}");
}

#[test]
fn the_shipped_motor_file_round_trips_and_bad_values_are_named() {
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/motor-chbeb2009.toml");
    let o = sensorless(&["--config", data, "config"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8(o.stdout).unwrap().contains("stator_resistance = 1.4"));

    let bad = scratch("bad.toml");
    std::fs::write(&bad, "[inverter]\ndc_voltage = -316.0\n").unwrap();
    let o = sensorless(&["--config", bad.to_str().unwrap(), "run"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8(o.stderr).unwrap();
    assert!(err.contains("inverter.dc_voltage") && err.contains("> 0"), "{err}");
    let _ = std::fs::remove_file(&bad);
}
