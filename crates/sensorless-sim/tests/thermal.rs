//! The thermal scenario (`Scenario::thermal`): over 60 s at rated torque the plant's `Rs` rises by 50 %
//! and its `ψf` falls by 10 %, while the drive alternates 800 rpm (where the adaptive estimator learns
//! `Rs`) and 3000 rpm (where it learns `ψf`). Switching inverter, saturating plant, 20 mA noise, 12-bit
//! ADC, 1 µs dead time compensated. The adaptive estimator against the 4-state EKF, which keeps the
//! nameplate values. Run with `-- --nocapture` for the figures `docs/results.md` reports.
//!
//! The adaptive estimator runs with its default settings, whose `q_psi_f` was raised 16 times for this
//! drift (the random walk's step 4 times larger: `ψf` settles in about 0.25 s rather than 1 s). In the
//! textbook form, with the former `q_psi_f`, the angle held as well but `Rs` was off by up to 4.8 % at
//! 800 rpm: `ψf` is learnt only at speed and held at 800 rpm, where the drive's voltage is still twice
//! as much back-EMF as resistive drop, so every 1 % of `ψf` the magnet has lost since (or that the slow
//! estimate has not yet followed) reads as about 2 % of `Rs`. With the default settings a held `ψf`
//! walks with `Rs` at 800 rpm, and the same slow walk, run as the `Slow` case, reads 1.71 % (seed 1).

use sensorless_drive::adaptive::AdaptiveSettings;
use sensorless_sim::sweep::parallel_map_on;
use sensorless_sim::{Record, Scenario, SimConfig, Trace, run};

/// The estimator a run uses.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Estimator {
    /// Adaptive with the default settings.
    Default,
    /// Adaptive with the former `q_psi_f`, a sixteenth of the default's (see the module documentation).
    Slow,
    /// The 4-state EKF.
    FourState,
    /// Adaptive in the textbook form (`AdaptiveSettings::at_estimate`): the parameters' Jacobian at the
    /// estimate, a held `ψf` not moved with `Rs`, no settling.
    AtEstimate,
    /// Adaptive with the default settings but this `thermal_ratio` instead of −0.25: another magnet
    /// model (the scenario's own is −0.2).
    Ratio(f64),
}

fn drive(estimator: Estimator, seed: u64) -> SimConfig {
    let cfg = SimConfig { seed, ..SimConfig::chbeb2009().with_dead_time(1e-6).unwrap() };
    let default = AdaptiveSettings::chbeb2009();
    let adaptive = match estimator {
        Estimator::Default => Some(default),
        Estimator::Slow => Some(AdaptiveSettings { q_psi_f: default.q_psi_f / 16.0, ..default }),
        Estimator::FourState => None,
        Estimator::AtEstimate => Some(default.at_estimate()),
        Estimator::Ratio(thermal_ratio) => Some(AdaptiveSettings { thermal_ratio, ..default }),
    };
    SimConfig { adaptive, ..cfg }
}

/// `(from, to)`, closed-loop time (s).
type Window = (f64, f64);

/// Time since the closed loop started (s).
fn since_start(t: &Trace, r: &Record) -> f64 {
    r.t - t.summary.run_start.unwrap()
}

/// The records of `t` whose time since the closed-loop start lies in one of `windows`.
fn within<'a>(t: &'a Trace, windows: &'a [(f64, f64)]) -> impl Iterator<Item = &'a Record> + 'a {
    t.records.iter().filter(move |r| {
        let s = since_start(t, r);
        windows.iter().any(|&(a, b)| s >= a && s <= b)
    })
}

/// The six periods at 800 rpm and the six at 3000 rpm (closed-loop time, s), each from `settle` s after
/// it has begun (the first low period from 1 s, when the load has been on for 0.65 s).
fn periods(settle: f64) -> (Vec<Window>, Vec<Window>) {
    let low = (0..6).map(|c| 10.0 * f64::from(c)).map(|t| ((t + settle).max(1.0), t + 4.5)).collect();
    let high = (0..6).map(|c| 10.0 * f64::from(c) + 5.0).map(|t| (t + settle, t + 4.5)).collect();
    (low, high)
}

/// Largest relative error of `estimate` against `truth` over `records` (%).
fn worst_relative<'a>(
    records: impl Iterator<Item = &'a Record>,
    estimate: impl Fn(&Record) -> f64,
    truth: impl Fn(&Record) -> f64,
) -> f64 {
    records.map(|r| 100.0 * (estimate(r) / truth(r) - 1.0).abs()).fold(0.0, f64::max)
}

