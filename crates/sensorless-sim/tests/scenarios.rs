//! The paper's scenarios and the EKF's own limits on the simulated drive (switching inverter, saturating
//! motor, 20 mA rms noise, 12-bit ADC over ±20 A, seeded), with the EKF at every speed
//! (`SimConfig::ekf_alone`: what the saliency tracker changes at low speed is in `full_speed_range.rs`).
//! Each test prints the figures that `docs/results.md` reports; run with
//! `cargo test -p sensorless-sim --test scenarios -- --nocapture` to see them.

mod common;

use common::{angle_bound, parallel_map, run_default};
use pmsm_model::mechanics::Load;
use sensorless_drive::{CommissionSettings, Discretisation, FaultReason, PhaseKind};
use sensorless_sim::scenario::{RATED_TORQUE, load_for_torque, viscous_load};
use sensorless_sim::sweep::{Statistics, parallel_map_on};
use sensorless_sim::{Mismatch, Scenario, SimConfig, Start, Summary, run};

fn print(s: &Summary) {
    println!(
        "{}: convergence {:?} s, initial max error {:?}°, steady error {:?}° ± {:?}°, speed {:?} rpm, \
         estimate bias {:?} rpm, backwards {:.3}° mech, NIS {:?}, faults {:?}",
        s.scenario,
        s.convergence_time,
        s.initial_max_error_deg,
        s.angle_error_mean_deg,
        s.angle_error_std_deg,
        s.speed_mean_rpm,
        s.speed_estimate_bias_rpm,
        s.max_backward_mech_deg,
        s.nis_mean,
        s.faults.iter().map(|f| (f.t, f.reason.to_string())).collect::<Vec<_>>()
    );
}

/// Whether `reason` is one of the two monitors that see a filter on the wrong side of the rotor: the NIS
/// window, or the estimated speed running against the torque at its limit (which trips first when the
/// seed is far off: the estimate then "sees" the rotor pushed the wrong way).
fn lost_the_rotor(reason: &FaultReason<f64>) -> bool {
    matches!(reason, FaultReason::Divergence { .. } | FaultReason::Overload { .. })
}

/// Turns off both monitors that stop a drive whose estimate has lost the rotor.
fn unmonitored(cfg: &mut SimConfig) {
    cfg.monitor.nis_limit = 1e12;
    cfg.monitor.overload_speed = 1e12;
}

#[test]
fn fig5_seeded_at_the_true_angle() {
    let s = run_default(&Scenario::fig5()).summary;
    print(&s);
    assert!(s.faults.is_empty());
    assert!(s.convergence_time.unwrap() < 0.01, "{:?}", s.convergence_time);
    assert!(s.initial_max_error_deg.unwrap() < 3.0);
    assert!(angle_bound(&s) < 1.0, "{}", angle_bound(&s));
    assert!((s.speed_mean_rpm.unwrap() - 1000.0).abs() < 5.0);
}

#[test]
fn fig6_seeded_90_degrees_off() {
    // With the monitor: the filter loses the rotor, the NIS trips, the gates go off; 20 ms later the
    // motion check finds the rotor (still lurching backwards, or at rest) and the drive starts properly
    // — by catching it or by the pulse test.
    let s = run_default(&Scenario::fig6()).summary;
    print(&s);
    let first = &s.faults[0];
    assert!(lost_the_rotor(&first.reason) && first.t < 0.05, "{first:?}");
    println!(
        "fig6 restart: {:?}, detections {:?}",
        s.catches,
        s.detections.iter().map(|d| d.error_deg).collect::<Vec<_>>()
    );
    let caught = s.catches.iter().any(|c| c.verdict == "turning");
    assert!(caught || s.detections.iter().any(|d| d.error_deg.is_some_and(|e| e.abs() < 5.0)), "{s:?}");
    assert_eq!(s.final_phase, PhaseKind::Run);
    assert!((s.final_speed_rpm - 1000.0).abs() < 10.0);
    assert!(angle_bound(&s) < 1.0);

    // Without it the drive runs away backwards until the overcurrent trip.
    let mut cfg = SimConfig::ekf_alone();
    unmonitored(&mut cfg);
    cfg.max_restarts = 0;
    let s = run(&cfg, &Scenario::fig6()).unwrap().summary;
    print(&s);
    assert!(s.max_backward_mech_deg > 360.0, "{}", s.max_backward_mech_deg);
    assert!(matches!(s.faults[0].reason, FaultReason::Overcurrent { .. }), "{:?}", s.faults);
}

