//! One full controller sample (speed loop, current loop, modulation) in f32 and f64, with and without
//! dead-time compensation (1 µs at 5 kHz, 50 mA band), against a
//! hand-written minimal FOC step (Park, two plain PIs, inverse Park, sinusoidal duties: no limits, no
//! decoupling, no validation) that bounds what the full step could cost. Budget: Ts = 500 µs.
use criterion::{Criterion, criterion_group, criterion_main};
use foc_controller::{DeadTimeCompensation, FocConfig, FocController, FocInput};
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
            FocInput { i_ab, theta, omega: T::of(520.0), speed_ref: T::of(523.6) }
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
