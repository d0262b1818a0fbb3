//! Inverter voltages, switching against averaged PWM, dead time, and the current sensor model.

use pmsm_model::frames::{Abc, Dq};
use pmsm_model::inverter::{Carrier, PwmMode, SwitchState, averaged_phase_voltages};
use pmsm_model::magnetics::Linear;
use pmsm_model::params::{InverterParams, MotorParams};
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use proptest::prelude::*;

#[test]
fn active_vectors_lie_on_their_axes_with_two_thirds_of_the_dc_link() {
    for (k, s) in SwitchState::ACTIVE.into_iter().enumerate() {
        let v = s.phase_voltages(300.0_f64);
        assert!((v.a + v.b + v.c).abs() < 1e-12, "floating neutral: zero-sum phase voltages");
        let ab = v.to_alpha_beta();
        assert!((ab.norm() - 200.0).abs() < 1e-12);
        let expect = (60.0 * k as f64).to_radians();
        assert!(pmsm_model::frames::angle_diff(ab.angle(), expect).abs() < 1e-12, "{s}");
        assert_eq!(s.opposite().phase_voltages(300.0), -v);
    }
    assert_eq!(SwitchState::S000.phase_voltages(300.0_f64), Abc::default());
    assert_eq!(SwitchState::S111.phase_voltages(300.0_f64), Abc::default());
    assert_eq!(SwitchState::from_bits(0b001).to_string(), "001");
}

proptest! {
    /// Over any whole number of carrier periods, the switching inverter's volt-seconds equal the
    /// averaged model's, for any duties (no dead time): the carrier edges are exact.
    #[test]
    fn switching_volt_seconds_equal_the_average(da in 0.0..1.0f64, db in 0.0..1.0f64, dc in 0.0..1.0f64, periods in 1usize..4) {
        let inv = InverterParams::new(316.0, 5e3, 0.0).unwrap();
        let carrier = Carrier::new(inv.pwm_period(), 0.0);
        let duties = Abc::new(da, db, dc);
        let mut volt_seconds = Abc::<f64>::default();
        let mut segs = [(0.0, SwitchState::S000); 7];
        for k in 0..periods {
            let start = k as f64 * inv.pwm_period();
            let n = carrier.segments(start, start, start + inv.pwm_period(), duties, Abc::default(), &mut segs);
            let mut t = start;
            for &(end, s) in &segs[..n] {
                volt_seconds = volt_seconds + s.phase_voltages(inv.dc_voltage()) * (end - t);
                t = end;
            }
        }
        let avg = averaged_phase_voltages(duties, inv.dc_voltage(), 0.0, Abc::default())
            * (periods as f64 * inv.pwm_period());
        let d = volt_seconds - avg;
        prop_assert!(d.a.abs() < 1e-12 && d.b.abs() < 1e-12 && d.c.abs() < 1e-12);
    }
}

#[test]
fn switching_and_averaged_plants_track_each_other() {
    // Over 20 ms at 1000 rpm the switching plant's currents ripple around the averaged plant's. Sampled
    // every Ts = 2.5 carrier periods, the samples fall alternately on the period start and its middle:
    // the centres of the zero vectors, where centre-aligned PWM ripple crosses its mean. So the sampled
    // currents agree with the averaged plant far better than the ≈ 1 A peak ripple.
    let p = MotorParams::<f64>::chbeb2009();
    let inv = InverterParams::<f64>::chbeb2009();
    let omega = pmsm_model::mechanics::rpm_to_electrical(&p, 1000.0);
    let mk = || {
        let mut s = Simulator::new(p, Linear::new(&p), RotorMode::FixedSpeed);
        s.set_speed(omega);
        s
    };
    let (mut sw, mut av) = (mk(), mk());
    let (ts, mut worst, mut mean_q) = (500e-6, 0.0_f64, 0.0);
    let n = 40;
    for _ in 0..n {
        // Voltage vector locked on q at the angle mid-sample, as a controller would command.
        let theta = sw.angle_unwrapped() + 0.5 * omega * ts;
        let v = Dq::new(-5.0, 60.0).to_alpha_beta(theta).to_abc();
        let duties = v.map(|x| 0.5 + x / inv.dc_voltage());
        sw.step_pwm(duties, &inv, PwmMode::Switching, ts);
        av.step_pwm(duties, &inv, PwmMode::Averaged, ts);
        let d = sw.currents_dq() - av.currents_dq();
        worst = worst.max(d.norm());
        mean_q += d.q / n as f64;
    }
    println!(
        "switching vs averaged: worst {worst:.3} A, mean q offset {mean_q:.4} A, iq {:.3} A",
        av.currents_dq().q
    );
    assert!((sw.time() - av.time()).abs() < 1e-15 && (sw.time() - n as f64 * ts).abs() < 1e-12);
    assert!(worst < 0.02, "sampled difference {worst} A");
    assert!(mean_q.abs() < 0.005, "mean offset {mean_q} A");
    assert!(av.currents_dq().q > 1.0, "the test must drive current");
}

