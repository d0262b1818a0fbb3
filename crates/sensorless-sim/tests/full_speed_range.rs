//! The whole speed range on the simulated drive (switching inverter, saturating motor, 20 mA rms noise,
//! 12-bit ADC, 1 µs dead time compensated) with the estimator's `Rs` 30 % high and `ψf` 10 % low:
//! standstill and creep under rated load, where the saliency tracker gives the angle. Run with
//! `-- --nocapture` to see the figures `docs/results.md` reports.

use sensorless_drive::PhaseKind;
use sensorless_sim::{Record, Scenario, SimConfig, Trace, run};

fn drive() -> SimConfig {
    SimConfig::chbeb2009().with_dead_time(1e-6).unwrap()
}

fn between(records: &[Record], t0: f64, t1: f64) -> impl Iterator<Item = &Record> {
    records.iter().filter(move |r| r.t >= t0 && r.t < t1)
}

fn worst_error(records: &[Record], t0: f64, t1: f64) -> f64 {
    between(records, t0, t1).map(|r| r.angle_error.abs().to_degrees()).fold(0.0, f64::max)
}

fn report(name: &str, t: &Trace) {
    let s = &t.summary;
    println!(
        "{name}: start {:?} s, steady error {:.2}° ± {:.2}°, worst {:.2}°, peak {:.2} A, faults {:?}",
        s.run_start,
        s.angle_error_mean_deg.unwrap_or(f64::NAN),
        s.angle_error_std_deg.unwrap_or(f64::NAN),
        worst_error(&t.records, s.run_start.unwrap_or(0.0), f64::INFINITY),
        s.peak_current,
        s.faults
    );
}

#[test]
fn zero_speed_under_rated_load_with_wrong_parameters() {
    let sc = Scenario::zero_speed();
    let cfg = drive();
    let t = run(&cfg, &sc).unwrap();
    report("zero speed", &t);
    let s = &t.summary;
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    assert_eq!(s.final_phase, PhaseKind::Run);
    let t0 = s.run_start.unwrap();
    let worst = worst_error(&t.records, t0, f64::INFINITY);
    // Holding, and the 0.4 s after each load step (the step is as hard as a load can be).
    let steady = [(0.1, 1.0), (1.4, 4.0), (4.4, 6.0), (6.4, 10.0)]
        .iter()
        .map(|&(a, b)| worst_error(&t.records, t0 + a, t0 + b))
        .fold(0.0, f64::max);
    let steps =
        [1.0, 4.0, 6.0].iter().map(|&a| worst_error(&t.records, t0 + a, t0 + a + 0.4)).fold(0.0, f64::max);
    // Where the rotor goes once each load transient is over (the speed loop has settled 1 s after each
    // step).
    let np = cfg.motor.np();
    let drift = |a: f64, b: f64| {
        let r: Vec<&Record> = between(&t.records, t0 + a, t0 + b).collect();
        let moved: f64 = r.windows(2).map(|w| pmsm_model::frames::wrap_pi(w[1].theta - w[0].theta)).sum();
        moved.abs().to_degrees() / np
    };
    let drifts = [drift(2.0, 4.0), drift(5.0, 6.0), drift(7.0, 10.0)];
    // The injection: the d current's ripple (the samples fall on its peaks), its loss and frequency.
    let quiet: Vec<&Record> = between(&t.records, t0 + 0.3, t0 + 0.9).collect();
    let ripple =
        quiet.windows(2).map(|w| (w[1].i_d - w[0].i_d).abs() / 2.0).sum::<f64>() / (quiet.len() - 1) as f64;
    let loss = 1.5 * cfg.motor.rs() * (ripple / 3f64.sqrt()).powi(2);
    println!(
        "zero speed: worst {worst:.2}° (holding {steady:.2}°, load steps {steps:.2}°), drift after the transients \
         {drifts:.2?}° mechanical; injection {:.0} Hz, ripple ±{ripple:.2} A, {loss:.1} W",
        0.5 / cfg.sample_time()
    );
    // Over eight seeds: holding ≤ 2.7°, load steps ≤ 3.9° (docs/low-speed.md).
    assert!(steady <= 3.0, "{steady}°");
    assert!(steps <= 4.0, "{steps}°");
    assert!(drifts.iter().all(|d| *d <= 1.0), "{drifts:?}");
    // The square wave's ripple is `V Ts / (2 Ld)` on the linear model (2.7 A); the saturating d axis's
    // incremental inductance at the operating point is lower.
    let injection = cfg.injection.unwrap();
    let linear = injection.voltage * cfg.sample_time() / (2.0 * cfg.motor.ld());
    assert!(ripple > 0.9 * linear && ripple < 1.3 * linear, "{ripple} A against {linear} A");
}

