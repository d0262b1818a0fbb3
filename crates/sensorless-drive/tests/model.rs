//! The EKF's discrete motor model: its analytic Jacobian against central differences, and its
//! one-sample prediction against the plant simulator (an independent RK4 on flux linkage).

use ekf::{ProcessModel, check_process_jacobian};
use nalgebra::{SVector, Vector2};
use pmsm_model::frames::{AlphaBeta, Dq};
use pmsm_model::magnetics::Linear;
use pmsm_model::mechanics::rpm_to_electrical;
use pmsm_model::params::MotorParams;
use pmsm_model::sim::{RotorMode, Simulator};
use sensorless_drive::model::{Discretisation, PmsmModel};

const TS: f64 = 500e-6;

fn discretisations() -> [Discretisation; 4] {
    [
        Discretisation::ForwardEuler,
        Discretisation::Rk4 { substeps: 1 },
        Discretisation::Rk4 { substeps: 2 },
        Discretisation::Rk4 { substeps: 5 },
    ]
}

#[test]
fn analytic_jacobian_matches_central_differences() {
    let p = MotorParams::<f64>::chbeb2009();
    for d in discretisations() {
        let m = PmsmModel::new(&p, d).unwrap();
        let mut worst = 0.0_f64;
        for k in 0..200 {
            let kf = f64::from(k);
            // Speeds from −4000 to 4000 rpm, angles away from the 2π wrap, currents up to ±15 A.
            let w = rpm_to_electrical(&p, -4000.0 + 40.0 * kf);
            let th = 0.3 + (kf * 0.731) % 5.6;
            let x = SVector::<f64, 4>::new(15.0 * (kf * 0.37).sin(), 12.0 * (kf * 0.91).cos(), w, th);
            let u = Vector2::new(180.0 * (kf * 1.3).cos(), 180.0 * (kf * 0.7).sin());
            // The step must keep θ + ω Ts inside (0, 2π) so the wrap does not show up in the differences.
            let end = th + w * TS;
            if !(0.05..6.2).contains(&end) {
                continue;
            }
            let c = check_process_jacobian(&m, &x, &u, TS);
            worst = worst.max(c.max_rel_error);
            assert!(c.max_rel_error < 1e-7, "{d:?} at {x:?}: {c:?}");
        }
        println!("{d:?}: worst relative Jacobian error {worst:.2e}");
    }
}

#[test]
fn wrong_jacobian_entry_would_be_caught() {
    // The check is not vacuous: perturbing the model's inductance in the Jacobian only shows up.
    let p = MotorParams::<f64>::chbeb2009();
    let m = PmsmModel::new(&p, Discretisation::default()).unwrap();
    let q = MotorParams::new(pmsm_model::params::MotorSpec { lq: p.lq() * 1.05, ..p.spec() }).unwrap();
    let other = PmsmModel::new(&q, Discretisation::default()).unwrap();
    let x = SVector::<f64, 4>::new(2.0, -5.0, 1500.0, 1.0);
    let u = Vector2::new(100.0, 50.0);
    let diff = (m.process_jacobian(&x, &u, TS) - other.process_jacobian(&x, &u, TS)).amax();
    let scale = m.process_jacobian(&x, &u, TS).amax();
    assert!(diff / scale > 1e-3, "a 5 % Lq change moves the Jacobian by only {}", diff / scale);
}

