//! The inductances each pulse test measures, handed to the estimator (`sensorless_drive::inductance`):
//! the default drive told `Ld` and `Lq` 10 % wrong, on the paper scenario over 20 seeds, against the
//! same drive keeping the told ones; and the measured inductances' spread against the noise model the
//! blend weighs them by. Switching inverter, saturating plant, 20 mA noise, 12-bit ADC. Run with
//! `-- --nocapture` for the figures `docs/results.md` reports.

mod common;

use common::{accuracy, threads};
use sensorless_drive::InductanceUpdate;
use sensorless_drive::inductance::SHORT_SETS;
use sensorless_sim::sweep::{Statistics, parallel_map_on};
use sensorless_sim::{Mismatch, Scenario, SimConfig, Trace, run};

const SEEDS: u64 = 20;

/// The paper scenario on `cfg` with the estimator told `Ld ×ld`, `Lq ×lq`, sensor seed `seed`.
fn paper(cfg: &SimConfig, ld: f64, lq: f64, seed: u64) -> Trace {
    let mut sc = Scenario::preset("paper").unwrap();
    sc.mismatch = Mismatch { ld, lq, ..Mismatch::NONE };
    run(&SimConfig { seed, ..cfg.clone() }, &sc).unwrap()
}

#[test]
fn inductances_ten_percent_off_are_measured_and_the_angle_stays_within_one_degree() {
    const CELLS: [(f64, f64); 5] = [(1.0, 1.0), (0.9, 0.9), (0.9, 1.1), (1.1, 0.9), (1.1, 1.1)];
    let measuring = SimConfig::chbeb2009();
    let kept = SimConfig { pulse_inductances: None, ..measuring.clone() };
    let mut items = Vec::new();
    for (ld, lq) in CELLS {
        for measured in [true, false] {
            items.extend((1..=SEEDS).map(|seed| (ld, lq, measured, seed)));
        }
    }
    let results = parallel_map_on(threads(), &items, |&(ld, lq, measured, seed)| {
        let t = paper(if measured { &measuring } else { &kept }, ld, lq, seed);
        let believed = t.summary.detections.last().map(|d| d.inductance_errors_pct);
        (accuracy(&t), t.summary.faults.len(), believed)
    });
    for (ld, lq) in CELLS {
        for measured in [true, false] {
            let rows: Vec<_> = items
                .iter()
                .zip(&results)
                .filter(|((a, b, m, _), _)| (*a, *b, *m) == (ld, lq, measured))
                .map(|(_, r)| *r)
                .collect();
            let faults: usize = rows.iter().map(|r| r.1).sum();
            let finite: Vec<f64> = rows.iter().map(|r| r.0).filter(|a| a.is_finite()).collect();
            let acc = Statistics::of(&finite);
            println!(
                "Ld ×{ld}, Lq ×{lq}, {}: |mean| + 2σ mean {:.2}°, worst {:.2}°, p95 {:.2}° ({} of {SEEDS} \
                 without a fault), {faults} faults",
                if measured { "measured" } else { "told    " },
                acc.map_or(f64::NAN, |s| s.mean),
                acc.map_or(f64::NAN, |s| s.worst),
                acc.map_or(f64::NAN, |s| s.p95),
                finite.len(),
            );
            if measured {
                assert_eq!(faults, 0, "Ld ×{ld}, Lq ×{lq}");
                let acc = acc.unwrap();
                assert!(acc.p95 <= 1.0 && acc.worst <= 1.2, "Ld ×{ld}, Lq ×{lq}: {acc:?}");
                for (_, _, believed) in &rows {
                    // Four standard deviations of the measured Lq (0.5 %): the told error is gone.
                    let (d, q) = believed.unwrap();
                    assert!(
                        d.abs() < 2.0 && q.abs() < 2.0,
                        "Ld ×{ld}, Lq ×{lq}: believed off by {d:.2} %, {q:.2} %"
                    );
                }
            } else if lq != 1.0 {
                // The same drive on the told inductances: the 2° the issue allows does not hold.
                assert!(acc.is_none_or(|s| s.p95 > 2.0) || faults > 0, "Ld ×{ld}, Lq ×{lq}: {acc:?}");
            }
        }
    }
}

#[test]
fn the_measured_inductances_spread_as_the_sensor_noise_predicts() {
    // Every measurement believed, the told values right: what the drive believes is what it measured.
    let mut cfg = SimConfig::chbeb2009();
    cfg.pulse_inductances = cfg.pulse_inductances.map(|u| InductanceUpdate { agreement: 0.0, ..u });
    let seeds: Vec<u64> = (1..=40).collect();
    let believed = parallel_map_on(threads(), &seeds, |&seed| {
        let mut sc = Scenario::preset("paper").unwrap();
        sc.duration = 0.05;
        let t = run(&SimConfig { seed, ..cfg.clone() }, &sc).unwrap();
        t.summary.detections[0].inductance_errors_pct
    });
    let ld = Statistics::of(&believed.iter().map(|b| b.0).collect::<Vec<_>>()).unwrap();
    let lq = Statistics::of(&believed.iter().map(|b| b.1).collect::<Vec<_>>()).unwrap();
    // The noise model of `relative_sigma` in closed form: each axis peak `(2/3)·Vdc·t/L` read
    // `2·SHORT_SETS` times with the sensor's noise.
    let (m, vdc) = (&cfg.motor, cfg.inverter.dc_voltage());
    let sigma = cfg.sensor.noise_rms / f64::from(2 * SHORT_SETS).sqrt();
    let peak = |l: f64| 2.0 / 3.0 * vdc * cfg.detector.short_pulse / l;
    let (sd, sq) = (sigma / peak(m.ld()), sigma / peak(m.lq()));
    println!(
        "40 seeds: Ld {:+.2} % ± {:.2} % (model {:.2} %), Lq {:+.2} % ± {:.2} % (model {:.2} %)",
        ld.mean,
        ld.std,
        100.0 * sd,
        lq.mean,
        lq.std,
        100.0 * sq
    );
    for (s, model) in [(ld, sd), (lq, sq)] {
        assert!(s.std > 0.6 * 100.0 * model && s.std < 1.5 * 100.0 * model, "{s:?} against {model}");
        // No bias beyond the mean's own noise (σ/√40) and the ADC's rounding.
        assert!(s.mean.abs() < 3.0 * s.std / 40f64.sqrt() + 0.2, "{s:?}");
    }
}
