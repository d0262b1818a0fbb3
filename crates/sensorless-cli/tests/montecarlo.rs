//! `sensorless montecarlo` end to end: one JSON document on standard output whose statistics are those
//! of the CSV rows, the grid's cells in order, the same output for the same seeds whatever the threads,
//! exit code 2 when runs fault, and the work bounded before anything runs.

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Output;

mod common;

use common::{scratch, sensorless};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!("stdout is not one JSON document ({e}):\n{}", String::from_utf8_lossy(&o.stdout))
    })
}

/// A CSV file of the program (no quoting: none of its fields holds a comma) as rows of named fields.
fn csv(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    lines
        .map(|l| {
            let fields: Vec<&str> = l.split(',').collect();
            assert_eq!(fields.len(), header.len(), "{l}");
            header.iter().zip(fields).map(|(h, f)| (h.to_string(), f.to_string())).collect()
        })
        .collect()
}

const FIGURES: [&str; 15] = [
    "angle_error_mean_deg",
    "angle_error_std_deg",
    "mean_abs_plus_2sigma_deg",
    "worst_angle_error_deg",
    "speed_error_rms_rpm",
    "speed_offset_rpm",
    "speed_estimate_bias_rpm",
    "nis_mean",
    "detection_error_deg",
    "max_backward_mech_deg",
    "convergence_time_s",
    "worst_through_zero_deg",
    "rs_error_end_pct",
    "psi_f_error_end_pct",
    "load_jumps",
];

/// The estimator's factors every row and cell carries.
const FACTORS: [&str; 4] = ["rs", "psi_f", "ld", "lq"];

/// Count, mean, largest |value| and 95th percentile of |value| (nearest rank) of `values`.
fn stats(values: &[f64]) -> (usize, Option<f64>, Option<f64>, Option<f64>) {
    if values.is_empty() {
        return (0, None, None, None);
    }
    let n = values.len();
    let mean = values.iter().sum::<f64>() / n as f64;
    let mut abs: Vec<f64> = values.iter().map(|v| v.abs()).collect();
    abs.sort_by(f64::total_cmp);
    let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n);
    (n, Some(mean), Some(abs[n - 1]), Some(abs[rank - 1]))
}

fn close(a: Option<f64>, b: Option<f64>, what: &str) {
    match (a, b) {
        (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-12 * (1.0 + a.abs()), "{what}: {a} != {b}"),
        (None, None) => {}
        _ => panic!("{what}: {a:?} != {b:?}"),
    }
}

/// Every cell of the summary (and its row of `cells.csv`) holds the statistics of its rows of
/// `runs.csv`; returns the number of cells.
fn check_statistics(out: &Path, s: &Value) -> usize {
    let runs = csv(&out.join("runs.csv"));
    let table = csv(&out.join("cells.csv"));
    let cells = s["cells"].as_array().unwrap();
    assert_eq!(table.len(), cells.len());
    assert_eq!(runs.len() as u64, s["runs"].as_u64().unwrap());
    for (k, (cell, row)) in cells.iter().zip(&table).enumerate() {
        let mine: Vec<_> = runs.iter().filter(|r| r["cell"] == k.to_string()).collect();
        assert_eq!(cell["cell"], k);
        assert_eq!(cell["runs"].as_u64().unwrap() as usize, mine.len());
        assert_eq!(row["runs"], mine.len().to_string());
        for r in &mine {
            for f in FACTORS {
                assert_eq!(r[f].parse::<f64>().unwrap(), cell[f].as_f64().unwrap(), "{f}");
                assert_eq!(row[f], r[f], "{f}");
            }
        }
        let count = |f: &dyn Fn(&BTreeMap<String, String>) -> bool| mine.iter().filter(|r| f(r)).count();
        let faulted = count(&|r| r["faults"] != "0");
        let not_started = count(&|r| r["started"] == "false");
        let not_running = count(&|r| r["outcome"] != "running");
        assert_eq!(cell["faulted"], faulted);
        assert_eq!(cell["not_started"], not_started);
        assert_eq!(cell["not_running"], not_running);
        assert_eq!(row["faulted"], faulted.to_string());
        for f in FIGURES {
            let values: Vec<f64> =
                mine.iter().filter(|r| !r[f].is_empty()).map(|r| r[f].parse().unwrap()).collect();
            let (n, mean, worst, p95) = stats(&values);
            let j = &cell[f];
            assert_eq!(j["count"].as_u64().unwrap() as usize, n, "{f}");
            close(j["mean"].as_f64(), mean, f);
            close(j["worst"].as_f64(), worst, f);
            close(j["p95"].as_f64(), p95, f);
            let table = |stat: &str| row[&format!("{f}_{stat}")].parse::<f64>().ok();
            close(table("mean"), mean, f);
            close(table("worst"), worst, f);
            close(table("p95"), p95, f);
        }
    }
    cells.len()
}

