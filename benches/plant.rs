//! Plant simulator cost: one RK4 sub-step, one simulated second of the drive plant on the switching
//! inverter (the averaged inverter as the baseline in the same group), and one pulse test on the
//! simulated probe (the unit of work of `sensorless detect`). Run with `cargo bench --bench plant`.
//!
//! The real-time factor is `1 s / (time of one simulated second)`; the target is ≥ 100× on one core with
//! the switching inverter and the saturating magnetics.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use pmsm_model::frames::{Abc, Dq};
use pmsm_model::inverter::PwmMode;
use pmsm_model::magnetics::{Linear, MagneticModel, SaturatingD};
use pmsm_model::mechanics::{Load, rpm_to_electrical};
use pmsm_model::params::{InverterParams, MotorParams, chbeb2009::TABLE_III};
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::{DEFAULT_MAX_SUBSTEP, RotorMode, Simulator};
use pulse_position::sim::SimProbe;
use pulse_position::{Detector, DetectorConfig};

fn substep(c: &mut Criterion) {
    let p = MotorParams::<f64>::chbeb2009();
    let mut g = c.benchmark_group("plant_substep");
    let v = Abc::new(100.0, -30.0, -70.0);
    let mut lin = Simulator::new(p, Linear::new(&p), RotorMode::Free);
    g.bench_function("rk4_linear_f64", |b| b.iter(|| lin.step_voltages(black_box(v), DEFAULT_MAX_SUBSTEP)));
    let mut sat = Simulator::new(p, SaturatingD::chbeb2009(), RotorMode::Free);
    g.bench_function("rk4_saturating_f64", |b| {
        b.iter(|| sat.step_voltages(black_box(v), DEFAULT_MAX_SUBSTEP))
    });
    let p32 = MotorParams::<f32>::chbeb2009();
    let mut lin32 = Simulator::new(p32, Linear::new(&p32), RotorMode::Free);
    let v32 = Abc::new(100.0_f32, -30.0, -70.0);
    g.bench_function("rk4_linear_f32", |b| b.iter(|| lin32.step_voltages(black_box(v32), 10e-6)));
    g.finish();
}

/// One simulated second: free rotor under a speed-proportional load, fed by a voltage vector locked
/// 90° ahead of the rotor (an open-loop stand-in for the controller), stepped at Ts = 500 µs.
fn one_second<M: MagneticModel<f64> + Clone>(mag: M, mode: PwmMode) -> f64 {
    let p = MotorParams::<f64>::chbeb2009();
    let inv = InverterParams::<f64>::chbeb2009();
    let mut sim = Simulator::new(p, mag, RotorMode::Free);
    sim.set_load(Load::proportional(TABLE_III.rated_torque, 1000.0));
    sim.set_speed(rpm_to_electrical(&p, 1000.0));
    let ts = TABLE_III.sampling_period;
    for _ in 0..(1.0 / ts) as usize {
        let theta = sim.angle_unwrapped() + 0.5 * sim.speed() * ts;
        let v = Dq::new(0.0, 75.0).to_alpha_beta(theta).to_abc();
        sim.step_pwm(v.map(|x| 0.5 + x / inv.dc_voltage()), &inv, mode, ts);
    }
    sim.speed()
}

fn simulated_second(c: &mut Criterion) {
    let p = MotorParams::<f64>::chbeb2009();
    let mut g = c.benchmark_group("plant_one_second");
    g.sample_size(10).measurement_time(Duration::from_secs(5));
    g.bench_function("switching_linear", |b| b.iter(|| one_second(Linear::new(&p), PwmMode::Switching)));
    g.bench_function("switching_saturating", |b| {
        b.iter(|| one_second(SaturatingD::chbeb2009(), PwmMode::Switching))
    });
    g.bench_function("averaged_linear_baseline", |b| {
        b.iter(|| one_second(Linear::new(&p), PwmMode::Averaged))
    });
    g.finish();

    // The same run timed once more, to print the real-time factor criterion does not show.
    let start = Instant::now();
    black_box(one_second(SaturatingD::chbeb2009(), PwmMode::Switching));
    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "plant, switching inverter, saturating magnetics: real-time factor {:.0}x (1 s in {:.1} ms)",
        1.0 / secs,
        secs * 1e3
    );
}

/// One pulse test with the detector's defaults (12 short and 18 long pulses, each followed by its decay:
/// the opposite vector, then the 1 µs regulator) on the locked saturating motor, read through a 12-bit
/// sensor with 20 mA of noise.
fn pulse_test(c: &mut Criterion) {
    let p = MotorParams::<f64>::chbeb2009();
    let vdc = InverterParams::<f64>::chbeb2009().dc_voltage();
    let detector = Detector::new(DetectorConfig::default()).expect("the default detector");
    let mut g = c.benchmark_group("pulse_test");
    g.bench_function("detect_saturating_20mA", |b| {
        b.iter(|| {
            let mut sim = Simulator::new(p, SaturatingD::chbeb2009(), RotorMode::Locked);
            sim.set_angle(black_box(1.0));
            let sensor = CurrentSensor::new(CurrentSensorSpec::adc12(0.02), 7).expect("a valid sensor");
            let mut probe = SimProbe::new(sim, vdc).with_sensor(sensor);
            detector.detect(&mut probe).expect("a detection").angle_mod_pi
        })
    });
    g.finish();
}

criterion_group!(benches, substep, simulated_second, pulse_test);
criterion_main!(benches);