#[test]
fn creep_under_rated_load_with_wrong_parameters() {
    let t = run(&drive(), &Scenario::creep()).unwrap();
    report("creep", &t);
    let s = &t.summary;
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    let (a, b) = s.run_start.map(|t0| (t0 + 0.7, t0 + 3.9)).unwrap();
    let worst = worst_error(&t.records, a, b);
    let creeping = between(&t.records, a, b).filter(|r| (r.speed_ref_rpm.abs() - 30.0).abs() < 1e-9);
    let mean_speed: Vec<f64> = creeping.map(|r| r.speed_rpm * r.speed_ref_rpm.signum()).collect();
    let mean = mean_speed.iter().sum::<f64>() / mean_speed.len() as f64;
    println!("creep: worst {worst:.2}°, mean speed along the reference {mean:.1} rpm");
    assert!(worst <= 3.0);
    assert!((mean - 30.0).abs() < 3.0, "{mean} rpm");
}

/// Through zero speed: the paper's scenario (start, 1000 rpm, rated load at 0.3 s), and a reversal
/// +1000 → −1000 rpm in 0.3 s under the rated torque of an active load (it pulls the same way on both
/// sides of zero: the drive motors, then brakes against it), through both hand-overs. With the
/// estimator's parameters right: with `Rs` 30 % high and `ψf` 10 % low the EKF's model error above
/// the injection's band trips the divergence monitor in both (the adaptive estimation's to solve, see
/// `docs/low-speed.md`).
#[test]
fn through_zero_speed_under_rated_load() {
    let mismatch = sensorless_sim::Mismatch::NONE;
    let mut paper = Scenario::paper();
    paper.mismatch = mismatch;
    let mut reversal = Scenario::reversal();
    reversal.duration = 1.4;
    reversal.speed_profile = vec![(0.0, 0.0), (0.3, 1000.0), (0.6, 1000.0), (0.9, -1000.0)];
    reversal.load_profile = vec![(0.35, pmsm_model::mechanics::Load::constant(3.3))];
    reversal.steady_window = Some((1.15, 1.35));
    reversal.mismatch = mismatch;
    for sc in [reversal, paper] {
        let t = run(&drive(), &sc).unwrap();
        report(&sc.name, &t);
        let s = &t.summary;
        assert!(s.faults.is_empty(), "{}: {:?}", sc.name, s.faults);
        assert_eq!(s.final_phase, PhaseKind::Run, "{}", sc.name);
        let t0 = s.run_start.unwrap();
        let slow = between(&t.records, t0, f64::INFINITY)
            .filter(|r| r.speed_rpm.abs() < 100.0)
            .map(|r| r.angle_error.abs().to_degrees())
            .fold(0.0, f64::max);
        let end = t.records.last().unwrap();
        println!("{}: worst below 100 rpm {slow:.2}°, end {:.1} rpm", sc.name, end.speed_rpm);
        assert!(slow <= 10.0, "{}: {slow}°", sc.name);
        assert!((end.speed_rpm - end.speed_ref_rpm).abs() < 30.0, "{}: {} rpm", sc.name, end.speed_rpm);
    }
}