#[test]
fn wrong_polarity_seed_turns_the_rotor_backwards() {
    let mut cfg = SimConfig::ekf_alone();
    unmonitored(&mut cfg);
    let unmonitored = run(&cfg, &Scenario::wrong_polarity()).unwrap().summary;
    print(&unmonitored);
    let monitored = run_default(&Scenario::wrong_polarity()).summary;
    print(&monitored);
    // Unmonitored, the filter finds the rotor again after the backward lurch; monitored, the drive stops,
    // waits for standstill, detects and restarts. Both end at speed.
    for s in [&unmonitored, &monitored] {
        assert_eq!(s.final_phase, PhaseKind::Run);
        assert!((s.final_speed_rpm - 1000.0).abs() < 10.0, "{}", s.final_speed_rpm);
    }
    // The counter-case: a start 180° off turns the rotor the wrong way, far beyond the 1° allowed.
    assert!(unmonitored.max_backward_mech_deg > 10.0, "{}", unmonitored.max_backward_mech_deg);
    assert!(monitored.max_backward_mech_deg > 10.0);
    assert!(lost_the_rotor(&monitored.faults[0].reason), "{:?}", monitored.faults);
}

/// From every 5°, unloaded and loaded, each on 20 seeds of the sensor noise (2880 starts, the paper's
/// drive): no fault, the detection within 10°, no backward turn beyond 1° mechanical, 1000 rpm reached.
#[test]
fn standstill_starts_at_every_angle_with_and_without_load() {
    const SEEDS: u64 = 20;
    let cases: Vec<(u32, bool, u64)> = (0..72)
        .flat_map(|k| [(k, false), (k, true)])
        .flat_map(|(k, loaded)| {
            let case = u64::from(k) * 2 + u64::from(loaded);
            (1..=SEEDS).map(move |seed| (k, loaded, case * SEEDS + seed))
        })
        .collect();
    let results = parallel_map(&cases, |&(k, loaded, seed)| {
        let mut cfg = SimConfig::ekf_alone();
        cfg.seed = seed;
        let sc = Scenario::standstill(f64::from(k * 5).to_radians(), loaded);
        run(&cfg, &sc).unwrap().summary
    });
    for ((k, loaded, seed), s) in cases.iter().zip(&results) {
        let ctx = format!("start at {}° (loaded: {loaded}, seed {seed})", k * 5);
        assert!(s.faults.is_empty(), "{ctx}: {:?}", s.faults);
        let d = s.detections[0].error_deg.unwrap();
        assert!(d.abs() < 10.0, "{ctx}: detection error {d}°");
        assert!(s.max_backward_mech_deg < 1.0, "{ctx}: backwards {}°", s.max_backward_mech_deg);
        assert!((s.final_speed_rpm - 1000.0).abs() < 20.0, "{ctx}: {} rpm", s.final_speed_rpm);
    }
    let stats = |f: fn(&Summary) -> f64| {
        let s = Statistics::of(&results.iter().map(f).collect::<Vec<_>>()).expect("finite figures");
        format!("{:.3} / {:.3} / {:.3}", s.mean, s.worst, s.p95)
    };
    println!(
        "{} starts (mean / worst / p95): detection error {}°, backward rotation {}° mech, steady |mean|+2σ {}°",
        cases.len(),
        stats(|s| s.detections[0].error_deg.unwrap()),
        stats(|s| s.max_backward_mech_deg),
        stats(angle_bound),
    );
}

/// Accelerates to `rpm`, applies the load for rated electromagnetic torque and measures the steady angle
/// error over 0.15 s, on the drive `cfg`.
fn rated_load_on(cfg: &SimConfig, rpm: f64, name: String) -> Summary {
    let ramp = (rpm / 4000.0 * 0.3).max(0.05);
    let sc = Scenario {
        name,
        duration: ramp + 0.45,
        initial_angle: 1.0,
        initial_speed_rpm: 0.0,
        speed_profile: vec![(0.0, 0.0), (ramp, rpm)],
        load_profile: vec![(ramp + 0.05, load_for_torque(RATED_TORQUE, rpm))],
        start: Start::Detect,
        mismatch: Mismatch::NONE,
        steady_window: Some((ramp + 0.25, ramp + 0.4)),
        dc_link_profile: Vec::new(),
        injections: Vec::new(),
        plant_drift: Vec::new(),
        ekf_alone: false,
        motor_scale: (1.0, 1.0),
    };
    run(cfg, &sc).unwrap().summary
}

