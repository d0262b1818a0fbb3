//! The commissioning sequence on every salient preset of `data/` (switching inverter, saturating plant,
//! 20 mA rms noise, 12-bit ADC, 1 µs dead time): accuracy of each identified value against the plant's
//! truth, motor time and rotor movement during the standstill tests. Run with `-- --nocapture` for the
//! figures.

mod common;

use common::{parallel_map, salient_presets, surface_preset};
use sensorless_sim::SimConfig;
use sensorless_sim::commission::{CommissionRun, commission};

fn show(name: &str, run: &CommissionRun) {
    let Some(r) = &run.report else {
        println!("{name}: failed {:?}", run.failure);
        return;
    };
    let t = &run.truth;
    let e = |x: f64, truth: f64| 100.0 * (x / truth - 1.0);
    println!(
        "{name}: Rs {:+.2} % (±{:.2}), Ld {:+.2} % (±{:.2}), Lq {:+.2} % (±{:.2}), ψf {:+.2} % (±{:.2}), J {:+.2} % \
         (±{:.2}), B {:.3e} ({:.3e} true, ±{:.1e}), dead time {:.3} µs ({:.3} true), {:.3} s, {:.3}° mech at \
         standstill; stages {:?}",
        e(r.staircase.rs, t.rs()),
        100.0 * r.staircase.rs_sigma / t.rs(),
        e(r.ld.0, t.ld()),
        100.0 * r.ld.1 / t.ld(),
        e(r.lq.0, t.lq()),
        100.0 * r.lq.1 / t.lq(),
        e(r.flux.psi_f, t.psi_f()),
        100.0 * r.flux.psi_f_sigma / t.psi_f(),
        e(r.mechanics.inertia, t.inertia()),
        100.0 * r.mechanics.inertia_sigma / t.inertia(),
        r.mechanics.friction,
        t.friction(),
        r.mechanics.friction_sigma,
        1e6 * r.dead_time.0,
        1e6 * run.dead_time,
        run.duration,
        run.standstill_movement_mech_deg,
        run.stage_times.iter().map(|(s, t)| format!("{} {:.3}", s.name(), t)).collect::<Vec<_>>(),
    );
}

#[test]
fn the_built_in_motor_is_identified_from_its_nameplate() {
    // Four rotor angles, each with its own noise seed, off the switch vectors' axes.
    let angles: Vec<(u64, f64)> = (0..4).map(|k| (k + 1, 0.7 + 1.6 * k as f64)).collect();
    let runs = parallel_map(&angles, |&(seed, angle)| {
        let mut cfg = SimConfig::chbeb2009().with_dead_time(1e-6).unwrap();
        cfg.seed = seed;
        commission(&cfg, 4000.0, angle).unwrap()
    });
    for (&(_, angle), run) in angles.iter().zip(&runs) {
        show(&format!("chbeb2009 at {:.0}°", angle.to_degrees()), run);
        let r = run.report.as_ref().expect("commissioned");
        let t = &run.truth;
        let err = |x: f64, truth: f64| (x / truth - 1.0).abs();
        assert!(err(r.staircase.rs, t.rs()) < 0.01, "Rs");
        assert!(err(r.ld.0, t.ld()) < 0.03 && err(r.lq.0, t.lq()) < 0.03, "Ld, Lq");
        assert!(err(r.flux.psi_f, t.psi_f()) < 0.02, "psi_f");
        assert!(err(r.mechanics.inertia, t.inertia()) < 0.05, "J");
        assert!(err(r.dead_time.0, run.dead_time) < 0.2, "dead time");
        assert!(run.duration < 3.0, "{} s", run.duration);
        assert!(run.standstill_movement_mech_deg < 1.0, "{}°", run.standstill_movement_mech_deg);
    }
}

