//! The 5-state EKF with the load torque as a state (`sensorless_drive::load`, `SimConfig::load_torque`)
//! against the 4-state one, on the same drive, plant and noise (switching inverter, saturating plant,
//! 20 mA rms, 12-bit ADC), the EKF at every speed:
//! the angle and speed errors over a rated load step at 1000 rpm, speed steps to 4000 rpm under load,
//! and a reversal through zero, over 20 seeds of the sensor noise each. Run with `-- --nocapture` for
//! the figures.

mod common;

use common::parallel_map;
use foc_controller::FocController;
use pmsm_model::params::{MotorParams, MotorSpec};
use sensorless_drive::load::{LoadSettings, LoadTorqueModel};
use sensorless_drive::{Drive, EkfEstimator, PhaseKind};
use sensorless_sim::sweep::Statistics;
use sensorless_sim::{Mismatch, Record, Scenario, SimConfig, Summary, Trace, run, run_drive};

/// `sc` on the drive of `cfg` with the 5-state EKF, its model told the inertia times `inertia`.
fn with_load_state(cfg: &SimConfig, sc: &Scenario, inertia: f64) -> Trace {
    let settings = cfg.drive_settings(&sc.mismatch).unwrap();
    let spec = settings.motor.spec();
    let told = MotorParams::new(MotorSpec { inertia: inertia * spec.inertia, ..spec }).unwrap();
    let model = LoadTorqueModel::new(&told, &settings.ekf, LoadSettings::for_rated_torque(3.3)).unwrap();
    let estimator = EkfEstimator::new(model, settings.ekf).unwrap();
    let foc = FocController::new(settings.foc).unwrap();
    run_drive(cfg, sc, Drive::with_parts(settings, estimator, foc).unwrap()).unwrap()
}

/// Worst |angle error| (° electrical) and rms speed-estimate error (rpm) in the closed loop from `t0`.
fn transient(records: &[Record], t0: f64) -> (f64, f64) {
    let run: Vec<&Record> = records.iter().filter(|r| r.t >= t0 && r.phase == PhaseKind::Run).collect();
    let worst = run.iter().map(|r| r.angle_error.abs().to_degrees()).fold(0.0, f64::max);
    let ms = run.iter().map(|r| (r.speed_hat_rpm - r.speed_rpm).powi(2)).sum::<f64>() / run.len() as f64;
    (worst, ms.sqrt())
}

fn bound(s: &Summary) -> f64 {
    s.angle_error_mean_deg.map_or(f64::NAN, |m| m.abs() + 2.0 * s.angle_error_std_deg.unwrap())
}

/// Seeds of the sensor noise per case and estimator.
const SEEDS: u64 = 20;

/// One run's figures: the worst |angle error| and the rms speed-estimate error after the event (°, rpm),
/// the steady `|mean| + 2σ` (°) and the faults.
type Figures = (f64, f64, f64, usize);

fn figures(t: &Trace, t0: f64) -> Figures {
    let (worst, speed) = transient(&t.records, t0);
    (worst, speed, bound(&t.summary), t.summary.faults.len())
}

/// `mean / worst / p95` of one figure over the seeds.
fn stats(runs: &[Figures], f: fn(&Figures) -> f64) -> Statistics {
    Statistics::of(&runs.iter().map(f).collect::<Vec<_>>()).unwrap()
}