/// [`rated_load_on`] the default drive with the EKF discretised by `discretisation`.
fn rated_load_at(rpm: f64, discretisation: Discretisation) -> Summary {
    let mut cfg = SimConfig::ekf_alone();
    cfg.ekf.discretisation = discretisation;
    rated_load_on(&cfg, rpm, format!("{rpm} rpm rated torque ({discretisation:?})"))
}

#[test]
fn steady_angle_error_within_one_degree_from_250_to_4000_rpm_at_rated_load() {
    let speeds = [250.0, 500.0, 1000.0, 2000.0, 3000.0, 4000.0];
    let results = parallel_map(&speeds, |&n| rated_load_at(n, Discretisation::default()));
    for (n, s) in speeds.iter().zip(&results) {
        print(s);
        assert!(s.faults.is_empty(), "{n} rpm: {:?}", s.faults);
        assert!((s.speed_mean_rpm.unwrap() - n).abs() < 0.01 * n, "{n} rpm: {:?}", s.speed_mean_rpm);
        assert!(angle_bound(s) <= 1.0, "{n} rpm: |mean| + 2σ = {}°", angle_bound(s));
    }
}

/// The statistical form of the accuracy claim (`docs/results.md` reports every figure over 20 seeds):
/// at 1000 rpm under rated load, |mean| + 2σ of the steady angle error stays within 1° on every one of
/// 20 seeds of the sensor noise, with no fault. One seed is one draw; the spread over seeds (about
/// ±0.03° at this speed) is what the docs' worst and 95th percentile columns stand on.
#[test]
fn rated_load_accuracy_at_1000_rpm_holds_over_20_seeds() {
    let seeds: Vec<u64> = (1..=20).collect();
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    let results = parallel_map_on(threads, &seeds, |&seed| {
        let cfg = SimConfig { seed, ..SimConfig::ekf_alone() };
        rated_load_on(&cfg, 1000.0, format!("1000 rpm rated torque, seed {seed}"))
    });
    for (seed, s) in seeds.iter().zip(&results) {
        assert!(s.faults.is_empty(), "seed {seed}: {:?}", s.faults);
    }
    let bounds: Vec<f64> = results.iter().map(angle_bound).collect();
    let stats = Statistics::of(&bounds).expect("every seed reaches its steady window");
    println!(
        "1000 rpm rated torque, 20 seeds: |mean| + 2σ mean {:.3}°, worst {:.3}°, p95 {:.3}°",
        stats.mean, stats.worst, stats.p95
    );
    assert!(stats.worst <= 1.0, "{stats:?}");
    // The seeds are different draws: a harness that ignored the seed would give one value 20 times.
    let spread = bounds.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
        - bounds.iter().fold(f64::INFINITY, |a, &b| a.min(b));
    assert!(spread > 1e-3, "{bounds:?}");
}

#[test]
fn forward_euler_baseline_is_biased_at_speed() {
    let speeds = [1000.0, 2000.0, 4000.0];
    let results = parallel_map(&speeds, |&n| rated_load_at(n, Discretisation::ForwardEuler));
    for (n, s) in speeds.iter().zip(&results) {
        print(s);
        let bound =
            s.angle_error_mean_deg.map_or(f64::INFINITY, |m| m.abs() + 2.0 * s.angle_error_std_deg.unwrap());
        println!("Euler at {n} rpm: |mean| + 2σ = {bound:.2}°, faults {}", s.faults.len());
    }
    let one = rated_load_at(4000.0, Discretisation::Rk4 { substeps: 1 });
    print(&one);
    // At 4000 rpm Euler fails the 1° target (or loses the rotor altogether).
    let s = &results[2];
    assert!(!s.faults.is_empty() || angle_bound(s) > 1.0, "Euler passed at 4000 rpm: {}", angle_bound(s));
}

