//! The adaptive estimator (`sensorless_drive::adaptive`: `Rs` and `ψf` as states) against the 4-state
//! EKF, with the estimator's `Rs` ×0.7…×1.5 and `ψf` ×0.9…×1.1 wrong: the steady angle at rated torque
//! from 250 to 4000 rpm, starts from 72 rotor angles, and through zero speed under rated load. Switching
//! inverter, saturating plant, 20 mA noise, 12-bit ADC, 1 µs dead time compensated. Run with
//! `-- --nocapture` for the tables `docs/results.md` reports.

mod common;

use common::{accuracy, threads};
use sensorless_drive::adaptive::AdaptiveSettings;
use sensorless_sim::sweep::{Statistics, parallel_map_on};
use sensorless_sim::{Mismatch, Scenario, SimConfig, run};

fn drive(adaptive: bool) -> SimConfig {
    let cfg = SimConfig::chbeb2009().with_dead_time(1e-6).unwrap();
    SimConfig { adaptive: adaptive.then(AdaptiveSettings::chbeb2009), ..cfg }
}

fn wrong(rs: f64, psi_f: f64) -> Mismatch {
    Mismatch { rs, psi_f, ..Mismatch::NONE }
}

/// The corners of the range and the right parameters.
const CELLS: [(f64, f64); 5] = [(1.0, 1.0), (0.7, 0.9), (0.7, 1.1), (1.5, 0.9), (1.5, 1.1)];

#[test]
fn steady_angle_within_one_degree_at_rated_load_with_wrong_rs_and_psi_f() {
    let mut items = Vec::new();
    for rpm in [250.0, 1000.0, 4000.0] {
        for (rs, psi_f) in CELLS {
            for adaptive in [true, false] {
                items.push((rpm, rs, psi_f, adaptive));
            }
        }
    }
    let results = parallel_map_on(threads(), &items, |&(rpm, rs, psi_f, adaptive)| {
        let mut sc = Scenario::low_speed(rpm);
        sc.mismatch = wrong(rs, psi_f);
        let t = run(&drive(adaptive), &sc).unwrap();
        (accuracy(&t), t.summary.faults.len(), t.summary.speed_mean_rpm)
    });
    let mut worst = 0.0_f64;
    for (&(rpm, rs, psi_f, adaptive), &(acc, faults, speed)) in items.iter().zip(&results) {
        println!(
            "{rpm:4} rpm, Rs ×{rs}, ψf ×{psi_f}, {}: |mean| + 2σ = {acc:.2}°, {faults} faults, speed {speed:?}",
            if adaptive { "adaptive" } else { "4-state " }
        );
        if adaptive {
            assert_eq!(faults, 0, "{rpm} rpm, Rs ×{rs}, ψf ×{psi_f}");
            assert!(acc <= 1.0, "{rpm} rpm, Rs ×{rs}, ψf ×{psi_f}: {acc}°");
            worst = worst.max(acc);
        }
    }
    println!("adaptive: worst |mean| + 2σ {worst:.2}° over the grid");
    // With the right parameters it gives up little against the 4-state filter that is told them, on
    // average over the sensor's noise: the figure of one run is one draw, whose spread (±0.2° at
    // 250 rpm over seeds, and as much for a change of the estimator's round-off: a Jacobian entry
    // scaled by 1 + 10⁻⁹) exceeds the margin.
    let mut runs = Vec::new();
    for rpm in [250.0, 1000.0, 4000.0] {
        for seed in 1..=SEEDS {
            for adaptive in [true, false] {
                runs.push((rpm, seed, adaptive));
            }
        }
    }
    let told = parallel_map_on(threads(), &runs, |&(rpm, seed, adaptive)| {
        accuracy(&run(&SimConfig { seed, ..drive(adaptive) }, &Scenario::low_speed(rpm)).unwrap())
    });
    for (k, chunk) in told.chunks(2 * SEEDS as usize).enumerate() {
        let mean = |adaptive: usize| chunk.iter().skip(adaptive).step_by(2).sum::<f64>() / SEEDS as f64;
        let (adaptive, told) = (mean(0), mean(1));
        let rpm = runs[k * 2 * SEEDS as usize].0;
        println!(
            "{rpm:4} rpm, right parameters, mean over {SEEDS} seeds: adaptive {adaptive:.2}°, 4-state {told:.2}°"
        );
        assert!(adaptive <= told + 0.1, "{rpm} rpm: {adaptive}° against {told}°");
    }
}

