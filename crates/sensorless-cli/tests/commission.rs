//! `sensorless commission` on every salient preset of `data/` with 1 µs of dead time (20 mA rms noise,
//! 12-bit ADC: the default sensor): the identified values against the plant's truth, the time and the
//! rotor's movement, the files it writes, and a start from nameplate values 30 % off with and without
//! the commissioned ones. The figures are printed
//! (`cargo test -p sensorless-cli --test commission -- --nocapture`).

use serde_json::Value;
use std::path::Path;

mod common;

use common::{scratch, sensorless};

fn preset(name: &str) -> String {
    std::fs::read_to_string(format!("{}/../../data/{name}.toml", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// `text` with `extra` keys added to its `[section]` (a section of the presets that exists).
fn with(text: &str, section: &str, extra: &str) -> String {
    text.replacen(&format!("[{section}]\n"), &format!("[{section}]\n{extra}\n"), 1)
}

/// Runs the paper scenario from `file` with the EKF's Rs, ψf, Ld, Lq scaled by `mismatch` at `angle`°.
fn start(dir: &Path, file: &str, mismatch: [f64; 4], angle: f64) -> Value {
    let text = std::fs::read_to_string(file).unwrap()
        + &format!(
            "\n[scenario]\ninitial_angle_deg = {angle}\nduration = 0.5\n[scenario.ekf_mismatch]\nrs = {}\npsi_f = {}\nld = {}\nlq = {}\n",
            mismatch[0], mismatch[1], mismatch[2], mismatch[3]
        );
    let f = dir.join(format!("start-{angle}-{}.toml", mismatch[0]));
    std::fs::write(&f, text).unwrap();
    let out = dir.join("run");
    let o = sensorless(&["--config", f.to_str().unwrap(), "run", "--out", out.to_str().unwrap()]);
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stderr)))
}

#[test]
fn every_salient_preset_is_commissioned_and_starts_from_bad_nameplate_values() {
    let mut misses = Vec::new();
    let mut check = |ok: bool, what: String| {
        if !ok {
            misses.push(what);
        }
    };
    for name in ["motor-chbeb2009", "motor-ipm-2200w", "motor-48v-lowl"] {
        let dir = scratch(&format!("commission-{name}"));
        let file = dir.join("motor.toml");
        std::fs::write(&file, with(&preset(name), "inverter", "dead_time = 1e-6")).unwrap();
        let out = dir.join("out");
        let o =
            sensorless(&["--config", file.to_str().unwrap(), "commission", "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(0), "{name}: {}", String::from_utf8_lossy(&o.stderr));
        let s: Value = serde_json::from_slice(&o.stdout).unwrap();
        let on_disk: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("commission.json")).unwrap()).unwrap();
        assert_eq!(on_disk, s);
        assert!(std::fs::metadata(out.join("figure.png")).unwrap().len() > 1000);
        let err = |key: &str| number(&s[key]["error_pct"]);
        let sig = |key: &str| 100.0 * number(&s[key]["sigma"]) / number(&s[key]["truth"]);
        let duration = number(&s["timing"]["duration_s"]);
        let moved = number(&s["timing"]["standstill_movement_mech_deg"]);
        println!(
            "{name}: Rs {:+.2} % (σ {:.2}), Ld {:+.2} % (σ {:.2}), Lq {:+.2} % (σ {:.2}), ψf {:+.2} % (σ {:.2}), \
             J {:+.2} % (σ {:.2}), B {:+.1} %, dead time {:+.1} %; {duration:.3} s, {moved:.3}° mech at standstill",
            err("stator_resistance"),
            sig("stator_resistance"),
            err("ld"),
            sig("ld"),
            err("lq"),
            sig("lq"),
            err("magnet_flux"),
            sig("magnet_flux"),
            err("inertia"),
            sig("inertia"),
            err("friction"),
            err("dead_time"),
        );
        // At this angle and seed; sensorless-sim's tests/identify.rs holds the same targets at 24 angles.
        check(err("stator_resistance").abs() < 1.0, format!("{name}: Rs"));
        check(err("ld").abs() < 3.0 && err("lq").abs() < 3.0, format!("{name}: Ld, Lq"));
        check(err("magnet_flux").abs() < 2.0, format!("{name}: psi_f"));
        check(err("inertia").abs() < 5.0, format!("{name}: J"));
        check(duration < 3.0, format!("{name}: {duration} s"));
        check(moved < 1.0, format!("{name}: {moved}°"));

        // identified.toml is a configuration `run` accepts.
        let identified = out.join("identified.toml");
        let o = sensorless(&["--config", identified.to_str().unwrap(), "config"]);
        assert_eq!(o.status.code(), Some(0), "{name}: {}", String::from_utf8_lossy(&o.stderr));

        // The drive told the nameplate 30 % off, and told the commissioned values, on the true plant.
        let ratio = |key: &str| 1.0 + err(key) / 100.0;
        let commissioned = [ratio("stator_resistance"), ratio("magnet_flux"), ratio("ld"), ratio("lq")];
        let mut worst_speed_error: f64 = 0.0;
        for angle in [7.0, 97.0, 187.0, 277.0] {
            let bad = start(&dir, file.to_str().unwrap(), [1.3; 4], angle);
            let good = start(&dir, file.to_str().unwrap(), commissioned, angle);
            let final_rpm = number(&good["final_speed_rpm"]);
            let reference = good["configuration"]["scenario"]["speed_profile"]
                .as_array()
                .and_then(|p| p.last())
                .map_or(f64::NAN, |e| number(&e[1]));
            println!(
                "  {angle}°: 30 % off → {} ({} faults, {:.1} rpm); commissioned → {} ({} faults, {final_rpm:.1} of {reference:.1} rpm)",
                bad["outcome"],
                bad["faults"].as_array().map_or(0, Vec::len),
                number(&bad["final_speed_rpm"]),
                good["outcome"],
                good["faults"].as_array().map_or(0, Vec::len),
            );
            assert_eq!(good["outcome"], "running", "{name} at {angle}°");
            assert_eq!(good["faults"].as_array().map(Vec::len), Some(0), "{name} at {angle}°");
            worst_speed_error = worst_speed_error.max((final_rpm / reference - 1.0).abs());
        }
        assert!(worst_speed_error < 0.02, "{name}: {worst_speed_error}");
        let _ = std::fs::remove_dir_all(&dir);
    }
    assert!(misses.is_empty(), "{misses:?}");
}