#[test]
fn speed_steps_load_step_and_reversal() {
    let presets = [Scenario::steps(), Scenario::load_step(), Scenario::reversal(), Scenario::paper()];
    let results = parallel_map(&presets, run_default);
    for (sc, t) in presets.iter().zip(&results) {
        let s = &t.summary;
        print(s);
        assert!(s.faults.is_empty(), "{}: {:?}", sc.name, s.faults);
        let target = sc.speed_ref_rpm(sc.duration);
        assert!((s.speed_mean_rpm.unwrap() - target).abs() < 0.01 * target.abs(), "{}", sc.name);
        assert!(angle_bound(s) <= 1.0, "{}: {}", sc.name, angle_bound(s));
    }
    // The reversal passes through zero speed under a load that opposes motion: the angle error stays
    // bounded through it.
    let rev = &results[2];
    let through_zero = rev.records.iter().filter(|r| r.speed_rpm.abs() < 100.0 && r.t > 0.2);
    let worst = through_zero.map(|r| r.angle_error.abs().to_degrees()).fold(0.0, f64::max);
    println!("reversal: worst angle error below 100 rpm {worst:.2}°");
    assert!(worst < 10.0, "{worst}");
}

#[test]
fn parameter_mismatch_biases_the_angle_but_the_drive_runs() {
    let m = Mismatch::NONE;
    // (name, EKF error, standstill resistance measurement before the seed)
    let cases = [
        ("Rs +30 %, commissioned", Mismatch { rs: 1.3, ..m }, true),
        ("Rs -30 %, commissioned", Mismatch { rs: 0.7, ..m }, true),
        ("Rs +30 %", Mismatch { rs: 1.3, ..m }, false),
        ("Rs -30 %", Mismatch { rs: 0.7, ..m }, false),
        ("Rs +20 %", Mismatch { rs: 1.2, ..m }, false),
        ("psi_f +10 %", Mismatch { psi_f: 1.1, ..m }, false),
        ("psi_f -10 %", Mismatch { psi_f: 0.9, ..m }, false),
        ("Ld +10 %", Mismatch { ld: 1.1, ..m }, false),
        ("Ld -10 %", Mismatch { ld: 0.9, ..m }, false),
        ("Lq +10 %", Mismatch { lq: 1.1, ..m }, false),
        ("Lq -10 %", Mismatch { lq: 0.9, ..m }, false),
        ("none", m, false),
    ];
    let results = parallel_map(&cases, |(_, mm, commissioned)| {
        let mut cfg = SimConfig::ekf_alone();
        if *commissioned {
            cfg.commission_resistance = Some(CommissionSettings::chbeb2009());
        }
        run(&cfg, &Scenario::mismatch(*mm)).unwrap().summary
    });
    let true_rs = SimConfig::ekf_alone().motor.rs();
    for ((name, mm, commissioned), s) in cases.iter().zip(&results) {
        println!(
            "mismatch {name}: angle bias {:?}°, σ {:?}°, speed {:?} rpm, estimate bias {:?} rpm, NIS {:?}, \
             measured Rs {:?}, faults {:?}",
            s.angle_error_mean_deg,
            s.angle_error_std_deg,
            s.speed_mean_rpm,
            s.speed_estimate_bias_rpm,
            s.nis_mean,
            s.commissionings.iter().map(|c| c.rs).collect::<Vec<_>>(),
            s.faults.iter().map(|f| f.reason.to_string()).collect::<Vec<_>>()
        );
        if *commissioned {
            // The EKF's nameplate Rs is 30 % off, the measured one within the measurement's noise: the
            // drive runs as without mismatch.
            let c = &s.commissionings[0];
            assert!((c.model_rs / true_rs - mm.rs).abs() < 1e-12, "{name}: {c:?}");
            let rs = c.rs.unwrap();
            assert!((rs / true_rs - 1.0).abs() < 0.015, "{name}: measured Rs {rs}");
            assert!(s.faults.is_empty(), "{name}: {:?}", s.faults);
            assert!(angle_bound(s) < 1.0, "{name}: |mean| + 2σ = {}", angle_bound(s));
            assert!((s.speed_mean_rpm.unwrap() - 1000.0).abs() < 10.0, "{name}: {:?}", s.speed_mean_rpm);
            assert!(s.nis_mean.unwrap() < 5.0, "{name}: NIS {:?}", s.nis_mean);
            continue;
        }
        assert!(s.commissionings.is_empty());
        if mm.rs > 1.25 {
            // The limit of the uncommissioned drive: at standstill and low speed the back-EMF is smaller
            // than a 30 % error of the resistive drop, the filter loses the rotor in the first 30 ms of the
            // start and the monitor stops the drive (every restart fails the same way).
            assert!(lost_the_rotor(&s.faults[0].reason) && s.faults[0].t < 0.05, "{:?}", s.faults);
            continue;
        }
        assert!(s.faults.is_empty(), "{name}: {:?}", s.faults);
        // It runs: speed within 10 % of the reference (the speed estimate inherits the model error).
        assert!((s.speed_mean_rpm.unwrap() - 1000.0).abs() < 100.0, "{name}: {:?}", s.speed_mean_rpm);
        assert!(s.angle_error_mean_deg.unwrap().abs() < 10.0, "{name}: {:?}", s.angle_error_mean_deg);
    }
    // Uncommissioned, Rs -30 % runs with a bias of about +3° that the measurement removes.
    assert!(results[3].angle_error_mean_deg.unwrap() > 2.0, "{:?}", results[3].angle_error_mean_deg);
    // Without mismatch the bias is what the accuracy test allows.
    assert!(angle_bound(&results[11]) < 1.0);
}