/// Seeds of the sensor noise the comparison with the right parameters is averaged over.
const SEEDS: u64 = 12;

/// From every 5° with `Rs` ×1.5, `ψf` ×0.9 and with `Rs` ×0.7, `ψf` ×1.1 wrong in the estimator, each
/// angle on 20 seeds of the sensor noise (2880 starts): no fault, 1000 rpm reached, and the steady
/// `|mean| + 2σ` within 1° on every one (measured 0.347° / 0.969° / 0.545°, mean / worst / p95).
#[test]
fn starts_from_72_rotor_angles_with_wrong_rs_and_psi_f() {
    const START_SEEDS: u64 = 20;
    let mut items = Vec::new();
    for (rs, psi_f) in [(1.5, 0.9), (0.7, 1.1)] {
        for k in 0..72_u32 {
            for seed in 1..=START_SEEDS {
                items.push((rs, psi_f, f64::from(k) * 5.0, u64::from(k) * START_SEEDS + seed));
            }
        }
    }
    let results = parallel_map_on(threads(), &items, |&(rs, psi_f, deg, seed)| {
        let mut sc = Scenario::paper();
        sc.initial_angle = deg.to_radians();
        sc.mismatch = wrong(rs, psi_f);
        let t = run(&SimConfig { seed, ..drive(true) }, &sc).unwrap();
        (t.summary.faults.len(), t.summary.speed_mean_rpm.unwrap_or(0.0), accuracy(&t))
    });
    let faults: usize = results.iter().map(|r| r.0).sum();
    let slowest = results.iter().map(|r| r.1).fold(f64::INFINITY, f64::min);
    let steady: Vec<f64> = results.iter().map(|r| r.2).collect();
    let s = Statistics::of(&steady).expect("every start has a steady window");
    println!(
        "{} starts (Rs ×1.5 ψf ×0.9, Rs ×0.7 ψf ×1.1; every 5°; {START_SEEDS} seeds each): {faults} faults, \
         slowest {slowest:.1} rpm, |mean| + 2σ {:.3}° / {:.3}° / {:.3}° (mean / worst / p95)",
        items.len(),
        s.mean,
        s.worst,
        s.p95
    );
    for ((rs, psi_f, deg, seed), r) in items.iter().zip(&results).filter(|(_, r)| r.0 > 0 || r.2 > 1.0) {
        println!("  Rs ×{rs} ψf ×{psi_f} at {deg}° seed {seed}: {r:?}");
    }
    assert_eq!(faults, 0);
    assert!((slowest - 1000.0).abs() < 5.0);
    // A margin of 3 % (the textbook form's worst 0.983°): the worst starts are those whose pulse test
    // measured `Lq` beyond two of its standard deviations, and the drive believed it
    // (`sensorless_drive::inductance`).
    assert!(s.worst <= 1.0, "{s:?}");
}

