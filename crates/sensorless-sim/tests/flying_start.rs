//! Catching a turning rotor on the simulated drive (switching inverter, saturating motor, 20 mA rms
//! noise, 12-bit ADC, 1 µs dead time compensated): the grid of coasting speeds and angles, a rotor too
//! slow to read, a windmilling load and a restart after a trip. Run with `-- --nocapture` to see the
//! figures `docs/results.md` reports.

mod common;

use common::parallel_map;
use sensorless_drive::PhaseKind;
use sensorless_sim::sweep::Statistics;
use sensorless_sim::{Record, Scenario, SimConfig, Trace, run};

/// The drive of the issue: the preset with 1 µs of dead time, compensated.
fn drive() -> SimConfig {
    SimConfig::chbeb2009().with_dead_time(1e-6).unwrap()
}

/// The records from `t0` (inclusive) to `t1` (exclusive).
fn between(records: &[Record], t0: f64, t1: f64) -> impl Iterator<Item = &Record> {
    records.iter().filter(move |r| r.t >= t0 - 1e-9 && r.t < t1 - 1e-9)
}

/// The figures of one catch.
#[derive(Debug, Clone, Copy)]
struct Catch {
    rpm: f64,
    deg: f64,
    /// From the drive's start to its first closed-loop period (s).
    control_after: f64,
    /// Largest true phase current from the start until 20 ms of control (A).
    peak_current: f64,
    /// Largest angle error over the first 20 ms of control, and from then on (degrees).
    error_first_20ms: f64,
    error_after_20ms: f64,
    /// The seed's error against the truth (degrees).
    seed_error: f64,
    faults: usize,
    detections: usize,
}

fn catch(rpm: f64, deg: f64, seed: u64) -> Catch {
    let mut cfg = drive();
    cfg.seed = seed;
    let mut sc = Scenario::flying_start(rpm, deg.to_radians());
    // Hold the speed it was caught at: the catch, not the speed loop, is under test.
    sc.speed_profile = vec![(0.0, rpm)];
    sc.duration = 0.1;
    sc.steady_window = None;
    let t = run(&cfg, &sc).unwrap();
    let s = &t.summary;
    let t0 = s.run_start.unwrap_or(f64::INFINITY);
    let worst = |it: &mut dyn Iterator<Item = &Record>| {
        it.map(|r| r.angle_error.abs().to_degrees()).fold(0.0, f64::max)
    };
    Catch {
        rpm,
        deg,
        control_after: t0,
        peak_current: between(&t.records, 0.0, t0 + 0.02).map(|r| r.i_peak).fold(0.0, f64::max),
        error_first_20ms: worst(&mut between(&t.records, t0, t0 + 0.02)),
        error_after_20ms: worst(&mut between(&t.records, t0 + 0.02, f64::INFINITY)),
        seed_error: s.catches.last().and_then(|c| c.angle_error_deg).unwrap_or(f64::NAN),
        faults: s.faults.len(),
        detections: s.detections.len(),
    }
}

/// Noise seeds per case of the sweep.
const SEEDS: u64 = 20;

