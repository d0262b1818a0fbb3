//! One full controller sample (speed loop, current loop, modulation) in f32 and f64, with and without
//! dead-time compensation (1 µs at 5 kHz, 50 mA band), against a
//! hand-written minimal FOC step (Park, two plain PIs, inverse Park, sinusoidal duties: no limits, no
//! decoupling, no validation) that bounds what the full step could cost. Budget: Ts = 500 µs.
//!
//! And one tick of the hysteresis current controller (reference turned to the tick's angle, three
//! comparators, the state's volt-seconds), which runs at the fast rate: budget one tick, 1–10 µs.
//!
//! Field weakening (MTPA, the recommended settings): the full step below base speed (one voltage
//! check of MTPA at `Im` is all it adds) and at 8000 rpm asking for more speed (the worst case: the
//! envelope's search for MTPV and its circle crossing, then the amplitude for the torque given, for the
//! speed loop's anti-windup); and the reference alone at a partial torque above base speed (the
//! envelope and the root for the torque asked).
use criterion::{Criterion, criterion_group, criterion_main};
use foc_controller::{
    CurrentControl, CurrentSample, CurrentStrategy, DeadTimeCompensation, FieldWeakening,
    FieldWeakeningReference, FocConfig, FocController, FocInput, HysteresisConfig, HysteresisController,
    Machine,
};
use pmsm_model::Real;
use pmsm_model::frames::{Abc, AlphaBeta, Dq, Rotation};
use pmsm_model::params::MotorParams;
use std::hint::black_box;

/// A table of inputs around a 1000 rpm-like operating point, cycled through so that nothing is
/// hoisted out of the loop and the input's own trigonometry is not timed.
fn inputs<T: Real>() -> Vec<FocInput<T>> {
    inputs_at(T::of(520.0), T::of(523.6))
}

/// The same table at the electrical speed `omega` and speed reference `speed_ref` (rad/s).
fn inputs_at<T: Real>(omega: T, speed_ref: T) -> Vec<FocInput<T>> {
    (0..1024)
        .map(|k| {
            let theta = T::of(f64::from(k) * core::f64::consts::TAU / 1024.0);
            let (s, c) = theta.sin_cos();
            let i_ab = AlphaBeta::new(-T::of(5.0) * s, T::of(5.0) * c);
            FocInput {
                i_ab,
                theta,
                omega,
                speed_ref,
                dc_voltage: T::of(316.0),
                v_injection: Default::default(),
            }
        })
        .collect()
}

fn full_step<T: Real>(c: &mut Criterion, name: &str, config: FocConfig<T>) {
    full_step_on(c, name, config, inputs::<T>());
}

fn full_step_on<T: Real>(c: &mut Criterion, name: &str, config: FocConfig<T>, table: Vec<FocInput<T>>) {
    let mut foc = FocController::new(config).expect("preset is valid");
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
            v_injection: Default::default(),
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
    let weakened = FocConfig::chbeb2009()
        .with_strategy(CurrentStrategy::Mtpa)
        .with_field_weakening(Some(FieldWeakening::recommended()));
    full_step::<f64>(c, "foc/step_f64_field_weakening_base", weakened);
    // 8000 rpm asked for 8400: the speed loop at Im, the torque cut at MTPV every sample.
    let w = 8000.0 / 60.0 * core::f64::consts::TAU * 5.0;
    full_step_on::<f64>(c, "foc/step_f64_field_weakening_mtpv", weakened, inputs_at(w, 1.05 * w));
    let m = Machine::from_params(&MotorParams::chbeb2009());
    let fw = FieldWeakeningReference::new(&m, CurrentStrategy::Mtpa).expect("valid motor");
    c.bench_function("foc/field_weakening_reference_f64", |b| {
        b.iter(|| black_box(fw.point(black_box(4.0), black_box(w), black_box(173.0), 15.0)))
    });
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
