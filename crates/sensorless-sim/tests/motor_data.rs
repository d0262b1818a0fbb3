//! Motor data the pulse test cannot work with is refused with the reason, before anything moves; an
//! inverse-saliency rotor (`Ld > Lq`) is handled: the drive starts it from every angle, and the pulse test
//! reads its inductances on the right axes.

use foc_controller::{CurrentStrategy, FocConfig, Machine, Tuning};
use pmsm_model::params::{MotorParams, MotorSpec};
use sensorless_sim::sweep::parallel_map;
use sensorless_sim::{Mismatch, Scenario, SimConfig, SimError, run};

fn with_motor(spec: MotorSpec<f64>) -> SimConfig {
    let mut cfg = SimConfig::chbeb2009();
    cfg.motor = MotorParams::new(spec).unwrap();
    cfg.foc = FocConfig::tuned(Machine::from_params(&cfg.motor), 316.0, 500e-6, 15.0, Tuning::chbeb2009())
        .unwrap()
        .with_strategy(CurrentStrategy::Mtpa);
    cfg
}

#[test]
fn an_inverse_saliency_rotor_starts_from_every_angle() {
    let t = MotorParams::<f64>::chbeb2009().spec();
    let mut cfg = with_motor(MotorSpec { ld: t.lq, lq: t.ld, ..t });
    // With Ld > Lq, MTPA asks for positive id, which adds to the magnet's flux and saturates the d axis
    // that the linear EKF model does not know (its NIS window trips at 51 ms); id = 0 keeps out of it.
    cfg.foc = cfg.foc.with_strategy(CurrentStrategy::ZeroD);
    let angles: Vec<u32> = (0..24).collect();
    // Every other start with the drive told Ld 10 % high and Lq 10 % low: the pulse test measures them.
    let results = parallel_map(&angles, |&k| {
        let mut sc = Scenario::standstill(f64::from(k * 15).to_radians() + 0.1, true);
        if k % 2 == 1 {
            sc.mismatch = Mismatch { ld: 1.1, lq: 0.9, ..Mismatch::NONE };
        }
        run(&cfg, &sc).unwrap().summary
    });
    let mut worst: f64 = 0.0;
    for (k, s) in angles.iter().zip(&results) {
        assert!(s.faults.is_empty(), "{}°: {:?}", k * 15, s.faults);
        // The fit's larger admittance is on d here: the inductances come out on the right axes.
        let (ld, lq) = s.detections[0].inductance_errors_pct;
        assert!(ld.abs() < 1.5 && lq.abs() < 1.5, "{}°: Ld {ld:+.2} %, Lq {lq:+.2} %", k * 15);
        let e = s.detections[0].error_deg.unwrap();
        worst = worst.max(e.abs());
        assert!(s.max_backward_mech_deg < 1.0, "{}°: {}° backwards", k * 15, s.max_backward_mech_deg);
        assert!((s.final_speed_rpm - 1000.0).abs() < 20.0, "{}°: {} rpm", k * 15, s.final_speed_rpm);
    }
    println!("Ld > Lq: 24 starts, worst detection error {worst:.2}°");
    assert!(worst < 5.0);
}

#[test]
fn a_motor_without_saliency_is_refused_with_the_reason() {
    let t = MotorParams::<f64>::chbeb2009().spec();
    let cfg = with_motor(MotorSpec { lq: t.ld * 1.02, ..t });
    let Err(SimError::Config(e)) = run(&cfg, &Scenario::paper()) else {
        panic!("a round rotor was accepted")
    };
    assert_eq!(e.field, "motor.lq");
    assert!(e.expected.contains("pulse test"), "{e}");
}

#[test]
fn a_long_pulse_too_short_to_saturate_is_refused() {
    let mut cfg = SimConfig::chbeb2009();
    cfg.detector.long_pulse = 100e-6;
    let Err(SimError::Config(e)) = run(&cfg, &Scenario::paper()) else { panic!("accepted") };
    assert_eq!(e.field, "detector.long_pulse");
    // And on a motor with ten times the inductance, the default 300 µs are too short as well.
    let t = MotorParams::<f64>::chbeb2009().spec();
    let cfg = with_motor(MotorSpec { ld: 10.0 * t.ld, lq: 10.0 * t.lq, ..t });
    let Err(SimError::Config(e)) = run(&cfg, &Scenario::paper()) else { panic!("accepted") };
    assert_eq!(e.field, "detector.short_pulse");
}