/// From every coasting speed in ±(50…4000) rpm and every angle on a 30° grid, on 20 seeds of the
/// sensor noise each (2880 catches): control within 50 ms, no pulse test, no fault, the current below
/// the motor's limit and the angle within 5° from 20 ms of control on. One catch (−300 rpm, 270°,
/// seed 1388) once tripped the open-phase check: the current vector stood still in the stator frame
/// for 6 ms as the speed loop took up the catch, a healthy phase near zero all along.
#[test]
fn every_coasting_rotor_is_caught() {
    let speeds = [50.0, 100.0, 300.0, 1000.0, 2000.0, 4000.0];
    let signed: Vec<f64> = speeds.iter().flat_map(|n| [*n, -n]).collect();
    let mut cases = Vec::new();
    for (k, &n) in signed.iter().enumerate() {
        for a in 0..12_u32 {
            let case = (k * 12 + a as usize) as u64;
            for seed in 1..=SEEDS {
                cases.push((n, f64::from(a * 30_u32), case * SEEDS + seed));
            }
        }
    }
    let results = parallel_map(&cases, |&(n, deg, seed)| catch(n, deg, seed));
    let limit = drive().foc.max_current;
    println!(
        "over 12 angles × {SEEDS} seeds × both directions: mean / worst / p95\n\
         rpm     control ms              peak A              seed err °          err first 20 ms °      after 20 ms °"
    );
    for &n in &speeds {
        let row: Vec<&Catch> = results.iter().filter(|c| c.rpm.abs() == n).collect();
        let stats = |f: fn(&Catch) -> f64| {
            let s = Statistics::of(&row.iter().map(|c| f(c)).collect::<Vec<_>>()).expect("finite figures");
            format!("{:>6.2} / {:>6.2} / {:>6.2}", s.mean, s.worst, s.p95)
        };
        println!(
            "±{n:<6} {}  {}  {}  {}  {}",
            stats(|c| c.control_after * 1e3),
            stats(|c| c.peak_current),
            stats(|c| c.seed_error.abs()),
            stats(|c| c.error_first_20ms),
            stats(|c| c.error_after_20ms),
        );
    }
    for c in &results {
        let at = format!("{} rpm, {}°: {c:?}", c.rpm, c.deg);
        assert_eq!(c.faults, 0, "{at}");
        assert_eq!(c.detections, 0, "a pulse test on a turning rotor: {at}");
        assert!(c.control_after <= 0.05, "{at}");
        assert!(c.peak_current < limit, "{at}");
        assert!(c.error_after_20ms <= 5.0, "{at}");
    }
}

/// A rotor too slow for its back-EMF to be read (12 rpm: between the pulse test's limit and what the
/// shorts can read) is braked by shorting the winding, and the pulse test runs only once the rotor is
/// below the limit.
#[test]
fn a_rotor_too_slow_to_read_is_braked_then_tested() {
    for (k, &n) in [12.0, -12.0].iter().enumerate() {
        let mut cfg = drive();
        cfg.seed = 40 + k as u64;
        let mut sc = Scenario::flying_start(n, 1.0);
        sc.speed_profile = vec![(0.0, 500.0)];
        sc.duration = 0.3;
        sc.steady_window = None;
        let t = run(&cfg, &sc).unwrap();
        let s = &t.summary;
        let motor = &cfg.motor;
        let limit = cfg.catch.unwrap().motion.rest_speed * 30.0 / core::f64::consts::PI / motor.np();
        let d = s.detections.first();
        println!(
            "{n} rpm: verdicts {:?}, pulse test at {:.2} rpm (limit {limit:.2}), error {:.2}°, control at {:.1} ms",
            s.catches.iter().map(|c| c.verdict).collect::<Vec<_>>(),
            d.map_or(f64::NAN, |d| d.speed_rpm),
            d.and_then(|d| d.error_deg).unwrap_or(f64::NAN),
            s.run_start.unwrap_or(f64::NAN) * 1e3,
        );
        assert!(s.faults.is_empty(), "{n} rpm: {:?}", s.faults);
        assert_eq!(s.catches[0].verdict, "unreadable", "{n} rpm: {:?}", s.catches);
        assert_eq!(s.catches.last().unwrap().verdict, "at-rest", "{n} rpm: {:?}", s.catches);
        assert_eq!(s.detections.len(), 1, "{n} rpm");
        let d = &s.detections[0];
        assert!(d.speed_rpm.abs() <= limit, "{n} rpm: pulse test at {} rpm (limit {limit})", d.speed_rpm);
        assert!(d.error_deg.unwrap().abs() <= 5.0, "{n} rpm: {d:?}");
        assert!(s.run_start.unwrap() < 0.15, "{n} rpm");
        assert_eq!(s.final_phase, PhaseKind::Run);
    }
}

/// The current limit of the speed loop with what rides on it: the saliency tracker's square wave at low
/// speed (`V Ts / (2 Ld)` on the linear model, with 30 % for the saturated d axis) and the PWM ripple.
/// A spike is a current above it.
fn current_bound() -> f64 {
    let cfg = drive();
    let square = cfg.injection.map_or(0.0, |i| i.voltage * cfg.sample_time() / (2.0 * cfg.motor.ld()));
    cfg.foc.max_current + 1.3 * square + 0.5
}

