//! The `sensorless` program end to end, as a script sees it: standard output is exactly the result (one
//! JSON document for `run` and `detect`), exit codes 0/1/2, errors naming the key and line, outputs
//! replaced whole or not at all, and `config` output that reads back as the same configuration.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::{Duration, Instant};

mod common;

use common::{scratch, sensorless};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Standard output as exactly one JSON document (trailing text is an error of `from_slice`).
fn json(o: &Output) -> Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!("stdout is not one JSON document ({e}):\n{}", String::from_utf8_lossy(&o.stdout))
    })
}

/// A configuration file with `text` in `dir`.
fn config_file(dir: &Path, text: &str) -> String {
    let path = dir.join("config.toml");
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

/// Every file below `dir` with its contents.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .map(|p| {
            let bytes = std::fs::read(&p).unwrap();
            (p, bytes)
        })
        .collect();
    files.sort();
    files
}

#[test]
fn run_prints_one_json_document_and_writes_the_outputs() {
    let dir = scratch("run");
    let out = dir.join("out");
    let o = sensorless(&["run", "--duration", "0.08", "--seed", "7", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s = json(&o);
    assert_eq!(s["outcome"], "running");
    assert_eq!(s["final_phase"], "run");
    assert_eq!(s["seed"], 7);
    assert_eq!(s["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(s["configuration"]["sensor"]["seed"], 7);
    assert_eq!(s["configuration"]["scenario"]["duration"], 0.08);
    assert!(s["work"]["control_periods"].as_u64().unwrap() >= 160, "{s}");
    let d = &s["detections"][0];
    assert_eq!(d["polarity"], "as-estimated");
    assert!(d["error_deg"].as_f64().unwrap().abs() < 10.0, "{d}");
    assert_eq!(s["faults"], Value::Array(Vec::new()));
    // The same document is the summary file; the messages went to standard error.
    let file: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(file, s);
    assert!(stderr(&o).contains("wrote trace.csv"), "{}", stderr(&o));
    for f in ["trace.csv", "pulses.csv", "figure.png", "figure.svg"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // Every short of the motion check and every pulse of the test, with its vector and currents.
    let pulses = std::fs::read_to_string(out.join("pulses.csv")).unwrap();
    let n = |kind: &str| pulses.lines().filter(|l| l.split(',').nth(1) == Some(kind)).count();
    assert_eq!(n("pulse") as u64, d["pulses"].as_u64().unwrap(), "{pulses}");
    assert!(n("short") >= 1, "{pulses}");
    assert!(pulses.lines().any(|l| l.contains(",pulse,100,")), "{pulses}");
    let csv = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    // One row per control period once the motion check (≈ 10 ms of shorts at rest) and the ≈ 30 ms
    // pulse test are over: (80 − 40) ms / 500 µs ≈ 80.
    let rows = csv.lines().count() - 1;
    assert!((74..=86).contains(&rows), "{rows} rows");
    assert!(csv.contains(",run,"), "no closed-loop row");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn exit_code_2_when_the_drive_faults_or_never_starts_with_the_summary_written() {
    let dir = scratch("exit2");
    // Seeded 180° off with no restart: the estimator never recovers and the drive stops in a fault.
    let file = config_file(&dir, "[scenario]\npreset = \"wrong-polarity\"\n[protection]\nmax_restarts = 0\n");
    let out = dir.join("fault");
    let o = sensorless(&["--config", &file, "run", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let s = json(&o);
    assert_eq!(s["outcome"], "fault");
    assert_eq!(s["final_phase"], "fault");
    let fault = &s["faults"][0];
    assert!(fault["code"].as_u64().unwrap() > 0 && fault["kind"].is_string(), "{fault}");
    assert!(out.join("summary.json").is_file());
    assert!(stderr(&o).contains("ends in phase fault"), "{}", stderr(&o));

    // Shorter than the pulse test: the closed loop never starts.
    let out = dir.join("short");
    let o = sensorless(&["run", "--duration", "0.005", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(json(&o)["outcome"], "not-started");
    assert!(out.join("summary.json").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn exit_code_1_for_bad_input_with_nothing_on_stdout() {
    let dir = scratch("exit1");
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    let cases: &[(&str, &[&str], &[&str])] = &[
        ("[motor]\nld = \"big\"\n", &["run"], &["`motor.ld` (line 2)", "wrong type", "expected a number"]),
        ("[motor]\nresistance = 1.0\n", &["config"], &["`motor.resistance` (line 2)", "unknown field"]),
        ("[motor]\nld = 0.01\nld = 0.02\n", &["run"], &["`motor.ld` (line 3)", "duplicate key"]),
        (
            "[scenario]\nspeed_profile = [[0.0, 500.0, 99.0]]\n",
            &["config"],
            &["`scenario.speed_profile[0]` (line 2)", "3 values"],
        ),
        (
            "[inverter]\ndc_voltage = -316.0\n",
            &["run"],
            &["`inverter.dc_voltage` (line 2)", "[1.0, 10000.0]"],
        ),
        ("", &["run", "--scenario", "wrong_polarity"], &["wrong-polarity"]),
        ("", &["run", "--duration", "nan"], &["`scenario.duration` (from --duration)"]),
        ("", &["run", "--bogus"], &["--bogus"]),
        ("", &["detect", "--step-deg", "0"], &["--step-deg"]),
    ];
    for (text, args, hints) in cases {
        let file = config_file(&dir, text);
        let mut argv = vec!["--config", &file];
        argv.extend_from_slice(args);
        if args[0] != "config" {
            argv.extend(["--out", out]);
        }
        let o = sensorless(&argv);
        assert_eq!(o.status.code(), Some(1), "{text} {args:?}: {}", stderr(&o));
        assert!(o.stdout.is_empty(), "{text} {args:?}: stdout {}", String::from_utf8_lossy(&o.stdout));
        let err = stderr(&o);
        for h in *hints {
            assert!(err.contains(h), "{text} {args:?}: `{h}` not in\n{err}");
        }
        assert!(!Path::new(out).exists(), "{text} {args:?} wrote outputs");
    }
    let o = sensorless(&["--config", "/nonexistent/sensorless.toml", "config"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("cannot read /nonexistent/sensorless.toml"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// What the libraries alone would reject after `config` had passed, and what would run away, is refused
/// by both `config` and `run` at once, naming the user's key.
#[test]
fn config_refuses_what_run_refuses_and_work_is_bounded_before_it_starts() {
    let dir = scratch("bounded");
    let out = dir.join("out");
    let cases = [
        // The saturating plant cannot have this Ld (A = ψf/Ld − N·B < 0): the library says `motor.a`.
        (
            "[motor]\nld = 0.1\nlq = 0.2\n[pulse_test]\nshort_pulse = 6e-4\nlong_pulse = 4e-3\n",
            "`motor.ld` (line 2)",
        ),
        ("[controller]\ncurrent_bandwidth = 1e300\n", "`controller.current_bandwidth` (line 2)"),
        ("[inverter]\npwm_frequency = 1e9\n", "`inverter.pwm_frequency` (line 2)"),
        ("[control]\nsampling_period = 1e-6\n[scenario]\nduration = 60.0\n", "`scenario.duration` (line 4)"),
        ("[plant]\nmax_substep = 1e-7\n[scenario]\nduration = 60.0\n", "`plant.max_substep` (line 2)"),
    ];
    for (text, hint) in cases {
        let file = config_file(&dir, text);
        for args in [
            vec!["--config", &file, "config"],
            vec!["--config", &file, "run", "--out", out.to_str().unwrap()],
        ] {
            let cmd = args[2];
            let started = Instant::now();
            let o = sensorless(&args);
            assert!(started.elapsed() < Duration::from_secs(5), "{text}: {cmd} took {:?}", started.elapsed());
            assert_eq!(o.status.code(), Some(1), "{text} {cmd}: {}", stderr(&o));
            assert!(stderr(&o).contains(hint), "{text} {cmd}: {}", stderr(&o));
        }
    }
    let o = sensorless(&["detect", "--step-deg", "1e-6", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("limit"), "{}", stderr(&o));
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_failed_write_leaves_the_previous_outputs_untouched() {
    let dir = scratch("atomic");
    let out = dir.join("out");
    let o = sensorless(&["run", "--duration", "0.05", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let before = snapshot(&out);
    assert_eq!(before.len(), 5);
    let summary = out.join("summary.json");
    for bad in [summary.join("new"), summary.clone(), dir.clone()] {
        let o = sensorless(&["run", "--duration", "0.05", "--seed", "9", "--out", bad.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(1), "{}: {}", bad.display(), stderr(&o));
        assert!(o.stdout.is_empty());
        assert_eq!(snapshot(&out), before, "{} changed the previous outputs", bad.display());
    }
    // Nothing staged is left behind beside the outputs.
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["out"]);
    // A run that succeeds replaces the directory whole.
    std::fs::remove_file(out.join("figure.svg")).unwrap();
    let o = sensorless(&["run", "--duration", "0.05", "--seed", "9", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let after = snapshot(&out);
    assert_eq!(after.len(), 5);
    assert!(
        String::from_utf8_lossy(&after.iter().find(|(p, _)| p.ends_with("summary.json")).unwrap().1)
            .contains("\"seed\": 9")
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_config_output_reads_back_as_the_same_configuration() {
    let dir = scratch("config");
    let text = "[motor]\ntorque_constant = 0.5\nld = 0.006\n[controller]\nstrategy = \"id0\"\n\
                [scenario]\npreset = \"reversal\"\nduration = 0.2\nload_steps = [[0.0, 1.0, 0.001]]\n";
    let first = config_file(&dir, text);
    let o = sensorless(&["--config", &first, "config"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let printed = String::from_utf8(o.stdout).unwrap();
    for shown in [
        "magnet_flux = 0.06666666666666667",
        "current_d_kp = ",
        "r_current = ",
        "sampling_period = 0.0005",
        "# Work of",
    ] {
        assert!(printed.contains(shown), "`{shown}` not in\n{printed}");
    }
    let second = dir.join("printed.toml");
    std::fs::write(&second, &printed).unwrap();
    let o = sensorless(&["--config", second.to_str().unwrap(), "config"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(String::from_utf8(o.stdout).unwrap(), printed);
    // Both files run the same drive.
    let summary = |file: &str, out: &str| {
        let o = sensorless(&["--config", file, "run", "--out", dir.join(out).to_str().unwrap()]);
        let mut s = json(&o);
        s.as_object_mut().unwrap().remove("configuration");
        s
    };
    assert_eq!(summary(&first, "a"), summary(second.to_str().unwrap(), "b"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A preset on another motor means the same thing for it: speeds scaled to its maximum speed, loads to
/// its rated torque (the paper's 1000 rpm and 3.3 N m become 750 rpm and 1.3 N m on a 3000 rpm, 1.3 N m
/// motor); the printed configuration holds the scaled values, and reads back as the same run.
#[test]
fn presets_are_scaled_to_the_configured_motor() {
    let dir = scratch("scaled");
    let text = "[motor]
pole_pairs = 4
stator_resistance = 0.9
ld = 0.0032
lq = 0.0048
                max_phase_current = 10.0
rated_torque = 1.3
max_speed_rpm = 3000.0
                torque_constant = 0.35
inertia = 0.0006
friction = 0.0002
                [inverter]
dc_voltage = 150.0
pwm_frequency = 10000.0
[scenario]
preset = \"paper\"
";
    let file = config_file(&dir, text);
    let o = sensorless(&["--config", &file, "config"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let printed = String::from_utf8(o.stdout).unwrap();
    assert!(printed.contains("750.0]") && printed.contains("1.3"), "{printed}");
    let o = sensorless(&["--config", &file, "run", "--out", dir.join("run").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s = json(&o);
    let speed = s["speed_mean_rpm"].as_f64().unwrap();
    println!("the paper's scenario on a 400 W motor: {speed:.1} rpm, faults {}", s["faults"]);
    assert!((speed - 750.0).abs() < 5.0, "{speed} rpm");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn detect_sweeps_and_reports() {
    let dir = scratch("detect");
    let out = dir.join("out");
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
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s = json(&o);
    assert_eq!(s["failed"], 0);
    assert_eq!(s["sweep"]["models"][0], "saturating");
    let groups = s["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 2);
    for g in groups {
        assert!(g["max_error_mod180_deg"].as_f64().unwrap() < 15.0, "{g}");
        assert_eq!(g["wrong_polarity"], 0);
    }
    let csv = std::fs::read_to_string(out.join("detection.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4 * 2, "{csv}");
    assert!(csv.starts_with("theta_deg,noise_ma,model,trial,"));
    assert!(csv.contains(",as-estimated,") || csv.contains(",flipped,"), "{csv}");
    assert!(out.join("detection_error.svg").is_file() && out.join("detection_error.png").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_help_describes_every_scenario() {
    let o = sensorless(&["run", "--help"]);
    assert!(o.status.success());
    let help = String::from_utf8(o.stdout).unwrap();
    // One line per preset: its name, a colon and its description.
    for (name, words) in [
        ("paper", "rated load step"),
        ("fig6", "90° off"),
        ("trip-restart", "glitch"),
        ("dc-sag", "Ts = 100 µs"),
    ] {
        let line = help.lines().find(|l| l.trim_start().starts_with(&format!("- {name}:")));
        assert!(line.is_some_and(|l| l.contains(words)), "{name}: `{words}` not in\n{help}");
    }
    let described = help.lines().filter(|l| l.trim_start().starts_with("- ") && l.contains(": ")).count();
    assert_eq!(described, 17, "{help}");
}

#[test]
fn tables_prints_twelve_sectors() {
    let o = sensorless(&["tables"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(text.lines().filter(|l| l.starts_with("| ") && l.contains(" or ")).count(), 12, "{text}");
}

#[test]
fn the_shipped_motor_file_is_a_configuration() {
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/motor-chbeb2009.toml");
    let o = sensorless(&["--config", data, "config"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8(o.stdout).unwrap().contains("stator_resistance = 1.4"));
}
