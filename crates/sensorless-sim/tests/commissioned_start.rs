//! A start from the nameplate alone on every salient preset of `data/` (switching inverter, saturating
//! plant, 20 mA rms noise, 12-bit ADC, 1 µs dead time): the motor commissioned at rest at each of 36
//! rotor angles on 20 seeds of the noise each, then the paper scenario scaled to the motor
//! (`Scenario::paper().for_motor(..)`) run from the same angle with the drive told the identified
//! values, its loops, pulse test and dead-time compensation scaled from them
//! (`SimConfig::with_identified`), while the plant stays the true motor. The counter-case: the drive
//! told every parameter 30 % high. Run with `-- --nocapture` for the figures.

mod common;

use common::{angle_bound, parallel_map, salient_presets};
use pmsm_model::params::{MotorParams, MotorSpec};
use sensorless_drive::PhaseKind;
use sensorless_sim::commission::commission;
use sensorless_sim::sweep::Statistics;
use sensorless_sim::{Identified, Scenario, Summary, run};

const ANGLES: usize = 36;
/// Noise seeds per angle.
const SEEDS: usize = 20;

#[test]
fn every_salient_preset_starts_from_36_angles_after_commissioning() {
    for (name, cfg, torque, rpm) in salient_presets() {
        let scenario =
            Scenario::paper().for_motor(torque, rpm, cfg.foc.max_current).for_link(cfg.inverter.dc_voltage());
        let reference = scenario.speed_profile.last().unwrap().1;
        let angles: Vec<usize> = (0..ANGLES * SEEDS).collect();
        let results = parallel_map(&angles, |&n| {
            let angle = (2.0 + 10.0 * (n / SEEDS) as f64).to_radians();
            let mut cfg = cfg.clone();
            cfg.seed = 100 + n as u64;
            let c = commission(&cfg, rpm, angle).unwrap();
            let identified = c.identified().expect("commissioned");
            let drive = cfg.with_identified(identified, torque).unwrap();
            let s = run(&drive, &Scenario { initial_angle: angle, ..scenario.clone() }).unwrap().summary;
            (c.duration, s)
        });
        let mut failures = Vec::new();
        for (n, (_, s)) in angles.iter().zip(&results) {
            let err = (s.final_speed_rpm / reference - 1.0).abs();
            if !(s.final_phase == PhaseKind::Run && s.faults.is_empty() && err < 0.02) {
                failures.push(format!(
                    "{}°, seed {}: {:?} {} faults {:.1} rpm",
                    2 + 10 * (n / SEEDS),
                    100 + n,
                    s.final_phase,
                    s.faults.len(),
                    s.final_speed_rpm
                ));
            }
        }
        assert!(failures.is_empty(), "{name}: {failures:?}");
        let of = |f: &dyn Fn(&(f64, Summary)) -> f64| {
            Statistics::of(&results.iter().map(f).collect::<Vec<_>>()).unwrap()
        };
        let stats = |f: &dyn Fn(&(f64, Summary)) -> f64| {
            let v = of(f);
            format!("{:.3} / {:.3} / {:.3}", v.mean, v.worst, v.p95)
        };
        println!(
            "{name}: {} starts after commissioning, no failure; final speed error {} % of {reference:.0} rpm; \
             steady |mean| + 2σ {}°; commissioning {} s (mean / worst / p95)",
            results.len(),
            stats(&|(_, s)| 100.0 * (s.final_speed_rpm / reference - 1.0)),
            stats(&|(_, s)| angle_bound(s)),
            stats(&|(duration, _)| *duration),
        );
        // Told the identified inductances as a 5 % nameplate, one start in twenty believed a pulse
        // test 2σ off: p95 0.74–1.09°, worst 1.7–2.0° (72 angles × 20 seeds).
        let bound = of(&|(_, s)| angle_bound(s));
        assert!(bound.p95 < 0.8 && bound.worst < 1.5, "{name}: steady |mean| + 2σ {bound:?}");

        // The counter-case: every parameter 30 % high, at four angles.
        let t = cfg.motor.spec();
        let bad = MotorParams::new(MotorSpec {
            rs: 1.3 * t.rs,
            ld: 1.3 * t.ld,
            lq: 1.3 * t.lq,
            psi_f: 1.3 * t.psi_f,
            inertia: 1.3 * t.inertia,
            friction: 1.3 * t.friction,
            ..t
        })
        .unwrap();
        let drive = cfg
            .clone()
            .with_identified(Identified { motor: bad, dead_time: 1.3e-6, inductance_sigma: 0.05 }, torque)
            .unwrap();
        let bad_runs = parallel_map(&[7.0, 97.0, 187.0, 277.0], |&a: &f64| {
            run(&drive, &Scenario { initial_angle: a.to_radians(), ..scenario.clone() }).unwrap().summary
        });
        for s in &bad_runs {
            println!(
                "  30 % off: {:?}, {} faults, {:.1} rpm",
                s.final_phase,
                s.faults.len(),
                s.final_speed_rpm
            );
        }
    }
}
