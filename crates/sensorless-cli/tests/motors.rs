//! The motor presets of `data/`: each salient one runs the paper's experiment, scaled to the motor by
//! `motor.rated_torque` and `motor.max_speed_rpm`, with the pulse test fitted to it, and starts without a
//! fault; the surface-magnet one, which the pulse test cannot read, starts by alignment and says so. The numbers are printed
//! (`cargo test -p sensorless-cli --test motors -- --nocapture`).

use serde_json::Value;
use std::process::Output;

mod common;

use common::{scratch, sensorless};

/// The preset `name` of the repository's `data/`.
fn preset(name: &str) -> String {
    format!("{}/../../data/{name}.toml", env!("CARGO_MANIFEST_DIR"))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Runs the paper scenario on `name` and returns its summary, after printing what it found.
fn run(name: &str) -> Value {
    let dir = scratch(name);
    let out = dir.join("out");
    let o = sensorless(&["--config", &preset(name), "run", "--out", out.to_str().unwrap()]);
    let s: Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{name}: no summary ({e}): {}", stderr(&o)));
    let _ = std::fs::remove_dir_all(&dir);
    let d = &s["detections"][0];
    let p = &s["configuration"]["pulse_test"];
    println!(
        "{name}: pulses {:.1} µs / {:.1} µs, decay timeout {:.2} ms, trip {} A; detection error {:.2}° \
         (polarity {}, margin {:.3}, {:.1} ms), closed loop from {:.4} s, final {:.1} rpm of {:.1}, \
         peak {:.2} A, faults {}",
        number(&p["short_pulse"]) * 1e6,
        number(&p["long_pulse"]) * 1e6,
        number(&p["decay_timeout"]) * 1e3,
        s["configuration"]["protection"]["overcurrent"],
        number(&d["error_deg"]),
        d["polarity"],
        number(&d["margin"]),
        number(&d["test_time_ms"]),
        number(&s["run_start_s"]),
        number(&s["final_speed_rpm"]),
        target_rpm(&s),
        number(&s["peak_phase_current_a"]),
        s["faults"],
    );
    assert_eq!(o.status.code(), Some(0), "{name}: {}", stderr(&o));
    s
}

/// The last speed reference of the run (the paper's 1000 rpm scaled to the motor's speed).
fn target_rpm(s: &Value) -> f64 {
    s["configuration"]["scenario"]["speed_profile"]
        .as_array()
        .and_then(|p| p.last())
        .map_or(f64::NAN, |e| number(&e[1]))
}

#[test]
fn the_salient_presets_start_and_reach_the_scaled_speed() {
    for (name, max_rpm) in [("motor-ipm-2200w", 3000.0), ("motor-48v-lowl", 3000.0)] {
        let s = run(name);
        assert_eq!(s["outcome"], "running", "{name}");
        assert_eq!(s["faults"].as_array().map(Vec::len), Some(0), "{name}: {}", s["faults"]);
        let target = target_rpm(&s);
        assert_eq!(target, 1000.0 * max_rpm / 4000.0, "{name}: the paper's speed, scaled");
        assert!((number(&s["final_speed_rpm"]) - target).abs() < 0.02 * target, "{name}");
        assert!(number(&s["detections"][0]["error_deg"]).abs() < 5.0, "{name}");
        assert_eq!(s["detections"][0]["polarity"], "as-estimated", "{name}");
        assert!(number(&s["run_start_s"]) < 0.1, "{name}");
        // The pulse test is the fitted one, not the built-in motor's.
        assert_ne!(s["configuration"]["pulse_test"]["long_pulse"], 300e-6, "{name}");
    }
}

#[test]
fn the_fitted_pulse_test_is_what_makes_the_ipm_motor_start() {
    // The built-in motor's 30 µs short pulse draws too little current through 60 mH to read.
    let dir = scratch("ipm-paper");
    let text = std::fs::read_to_string(preset("motor-ipm-2200w")).unwrap()
        + "[pulse_test]\nshort_pulse = 30e-6\nlong_pulse = 300e-6\ndecay_timeout = 2e-3\n";
    let file = dir.join("paper-pulses.toml");
    std::fs::write(&file, text).unwrap();
    let o = sensorless(&["--config", file.to_str().unwrap(), "config"]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(o.status.code(), Some(1));
    println!("motor-ipm-2200w with the paper's pulses: {}", stderr(&o).trim());
    assert!(stderr(&o).contains("pulse_test.short_pulse"), "{}", stderr(&o));
}

#[test]
fn the_surface_magnet_preset_starts_by_alignment_and_says_why() {
    let dir = scratch("motor-spm");
    let out = dir.join("out");
    let o = sensorless(&["--config", &preset("motor-spm"), "run", "--out", out.to_str().unwrap()]);
    let _ = std::fs::remove_dir_all(&dir);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{e}");
    // Why: stderr says it before the run, the summary names the method.
    assert!(e.contains("no saliency") && e.contains("alignment"), "{e}");
    let s: Value = serde_json::from_slice(&o.stdout).expect("a summary");
    let d = &s["detections"][0];
    println!(
        "motor-spm: {} in {:.0} ms, rotor moved {:.1}° mech, seed error {:.3}°, final {:.1} rpm of {:.1}, \
         peak {:.2} A, faults {}",
        d["method"],
        number(&d["test_time_ms"]),
        number(&d["rotor_movement_mech_deg"]),
        number(&d["error_deg"]),
        number(&s["final_speed_rpm"]),
        target_rpm(&s),
        number(&s["peak_phase_current_a"]),
        s["faults"],
    );
    assert_eq!(s["outcome"], "running");
    assert_eq!(s["faults"].as_array().map(Vec::len), Some(0), "{}", s["faults"]);
    assert_eq!(d["method"], "alignment (no saliency)");
    assert_eq!(d["polarity"], "none (alignment)");
    // The alignment starts the closed loop 0.171 s in, and the paper's 0.6 s end before its steady window
    // (0.45 s after that start): the summary has no steady figures, and stderr says why and what covers it.
    assert!(s["angle_error_mean_deg"].is_null(), "{}", s["angle_error_mean_deg"]);
    assert!(e.contains("no steady figures") && e.contains("scenario.duration = 0.771 covers it"), "{e}");
    assert_eq!(d["pulses"], 0);
    assert!(number(&d["error_deg"]).abs() < 3.0, "{d}");
    let target = target_rpm(&s);
    assert_eq!(target, 1000.0 * 6000.0 / 4000.0, "the paper's speed, scaled");
    assert!((number(&s["final_speed_rpm"]) - target).abs() < 0.02 * target);
}

#[test]
fn each_salient_preset_prints_a_configuration_that_reads_back_to_itself() {
    let dir = scratch("presets-config");
    for name in ["motor-chbeb2009", "motor-ipm-2200w", "motor-48v-lowl"] {
        let o = sensorless(&["--config", &preset(name), "config"]);
        assert_eq!(o.status.code(), Some(0), "{name}: {}", stderr(&o));
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, &o.stdout).unwrap();
        let again = sensorless(&["--config", file.to_str().unwrap(), "config"]);
        assert_eq!(again.status.code(), Some(0), "{name}: {}", stderr(&again));
        assert_eq!(String::from_utf8_lossy(&again.stdout), String::from_utf8_lossy(&o.stdout), "{name}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_salient_presets_start_from_every_angle() {
    let dir = scratch("presets-angles");
    for name in ["motor-ipm-2200w", "motor-48v-lowl"] {
        let base = std::fs::read_to_string(preset(name)).unwrap();
        let mut worst: f64 = 0.0;
        let mut latest: f64 = 0.0;
        // Every 30° with an offset off the switch vectors' axes, both polarities covered.
        for k in 0..12 {
            let angle = 30.0 * f64::from(k) + 7.0;
            let file = dir.join(format!("{name}-{k}.toml"));
            std::fs::write(
                &file,
                format!("{base}\n[scenario]\ninitial_angle_deg = {angle}\nduration = 0.25\n"),
            )
            .unwrap();
            let out = dir.join(format!("out-{name}-{k}"));
            let o = sensorless(&["--config", file.to_str().unwrap(), "run", "--out", out.to_str().unwrap()]);
            assert_eq!(o.status.code(), Some(0), "{name} at {angle}°: {}", stderr(&o));
            let s: Value = serde_json::from_slice(&o.stdout).unwrap();
            assert_eq!(s["faults"].as_array().map(Vec::len), Some(0), "{name} at {angle}°: {}", s["faults"]);
            worst = worst.max(number(&s["detections"][0]["error_deg"]).abs());
            latest = latest.max(number(&s["run_start_s"]));
        }
        println!(
            "{name}: 12 angles, worst detection error {worst:.2}°, latest start {latest:.4} s, no fault"
        );
        assert!(worst < 5.0, "{name}: {worst}°");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