#[test]
fn seeds_give_one_json_document_whose_statistics_are_the_csv_rows() {
    let dir = scratch("montecarlo-seeds");
    let out = dir.join("out");
    let o =
        sensorless(&["montecarlo", "--scenario", "paper", "--seeds", "3", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s = json(&o);
    assert_eq!(s["program"], "sensorless-cli");
    assert_eq!(s["scenario"], "paper");
    assert_eq!(s["seeds"]["first"], 1);
    assert_eq!(s["seeds"]["count"], 3);
    assert!(s["grid"].is_null());
    assert_eq!(
        (s["runs"].as_u64(), s["faulted"].as_u64(), s["not_started"].as_u64()),
        (Some(3), Some(0), Some(0))
    );
    assert_eq!(s["configuration"]["scenario"]["preset"], "paper");
    assert_eq!(s["work"]["records"], 3);
    assert_eq!(check_statistics(&out, &s), 1);
    let runs = csv(&out.join("runs.csv"));
    let seeds: Vec<&str> = runs.iter().map(|r| r["seed"].as_str()).collect();
    assert_eq!(seeds, ["1", "2", "3"]);
    // The paper's drive holds its angle: well within a degree at steady state, every seed.
    let steady = &s["cells"][0]["mean_abs_plus_2sigma_deg"];
    assert_eq!(steady["count"], 3);
    assert!(steady["worst"].as_f64().unwrap() < 1.0, "{steady}");
    // The figures besides the angle: every seed's pulse test within 5° (the detector's sweep), the
    // speed held within a few rpm of the reference, no backward turn beyond the pulses' jitter.
    let cell = &s["cells"][0];
    for (figure, bound) in
        [("detection_error_deg", 5.0), ("speed_offset_rpm", 3.0), ("max_backward_mech_deg", 1.0)]
    {
        assert_eq!(cell[figure]["count"], 3, "{figure}");
        assert!(cell[figure]["worst"].as_f64().unwrap() < bound, "{figure}: {}", cell[figure]);
    }
    // The default estimator learns Rs and ψf: told the motor's, it ends within 2 % and 0.1 % of them
    // (0.5–0.9 % and under 0.002 % measured); the paper's run never comes back below 100 rpm.
    for (figure, bound) in [("rs_error_end_pct", 2.0), ("psi_f_error_end_pct", 0.1)] {
        assert_eq!(cell[figure]["count"], 3, "{figure}");
        assert!(cell[figure]["worst"].as_f64().unwrap() < bound, "{figure}: {}", cell[figure]);
    }
    assert_eq!(cell["worst_through_zero_deg"]["count"], 0);
    let png = std::fs::read(out.join("montecarlo.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"));
    assert!(std::fs::read_to_string(out.join("montecarlo.svg")).unwrap().contains("<svg"));
    assert_eq!(std::fs::read(out.join("montecarlo_summary.json")).unwrap(), o.stdout.trim_ascii_end());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_grid_reports_every_cell_and_the_same_seeds_give_the_same_output() {
    let dir = scratch("montecarlo-grid");
    // On the 4-state EKF, which does not learn the resistance.
    let config = dir.join("four_state.toml");
    std::fs::write(&config, "[ekf]\nadaptive = false\n").unwrap();
    let run = |name: &str, threads: &str| {
        let out = dir.join(name);
        let o = sensorless(&[
            "--config",
            config.to_str().unwrap(),
            "montecarlo",
            "--seeds",
            "2",
            "--grid",
            "mismatch",
            "--rs",
            "1.0,1.5",
            "--psi-f",
            "1.0,1.05",
            "--threads",
            threads,
            "--out",
            out.to_str().unwrap(),
        ]);
        (out, o)
    };
    let (out, o) = run("a", "2");
    // An estimator's Rs 50 % high faults the 4-state drive: the outputs are written, the exit code says
    // so.
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let s = json(&o);
    assert_eq!(s["grid"]["kind"], "mismatch");
    assert_eq!(s["grid"]["rs"], serde_json::json!([1.0, 1.5]));
    assert_eq!(s["grid"]["psi_f"], serde_json::json!([1.0, 1.05]));
    assert_eq!(check_statistics(&out, &s), 4);
    let cells = s["cells"].as_array().unwrap();
    let at: Vec<(f64, f64)> =
        cells.iter().map(|c| (c["rs"].as_f64().unwrap(), c["psi_f"].as_f64().unwrap())).collect();
    assert_eq!(at, [(1.0, 1.0), (1.0, 1.05), (1.5, 1.0), (1.5, 1.05)]);
    assert_eq!(cells[0]["faulted"], 0);
    assert_eq!(cells[0]["rs_error_end_pct"]["count"], 0, "the 4-state EKF learns no Rs");
    assert_eq!(cells[0]["load_jumps"]["count"], 0, "nor tests for a jump of the load");
    assert!(cells[2]["faulted"].as_u64().unwrap() > 0, "{}", cells[2]);
    assert!(s["not_running"].as_u64().unwrap() > 0);
    assert!(stderr(&o).contains("do not end in closed-loop control"), "{}", stderr(&o));

    let (again, o2) = run("b", "1");
    assert_eq!(o2.status.code(), Some(2), "{}", stderr(&o2));
    assert_eq!(o.stdout, o2.stdout, "the same seeds give the same summary");
    for f in ["runs.csv", "cells.csv", "montecarlo.svg", "montecarlo.png", "montecarlo_summary.json"] {
        assert_eq!(std::fs::read(out.join(f)).unwrap(), std::fs::read(again.join(f)).unwrap(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_inductance_grid_scales_ld_and_lq_and_keeps_the_configured_rs_and_psi_f() {
    let dir = scratch("montecarlo-inductance");
    let out = dir.join("out");
    let config = dir.join("rs.toml");
    std::fs::write(&config, "[scenario.ekf_mismatch]\nrs = 1.1\n").unwrap();
    let o = sensorless(&[
        "--config",
        config.to_str().unwrap(),
        "montecarlo",
        "--seeds",
        "2",
        "--grid",
        "inductance",
        "--ld",
        "0.9,1.1",
        "--lq",
        "1.0,1.05",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(matches!(o.status.code(), Some(0 | 2)), "{}", stderr(&o));
    let s = json(&o);
    assert_eq!(s["grid"]["kind"], "inductance");
    assert_eq!(s["grid"]["ld"], serde_json::json!([0.9, 1.1]));
    assert_eq!(s["grid"]["lq"], serde_json::json!([1.0, 1.05]));
    assert!(s["grid"]["rs"].is_null(), "{}", s["grid"]);
    assert_eq!(check_statistics(&out, &s), 4);
    let at: Vec<[f64; 4]> =
        s["cells"].as_array().unwrap().iter().map(|c| FACTORS.map(|f| c[f].as_f64().unwrap())).collect();
    let rs = 1.1;
    assert_eq!(at, [[rs, 1.0, 0.9, 1.0], [rs, 1.0, 0.9, 1.05], [rs, 1.0, 1.1, 1.0], [rs, 1.0, 1.1, 1.05]]);
    // Lq is the parameter the angle is most sensitive to (0.5° per 1 % at rated load), but the pulse
    // test measures it before the start: a cell with it told 5 % high reads as its neighbour with it
    // right, for either Ld.
    let steady = |k: usize| s["cells"][k]["angle_error_mean_deg"]["mean"].as_f64().unwrap();
    assert!((steady(1) - steady(0)).abs() < 0.1 && (steady(3) - steady(2)).abs() < 0.1, "{}", s["cells"]);
    assert!(std::fs::read_to_string(out.join("montecarlo.svg")).unwrap().contains("true Lq"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_grids_and_too_much_work_are_refused_before_anything_runs() {
    let dir = scratch("montecarlo-refused");
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    let cases: [(&[&str], &str); 8] = [
        (&["--seeds", "10000", "--grid", "mismatch"], "limit"),
        (&["--grid", "mismatch", "--rs", "0"], "--rs = 0"),
        (&["--grid", "mismatch", "--psi-f", "1,1"], "given twice"),
        (&["--rs", "1.1"], "--grid"),
        (&["--seeds", "0"], "--seeds"),
        (&["--grid", "inductance", "--lq", "1.1,-1"], "--lq = -1"),
        (&["--grid", "mismatch", "--ld", "0.9"], "--ld: not an axis of --grid mismatch"),
        (&["--grid", "inductance", "--rs", "1.2"], "--rs: not an axis of --grid inductance"),
    ];
    for (args, message) in cases {
        let mut all = vec!["montecarlo", "--out", o];
        all.extend_from_slice(args);
        let r = sensorless(&all);
        assert_eq!(r.status.code(), Some(1), "{args:?}: {}", stderr(&r));
        assert!(r.stdout.is_empty(), "{args:?}");
        assert!(stderr(&r).contains(message), "{args:?}: {}", stderr(&r));
        assert!(!out.exists(), "{args:?}: nothing is written");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every study file of the repository's `data/montecarlo/` (the files the documentation's campaigns
/// run) is a configuration the program accepts, so that a renamed or narrowed key cannot leave one
/// behind.
#[test]
fn every_study_file_is_accepted() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/montecarlo");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() > 30, "{} files in {}", files.len(), dir.display());
    for f in &files {
        let o = sensorless(&["--config", f.to_str().unwrap(), "config"]);
        assert_eq!(o.status.code(), Some(0), "{}: {}", f.display(), stderr(&o));
    }
}

/// `controller.commission` commissions the motor before every seed's run: told `Rs` 30 % high, the
/// 4-state EKF does not start (the runs fault); commissioned, the estimator runs on the identified
/// values and every seed starts and holds. With `--grid` it is refused: commissioning replaces the told
/// values the grid makes wrong.
#[test]
fn commissioning_runs_before_every_seed() {
    let dir = scratch("montecarlo-commission");
    let told = "[scenario]\npreset = \"standstill\"\nekf_mismatch = { rs = 1.3 }\n[ekf]\nadaptive = false\n";
    let plain = dir.join("plain.toml");
    std::fs::write(&plain, told).unwrap();
    let commissioned = dir.join("commissioned.toml");
    std::fs::write(&commissioned, format!("{told}[controller]\ncommission = true\n")).unwrap();
    let run = |config: &Path, name: &str, options: &[&str]| {
        let out = dir.join(name);
        let mut args =
            vec!["--config", config.to_str().unwrap(), "montecarlo", "--out", out.to_str().unwrap()];
        args.extend_from_slice(options);
        (sensorless(&args), out)
    };
    let (r, _) = run(&plain, "plain", &["--seeds", "4"]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(json(&r)["not_running"].as_u64().unwrap() > 0);
    let (r, out) = run(&commissioned, "commissioned", &["--seeds", "4"]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let s = json(&r);
    assert_eq!(s["not_running"].as_u64(), Some(0), "{s}");
    let rows = csv(&out.join("runs.csv"));
    assert_eq!(rows.len(), 4);
    for row in &rows {
        let bound: f64 = row["mean_abs_plus_2sigma_deg"].parse().unwrap();
        assert!(bound < 1.0, "seed {}: {bound}°", row["seed"]);
    }
    let (r, grid) = run(&commissioned, "grid", &["--grid", "mismatch"]);
    assert_eq!(r.status.code(), Some(1));
    assert!(stderr(&r).contains("controller.commission"), "{}", stderr(&r));
    assert!(!grid.exists());
    let _ = std::fs::remove_dir_all(&dir);
}