/// Where the 4-state filter trips its divergence monitor with `Rs` 30 % high and `ψf` 10 % low
/// (`full_speed_range.rs`): the paper's scenario, a reversal under the rated torque of an active load,
/// and zero speed under rated load (the saliency tracker below the hand-over, the adaptive filter
/// above), each on 20 seeds: no fault.
#[test]
fn through_zero_speed_under_rated_load_with_wrong_rs_and_psi_f() {
    let mut reversal = Scenario::reversal();
    reversal.duration = 1.4;
    reversal.speed_profile = vec![(0.0, 0.0), (0.3, 1000.0), (0.6, 1000.0), (0.9, -1000.0)];
    reversal.load_profile = vec![(0.35, pmsm_model::mechanics::Load::constant(3.3))];
    reversal.steady_window = Some((1.15, 1.35));
    let mut paper = Scenario::paper();
    for sc in [&mut reversal, &mut paper] {
        sc.mismatch = wrong(1.3, 0.9);
    }
    let scenarios = [paper, reversal, Scenario::zero_speed()];
    let runs: Vec<(usize, u64)> =
        (0..scenarios.len()).flat_map(|k| (1..=20).map(move |seed| (k, seed))).collect();
    let worsts = parallel_map_on(threads(), &runs, |&(k, seed)| {
        let sc = &scenarios[k];
        let t = run(&SimConfig { seed, ..drive(true) }, sc).unwrap();
        let s = &t.summary;
        assert!(s.faults.is_empty(), "{} (seed {seed}): {:?}", sc.name, s.faults);
        let t0 = s.run_start.unwrap();
        let worst = t
            .records
            .iter()
            .filter(|r| r.t > t0 + 0.05)
            .map(|r| r.angle_error.abs().to_degrees())
            .fold(0.0, f64::max);
        // A guard against losing the rotor, not an accuracy target (the low-speed issue sets that):
        // over 20 seeds the reversal's worst reached 10.2°, the others 3.9°.
        assert!(worst <= 15.0, "{} (seed {seed}): {worst}°", sc.name);
        worst
    });
    for (k, sc) in scenarios.iter().enumerate() {
        let w: Vec<f64> = runs.iter().zip(&worsts).filter(|((j, _), _)| *j == k).map(|(_, w)| *w).collect();
        let s = Statistics::of(&w).expect("finite errors");
        println!(
            "{}: no fault in {} seeds; worst error after the first 50 ms {:.2}° / {:.2}° / {:.2}° (mean / worst / p95)",
            sc.name, s.count, s.mean, s.worst, s.p95
        );
    }
}

/// Seeded 180° off (the `wrong-polarity` preset, the monitor on): the run learns the fault (the magnet
/// flux read at half the motor's), the divergence monitor stops it, and the estimates go back to their
/// values at the seed (`Estimator::faulted`), so the restart starts as the first start did. Without
/// that, every restart began from the learned half magnet and diverged again, and the drive ended in
/// the fault state on every seed.
#[test]
fn a_fault_takes_the_learned_parameters_back_and_the_restart_runs() {
    let seeds: Vec<u64> = (1..=4).collect();
    let traces = parallel_map_on(threads(), &seeds, |&seed| {
        run(&SimConfig { seed, ..drive(true) }, &Scenario::wrong_polarity()).unwrap()
    });
    for (seed, t) in seeds.iter().zip(&traces) {
        let s = &t.summary;
        let last = t.records.last().unwrap();
        println!(
            "seed {seed}: {} faults, final {:?} at {:.1} rpm, Rs {:.3} Ω, ψf {:.4} Wb, |mean| + 2σ {:.2}° over the \
             preset's window (the restart's transient), {:.1}° mech backwards",
            s.faults.len(),
            s.final_phase,
            s.final_speed_rpm,
            last.rs_hat,
            last.psi_f_hat,
            accuracy_of(s),
            s.max_backward_mech_deg
        );
        assert!(!s.faults.is_empty(), "seed {seed}: the wrong polarity is not noticed");
        assert_eq!(s.final_phase, sensorless_drive::PhaseKind::Run, "seed {seed}");
        assert!((s.final_speed_rpm / 1000.0 - 1.0).abs() < 0.02, "seed {seed}: {} rpm", s.final_speed_rpm);
        assert!((last.psi_f_hat / last.psi_f - 1.0).abs() < 0.05, "seed {seed}: ψf {}", last.psi_f_hat);
    }
}

