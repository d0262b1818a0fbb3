//! Cost of the sensorless drive's per-sample work against the `Ts` = 500 µs budget. Run with
//! `cargo bench --bench drive`.
//!
//! The inputs are recorded, not synthetic: the `steps` scenario is simulated once (switching inverter,
//! saturating motor, 20 mA rms sensor noise) and its last 0.2 s at 4000 rpm under rated torque are
//! replayed.
//!
//! * `drive/ekf_step`: one measurement update plus one prediction of the salient EKF as the drive uses
//!   it (`exact`: the closed-form solution over the sample, the default, with its exact Jacobian), the
//!   previous default (`rk4x2`: RK4 with 2 sub-steps, Jacobian of that map) and the forward-Euler
//!   baseline, in f64 and f32. Target: ≤ 160 ns (f64) at RK4x2's accuracy or better.
//! * `drive/adaptive_step/f64`: the adaptive estimator (`Rs`, `ψf` and the load torque as states) through
//!   the estimator seam, as the drive builds it: update, prediction, gating and bounds, the parameters'
//!   Jacobian columns taken two samples ahead (two predictions and a second Jacobian more per step)
//!   and a held parameter's variance settling. Target: ≤ 250 ns (set before the columns were taken ahead).
//! * `drive/adaptive_at_estimate_step/f64`: the same with `AdaptiveSettings::at_estimate` (the textbook
//!   form: every column at the estimate, no settling), the baseline of the row above.
//! * `drive/load_step/f64`: the 5-state EKF with the load torque as a state, through the same seam.
//! * `drive/adaptive_step/f64/low_speed`: the adaptive estimator on the last 0.2 s of `low-speed`
//!   (100 rpm under rated torque), where it tests each sample for a jump of the load (a copy of the
//!   filter, and the test's Jacobian where the NIS allows a jump); `…/no_jump_test`, the same without
//!   the test (`load_jump: None`), its baseline.
//! * `drive/control_step`: the whole control step of the no_std core, [`Drive::step`]: sample checks and
//!   monitors, EKF prediction over the last period and update, speed and current loops, SVPWM; with
//!   the default (adaptive) estimator and with the 4-state EKF. Target: ≤ 250 ns (f64, 4-state).
//!
//! After the criterion measurements each case is timed once more over whole replays and printed with
//! its fraction of the 500 µs budget.
//!
//! With `DRIVE_BENCH_COUNT=control_step/f64` (any part of a row's name) the binary instead makes
//! [`COUNT_STEPS`] steps of each matching row through the out-of-line [`counted`] and exits, for
//! `valgrind --tool=callgrind --collect-atstart=no --toggle-collect=drive::counted`: the instructions
//! collected divided by [`COUNT_STEPS`] are the row's instructions per step.

use std::hint::black_box;
use std::time::Instant;

use criterion::Criterion;
use ekf::Ekf;
use foc_controller::FocConfig;
use nalgebra::SVector;
use pmsm_model::frames::AlphaBeta;
use pmsm_model::params::MotorParams;
use sensorless_drive::adaptive::{AdaptiveEstimator, AdaptiveSettings};
use sensorless_drive::load::{LoadSettings, LoadTorqueModel};
use sensorless_drive::{
    Discretisation, Drive, DriveSettings, EkfEstimator, EkfTuning, Estimator, EstimatorInput, MotorModel,
    PhaseKind, PmsmModel, Sample, Scalar, Seed,
};
use sensorless_sim::{Record, Scenario, SimConfig, run};

const TS: f64 = 500e-6;
const BUDGET_NS: f64 = 500e3;

/// The last 0.2 s of the `low-speed` scenario: 100 rpm at rated torque, where the adaptive estimator
/// tests each sample for a jump of the load.
fn low_speed_recording() -> Vec<Record> {
    let trace = run(&SimConfig::chbeb2009(), &Scenario::low_speed(100.0)).expect("the low-speed preset runs");
    let end = Scenario::low_speed(100.0).duration;
    trace.window(end - 0.2, end).copied().collect()
}

/// The last 0.2 s of the `steps` scenario: 4000 rpm at rated torque.
fn recording() -> Vec<Record> {
    let trace = run(&SimConfig::chbeb2009(), &Scenario::steps()).expect("the steps preset runs");
    let end = Scenario::steps().duration;
    trace.window(end - 0.2, end).copied().collect()
}

struct Replay<T: Scalar> {
    z: Vec<SVector<T, 2>>,
    u: Vec<SVector<T, 2>>,
    filter: Ekf<T, 4, 2>,
    model: PmsmModel<T>,
}

