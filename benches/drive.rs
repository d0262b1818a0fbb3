//! Cost of the sensorless drive's per-sample work against the `Ts` = 500 µs budget. Run with
//! `cargo bench --bench drive`.
//!
//! The inputs are recorded, not synthetic: the `steps` scenario is simulated once (switching inverter,
//! saturating motor, 20 mA rms sensor noise) and its last 0.2 s at 4000 rpm under rated torque are
//! replayed.
//!
//! * `drive/ekf_step`: one measurement update plus one prediction of the salient EKF as the drive uses
//!   it (RK4, 2 sub-steps, analytic Jacobian of the discrete map), and the forward-Euler baseline, in
//!   f64 and f32. Targets: ≤ 400 ns (f64).
//! * `drive/control_step`: the whole control step of the no_std core, [`Drive::step`]: sample checks and
//!   monitors, EKF prediction over the last period and update, speed and current loops, SVPWM. Target:
//!   ≤ 1 µs (f64).
//!
//! After the criterion measurements each case is timed once more over whole replays and printed with
//! its fraction of the 500 µs budget.

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use ekf::Ekf;
use foc_controller::FocConfig;
use nalgebra::SVector;
use pmsm_model::frames::AlphaBeta;
use pmsm_model::params::MotorParams;
use sensorless_drive::{
    Discretisation, Drive, DriveSettings, EkfTuning, MotorModel, PhaseKind, PmsmModel, Sample, Scalar,
};
use sensorless_sim::{Record, Scenario, SimConfig, run};

const TS: f64 = 500e-6;
const BUDGET_NS: f64 = 500e3;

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

struct ControlReplay<T: Scalar> {
    samples: Vec<Sample<T>>,
    drive: Drive<T>,
}

impl<T: Scalar> ControlReplay<T> {
    fn new(records: &[Record]) -> Self {
        // The replayed currents answer the recorded voltages, not this drive's (its integrators start
        // at zero), so the monitors are opened: the point is the cost of the running step.
        // The first wave's bench configuration: id = 0 (the drive's default is MTPA).
        let mut cfg = DriveSettings::<T> { foc: FocConfig::chbeb2009(), ..DriveSettings::chbeb2009() };
        cfg.monitor.nis_limit = T::of(1e30);
        cfg.monitor.overcurrent = T::of(1e6);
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

fn benches(c: &mut Criterion) {
    let rec = recording();
    let rk4_64 = Replay::<f64>::new(&rec, Discretisation::default());
    let euler_64 = Replay::<f64>::new(&rec, Discretisation::ForwardEuler);
    let rk4_32 = Replay::<f32>::new(&rec, Discretisation::default());
    let euler_32 = Replay::<f32>::new(&rec, Discretisation::ForwardEuler);
    let control_64 = ControlReplay::<f64>::new(&rec);
    let control_32 = ControlReplay::<f32>::new(&rec);

    let mut g = c.benchmark_group("drive");
    g.bench_function("ekf_step/f64/rk4x2", |b| b.iter_custom(|n| time(n, |n| rk4_64.run(n))));
    g.bench_function("ekf_step/f64/euler", |b| b.iter_custom(|n| time(n, |n| euler_64.run(n))));
    g.bench_function("ekf_step/f32/rk4x2", |b| b.iter_custom(|n| time(n, |n| rk4_32.run(n))));
    g.bench_function("ekf_step/f32/euler", |b| b.iter_custom(|n| time(n, |n| euler_32.run(n))));
    g.bench_function("control_step/f64", |b| b.iter_custom(|n| time(n, |n| control_64.run(n))));
    g.bench_function("control_step/f32", |b| b.iter_custom(|n| time(n, |n| control_32.run(n))));
    g.finish();

    const N: u64 = 200_000;
    report("drive/ekf_step/f64/rk4x2", time_per_step(N, |n| rk4_64.run(n)), Some(400.0));
    report("drive/ekf_step/f64/euler", time_per_step(N, |n| euler_64.run(n)), None);
    report("drive/ekf_step/f32/rk4x2", time_per_step(N, |n| rk4_32.run(n)), None);
    report("drive/ekf_step/f32/euler", time_per_step(N, |n| euler_32.run(n)), None);
    report("drive/control_step/f64", time_per_step(N, |n| control_64.run(n)), Some(1000.0));
    report("drive/control_step/f32", time_per_step(N, |n| control_32.run(n)), None);
}

fn time(n: u64, f: impl Fn(u64)) -> std::time::Duration {
    let start = Instant::now();
    f(n);
    start.elapsed()
}

criterion_group!(drive, benches);
criterion_main!(drive);