/// `|mean| + 2σ` of a summary's steady window, whatever its faults before it (°).
fn accuracy_of(s: &sensorless_sim::Summary) -> f64 {
    s.angle_error_mean_deg.zip(s.angle_error_std_deg).map_or(f64::INFINITY, |(m, sd)| m.abs() + 2.0 * sd)
}

/// Told the right values and held for 20 s under rated torque at 250, 1000 and 4000 rpm (20 seeds
/// each), with the default settings (the parameters' Jacobian taken two samples ahead, a held
/// parameter's variance settling over 2 s): the learnt `Rs` within 2.5 % and `ψf` within 1 % of the
/// motor's on average over the seeds, no seed's `Rs` beyond 8 %, and every run's angle within 0.7°.
/// Measured: `Rs` +0.01 %, +0.69 % and −1.35 % on average, `ψf` −0.19 %, −0.46 % and −0.16 %, the angle
/// 0.68° at worst. At 1000 rpm, where the walk of `Rs` and `ψf` together is one the voltages hardly
/// see, the seeds spread from −6.2 % to +4.7 % of `Rs`. The textbook form
/// (`AdaptiveSettings::at_estimate`) is run too and printed, not asserted: the noise pushes its
/// parameters one way for as long as a run lasts, after 20 s `Rs` +0.8 %, +9.8 % and +4.0 %, `ψf`
/// −1.2 %, −3.3 % and −0.6 %, the angle 0.98° at worst.
#[test]
fn told_the_right_values_the_learnt_parameters_stay_for_20_s() {
    const LONG_SEEDS: u64 = 20;
    let mut items = Vec::new();
    for ahead in [true, false] {
        for rpm in [250.0, 1000.0, 4000.0] {
            items.extend((1..=LONG_SEEDS).map(|seed| (ahead, rpm, seed)));
        }
    }
    let results = parallel_map_on(threads(), &items, |&(ahead, rpm, seed)| {
        let mut sc = Scenario::low_speed(rpm);
        sc.duration = 20.0;
        sc.steady_window = Some((19.8, 20.0));
        let settings = AdaptiveSettings::chbeb2009();
        let adaptive = Some(if ahead { settings } else { settings.at_estimate() });
        let t = run(&SimConfig { seed, adaptive, ..drive(true) }, &sc).unwrap();
        let last = t.records.last().unwrap();
        (accuracy(&t), 100.0 * (last.rs_hat / last.rs - 1.0), 100.0 * (last.psi_f_hat / last.psi_f - 1.0))
    });
    let name = |ahead: bool| if ahead { "default" } else { "at the estimate" };
    let mut beyond = Vec::new();
    for (&(ahead, rpm, seed), &(acc, rs, psi)) in items.iter().zip(&results) {
        println!(
            "{}, {rpm:4} rpm, seed {seed}: after 20 s |mean| + 2σ {acc:.3}°, Rs {rs:+.2} %, ψf {psi:+.2} %",
            name(ahead)
        );
        if ahead && !(acc <= 0.7 && rs.abs() < 8.0) {
            beyond.push(format!("{rpm} rpm, seed {seed}: {acc}°, Rs {rs} %"));
        }
    }
    for (k, chunk) in results.chunks(LONG_SEEDS as usize).enumerate() {
        let mean = |f: fn(&(f64, f64, f64)) -> f64| chunk.iter().map(f).sum::<f64>() / chunk.len() as f64;
        let (rs, psi) = (mean(|r| r.1), mean(|r| r.2));
        let (ahead, rpm, _) = items[k * LONG_SEEDS as usize];
        println!("{}, {rpm:4} rpm: Rs {rs:+.2} %, ψf {psi:+.2} % on average after 20 s", name(ahead));
        if ahead {
            assert!(rs.abs() < 2.5 && psi.abs() < 1.0, "{rpm} rpm: Rs {rs} %, ψf {psi} %");
        }
    }
    assert!(beyond.is_empty(), "{beyond:?}");
}

