//! Seeded Monte Carlo with a 12-bit ±20 A current sensor: accuracy, polarity calls and identification
//! under noise. The noise-free motor response at each angle is simulated once and replayed through the
//! sensor (see `common::Recording`), so each trial costs only the sensor and the detector.

mod common;

use common::{Model, Recording, err_deg, err_mod_pi_deg, par_map};
use pmsm_model::params::MotorParams;
use pulse_position::{Detector, DetectorConfig, PolarityRule};

const TRIALS: usize = 100;
const SHORT: f64 = 30e-6;
const LONG: f64 = 300e-6;

fn recordings(model: Model) -> Vec<Recording> {
    par_map(360, |deg| Recording::of(model, (deg as f64).to_radians(), &[SHORT, LONG]))
}

fn seed(deg: usize, trial: usize, salt: u64) -> u64 {
    salt ^ ((deg as u64) << 32 | trial as u64)
}

/// 20 mA rms, one short-pulse set of six vectors: fewer than 1 % of (angle, trial) pairs off by > 15°.
#[test]
fn one_set_at_20_ma_meets_the_15_degree_claim() {
    let recs = recordings(Model::Saturating);
    let cfg = DetectorConfig { short_repeats: 1, long_repeats: 1, ..DetectorConfig::default() };
    let det = Detector::new(cfg).unwrap();
    let three =
        Detector::new(DetectorConfig { vectors: pulse_position::VectorSet::PhaseAxes, ..cfg }).unwrap();
    let stats = par_map(360, |deg| {
        let th = (deg as f64).to_radians();
        let (mut over, mut over3, mut sq, mut worst) = (0usize, 0usize, 0.0, 0.0f64);
        for t in 0..TRIALS {
            let r = det.detect(&mut recs[deg].replay(0.02, seed(deg, t, 1))).unwrap();
            let e = err_mod_pi_deg(r.angle_mod_pi, th);
            over += usize::from(e > 15.0);
            sq += e * e;
            worst = worst.max(e);
            let r3 = three.detect(&mut recs[deg].replay(0.02, seed(deg, t, 2))).unwrap();
            over3 += usize::from(err_mod_pi_deg(r3.angle_mod_pi, th) > 15.0);
        }
        (over, over3, sq, worst)
    });
    let n = (360 * TRIALS) as f64;
    let over: usize = stats.iter().map(|s| s.0).sum();
    let over3: usize = stats.iter().map(|s| s.1).sum();
    let rms = (stats.iter().map(|s| s.2).sum::<f64>() / n).sqrt();
    let worst = stats.iter().map(|s| s.3).fold(0.0, f64::max);
    println!(
        "20 mA, one set: six vectors rms {rms:.2}°, worst {worst:.1}°, > 15° in {over}/{n}; three vectors > 15° in {over3}/{n}"
    );
    assert!((over as f64) < 0.01 * n && (over3 as f64) < 0.01 * n);
    // Noise of 20 mA on ≈ 0.16 A of modulation: a few degrees rms, not tenths (the test sees the noise).
    assert!(rms > 1.0 && rms < 5.0, "rms {rms}");
}

/// 50 mA rms: the robust rule makes no wrong call in 360 angles × 100 trials; Table 2's failure rate is
/// measured on the same data.
#[test]
fn polarity_at_50_ma() {
    let recs = recordings(Model::Saturating);
    let robust = Detector::new(DetectorConfig::default()).unwrap();
    let table2 = Detector::new(DetectorConfig {
        polarity_rule: PolarityRule::PaperTable2,
        ambiguity_margin: 0.0,
        ..DetectorConfig::default()
    })
    .unwrap();
    let counts = par_map(360, |deg| {
        let th = (deg as f64).to_radians();
        let mut c = [0usize; 4]; // robust wrong, robust ambiguous, table 2 wrong, table 2 ambiguous
        for t in 0..TRIALS {
            for (k, det) in [(0, &robust), (2, &table2)] {
                let r = det.detect(&mut recs[deg].replay(0.05, seed(deg, t, 3 + k as u64))).unwrap();
                match r.angle() {
                    None => c[k + 1] += 1,
                    Some(a) => c[k] += usize::from(err_deg(a, th) > 90.0),
                }
            }
        }
        c
    });
    let sum = |k: usize| counts.iter().map(|c| c[k]).sum::<usize>();
    let n = 360 * TRIALS;
    let t2_angles = counts.iter().filter(|c| c[2] > TRIALS / 2).count();
    println!(
        "50 mA: opposite pairs wrong {}/{n}, ambiguous {}; Table 2 wrong {}/{n} ({:.1} %), angles mostly wrong {t2_angles}/360",
        sum(0),
        sum(1),
        sum(2),
        100.0 * sum(2) as f64 / n as f64
    );
    assert_eq!(sum(0), 0, "robust rule made wrong calls");
    assert_eq!(sum(1), 0, "robust rule ambiguous");
    // Table 2 is wrong within ≈ ±14.7° of three sector edges: ≈ 88 of 360 angles (see the `tables` tests).
    let rate = sum(2) as f64 / n as f64;
    assert!(rate > 0.18 && rate < 0.30, "Table 2 failure rate {rate}");
}

/// 20 mA with 8 short-pulse sets: Ld and Lq within 5 %.
#[test]
fn inductances_at_20_ma_with_8_repeats() {
    let p = MotorParams::<f64>::chbeb2009();
    let cfg = DetectorConfig { short_repeats: 8, long_repeats: 1, ..DetectorConfig::default() };
    let det = Detector::new(cfg).unwrap();
    let worst = par_map(36, |k| {
        let deg = 10 * k;
        let rec = Recording::of(Model::Saturating, (deg as f64).to_radians(), &[SHORT, LONG]);
        (0..20)
            .map(|t| {
                let r = det.detect(&mut rec.replay(0.02, seed(deg, t, 9))).unwrap();
                let l = r.inductances(common::VDC, p.rs()).unwrap();
                (l.ld / p.ld() - 1.0).abs().max((l.lq / p.lq() - 1.0).abs())
            })
            .fold(0.0, f64::max)
    })
    .into_iter()
    .fold(0.0, f64::max);
    println!("20 mA, 8 sets: worst Ld/Lq relative error {worst:.4}");
    assert!(worst < 0.05, "{worst}");
    assert!(worst > 0.002, "noise should show: {worst}");
}

/// On the linear model a decided polarity would be a guess: under noise the rule still reports ambiguity.
#[test]
fn linear_model_stays_ambiguous_under_noise() {
    let det = Detector::new(DetectorConfig::default()).unwrap();
    let wrong_or_guess = par_map(36, |k| {
        let rec = Recording::of(Model::Linear, (10.0 * k as f64).to_radians(), &[SHORT, LONG]);
        (0..20)
            .filter(|&t| det.detect(&mut rec.replay(0.05, seed(k, t, 11))).unwrap().angle().is_some())
            .count()
    });
    assert_eq!(wrong_or_guess.iter().sum::<usize>(), 0);
}