#[test]
fn dead_time_reduces_the_voltage_against_the_current() {
    let inv = InverterParams::<f64>::new(316.0, 5e3, 2e-6).unwrap();
    let carrier = Carrier::new(inv.pwm_period(), inv.dead_time());
    let (on, off) = carrier.high_interval(0.0, 0.5, 3.0);
    let (on0, off0) = Carrier::new(inv.pwm_period(), 0.0).high_interval(0.0, 0.5, 3.0);
    assert!(((off - on) - (off0 - on0 - 2e-6)).abs() < 1e-15, "positive current loses td of on-time");
    let (on, off) = carrier.high_interval(0.0, 0.5, -3.0);
    assert!(((off - on) - (off0 - on0 + 2e-6)).abs() < 1e-15, "negative current gains td");
    // Averaged: a phase carrying positive current loses td·fc·Vdc = 3.16 V of pole voltage and the
    // two negative ones gain as much, so the line voltage a−b drops by 6.32 V.
    let v =
        averaged_phase_voltages(Abc::new(0.5, 0.5, 0.5), 316.0_f64, 2e-6 * 5e3, Abc::new(1.0, -0.5, -0.5));
    assert!((v.a - v.b - (-2.0 * 3.16)).abs() < 1e-9, "{v:?}");
}

#[test]
fn sensor_noise_is_seeded_gaussian_and_the_adc_quantizes() {
    let spec = CurrentSensorSpec::<f64>::adc12(0.02);
    let mut s1 = CurrentSensor::new(spec, 42).unwrap();
    let mut s2 = CurrentSensor::new(spec, 42).unwrap();
    let lsb = spec.lsb();
    assert!((lsb - 40.0 / 4096.0).abs() < 1e-15);
    let n = 200_000;
    let (mut sum, mut sum2) = (0.0, 0.0);
    for _ in 0..n {
        let a = s1.measure_one(1.234);
        assert_eq!(a, s2.measure_one(1.234), "same seed, same stream");
        let k = a / lsb;
        assert!((k - k.round()).abs() < 1e-9, "on the ADC grid");
        sum += a - 1.234;
        sum2 += (a - 1.234).powi(2);
    }
    let mean = sum / n as f64;
    // Quantization adds lsb²/12 to the variance.
    let rms = (sum2 / n as f64 - mean * mean).sqrt();
    let expect = (0.02f64.powi(2) + lsb * lsb / 12.0).sqrt();
    assert!(mean.abs() < 3.0 * lsb / (n as f64).sqrt() + 2e-4, "mean {mean}");
    assert!((rms - expect).abs() < 0.02 * expect, "rms {rms} vs {expect}");
    let gain_err = CurrentSensorSpec::<f64> { gain: 1.02, offset: 0.1, ..CurrentSensorSpec::ideal() };
    let mut g = CurrentSensor::new(gain_err, 0).unwrap();
    assert!((g.measure_one(5.0) - 5.2).abs() < 1e-12);
    assert_eq!(
        CurrentSensor::new(CurrentSensorSpec { noise_rms: -1.0, ..spec }, 0).unwrap_err().field,
        "noise_rms"
    );
    assert_eq!(CurrentSensor::new(CurrentSensorSpec { gain: 0.0, ..spec }, 0).unwrap_err().field, "gain");
}