/// The noise's drift of the learnt parameters lies on the line the steady voltages cannot see: the
/// angle error and the two parameters' errors that leave both dq voltage equations balanced. In the
/// estimated frame, with the currents held, a resistance `ΔRs` too high adds `ΔRs·id` to the d voltage
/// the model expects, and the frame turns until the back-EMF's d component makes up for it:
/// `δ = ΔRs·id / (ω (ψf − (Lq − Ld) id))`; the q equation then says what `ψf` must be,
/// `Δψf = (Lq − Ld) iq δ − ΔRs iq / ω`. The textbook form (`AdaptiveSettings::at_estimate`, whose noise drives the drift), no dead time, 250 rpm under rated torque
/// (MTPA: `id` about −1.4 A) for 40 s, two seeds: the changes of the mean angle error and of `ψf` from
/// the 3rd to the 40th second are each within 15 % of what the change of `Rs` predicts, and the angle's
/// is large enough to tell (over 0.15°). Measured: the angle moved by −0.274° and −0.257° against
/// −0.255° and −0.253° predicted, `ψf` by −2.26 % and −2.23 % against −2.26 % and −2.24 %. With
/// `id` = 0 the same drift would leave the angle alone.
#[test]
fn the_parameters_drift_along_the_line_the_steady_voltages_cannot_see() {
    let motor = pmsm_model::params::MotorParams::<f64>::chbeb2009();
    let (np, saliency) = (motor.np(), motor.lq() - motor.ld());
    let results = parallel_map_on(threads(), &[1_u64, 2], |&seed| {
        let mut sc = Scenario::low_speed(250.0);
        sc.duration = 40.0;
        let adaptive = Some(AdaptiveSettings::chbeb2009().at_estimate());
        let t = run(&SimConfig { seed, adaptive, ..SimConfig::chbeb2009() }, &sc).unwrap();
        // Means over one second: angle error (rad), ΔRs (Ω), Δψf (Wb) and the predicted δ and Δψf.
        let window = |from: f64| {
            let w: Vec<_> = t.records.iter().filter(|r| r.t >= from && r.t < from + 1.0).collect();
            let mean = |f: &dyn Fn(&sensorless_sim::Record) -> f64| {
                w.iter().map(|r| f(r)).sum::<f64>() / w.len() as f64
            };
            let omega = mean(&|r| r.speed_rpm) * np * std::f64::consts::PI / 30.0;
            let (i_d, i_q, psi_f) = (mean(&|r| r.i_d), mean(&|r| r.i_q), mean(&|r| r.psi_f));
            let (delta, d_rs) = (mean(&|r| r.angle_error), mean(&|r| r.rs_hat - r.rs));
            let d_psi = mean(&|r| r.psi_f_hat - r.psi_f);
            let predicted = d_rs * i_d / (omega * (psi_f - saliency * i_d));
            let predicted_psi = saliency * i_q * delta - d_rs * i_q / omega;
            (delta, d_psi / psi_f, predicted, predicted_psi / psi_f)
        };
        let (early, late) = (window(2.0), window(39.0));
        (late.0 - early.0, late.2 - early.2, late.1 - early.1, late.3 - early.3)
    });
    for (seed, &(angle, angle_predicted, psi, psi_predicted)) in results.iter().enumerate() {
        println!(
            "seed {}: the angle moved {:+.3}° ({:+.3}° predicted), ψf {:+.2} % ({:+.2} % predicted)",
            seed + 1,
            angle.to_degrees(),
            angle_predicted.to_degrees(),
            100.0 * psi,
            100.0 * psi_predicted
        );
        assert!(
            angle_predicted.to_degrees().abs() > 0.15,
            "the drift is too small to test: {angle_predicted}"
        );
        assert!(
            (angle / angle_predicted - 1.0).abs() < 0.15,
            "seed {}: {angle} against {angle_predicted}",
            seed + 1
        );
        assert!((psi / psi_predicted - 1.0).abs() < 0.15, "seed {}: {psi} against {psi_predicted}", seed + 1);
    }
}

