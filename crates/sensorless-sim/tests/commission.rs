//! The standstill resistance measurement on the simulated drive (switching inverter, saturating motor,
//! 20 mA rms noise, 12-bit ADC): accuracy, time and rotor movement over the rotor angle, with and
//! without dead time. Run with `-- --nocapture` to see the figures `docs/results.md` reports.

mod common;

use common::parallel_map;
use sensorless_drive::{CommissionSettings, PhaseKind};
use sensorless_sim::sweep::Statistics;
use sensorless_sim::{CommissioningSummary, Scenario, SimConfig, run};

/// Pulse test and resistance measurement from standstill at `deg` electrical on `cfg`; the first
/// measurement's summary.
fn measure(cfg: &SimConfig, deg: f64) -> CommissioningSummary {
    let mut sc = Scenario::standstill(deg.to_radians(), false);
    // The motion check (10 ms at rest), the pulse test (30 ms) and the 40 ms measurement.
    sc.duration = 0.1;
    let t = run(cfg, &sc).unwrap();
    assert_eq!(t.summary.final_phase, PhaseKind::Run, "{deg}°: {:?}", t.summary.faults);
    t.summary.commissionings[0]
}

/// Seeds of the sensor noise per rotor angle.
const SEEDS: u64 = 20;

/// From 72 rotor angles, each on 20 seeds of the noise (1440 measurements per plant): the measured `Rs`
/// without a systematic error and within 1.5 %, the rotor moved less than 0.6° mechanical.
#[test]
fn measured_resistance_over_the_rotor_angle() {
    let settings = CommissionSettings::chbeb2009();
    let mut nominal = SimConfig::chbeb2009();
    nominal.commission_resistance = Some(settings);
    let dead_time = nominal.clone().with_dead_time(1e-6).unwrap();
    let true_rs = nominal.motor.rs();
    for (name, cfg) in [("no dead time", &nominal), ("1 µs dead time, compensated", &dead_time)] {
        let runs: Vec<(u64, f64)> =
            (0..72_u64).flat_map(|k| (1..=SEEDS).map(move |s| (k * SEEDS + s, (k * 5) as f64))).collect();
        let results = parallel_map(&runs, |&(seed, deg)| {
            let mut cfg = cfg.clone();
            cfg.seed = seed;
            measure(&cfg, deg)
        });
        let errors: Vec<f64> = results.iter().map(|c| c.rs.unwrap() / true_rs - 1.0).collect();
        let e = Statistics::of(&errors).expect("finite errors");
        let (mean, worst) = (e.mean, e.worst);
        let moved = results.iter().fold(0.0f64, |w, c| w.max(c.rotor_movement_mech_deg));
        println!(
            "{name}, {} measurements: Rs error {:+.3} % ± {:.3} %, worst {:.3} %, p95 {:.3} %, time {:.1} ms, \
             worst rotor movement {moved:.4}° mech",
            runs.len(),
            100.0 * mean,
            100.0 * e.std,
            100.0 * worst,
            100.0 * e.p95,
            1e3 * results[0].duration
        );
        // The noise of 16 averaged samples per level, without a systematic error: a 1 % error of Rs
        // shifts the speed held at rated torque by 2–2.5 rpm.
        assert!(mean.abs() < 0.003, "{name}: mean error {mean}");
        assert!(worst < 0.015, "{name}: worst error {worst}");
        assert!(moved < 0.6, "{name}: the rotor moved {moved}° mech");
        for c in &results {
            assert!((c.duration - settings.duration(cfg.sample_time())).abs() < 1e-9, "{}", c.duration);
            assert!((c.model_rs - true_rs).abs() < 1e-12);
        }
    }
}