fn trace_of(sc: &Scenario) -> Trace {
    run(&drive(), sc).unwrap()
}

/// Coasting backwards at 1000 rpm with a +1000 rpm reference: through zero without a fault, a spike
/// beyond the current limit and its ripple, or a lost lock.
#[test]
fn a_rotor_coasting_backwards_is_brought_through_zero() {
    let t = trace_of(&Scenario::flying_start(-1000.0, 1.0));
    let s = &t.summary;
    let t0 = s.run_start.unwrap();
    let worst = between(&t.records, t0 + 0.02, f64::INFINITY)
        .map(|r| r.angle_error.abs().to_degrees())
        .fold(0.0, f64::max);
    println!(
        "flying start −1000 → +1000 rpm: control at {:.1} ms, peak {:.2} A, worst error after 20 ms {worst:.2}°, final {:.1} rpm",
        t0 * 1e3,
        s.peak_current,
        s.final_speed_rpm
    );
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    assert!(worst <= 5.0);
    assert!((s.final_speed_rpm - 1000.0).abs() < 10.0);
    assert!(s.peak_current < current_bound(), "{} A", s.peak_current);
}

/// A windmilling fan: the load holds the rotor at −1500 rpm; the drive catches it and brings it through
/// zero to +1000 rpm against 3.9 N m, with no fault and no lost lock.
#[test]
fn a_windmilling_rotor_is_brought_to_speed_against_its_load() {
    let t = trace_of(&Scenario::windmill());
    let s = &t.summary;
    let t0 = s.run_start.unwrap();
    let worst = between(&t.records, t0 + 0.02, f64::INFINITY)
        .map(|r| r.angle_error.abs().to_degrees())
        .fold(0.0, f64::max);
    let zero = t.records.iter().find(|r| r.phase == PhaseKind::Run && r.speed_rpm > 0.0).map(|r| r.t);
    println!(
        "windmill −1500 → +1000 rpm: control at {:.1} ms, through zero at {:.3} s, peak {:.2} A, worst error {worst:.2}°, mean speed {:.1} rpm, final {:.1} rpm",
        t0 * 1e3,
        zero.unwrap_or(f64::NAN),
        s.peak_current,
        s.speed_mean_rpm.unwrap_or(f64::NAN),
        s.final_speed_rpm
    );
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    assert_eq!(s.catches[0].verdict, "turning");
    assert!(s.detections.is_empty());
    assert!(worst <= 5.0);
    assert!((s.speed_mean_rpm.unwrap() - 1000.0).abs() < 5.0);
    assert!(s.peak_current < current_bound(), "{} A", s.peak_current);
}

/// A trip at 2000 rpm (a sensor glitch reads 25 A): the drive waits out its restart delay with the gates
/// off, catches the rotor that still turns, and has control again within 100 ms of the fault.
#[test]
fn after_a_trip_the_still_turning_rotor_is_caught() {
    let t = trace_of(&Scenario::trip_restart());
    let s = &t.summary;
    assert_eq!(s.faults.len(), 1, "{:?}", s.faults);
    let fault = s.faults[0].t;
    let back = t.records.iter().find(|r| r.t > fault && r.phase == PhaseKind::Run).map(|r| r.t).unwrap();
    let caught = s.catches.last().unwrap();
    let worst = between(&t.records, back + 0.02, f64::INFINITY)
        .map(|r| r.angle_error.abs().to_degrees())
        .fold(0.0, f64::max);
    println!(
        "trip at {fault:.4} s: control again after {:.1} ms at {:.0} rpm (seed error {:.2}°), worst error after 20 ms {worst:.2}°, final {:.1} rpm",
        (back - fault) * 1e3,
        caught.speed_rpm,
        caught.angle_error_deg.unwrap_or(f64::NAN),
        s.final_speed_rpm
    );
    assert_eq!(caught.verdict, "turning");
    assert!(caught.speed_rpm > 1500.0, "the rotor still turns: {caught:?}");
    assert!(back - fault < 0.1);
    assert!(worst <= 5.0);
    assert_eq!(s.detections.len(), 1, "only the start's: {:?}", s.detections);
    assert!((s.final_speed_rpm - 2000.0).abs() < 10.0);
}