/// One-sample prediction error (A) against the plant at `rpm`, rated q current, the voltage that holds it.
fn one_step_error(d: Discretisation, rpm: f64) -> f64 {
    let p = MotorParams::<f64>::chbeb2009();
    let m = PmsmModel::new(&p, d).unwrap();
    let w = rpm_to_electrical(&p, rpm);
    let mut worst = 0.0_f64;
    for k in 0..12 {
        let th = f64::from(k) * 0.5;
        let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::FixedSpeed);
        sim.set_angle(th);
        sim.set_speed(w);
        let i = Dq::new(-1.0, 7.16);
        sim.set_currents_dq(i);
        // Steady-state dq voltage, held in αβ at the mid-sample angle.
        let v_dq = Dq::new(p.rs() * i.d - w * p.lq() * i.q, p.rs() * i.q + w * (p.ld() * i.d + p.psi_f()));
        let v = v_dq.to_alpha_beta(th + 0.5 * w * TS);
        let i0 = sim.currents_alpha_beta();
        sim.step_voltages(v.to_abc(), TS);
        let truth = sim.currents_alpha_beta();
        let x = SVector::<f64, 4>::new(i0.alpha, i0.beta, w, th);
        let y = m.predict(&x, &Vector2::new(v.alpha, v.beta), TS);
        worst = worst.max((AlphaBeta::new(y[0], y[1]) - truth).norm());
    }
    worst
}

#[test]
fn rk4_prediction_matches_the_plant_where_euler_does_not() {
    for rpm in [250.0, 1000.0, 2000.0, 4000.0] {
        let e = one_step_error(Discretisation::ForwardEuler, rpm);
        let r1 = one_step_error(Discretisation::Rk4 { substeps: 1 }, rpm);
        let r2 = one_step_error(Discretisation::Rk4 { substeps: 2 }, rpm);
        println!("{rpm:6.0} rpm: one-sample current error Euler {e:.4} A, RK4x1 {r1:.5} A, RK4x2 {r2:.6} A");
        // The sensor noise is 20 mA rms: the default model must be far below it at every speed.
        assert!(r2 < 2e-3, "RK4x2 error {r2} A at {rpm} rpm");
        assert!(r2 < r1 && r1 < e, "ordering at {rpm} rpm: {e} {r1} {r2}");
    }
    // Euler at 4000 rpm mispredicts by amperes (the EMF rotates 60° over the sample).
    assert!(one_step_error(Discretisation::ForwardEuler, 4000.0) > 0.5);
}

#[test]
fn f32_model_agrees_with_f64() {
    let p = MotorParams::<f64>::chbeb2009();
    let m64 = PmsmModel::new(&p, Discretisation::default()).unwrap();
    let m32 = PmsmModel::new(&p.cast::<f32>(), Discretisation::default()).unwrap();
    let x = SVector::<f64, 4>::new(3.0, -6.0, 2000.0, 2.0);
    let u = Vector2::new(120.0, 80.0);
    let y64 = m64.predict(&x, &u, TS);
    let y32 = m32.predict(&x.cast::<f32>(), &u.cast::<f32>(), 500e-6_f32);
    for r in 0..4 {
        assert!((f64::from(y32[r]) - y64[r]).abs() < 1e-4 * y64[r].abs().max(1.0), "row {r}");
    }
    let j64 = m64.process_jacobian(&x, &u, TS);
    let j32 = m32.process_jacobian(&x.cast::<f32>(), &u.cast::<f32>(), 500e-6_f32);
    assert!((j32.cast::<f64>() - j64).amax() < 1e-4 * j64.amax());
}

#[test]
fn prediction_after_the_jacobian_equals_a_fresh_one() {
    let p = MotorParams::<f64>::chbeb2009();
    let m = PmsmModel::new(&p, Discretisation::default()).unwrap();
    let fresh = PmsmModel::new(&p, Discretisation::default()).unwrap();
    let x = SVector::<f64, 4>::new(1.0, -2.0, 1800.0, 2.5);
    let (u, u2) = (Vector2::new(30.0, 90.0), Vector2::new(31.0, 90.0));
    m.process_jacobian(&x, &u, TS);
    assert_eq!(m.predict(&x, &u, TS), fresh.predict(&x, &u, TS));
    // Another input is not served from the last evaluation.
    assert_eq!(m.predict(&x, &u2, TS), fresh.predict(&x, &u2, TS));
    assert_ne!(m.predict(&x, &u2, TS), m.predict(&x, &u, TS));
}
