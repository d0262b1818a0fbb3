//! The saliency tracker on the plant simulator (flux-state model, saturating d axis), with the
//! injection applied as the drive applies it: the square wave on the tracker's d axis, held over each
//! sample, plus a DC current the loops would hold. The tracker alone, without the drive's loops, must
//! lock onto the rotor's angle from a wrong start, follow a turning rotor and its speed, hold its lock
//! under a steady current, and lock where the rotor is when its inductances are 10 % wrong (they scale
//! its gain only). It reads neither the resistance nor the magnet. On a cross-saturating plant it locks
//! on the turned saliency axis, and its axis shift, fitted from the plant's model, returns the rotor's.

use pmsm_model::frames::{AlphaBeta, Dq, Rotation, wrap_pi};
use pmsm_model::magnetics::{CrossSaturating, MagneticModel, SaturatingD};
use pmsm_model::params::MotorParams;
use pmsm_model::sim::{RotorMode, Simulator};
use sensorless_drive::{InjectionSettings, SaliencyTracker};

const TS: f64 = 500e-6;

/// Runs the tracker for `seconds` on a rotor at `theta0` turning at `omega` (electrical), started
/// `offset` away, with a rotor-frame voltage `v_dc` held besides the injection; the largest angle error
/// over the last 0.1 s and the final speed estimate.
fn track(theta0: f64, omega: f64, offset: f64, v_dc: Dq<f64>, seconds: f64) -> (f64, f64) {
    track_believing(MotorParams::chbeb2009(), theta0, omega, offset, v_dc, seconds)
}

/// [`track`] with a tracker that believes in the motor `believed`.
fn track_believing(
    believed: MotorParams<f64>,
    theta0: f64,
    omega: f64,
    offset: f64,
    v_dc: Dq<f64>,
    seconds: f64,
) -> (f64, f64) {
    let setup = Setup {
        magnetics: SaturatingD::chbeb2009(),
        settings: InjectionSettings::chbeb2009(),
        believed,
        i_ref: Dq::default(),
    };
    track_on(setup, theta0, omega, offset, v_dc, seconds)
}

/// The plant's magnetics, and the tracker's settings, motor and current reference.
struct Setup<M> {
    magnetics: M,
    settings: InjectionSettings<f64>,
    believed: MotorParams<f64>,
    i_ref: Dq<f64>,
}

/// [`track`] with `setup`.
fn track_on<M: MagneticModel<f64>>(
    setup: Setup<M>,
    theta0: f64,
    omega: f64,
    offset: f64,
    v_dc: Dq<f64>,
    seconds: f64,
) -> (f64, f64) {
    let p = MotorParams::chbeb2009();
    let mode = if omega == 0.0 { RotorMode::Locked } else { RotorMode::FixedSpeed };
    let mut sim = Simulator::new(p, setup.magnetics, mode);
    sim.set_angle(theta0);
    sim.set_speed(omega);
    let mut tracker = SaliencyTracker::new(setup.settings, &setup.believed, 0.5, theta0 + offset, 0.0);
    let n = (seconds / TS) as usize;
    let mut worst = 0.0f64;
    let mut speed = 0.0;
    for k in 0..n {
        let i_ab: AlphaBeta<f64> = sim.currents_alpha_beta();
        let (theta, omega_hat) = tracker.update(i_ab, TS, setup.i_ref);
        if k as f64 * TS > seconds - 0.1 {
            worst = worst.max(wrap_pi(theta - sim.angle()).abs());
        }
        speed = omega_hat;
        // The DC voltage in the true rotor frame (what a current loop would settle to), the injection on
        // the tracker's d axis advanced by half a sample, as the controller modulates it.
        let frame = Rotation::new(theta + 0.5 * TS * omega_hat);
        let v = Rotation::new(sim.angle()).inverse_park(v_dc) + frame.inverse_park(tracker.injection());
        sim.step_voltages(v.to_abc(), TS);
    }
    (worst.to_degrees(), speed)
}

#[test]
fn it_locks_onto_a_stopped_rotor_from_up_to_60_degrees_off() {
    for deg in [0.0f64, 90.0, 200.0, 333.0] {
        for offset in [-60.0f64, -20.0, 20.0, 60.0] {
            let (worst, speed) = track(deg.to_radians(), 0.0, offset.to_radians(), Dq::default(), 0.4);
            assert!(worst < 0.2, "{deg}° from {offset}°: {worst}°");
            assert!(speed.abs() < 0.5, "{deg}° from {offset}°: {speed} rad/s");
        }
    }
}

#[test]
fn it_follows_a_slowly_turning_rotor_with_its_speed() {
    for omega in [-30.0, 10.0, 60.0] {
        let (worst, speed) = track(1.0, omega, 0.3, Dq::default(), 0.6);
        println!("{omega} rad/s: worst {worst:.3}°, speed {speed:.2} rad/s");
        assert!(worst < 0.3, "{omega} rad/s: {worst}°");
        assert!((speed - omega).abs() < 0.02 * omega.abs() + 0.5, "{omega} rad/s: {speed}");
    }
}

#[test]
fn a_steady_current_does_not_move_the_lock() {
    // 9.8 V along q holds 7 A in the winding (Rs = 1.4 Ω): the rated current at standstill. The d axis
    // saturates differently, the q axis not at all (no cross-saturation): the axis stays.
    let (worst, _) = track(2.0, 0.0, 0.4, Dq::new(0.0, 9.8), 0.4);
    assert!(worst < 0.3, "{worst}°");
}

#[test]
fn wrong_inductances_change_the_gain_not_the_lock() {
    let p = MotorParams::<f64>::chbeb2009();
    for (fd, fq) in [(1.1, 0.9), (0.9, 1.1), (1.1, 1.1)] {
        let spec = pmsm_model::params::MotorSpec { ld: p.ld() * fd, lq: p.lq() * fq, ..p.spec() };
        let believed = MotorParams::new(spec).unwrap();
        let (worst, _) = track_believing(believed, 0.7, 20.0, -0.5, Dq::default(), 0.5);
        assert!(worst < 0.3, "Ld ×{fd}, Lq ×{fq}: {worst}°");
    }
}

#[test]
fn on_a_cross_saturating_plant_the_axis_shift_returns_the_rotor_angle() {
    // 9.8 V along q holds 7 A, at which the plant's saliency axis has turned by about 5°.
    let model = CrossSaturating::<f64>::chbeb2009();
    let i_ref = Dq::new(0.0, 9.8 / MotorParams::<f64>::chbeb2009().rs());
    let shift = model.saliency_axis_shift(model.flux(i_ref)).to_degrees();
    let settings = |axis_shift| InjectionSettings { axis_shift, ..InjectionSettings::chbeb2009() };
    let worst = |axis_shift| {
        let believed = MotorParams::chbeb2009();
        let setup = Setup { magnetics: model, settings: settings(axis_shift), believed, i_ref };
        track_on(setup, 2.0, 0.0, 0.4, Dq::new(0.0, 9.8), 0.4).0
    };
    let k = InjectionSettings::axis_shift_of(&model, i_ref).unwrap();
    let (without, with) = (worst(0.0), worst(k));
    println!(
        "7 A on the cross-saturating plant: {shift:.2}° predicted, {without:.2}° without the shift, {with:.2}° with it"
    );
    assert!((without - shift).abs() < 0.3, "{without}° against {shift}°");
    assert!(with < 0.3, "{with}°");
}