#[test]
fn the_load_state_follows_load_steps_and_speed_steps() {
    let cfg = SimConfig::ekf_alone();
    let cases: Vec<(&str, Scenario, f64)> = vec![
        ("rated load step at 1000 rpm", Scenario::load_step(), 0.3),
        ("1000 → 4000 rpm, then rated load", Scenario::steps(), 0.3),
        ("reversal ±1000 rpm under viscous load", Scenario::reversal(), 0.3),
        ("0 → 1000 rpm ramp under viscous load", Scenario::mismatch(Mismatch::NONE), 0.05),
    ];
    let five = SimConfig { load_torque: Some(LoadSettings::for_rated_torque(3.3)), ..cfg.clone() };
    let items: Vec<(usize, bool, u64)> = (0..cases.len())
        .flat_map(|k| {
            [false, true].into_iter().flat_map(move |load| (1..=SEEDS).map(move |seed| (k, load, seed)))
        })
        .collect();
    let results = parallel_map(&items, |&(k, load, seed)| {
        let base = if load { &five } else { &cfg };
        figures(&run(&SimConfig { seed, ..base.clone() }, &cases[k].1).unwrap(), cases[k].2)
    });
    let of = |k: usize, load: bool| -> Vec<Figures> {
        items.iter().zip(&results).filter(|((c, l, _), _)| (*c, *l) == (k, load)).map(|(_, r)| *r).collect()
    };
    for (k, (name, _, _)) in cases.iter().enumerate() {
        let (four, five) = (of(k, false), of(k, true));
        for (label, runs) in [("4-state", &four), ("5-state", &five)] {
            let (w, sp, st) = (stats(runs, |r| r.0), stats(runs, |r| r.1), stats(runs, |r| r.2));
            println!(
                "{name}, {label} over {SEEDS} seeds (mean / worst / p95): worst {:.2}° / {:.2}° / {:.2}°, \
                 speed error {:.2} / {:.2} / {:.2} rpm rms, steady {:.3}° / {:.3}° / {:.3}°",
                w.mean, w.worst, w.p95, sp.mean, sp.worst, sp.p95, st.mean, st.worst, st.p95
            );
        }
        assert!(four.iter().chain(&five).all(|r| r.3 == 0), "{name}: faults");
        // With the right parameters the steady accuracy is no worse (within the seeds' scatter).
        assert!(stats(&five, |r| r.2).mean < stats(&four, |r| r.2).mean + 0.05, "{name}");
        assert!(stats(&five, |r| r.0).worst < 2.5, "{name}");
    }
    // Where the speed changes, the speed estimate follows it: the speed steps and the reversal.
    for k in [1, 2] {
        let (s4, s5) = (stats(&of(k, false), |r| r.1).mean, stats(&of(k, true), |r| r.1).mean);
        assert!(s5 < 0.5 * s4, "{}: {s5} against {s4} rpm", cases[k].0);
    }
}

/// The inertia told 30 % off: part of each acceleration reads as load, and the load state takes it
/// back; the speed steps still run without fault, the steady error unchanged (20 seeds each).
#[test]
fn a_wrong_inertia_costs_the_transients_only() {
    let cfg = SimConfig::ekf_alone();
    let sc = Scenario::steps();
    let factors = [0.7, 1.0, 1.3];
    let items: Vec<(usize, u64)> =
        (0..factors.len()).flat_map(|k| (1..=SEEDS).map(move |s| (k, s))).collect();
    let results = parallel_map(&items, |&(k, seed)| {
        figures(&with_load_state(&SimConfig { seed, ..cfg.clone() }, &sc, factors[k]), 0.3)
    });
    let of = |k: usize| -> Vec<Figures> {
        items.iter().zip(&results).filter(|((c, _), _)| *c == k).map(|(_, r)| *r).collect()
    };
    let right = stats(&of(1), |r| r.2);
    for (k, f) in factors.iter().enumerate() {
        let runs = of(k);
        let (w, sp, st) = (stats(&runs, |r| r.0), stats(&runs, |r| r.1), stats(&runs, |r| r.2));
        println!(
            "J ×{f} over {SEEDS} seeds (mean / worst / p95): worst {:.2}° / {:.2}° / {:.2}°, speed error \
             {:.2} / {:.2} / {:.2} rpm rms, steady {:.3}° / {:.3}° / {:.3}°",
            w.mean, w.worst, w.p95, sp.mean, sp.worst, sp.p95, st.mean, st.worst, st.p95
        );
        assert!(runs.iter().all(|r| r.3 == 0), "J ×{f}: faults");
        assert!(w.worst < 2.0, "J ×{f}: {}°", w.worst);
        assert!(st.mean < right.mean + 0.05, "J ×{f}");
    }
}