/// Why Rs +30 % fails, and what runs it. The speed loop closes through the EKF's speed estimate, which a
/// resistance error biases in proportion to the torque current, `ω̂ − ω ≈ −c ΔRs iq / ψf`; through the speed
/// PI that is a second loop of gain `kp c ΔRs / ψf`. From the Rs +20 % run, c ≈ 0.56, so with the preset's
/// symmetric-optimum spacing a = 4 (kp = 0.2475 A s/rad) the gain is ≈ 0.95 at +30 %: the start-up
/// diverges. With a = 8 (kp halved, ki quartered) it is ≈ 0.47 and the drive runs — at the price of a
/// speed loop half as fast, which the other scenarios' settling windows do not allow, so a = 4 stays the
/// default. The standstill resistance measurement is the cure (see the mismatch test above); this is the
/// uncommissioned failure.
#[test]
fn rs_plus_30_percent_runs_with_a_slower_speed_loop() {
    use foc_controller::{CurrentStrategy, FocConfig, Machine, Tuning};
    let rs30 = Scenario::mismatch(Mismatch { rs: 1.3, ..Mismatch::NONE });
    let default = run_default(&rs30).summary;
    assert!(lost_the_rotor(&default.faults[0].reason) && default.faults[0].t < 0.05, "{:?}", default.faults);

    let mut cfg = SimConfig::ekf_alone();
    let tuning = Tuning { speed_spacing: 8.0, ..Tuning::chbeb2009() };
    cfg.foc = FocConfig::tuned(Machine::from_params(&cfg.motor), 316.0, 500e-6, 15.0, tuning)
        .unwrap()
        .with_strategy(CurrentStrategy::Mtpa);
    let s = run(&cfg, &rs30).unwrap().summary;
    print(&s);
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    // Measured: −3.61° ± 0.10°, 1052 rpm held (the estimate reads 52 rpm low), mean NIS 93.
    let bias = s.angle_error_mean_deg.unwrap();
    assert!((-4.5..-2.5).contains(&bias), "{bias}");
    assert!((s.speed_mean_rpm.unwrap() - 1052.0).abs() < 15.0, "{:?}", s.speed_mean_rpm);
}

/// Lowest of `speeds` (descending) held under rated torque; `None` if none.
fn lowest_held(cfg: &SimConfig, speeds: &[f64]) -> Vec<(f64, Summary)> {
    parallel_map(speeds, |&n| run(cfg, &Scenario::low_speed(n)).unwrap().summary)
        .into_iter()
        .zip(speeds)
        .map(|(s, &n)| (n, s))
        .collect()
}

fn holds(n: f64, s: &Summary) -> bool {
    s.faults.is_empty()
        && s.speed_mean_rpm.is_some_and(|m| (m - n).abs() <= 0.1 * n)
        && s.speed_error_rms_rpm.is_some_and(|e| e <= 0.2 * n)
}