fn angle_stats<'a>(records: impl Iterator<Item = &'a Record>) -> (f64, f64, f64) {
    let e: Vec<f64> = records.map(|r| r.angle_error.to_degrees()).collect();
    let n = e.len() as f64;
    let mean = e.iter().sum::<f64>() / n;
    let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    (e.iter().fold(0.0, |m, x| m.max(x.abs())), mean, sd)
}

/// What the assertions look at in one adaptive run (% and degrees).
#[derive(Debug)]
struct Tracking {
    /// Worst |Rs error| over the low-speed periods, from 0.5 s in to their ends.
    rs: f64,
    /// Worst |Rs error| over the last 10 ms of each low-speed period.
    rs_ends: f64,
    /// Worst |ψf error| over the high-speed periods, from 0.5 s in to their ends.
    psi_f: f64,
    /// Worst |ψf error| over 1-60 s.
    psi_f_all: f64,
    /// Angle error over 1-60 s: worst |error|, mean, standard deviation.
    angle: (f64, f64, f64),
    faults: usize,
}

fn tracking(t: &Trace) -> Tracking {
    let (low, high) = periods(0.5);
    let ends: Vec<(f64, f64)> = low.iter().map(|&(_, b)| (b - 0.01, b)).collect();
    let rs = |w: &[(f64, f64)]| worst_relative(within(t, w), |r| r.rs_hat, |r| r.rs);
    let psi_f = |w: &[(f64, f64)]| worst_relative(within(t, w), |r| r.psi_f_hat, |r| r.psi_f);
    Tracking {
        rs: rs(&low),
        rs_ends: rs(&ends),
        psi_f: psi_f(&high),
        psi_f_all: psi_f(&[(1.0, 60.0)]),
        angle: angle_stats(within(t, &[(1.0, 60.0)])),
        faults: t.summary.faults.len(),
    }
}

/// One figure of a run.
type Figure = fn(&Tracking) -> f64;

/// Seeds of the default estimator's Monte Carlo.
const SEEDS: u64 = 20;