impl<T: Scalar> Replay<T> {
    fn new(records: &[Record], discretisation: Discretisation) -> Self {
        let tuning = EkfTuning::<T>::chbeb2009(T::of(0.02), T::of(40.0 / 4096.0));
        let model = PmsmModel::new(&MotorParams::<T>::chbeb2009(), discretisation).expect("valid model");
        let c = |x: f64| T::of(x);
        let z = records.iter().map(|r| SVector::<T, 2>::new(c(r.i_alpha_meas), c(r.i_beta_meas))).collect();
        let u = records.iter().map(|r| SVector::<T, 2>::new(c(r.v_alpha), c(r.v_beta))).collect();
        let r0 = &records[0];
        let omega = r0.speed_rpm * std::f64::consts::PI / 30.0 * 5.0;
        let x0 = SVector::<T, 4>::new(c(r0.i_alpha), c(r0.i_beta), c(omega), c(r0.theta));
        let p0 = model.seed_covariance(&tuning, tuning.min_seed_sigma, None);
        let q = model.process_noise(&tuning);
        let filter = Ekf::new(x0, p0, q, tuning.measurement_noise()).expect("valid filter");
        Self { z, u, filter, model }
    }

    /// Runs `n` steps, restarting the replay (and the filter) at the end of the recording.
    fn run(&self, n: u64) {
        let mut f = self.filter;
        let dt = T::of(TS);
        for k in 0..n as usize {
            let i = k % self.z.len();
            if i == 0 {
                f = self.filter;
            }
            // A rejected sample leaves the filter as it was; the replay simply carries on.
            let _ = black_box(f.update(&self.model, &self.z[i]));
            let _ = black_box(f.predict(&self.model, &self.u[i], dt));
        }
        black_box(f.state());
    }
}

/// An estimator with more states than the 4-state EKF, through the estimator seam, on the same
/// recording: one update plus one prediction per step, its own gating and bounds included. The
/// adaptive estimator (7 states: the load torque, `Rs` and `ψf` learned) and the 5-state EKF with the
/// load torque.
struct EstimatorReplay<E> {
    inputs: Vec<EstimatorInput<f64>>,
    estimator: E,
}

impl<E: Estimator<f64> + Clone> EstimatorReplay<E> {
    fn new(records: &[Record], mut estimator: E) -> Self {
        let r0 = &records[0];
        let omega = r0.speed_rpm * std::f64::consts::PI / 30.0 * 5.0;
        estimator
            .seed(Seed { angle: r0.theta, omega, sigma: 0.01, speed_sigma: Some(1.0), currents: None })
            .expect("a valid seed");
        // A record's voltage is the one held over the coming sample; the estimator's input is the
        // one held over the last, which led to the currents measured now.
        let inputs = records
            .windows(2)
            .map(|w| EstimatorInput {
                i_ab: AlphaBeta::new(w[1].i_alpha_meas, w[1].i_beta_meas),
                v_ab: Some(AlphaBeta::new(w[0].v_alpha, w[0].v_beta)),
                dt: TS,
            })
            .collect();
        Self { inputs, estimator }
    }

    /// Runs `n` steps, restarting the replay (and the estimator) at the end of the recording.
    fn run(&self, n: u64) {
        let mut e = self.estimator.clone();
        for k in 0..n as usize {
            let i = k % self.inputs.len();
            if i == 0 {
                e = self.estimator.clone();
            }
            let _ = black_box(e.update(&self.inputs[i]));
        }
        black_box(e.estimate());
    }
}

type AdaptiveReplay = EstimatorReplay<AdaptiveEstimator<f64>>;

impl AdaptiveReplay {
    /// The samples of one pass of the replay, those whose NIS let the test for a jump of the load run
    /// its Jacobian (above 4.5), and the jumps taken.
    fn jumps(&self) -> (usize, usize, u32) {
        let mut e = self.estimator.clone();
        let tested = self
            .inputs
            .iter()
            .filter(|i| e.update(i).ok().and_then(|x| x.nis).is_some_and(|n| n > 4.5))
            .count();
        (self.inputs.len(), tested, e.load_jumps())
    }
}
type LoadReplay = EstimatorReplay<EkfEstimator<f64, LoadTorqueModel<f64>, 5>>;
/// The estimators with more states than the 4-state EKF: the adaptive estimator with its default
/// settings and with `AdaptiveSettings::at_estimate`, and the 5-state one; the adaptive estimator at
/// 100 rpm with its default settings and without the test for a jump of the load.
type MoreStates = (AdaptiveReplay, AdaptiveReplay, LoadReplay, AdaptiveReplay, AdaptiveReplay);