/// A rated step of an active load at 7.5 % of the speed limit (225 rpm) on the 48 V preset
/// (`common::salient_presets`, 1 µs of dead time; `J` 1.2·10⁻⁴ kg m²: the step takes 25 rpm off the
/// rotor per sample), 20 seeds, told the right values. Without the test for a jump of the load
/// (`sensorless_drive::adaptive`, *A load that jumps*) `Rs` takes what the speed should, the speed
/// estimate stays up while the rotor stops, and most runs fault (19 of 20 measured); with it none does,
/// and the |mean| + 2σ is within 1.5 times the 4-state EKF's on average (0.383° against 0.424°,
/// measured).
#[test]
fn a_rated_step_at_low_speed_is_taken_by_the_load_not_the_resistance() {
    let (_, cfg, rated, max_rpm) =
        common::salient_presets().into_iter().find(|p| p.0 == "motor-48v-lowl").expect("the 48 V preset");
    let mut sc = Scenario::steps();
    sc.initial_angle = 1.0;
    sc.speed_profile = vec![(0.0, 0.0), (0.05, 0.075 * max_rpm)];
    sc.load_profile = vec![(0.1, pmsm_model::mechanics::Load::constant(rated))];
    let without = cfg.adaptive.map(|a| AdaptiveSettings { load_jump: None, ..a });
    let drives =
        [cfg.clone(), SimConfig { adaptive: without, ..cfg.clone() }, SimConfig { adaptive: None, ..cfg }];
    let mut items = Vec::new();
    for d in 0..drives.len() {
        for seed in 1..=20 {
            items.push((d, seed));
        }
    }
    let results = parallel_map_on(threads(), &items, |&(d, seed)| {
        let t = run(&SimConfig { seed, ..drives[d].clone() }, &sc).unwrap();
        (t.summary.faults.len(), accuracy(&t), t.summary.load_jumps)
    });
    let of =
        |d: usize| results.iter().zip(&items).filter(|(_, i)| i.0 == d).map(|(r, _)| *r).collect::<Vec<_>>();
    let faults = |d: usize| of(d).iter().filter(|r| r.0 > 0).count();
    let mean = |d: usize| of(d).iter().map(|r| r.1).sum::<f64>() / 20.0;
    println!(
        "48 V rated step at 225 rpm, 20 seeds: {} faulted with the jump test ({:.3}°), {} without, {} with the 4-state EKF ({:.3}°)",
        faults(0),
        mean(0),
        faults(1),
        faults(2),
        mean(2)
    );
    assert_eq!(faults(0), 0);
    // Every run took the step as a jump; without the test there is none to count.
    assert!(of(0).iter().all(|r| r.2.is_some_and(|n| n >= 1)), "{:?}", of(0));
    assert!(of(1).iter().chain(&of(2)).all(|r| r.2.is_none()));
    assert!(faults(1) >= 10, "{}", faults(1));
    assert_eq!(faults(2), 0);
    assert!(mean(0) <= 1.5 * mean(2), "{} against {}", mean(0), mean(2));
}

/// The test for a jump of the load stays out of the built-in motor's paper scenario (1 µs of dead
/// time, told the right values and told `Rs` ×1.5, `ψf` ×0.9): no jump taken on 10 seeds each.
#[test]
fn the_paper_scenario_takes_no_load_jump() {
    let items: Vec<(u64, bool)> = (1..=10).flat_map(|seed| [(seed, false), (seed, true)]).collect();
    let jumps = parallel_map_on(threads(), &items, |&(seed, told_wrong)| {
        let mut sc = Scenario::paper();
        if told_wrong {
            sc.mismatch = wrong(1.5, 0.9);
        }
        run(&SimConfig { seed, ..drive(true) }, &sc).unwrap().summary.load_jumps
    });
    assert!(jumps.iter().all(|&j| j == Some(0)), "{jumps:?}");
}