/// The surface-magnet preset (`Ld ≈ Lq`) from 8 rotor angles, each with its own noise seed: the
/// pulse test finds no saliency, so the rotor is aligned (by design it turns, up to 180° electrical),
/// and the rest of the sequence runs from the aligned angle. The accuracy and time targets hold; the
/// standstill movement is the alignment's.
#[test]
fn a_surface_magnet_rotor_is_aligned_then_identified() {
    let (name, cfg, _, rpm) = surface_preset();
    let angles: Vec<u64> = (0..8).collect();
    let runs = parallel_map(&angles, |&k| {
        let mut cfg = cfg.clone();
        cfg.seed = k + 1;
        commission(&cfg, rpm, (7.0 + 45.0 * k as f64).to_radians()).unwrap()
    });
    for run in &runs {
        let r = run.report.as_ref().unwrap_or_else(|| panic!("{:?}", run.failure));
        let a = r.alignment.expect("aligned, for want of saliency");
        assert!(a.settled, "{a:?}");
        assert!(r.detection.short.saliency_ratio() < 0.05);
    }
    show(&format!("{name} at 7°"), &runs[0]);
    let w = worst(&runs);
    println!(
        "{name}, worst over 8 angles: Rs {:.2} %, Ld {:.2} %, Lq {:.2} %, ψf {:.2} %, J {:.2} %, {:.1}° mech (the alignment's), {:.3} s",
        w[0], w[1], w[2], w[3], w[4], w[5], w[6]
    );
    for (k, (w, b)) in w.iter().zip([1.0, 3.0, 3.0, 2.0, 5.0]).enumerate() {
        assert!(w < &b, "{name}: figure {k}: {w} against {b}");
    }
    assert!(w[6] < 3.0, "{} s", w[6]);
}

/// Worst relative errors (%) of Rs, Ld, Lq, ψf and J, the worst standstill movement (° mechanical) and
/// the longest time (s) of `runs`.
fn worst(runs: &[CommissionRun]) -> [f64; 7] {
    let mut w = [0.0f64; 7];
    for run in runs {
        let r = run.report.as_ref().expect("commissioned");
        let t = &run.truth;
        let e = [
            r.staircase.rs / t.rs(),
            r.ld.0 / t.ld(),
            r.lq.0 / t.lq(),
            r.flux.psi_f / t.psi_f(),
            r.mechanics.inertia / t.inertia(),
        ];
        for (w, e) in w.iter_mut().zip(e) {
            *w = w.max(100.0 * (e - 1.0).abs());
        }
        w[5] = w[5].max(run.standstill_movement_mech_deg);
        w[6] = w[6].max(run.duration);
    }
    w
}

#[test]
fn every_salient_preset_is_identified_at_the_papers_angle() {
    let presets = salient_presets();
    let runs = parallel_map(&presets, |(_, cfg, _, rpm)| commission(cfg, *rpm, 40f64.to_radians()).unwrap());
    for ((name, ..), run) in presets.iter().zip(&runs) {
        show(&format!("{name} at 40°"), run);
        let [rs, ld, lq, psi_f, j, moved, time] = worst(std::slice::from_ref(run));
        assert!(rs < 1.0, "{name}: Rs {rs} %");
        assert!(ld < 3.0 && lq < 3.0, "{name}: Ld {ld} %, Lq {lq} %");
        assert!(psi_f < 2.0, "{name}: psi_f {psi_f} %");
        assert!(j < 5.0, "{name}: J {j} %");
        assert!(time < 3.0, "{name}: {time} s");
        assert!(moved < 1.0, "{name}: {moved}°");
    }
}

/// Over 24 rotor angles, each with its own noise seed, every preset meets the accuracy, time and
/// movement the commissioning promises (`docs/commissioning.md` reports the worst figures).
#[test]
fn every_salient_preset_over_24_angles() {
    // Rs, Ld, Lq, ψf, J (%), standstill movement (° mechanical), time (s).
    let targets = [1.0, 3.0, 3.0, 2.0, 5.0, 1.0, 3.0];
    for (name, cfg, _, rpm) in salient_presets() {
        let angles: Vec<u64> = (0..24).collect();
        let runs = parallel_map(&angles, |&k| {
            let mut cfg = cfg.clone();
            cfg.seed = k + 1;
            commission(&cfg, rpm, (7.0 + 15.0 * k as f64).to_radians()).unwrap()
        });
        let w = worst(&runs);
        println!(
            "{name}, worst over 24 angles: Rs {:.2} %, Ld {:.2} %, Lq {:.2} %, ψf {:.2} %, J {:.2} %, {:.3}° mech, {:.3} s",
            w[0], w[1], w[2], w[3], w[4], w[5], w[6]
        );
        for (k, (w, b)) in w.iter().zip(targets).enumerate() {
            assert!(w < &b, "{name}: figure {k}: {w} against {b}");
        }
    }
}