#[test]
fn lowest_speed_held_under_rated_load() {
    let speeds = [1000.0, 700.0, 500.0, 300.0, 200.0, 150.0, 100.0, 70.0, 50.0, 30.0, 20.0, 10.0, 5.0, 2.0];
    let nominal = SimConfig::ekf_alone();
    // 1 µs is 0.5 % of the carrier period: a 1.6 V error of the mean phase voltage, uncompensated.
    let compensated = SimConfig::ekf_alone().with_dead_time(1e-6).unwrap();
    let mut uncompensated = compensated.clone();
    uncompensated.dead_time_compensation = None;
    let cases =
        [("no dead time", nominal), ("1 µs uncompensated", uncompensated), ("1 µs compensated", compensated)];
    let mut lowest = [None; 3];
    for (k, (name, cfg)) in cases.iter().enumerate() {
        for (n, s) in lowest_held(cfg, &speeds) {
            let ok = holds(n, &s);
            println!(
                "{name}, {n} rpm: holds {ok}, speed {:?} rpm (rms error {:?}), angle {:?}° ± {:?}°, faults {}",
                s.speed_mean_rpm,
                s.speed_error_rms_rpm,
                s.angle_error_mean_deg,
                s.angle_error_std_deg,
                s.faults.len()
            );
            if ok && lowest[k].is_none_or(|l| n < l) {
                lowest[k] = Some(n);
            }
        }
    }
    println!(
        "lowest speed held at rated torque: {:?} rpm without dead time, {:?} rpm with 1 µs uncompensated, \
         {:?} rpm compensated",
        lowest[0], lowest[1], lowest[2]
    );
    assert!(lowest[0].is_some_and(|n| n <= 20.0), "{:?}", lowest[0]);
    // The uncompensated dead time costs the low-speed range: the drive needs more back-EMF.
    assert!(lowest[1].is_none_or(|n| n >= 300.0), "{lowest:?}");
    // Compensated, the range is that of the plant without dead time.
    assert!(lowest[2].is_some_and(|n| n <= 20.0), "{lowest:?}");
}

#[test]
fn dead_time_compensation_removes_the_angle_bias() {
    let speeds = [250.0, 1000.0, 4000.0];
    let compensated = SimConfig::ekf_alone().with_dead_time(1e-6).unwrap();
    let mut uncompensated = compensated.clone();
    uncompensated.dead_time_compensation = None;
    let cases: Vec<(bool, f64)> = speeds.iter().flat_map(|&n| [(false, n), (true, n)]).collect();
    let results = parallel_map(&cases, |&(comp, n)| {
        let cfg = if comp { &compensated } else { &uncompensated };
        let name = format!("{n} rpm rated torque, 1 µs dead time, compensated: {comp}");
        rated_load_on(cfg, n, name)
    });
    for ((comp, n), s) in cases.iter().zip(&results) {
        print(s);
        assert!(s.faults.is_empty(), "{n} rpm, compensated {comp}: {:?}", s.faults);
        if *comp {
            // The accuracy target of the plant without dead time, and a consistent filter again.
            assert!(angle_bound(s) <= 1.0, "{n} rpm: |mean| + 2σ = {}°", angle_bound(s));
            assert!(s.angle_error_mean_deg.unwrap().abs() < 0.5, "{n} rpm: {:?}", s.angle_error_mean_deg);
            assert!(s.nis_mean.unwrap() < 5.0, "{n} rpm: NIS {:?}", s.nis_mean);
            assert!((s.speed_mean_rpm.unwrap() - n).abs() < 0.01 * n, "{n} rpm: {:?}", s.speed_mean_rpm);
        }
    }
    // Uncompensated at 1000 rpm: the 1.6 V error reads as a rotor lead of about 2°, and the NIS shows it.
    let plain = &results[2];
    assert!(plain.angle_error_mean_deg.unwrap() > 1.5, "{:?}", plain.angle_error_mean_deg);
    assert!(plain.nis_mean.unwrap() > 10.0, "{:?}", plain.nis_mean);
}

#[test]
fn viscous_load_is_rated_at_1000_rpm() {
    let l: Load<f64> = viscous_load(RATED_TORQUE, 1000.0);
    assert!((l.torque(1000.0 * core::f64::consts::PI / 30.0) - 3.3).abs() < 1e-12);
}