#[test]
fn the_adaptive_estimator_tracks_a_thermal_drift_of_rs_and_psi_f() {
    use sensorless_sim::sweep::Statistics;
    let sc = Scenario::thermal();
    // Each group's seeds: the default, the textbook form and two other magnet models, then one run each
    // of the slow walk and the 4-state EKF.
    let groups = [Estimator::Default, Estimator::AtEstimate, Estimator::Ratio(-0.3), Estimator::Ratio(-0.2)];
    let mut runs: Vec<(Estimator, u64)> =
        groups.iter().flat_map(|&e| (1..=SEEDS).map(move |seed| (e, seed))).collect();
    runs.extend([(Estimator::Slow, 1), (Estimator::FourState, 1)]);
    let started = std::time::Instant::now();
    let traces = parallel_map_on(2, &runs, |&(e, seed)| run(&drive(e, seed), &sc).unwrap());
    println!("{} runs of 60 s in {:.1} s", runs.len(), started.elapsed().as_secs_f64());
    let tracked: Vec<Tracking> = traces.iter().map(tracking).collect();
    let singles = groups.len() * SEEDS as usize;
    for i in [SEEDS as usize - 1, singles] {
        let ((e, seed), k) = (runs[i], &tracked[i]);
        let (worst, mean, sd) = k.angle;
        println!(
            "{e:?} (seed {seed}): Rs worst {:.2} % (low-speed periods from 0.5 s in; {:.2} % at their ends), ψf worst \
             {:.2} % (high-speed periods from 0.5 s in; {:.2} % over 1-60 s); angle over 1-60 s worst {worst:.2}°, \
             mean {mean:+.3}°, sd {sd:.3}°; {} faults",
            k.rs, k.rs_ends, k.psi_f, k.psi_f_all, k.faults
        );
    }
    // Each figure is a run's worst, and the statistics are over the runs. The default and the textbook
    // form are held to the bounds. The textbook form holds `ψf` exactly and meets them because
    // its noise's drift happens to follow the magnet; the default's walk of `ψf` with `Rs` meets them
    // with the materials' ratio at one temperature (−0.25), which reads better here than the ramp's
    // own (−0.2, 0.3 % more of `Rs` on average) and much better than −0.3 (1.9 % more): the walk's
    // share of the voltages at 800 rpm is half of `Rs`'s own, so a ratio off moves `Rs` by about twice
    // the magnet's share it got wrong (`sensorless_drive::adaptive`, *A magnet that warms with the
    // winding*).
    let of_group = |g: usize, f: Figure| {
        let runs = &tracked[g * SEEDS as usize..(g + 1) * SEEDS as usize];
        Statistics::of(&runs.iter().map(f).collect::<Vec<_>>()).unwrap()
    };
    for (g, estimator) in groups.iter().enumerate() {
        let bounded = g < 2;
        let figures: [(&str, Figure, f64); 5] = [
            ("Rs at 800 rpm (%)", |k| k.rs, 3.0),
            ("Rs at the periods' ends (%)", |k| k.rs_ends, 3.0),
            ("ψf at 3000 rpm (%)", |k| k.psi_f, 2.0),
            ("ψf over 1-60 s (%)", |k| k.psi_f_all, f64::INFINITY),
            ("angle over 1-60 s (°)", |k| k.angle.0, 1.0),
        ];
        println!("{estimator:?} over {SEEDS} seeds: mean / worst / p95 of each run's worst");
        for (figure, f, bound) in figures {
            let st = of_group(g, f);
            println!("  {figure}: {:.2} / {:.2} / {:.2}", st.mean, st.worst, st.p95);
            if bounded {
                assert!(st.worst <= bound, "{estimator:?}, {figure}: {st:?}");
            }
        }
        let (means, sds) = (of_group(g, |k| k.angle.1), of_group(g, |k| k.angle.2));
        println!(
            "  angle mean: worst {:+.3}°; angle sd: mean {:.3}°, worst {:.3}°",
            means.worst, sds.mean, sds.worst
        );
        let runs = &tracked[g * SEEDS as usize..(g + 1) * SEEDS as usize];
        assert_eq!(runs.iter().map(|k| k.faults).sum::<usize>(), 0, "{estimator:?}");
        if !bounded {
            let (rs, fitted) = (of_group(g, |k| k.rs), of_group(0, |k| k.rs));
            assert!(rs.mean > fitted.mean, "{estimator:?}: Rs {rs:?} against the default's ratio {fitted:?}");
        }
    }
    // The counter-case: the 4-state EKF keeps the nameplate Rs and ψf while the motor drifts.
    let fixed = &traces[singles + 1];
    let fs = &fixed.summary;
    let t0 = fs.run_start.unwrap();
    let first_fault = fs.faults.first().map(|f| f.t - t0);
    let (worst, mean, sd) = angle_stats(within(fixed, &[(1.0, first_fault.unwrap_or(60.0))]));
    let last_good = angle_stats(within(fixed, &[(40.5, 44.5)]));
    println!(
        "FourState (seed 1): {} faults ({:?}), the first after {first_fault:?} s of closed loop; angle before it worst \
         {worst:.2}°, mean {mean:+.3}°, sd {sd:.3}°; at 800 rpm over 40.5-44.5 s (Rs ×1.35, ψf ×0.93) worst {:.2}°, \
         mean {:+.2}°",
        fs.faults.len(),
        fs.faults.iter().map(|f| f.reason.name()).collect::<Vec<_>>(),
        last_good.0,
        last_good.1
    );
    assert!(!fs.faults.is_empty() && worst > 4.0, "{:?}, {worst}°", fs.faults);
}

#[test]
fn a_drift_out_of_range_is_refused_by_name() {
    use sensorless_sim::PlantFactors;
    let drift = |t: f64, rs: f64, psi_f: f64| {
        let mut s = Scenario::thermal();
        s.plant_drift.push((t, PlantFactors { rs, psi_f }));
        s.validate().map_err(|e| e.field)
    };
    assert_eq!(drift(61.0, 1.5, 0.9), Ok(()));
    assert_eq!(drift(59.0, 1.5, 0.9).unwrap_err(), "scenario.plant_drift[2].time");
    assert_eq!(drift(f64::NAN, 1.5, 0.9).unwrap_err(), "scenario.plant_drift[2].time");
    assert_eq!(drift(61.0, 0.0, 0.9).unwrap_err(), "scenario.plant_drift[2].rs");
    assert_eq!(drift(61.0, f64::INFINITY, 0.9).unwrap_err(), "scenario.plant_drift[2].rs");
    assert_eq!(drift(61.0, 1.5, -0.1).unwrap_err(), "scenario.plant_drift[2].psi_f");
    assert_eq!(drift(61.0, 1.5, 2.5).unwrap_err(), "scenario.plant_drift[2].psi_f");
    // `run` validates too: no run starts on a bad drift.
    let mut s = Scenario::thermal();
    s.plant_drift[1].1.psi_f = 0.0;
    let e = run(&SimConfig::chbeb2009(), &s).unwrap_err();
    assert!(e.to_string().contains("scenario.plant_drift[1].psi_f"), "{e}");
}