struct ControlReplay<T: Scalar> {
    samples: Vec<Sample<T>>,
    drive: Drive<T>,
}

impl<T: Scalar> ControlReplay<T> {
    /// The replay through the default drive, or with `adaptive` off through the 4-state EKF's.
    fn new(records: &[Record], adaptive: bool) -> Self {
        // The replayed currents answer the recorded voltages, not this drive's (its integrators start
        // at zero), so the monitors are opened: the point is the cost of the running step.
        // The first wave's bench configuration: id = 0 (the drive's default is MTPA).
        let mut cfg = DriveSettings::<T> { foc: FocConfig::chbeb2009(), ..DriveSettings::chbeb2009() };
        cfg.monitor.nis_limit = T::of(1e30);
        // Nor the innovation gate: the replayed currents do not answer this drive's voltages.
        cfg.ekf.max_nis = T::of(1e30);
        // The largest trip the sensor's range allows (the replayed currents stay below 10 A).
        cfg.monitor.overcurrent = cfg.sensor.full_scale * T::of(0.99);
        // The loop cannot reach its reference on currents that do not answer it: no overload or stall.
        cfg.monitor.overload_time = T::of(1e30);
        cfg.monitor.stall_time = T::of(1e30);
        if !adaptive {
            cfg.adaptive = None;
        }
        let mut drive = Drive::new(cfg).expect("valid drive");
        let r0 = &records[0];
        let omega = r0.speed_rpm * std::f64::consts::PI / 30.0 * 5.0;
        drive.seed_running(T::of(r0.theta), T::of(0.01), T::of(omega)).expect("seeded");
        drive.set_speed_reference(T::of(omega));
        let samples = records
            .iter()
            .map(|r| {
                let abc = AlphaBeta::new(r.i_alpha_meas, r.i_beta_meas).to_abc();
                let currents = pmsm_model::frames::Abc::new(T::of(abc.a), T::of(abc.b), T::of(abc.c));
                Sample { currents, dc_voltage: T::of(316.0), dt: T::of(TS), ..Sample::default() }
            })
            .collect();
        let replay = Self { samples, drive };
        let mut d = replay.drive.clone();
        for s in &replay.samples {
            d.step(s);
        }
        assert_eq!(d.phase(), PhaseKind::Run, "the replay must keep the drive running");
        replay
    }

    fn run(&self, n: u64) {
        let mut d = self.drive.clone();
        for k in 0..n as usize {
            let i = k % self.samples.len();
            if i == 0 {
                d = self.drive.clone();
            }
            black_box(d.step(black_box(&self.samples[i])));
        }
    }
}

/// Mean time per step (ns) over `n` steps.
fn time_per_step(n: u64, f: impl Fn(u64)) -> f64 {
    f(n / 10);
    let start = Instant::now();
    f(n);
    start.elapsed().as_secs_f64() * 1e9 / n as f64
}

fn report(name: &str, ns: f64, target_ns: Option<f64>) {
    if cfg!(debug_assertions) {
        // `cargo test --benches` builds with the test profile: the figure only shows that the case runs.
        println!("{name}: {ns:.0} ns per step (test build, not representative; use `cargo bench`)");
        return;
    }
    let target = target_ns
        .map_or(String::new(), |t| format!(", target {t:.0} ns: {}", if ns <= t { "met" } else { "MISSED" }));
    println!(
        "{name}: {ns:.0} ns per step = {:.5} of the 500 µs budget (1/{:.0}){target}",
        ns / BUDGET_NS,
        BUDGET_NS / ns
    );
}

/// One row: its name under `drive/`, what it runs (`n` steps) and its target (ns, f64).
type Case<'a> = (String, Box<dyn Fn(u64) + 'a>, Option<f64>);

