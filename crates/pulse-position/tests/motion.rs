//! The motion check on the simulated motor (saturating d axis, 20 mA rms noise, 12-bit ADC): at rest it
//! says so; turning from 50 to 4000 rpm either way, at any angle, it finds the speed and the angle
//! within what the drive's estimator needs to take over; the current stays small.

use pmsm_model::frames::angle_diff;
use pmsm_model::magnetics::SaturatingD;
use pmsm_model::params::MotorParams;
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::Probe;
use pulse_position::motion::{Motion, MotionCheck, MotionConfig, MotionStep, ShortCircuit};
use pulse_position::sim::SimProbe;

/// Runs the check on a rotor turning at `rpm` from electrical angle `theta`; the verdict, the rotor's
/// angle and speed when it held, and the largest phase current read.
fn check(rpm: f64, theta: f64, seed: u64) -> (Motion<f64>, f64, f64, f64) {
    let p = MotorParams::<f64>::chbeb2009();
    let mut sim = Simulator::new(p, SaturatingD::chbeb2009(), RotorMode::FixedSpeed);
    sim.set_angle(theta);
    let omega = rpm * std::f64::consts::PI / 30.0 * 5.0;
    sim.set_speed(omega);
    let sensor = CurrentSensor::new(CurrentSensorSpec::adc12(0.02), seed).unwrap();
    let mut probe = SimProbe::new(sim, 316.0).with_sensor(sensor);
    let mut check = MotionCheck::new(MotionConfig::default(), ShortCircuit::new(&p)).unwrap();
    let mut request = check.pending().unwrap();
    let mut largest: f64 = 0.0;
    loop {
        // Wait with the gates off until the short may start.
        let start = request.not_before - request.duration;
        let now = probe.simulator().time();
        if start > now {
            probe.hold_off(start - now);
        }
        let i = probe.short(request.duration).unwrap();
        let at = probe.simulator().time();
        let (angle_at, speed) = (probe.simulator().angle(), probe.simulator().speed());
        largest = largest.max(i.a.abs()).max(i.b.abs()).max(i.c.abs());
        probe.decay(request.decay_timeout).unwrap();
        match check.respond(i, at) {
            MotionStep::Short(r) => request = r,
            MotionStep::Done(m) => return (m, angle_at, speed, largest),
        }
    }
}

#[test]
fn a_stopped_rotor_is_at_rest() {
    for k in 0..12u32 {
        let (m, ..) = check(0.0, f64::from(k) * 0.5, u64::from(k));
        assert_eq!(m, Motion::AtRest);
    }
}

#[test]
fn a_turning_rotor_is_found_either_way_at_every_angle() {
    let mut worst_angle: f64 = 0.0;
    let mut worst_speed: f64 = 0.0;
    let mut worst_current: f64 = 0.0;
    for rpm in [50.0, 100.0, 300.0, 1000.0, 2000.0, 4000.0] {
        for sign in [1.0, -1.0] {
            for k in 0..12u32 {
                let theta = f64::from(k) * 30f64.to_radians() + 0.1;
                let (m, angle, speed, largest) = check(sign * rpm, theta, u64::from(k));
                let Motion::Turning { angle: found, speed: omega, angle_sigma, .. } = m else {
                    panic!("{} rpm at {k}: {m:?}", sign * rpm)
                };
                let e = angle_diff(found, angle).to_degrees();
                let se = (omega - speed).abs() / speed.abs();
                worst_angle = worst_angle.max(e.abs());
                worst_speed = worst_speed.max(se);
                worst_current = worst_current.max(largest);
                assert!(
                    e.abs() < 15.0,
                    "{} rpm at {k}: angle error {e}° (σ {}°)",
                    sign * rpm,
                    angle_sigma.to_degrees()
                );
                assert!(se < 0.15, "{} rpm at {k}: speed {omega} against {speed}", sign * rpm);
            }
        }
    }
    println!(
        "motion check, 50–4000 rpm both ways, 12 angles: worst angle error {worst_angle:.2}°, worst speed error \
         {:.1} %, largest current read {worst_current:.2} A",
        100.0 * worst_speed
    );
    assert!(worst_current < 3.0);
}