/// `run` with `controller.commission = true`: the 2.2 kW preset, its nameplate's Rs, ψf, Ld and Lq 30 %
/// high in the scenario, commissions first and runs the drive on the identified values (the plant stays
/// the preset's motor); the summary carries what was identified. Without the key the same run starts
/// on the inductances the pulse test measures, and faults on the told ones.
#[test]
fn run_commissions_first_when_asked() {
    let dir = scratch("commission-first");
    let text = with(&preset("motor-ipm-2200w"), "inverter", "dead_time = 1e-6")
        + "\n[scenario]\ninitial_angle_deg = 40.0\n\
           [scenario.ekf_mismatch]\nrs = 1.3\npsi_f = 1.3\nld = 1.3\nlq = 1.3\n";
    let summary = |extra: &str| {
        let f = dir.join("m.toml");
        std::fs::write(&f, with(&text, "inverter", "") + extra).unwrap();
        let out = dir.join("run");
        let o = sensorless(&["--config", f.to_str().unwrap(), "run", "--out", out.to_str().unwrap()]);
        let v: Value = serde_json::from_slice(&o.stdout)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stderr)));
        v
    };
    let first = summary("[controller]\ncommission = true\n");
    let id = &first["identification"];
    println!(
        "commissioned first: {}, Rs {:+.2} %, ψf {:+.2} %; run {} at {:.1} rpm, faults {}",
        id["outcome"],
        number(&id["stator_resistance"]["error_pct"]),
        number(&id["magnet_flux"]["error_pct"]),
        first["outcome"],
        number(&first["speed_mean_rpm"]),
        first["faults"].as_array().map_or(0, Vec::len)
    );
    assert_eq!(id["outcome"], "identified");
    assert!(number(&id["stator_resistance"]["error_pct"]).abs() < 3.0, "{id}");
    assert_eq!(first["faults"].as_array().map(Vec::len), Some(0), "{first}");
    assert!((number(&first["speed_mean_rpm"]) - 750.0).abs() < 0.02 * 750.0, "{first}");
    // Without commissioning the pulse test still measures Ld and Lq, and the adaptive estimator learns
    // Rs and ψf: the same run starts and holds its speed. With the told inductances kept, it faults.
    let plain = summary("");
    assert!(plain.get("identification").is_none());
    assert_eq!(plain["faults"].as_array().map(Vec::len), Some(0), "{plain}");
    assert!((number(&plain["speed_mean_rpm"]) - 750.0).abs() < 0.02 * 750.0, "{plain}");
    let told = summary("[pulse_test]\ninductances = false\n");
    assert!(!told["faults"].as_array().unwrap().is_empty(), "30 % off runs without fault: {told}");
}

/// `sensorless commission` on the surface-PM preset (`Ld ≈ Lq`): the pulse test finds no saliency,
/// the rotor is aligned and the report says so; the values are identified within the same targets as
/// a salient motor's, and `run` on the identified configuration starts the motor (by alignment).
#[test]
fn the_surface_magnet_preset_is_commissioned_by_alignment() {
    let dir = scratch("commission-motor-spm");
    let file = dir.join("motor.toml");
    std::fs::write(&file, with(&preset("motor-spm"), "inverter", "dead_time = 1e-6")).unwrap();
    let out = dir.join("out");
    let o = sensorless(&["--config", file.to_str().unwrap(), "commission", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let s: Value = serde_json::from_slice(&o.stdout).unwrap();
    let err = |key: &str| number(&s[key]["error_pct"]);
    println!(
        "motor-spm: {}, saliency {:.3}, Rs {:+.2} %, Ld {:+.2} %, Lq {:+.2} %, ψf {:+.2} %, J {:+.2} %; {:.3} s",
        s["detection"]["method"],
        number(&s["detection"]["saliency_ratio"]),
        err("stator_resistance"),
        err("ld"),
        err("lq"),
        err("magnet_flux"),
        err("inertia"),
        number(&s["timing"]["duration_s"]),
    );
    assert_eq!(s["outcome"], "identified");
    assert_eq!(s["detection"]["method"], "alignment (no saliency)");
    assert_eq!(s["detection"]["settled"], true);
    assert!(err("stator_resistance").abs() < 1.0, "{s}");
    assert!(err("ld").abs() < 3.0 && err("lq").abs() < 3.0, "{s}");
    assert!(err("magnet_flux").abs() < 2.0 && err("inertia").abs() < 5.0, "{s}");
    assert!(number(&s["timing"]["duration_s"]) < 3.0);

    let identified = out.join("identified.toml");
    let run = dir.join("run");
    let o = sensorless(&["--config", identified.to_str().unwrap(), "run", "--out", run.to_str().unwrap()]);
    let v: Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stderr)));
    println!("  run on identified.toml: {}, {:.1} rpm", v["outcome"], number(&v["final_speed_rpm"]));
    assert_eq!(v["outcome"], "running", "{v}");
    assert_eq!(v["faults"].as_array().map(Vec::len), Some(0), "{v}");
    let _ = std::fs::remove_dir_all(&dir);
}