/// The EKF rows' replays: each discretisation in f64 and f32, by its short name.
type EkfReplays = Vec<(&'static str, Replay<f64>, Replay<f32>)>;

/// The whole step's replays, by the estimator's name: f64 and f32.
type ControlReplays = Vec<(&'static str, ControlReplay<f64>, ControlReplay<f32>)>;

/// The recorded inputs, ready to replay in every row.
fn setup() -> (EkfReplays, MoreStates, ControlReplays) {
    let rec = recording();
    let ekf = [
        ("exact", Discretisation::Exact),
        ("rk4x2", Discretisation::Rk4 { substeps: 2 }),
        ("euler", Discretisation::ForwardEuler),
    ]
    .into_iter()
    .map(|(name, d)| (name, Replay::new(&rec, d), Replay::new(&rec, d)))
    .collect();
    let s = DriveSettings::<f64>::chbeb2009();
    let adaptive =
        |a: AdaptiveSettings<f64>| AdaptiveEstimator::new(&s.motor, s.ekf, a).expect("valid estimator");
    let (fitted, at_estimate) =
        (adaptive(AdaptiveSettings::chbeb2009()), adaptive(AdaptiveSettings::chbeb2009().at_estimate()));
    let load =
        LoadTorqueModel::new(&s.motor, &s.ekf, LoadSettings::for_rated_torque(3.3)).expect("valid model");
    let load = EkfEstimator::new(load, s.ekf).expect("valid estimator");
    let low = low_speed_recording();
    let no_jump = adaptive(AdaptiveSettings { load_jump: None, ..AdaptiveSettings::chbeb2009() });
    let more = (
        EstimatorReplay::new(&rec, fitted.clone()),
        EstimatorReplay::new(&rec, at_estimate),
        EstimatorReplay::new(&rec, load),
        EstimatorReplay::new(&low, fitted),
        EstimatorReplay::new(&low, no_jump),
    );
    let control = [("adaptive", true), ("four_state", false)]
        .into_iter()
        .map(|(name, a)| (name, ControlReplay::new(&rec, a), ControlReplay::new(&rec, a)))
        .collect();
    (ekf, more, control)
}

fn cases<'a>(ekf: &'a EkfReplays, more: &'a MoreStates, control: &'a ControlReplays) -> Vec<Case<'a>> {
    let mut rows: Vec<Case<'a>> = Vec::new();
    for (name, r64, _) in ekf {
        let target = (*name == "exact").then_some(160.0);
        rows.push((format!("ekf_step/f64/{name}"), Box::new(|n| r64.run(n)), target));
    }
    for (name, _, r32) in ekf {
        rows.push((format!("ekf_step/f32/{name}"), Box::new(|n| r32.run(n)), None));
    }
    rows.push(("adaptive_step/f64".into(), Box::new(|n| more.0.run(n)), Some(250.0)));
    rows.push(("adaptive_at_estimate_step/f64".into(), Box::new(|n| more.1.run(n)), None));
    rows.push(("load_step/f64".into(), Box::new(|n| more.2.run(n)), None));
    rows.push(("adaptive_step/f64/low_speed".into(), Box::new(|n| more.3.run(n)), None));
    rows.push(("adaptive_step/f64/low_speed/no_jump_test".into(), Box::new(|n| more.4.run(n)), None));
    for (name, c64, _) in control {
        let target = (*name == "four_state").then_some(250.0);
        rows.push((format!("control_step/f64/{name}"), Box::new(|n| c64.run(n)), target));
    }
    for (name, _, c32) in control {
        rows.push((format!("control_step/f32/{name}"), Box::new(|n| c32.run(n)), None));
    }
    rows
}

fn benches(c: &mut Criterion) {
    let (ekf, more, control) = setup();
    let rows = cases(&ekf, &more, &control);
    let mut g = c.benchmark_group("drive");
    for (name, run, _) in &rows {
        g.bench_function(name, |b| b.iter_custom(|n| time(n, run)));
    }
    g.finish();

    const N: u64 = 200_000;
    for (name, run, target) in &rows {
        report(&format!("drive/{name}"), time_per_step(N, run), *target);
    }
    let (samples, tested, jumps) = more.3.jumps();
    println!(
        "drive/adaptive_step/f64/low_speed: of the replay's {samples} samples {tested} ran the load-jump test's Jacobian, {jumps} took a jump"
    );
}

fn time(n: u64, f: impl Fn(u64)) -> std::time::Duration {
    let start = Instant::now();
    f(n);
    start.elapsed()
}

/// Steps per row in the instruction-counting mode: the replay ten times.
const COUNT_STEPS: u64 = 4000;

/// `COUNT_STEPS` steps of one row, out of line: the unit callgrind collects.
#[inline(never)]
fn counted(run: &dyn Fn(u64)) {
    run(black_box(COUNT_STEPS));
}

fn main() {
    if let Ok(filter) = std::env::var("DRIVE_BENCH_COUNT") {
        let (ekf, more, control) = setup();
        for (name, run, _) in cases(&ekf, &more, &control).iter().filter(|r| r.0.contains(&filter)) {
            counted(run);
            println!("counted {COUNT_STEPS} steps of drive/{name}");
        }
        return;
    }
    let mut c = Criterion::default().configure_from_args();
    benches(&mut c);
    c.final_summary();
}
