//! One full controller sample (speed loop, current loop, modulation) in f32 and f64, with and without
//! dead-time compensation (1 µs at 5 kHz, 50 mA band), against a
//! hand-written minimal FOC step (Park, two plain PIs, inverse Park, sinusoidal duties: no limits, no
//! decoupling, no validation) that bounds what the full step could cost. Budget: Ts = 500 µs.
//!
//! And one tick of the hysteresis current controller (reference turned to the tick's angle, three
//! comparators, the state's volt-seconds), which runs at the fast rate: budget one tick, 1–10 µs.
use criterion::{Criterion, criterion_group, criterion_main};
use foc_controller::{
    CurrentControl, CurrentSample, DeadTimeCompensation, FocConfig, FocController, FocInput,
    HysteresisConfig, HysteresisController,
};
use pmsm_model::Real;
use pmsm_model::frames::{Abc, AlphaBeta, Dq, Rotation};
use std::hint::black_box;

/// A table of inputs around a 1000 rpm-like operating point, cycled through so that nothing is
/// hoisted out of the loop and the input's own trigonometry is not timed.
fn inputs<T: Real>() -> Vec<FocInput<T>> {
    (0..1024)
        .map(|k| {
            let theta = T::of(f64::from(k) * core::f64::consts::TAU / 1024.0);
            let (s, c) = theta.sin_cos();
            let i_ab = AlphaBeta::new(-T::of(5.0) * s, T::of(5.0) * c);
            FocInput { i_ab, theta, omega: T::of(520.0), speed_ref: T::of(523.6), dc_voltage: T::of(316.0) }
        })
        .collect()
}

fn full_step<T: Real>(c: &mut Criterion, name: &str, config: FocConfig<T>) {
    let mut foc = FocController::new(config).expect("preset is valid");
    let table = inputs::<T>();
    let mut k = 0usize;
    c.bench_function(name, |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(foc.step(black_box(table[k])))
        })
    });
}

/// Ticks of the hysteresis controller for a 5 A reference at 1000 rpm, the measured phase currents
/// cycled through a table that turns through a whole revolution (so that the comparators do switch).
fn hysteresis_tick<T: Real>(c: &mut Criterion, name: &str) {
    let config = HysteresisConfig { band: T::of(0.5), max_current: T::of(15.0) };
    let mut hysteresis = HysteresisController::new(config).expect("valid settings");
    let table: Vec<Abc<T>> = inputs::<T>().iter().map(|i| (i.i_ab * T::of(1.05)).to_abc()).collect();
    let sample = |h: &mut HysteresisController<T>| {
        let s = CurrentSample {
            i_ab: table[0].to_alpha_beta(),
            theta: T::zero(),
            omega: T::of(523.6),
            i_dq_ref: Dq::new(T::zero(), T::of(5.0)),
            dc_voltage: T::of(316.0),
        };
        h.sample(&s).expect("valid sample")
    };
    sample(&mut hysteresis);
    let hold = T::of(1e-6);
    let mut k = 0usize;
    c.bench_function(name, |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            // A new sample every 500 ticks, as in a drive, so that τ stays within one period.
            if k.is_multiple_of(512) {
                sample(&mut hysteresis);
            }
            black_box(hysteresis.tick(black_box(table[k]), hold))
        })
    });
}

/// The minimal baseline: what any FOC step must at least do.
struct Minimal {
    x: Dq<f64>,
}

impl Minimal {
    fn step(&mut self, i: FocInput<f64>) -> Abc<f64> {
        let r = Rotation::new(i.theta);
        let e = Dq::new(0.0, 2.0) - r.park(i.i_ab);
        self.x = self.x + e * 0.55;
        let v = r.inverse_park(e * 6.2 + self.x).to_abc();
        v.map(|p| 0.5 + p / 316.0)
    }
}

fn benches(c: &mut Criterion) {
    full_step::<f64>(c, "foc/step_f64", FocConfig::chbeb2009());
    full_step::<f32>(c, "foc/step_f32", FocConfig::chbeb2009());
    let dead_time = DeadTimeCompensation { dead_time: 1e-6, pwm_frequency: 5e3, current_band: 0.05 };
    full_step::<f64>(
        c,
        "foc/step_f64_dead_time",
        FocConfig::chbeb2009().with_dead_time_compensation(Some(dead_time)),
    );
    hysteresis_tick::<f64>(c, "foc/hysteresis_tick_f64");
    hysteresis_tick::<f32>(c, "foc/hysteresis_tick_f32");
    let mut m = Minimal { x: Dq::default() };
    let table = inputs::<f64>();
    let mut k = 0usize;
    c.bench_function("foc/minimal_baseline_f64", |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(m.step(black_box(table[k])))
        })
    });
}

criterion_group!(foc, benches);
criterion_main!(foc);
