//! The EKF's exact discretisation (`Discretisation::Exact`) against references that share none of its
//! algebra: the plant simulator (RK4 on flux linkage in phase quantities) and an RK4 on the αβ current
//! equations, both at fine steps; the RL circuit at standstill. Its one-sample prediction must be at
//! least as accurate as RK4 with two sub-steps, the previous default, wherever the drive runs; its
//! Jacobian must be the derivative of the map it computes, on both sides of the series limit, with the
//! structure the model declares.

use ekf::{MeasurementModel, ProcessModel, check_measurement_jacobian, check_process_jacobian};
use nalgebra::{SVector, Vector2};
use pmsm_model::alpha_beta::current_derivative;
use pmsm_model::frames::{AlphaBeta, Dq};
use pmsm_model::integrate::rk4;
use pmsm_model::magnetics::Linear;
use pmsm_model::mechanics::rpm_to_electrical;
use pmsm_model::params::{MotorParams, MotorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use sensorless_drive::model::{Discretisation, PmsmModel};

const TS: f64 = 500e-6;
const RK4X2: Discretisation = Discretisation::Rk4 { substeps: 2 };

/// Where a one-sample prediction starts: rated q current, a little negative d current, and the αβ
/// voltage that holds it, taken at the mid-sample angle (what a drive applies).
fn operating_point(p: &MotorParams<f64>, w: f64, theta: f64) -> (Dq<f64>, AlphaBeta<f64>) {
    let i = Dq::new(-1.0, 7.16);
    let v_dq = Dq::new(p.rs() * i.d - w * p.lq() * i.q, p.rs() * i.q + w * (p.ld() * i.d + p.psi_f()));
    (i, v_dq.to_alpha_beta(theta + 0.5 * w * TS))
}

/// The plant simulator over one sample at 1 µs sub-steps (its default is 10 µs).
fn plant(p: &MotorParams<f64>, w: f64, theta: f64, i: Dq<f64>, v: AlphaBeta<f64>) -> AlphaBeta<f64> {
    let mut sim = Simulator::new(*p, Linear::new(p), RotorMode::FixedSpeed);
    sim.set_max_substep(1e-6);
    sim.set_angle(theta);
    sim.set_speed(w);
    sim.set_currents_dq(i);
    sim.step_voltages(v.to_abc(), TS);
    sim.currents_alpha_beta()
}

/// RK4 at 0.1 µs on the αβ current equations of `pmsm_model::alpha_beta`, the angle exact at every stage.
fn alpha_beta_rk4(
    p: &MotorParams<f64>,
    w: f64,
    theta: f64,
    i: AlphaBeta<f64>,
    v: AlphaBeta<f64>,
) -> AlphaBeta<f64> {
    let mut f = |t: f64, x: &[f64; 2]| {
        let d = current_derivative(p, AlphaBeta::new(x[0], x[1]), w, theta + w * t, v);
        [d.alpha, d.beta]
    };
    let x = rk4(&mut f, 0.0, &[i.alpha, i.beta], TS, 1e-7);
    AlphaBeta::new(x[0], x[1])
}

/// Largest one-sample current error (A) of `d` at `rpm` over 12 start angles, against the plant and
/// against the αβ RK4; also the largest difference between the two references.
fn one_sample_errors(d: Discretisation, rpm: f64) -> (f64, f64, f64) {
    let p = MotorParams::<f64>::chbeb2009();
    let m = PmsmModel::new(&p, d).unwrap();
    let w = rpm_to_electrical(&p, rpm);
    let mut worst = (0.0_f64, 0.0_f64, 0.0_f64);
    for k in 0..12 {
        let theta = f64::from(k) * 0.5;
        let (i, v) = operating_point(&p, w, theta);
        let i0 = i.to_alpha_beta(theta);
        let (by_plant, by_rk4) = (plant(&p, w, theta, i, v), alpha_beta_rk4(&p, w, theta, i0, v));
        let y = m.predict(
            &SVector::<f64, 4>::new(i0.alpha, i0.beta, w, theta),
            &Vector2::new(v.alpha, v.beta),
            TS,
        );
        let ours = AlphaBeta::new(y[0], y[1]);
        worst.0 = worst.0.max((ours - by_plant).norm());
        worst.1 = worst.1.max((ours - by_rk4).norm());
        worst.2 = worst.2.max((by_plant - by_rk4).norm());
    }
    worst
}

#[test]
fn one_sample_prediction_is_at_least_as_accurate_as_rk4x2() {
    for rpm in [-4000.0, 250.0, 1000.0, 2000.0, 4000.0, 6000.0, 8000.0] {
        let (exact_plant, exact_rk4, references) = one_sample_errors(Discretisation::Exact, rpm);
        let (rk4x2_plant, rk4x2_rk4, _) = one_sample_errors(RK4X2, rpm);
        println!(
            "{rpm:6.0} rpm: one-sample error against the plant / the αβ RK4: exact {exact_plant:.2e} / \
             {exact_rk4:.2e} A, RK4x2 {rk4x2_plant:.2e} / {rk4x2_rk4:.2e} A (references differ by \
             {references:.1e} A)"
        );
        // The references agree far below what is asserted, so the figures are the models' own errors.
        assert!(references < 1e-9, "references disagree by {references} A at {rpm} rpm");
        // No discretisation error: what is left is round-off of currents of amperes.
        assert!(exact_plant < 1e-9 && exact_rk4 < 1e-9, "exact: {exact_plant} / {exact_rk4} A at {rpm} rpm");
        assert!(exact_plant <= rk4x2_plant && exact_rk4 <= rk4x2_rk4, "at {rpm} rpm");
    }
    // The figure the issue quotes for RK4x2 at 4000 rpm, which the new default must not exceed.
    let (rk4x2, _, _) = one_sample_errors(RK4X2, 4000.0);
    assert!((1.4e-3..1.6e-3).contains(&rk4x2), "RK4x2 at 4000 rpm: {rk4x2} A");
}

#[test]
fn standstill_is_the_rl_circuit_of_each_axis() {
    let p = MotorParams::<f64>::chbeb2009();
    let m = PmsmModel::new(&p, Discretisation::Exact).unwrap();
    let theta = 0.7;
    let (i0, v) = (Dq::new(3.0, -2.0), Dq::new(40.0, 25.0));
    let (ia, va) = (i0.to_alpha_beta(theta), v.to_alpha_beta(theta));
    let y = m.predict(
        &SVector::<f64, 4>::new(ia.alpha, ia.beta, 0.0, theta),
        &Vector2::new(va.alpha, va.beta),
        TS,
    );
    let got = AlphaBeta::new(y[0], y[1]).to_dq(theta);
    let rl = |i: f64, v: f64, l: f64| v / p.rs() + (i - v / p.rs()) * (-p.rs() * TS / l).exp();
    assert!((got.d - rl(i0.d, v.d, p.ld())).abs() < 1e-13, "{got:?}");
    assert!((got.q - rl(i0.q, v.q, p.lq())).abs() < 1e-13, "{got:?}");
}

/// The speed at which `y = ν² dt²`, the argument of the rotor-frame oscillation, equals `y`.
fn speed_at(p: &MotorParams<f64>, y: f64, dt: f64) -> f64 {
    let h = 0.5 * p.rs() * (1.0 / p.lq() - 1.0 / p.ld());
    (y / (dt * dt) + h * h).sqrt()
}

#[test]
fn analytic_jacobian_matches_central_differences() {
    let p = MotorParams::<f64>::chbeb2009();
    let m = PmsmModel::new(&p, Discretisation::Exact).unwrap();
    let h = 0.5 * p.rs() * (1.0 / p.lq() - 1.0 / p.ld());
    // The oscillation's special speeds: standstill, ν = 0 (ω = ±h, the critically damped axis
    // coupling), inside (ν² < 0) and on both sides of the series limit.
    let mut speeds = vec![0.0, h, -h, 0.5 * h, speed_at(&p, 2.5 - 1e-9, TS), -speed_at(&p, 2.5 + 1e-9, TS)];
    speeds.extend((0..=80).map(|k| rpm_to_electrical(&p, -8000.0 + 200.0 * f64::from(k))));
    let mut worst = 0.0_f64;
    for dt in [100e-6, TS] {
        for (n, &w) in speeds.iter().enumerate() {
            let kf = n as f64;
            let x = SVector::<f64, 4>::new(15.0 * (kf * 0.37).sin(), 12.0 * (kf * 0.91).cos(), w, 0.0);
            let u = Vector2::new(180.0 * (kf * 1.3).cos(), 180.0 * (kf * 0.7).sin());
            // Angles whose end stays inside (0, 2π), so the wrap does not show in the differences.
            for theta in [0.3, 1.9, 3.1, 4.4] {
                let x = SVector::<f64, 4>::new(x[0], x[1], w, theta);
                if !(0.05..6.2).contains(&(theta + w * dt)) {
                    continue;
                }
                let c = check_process_jacobian(&m, &x, &u, dt);
                worst = worst.max(c.max_rel_error);
                assert!(c.max_rel_error < 1e-7, "dt {dt} at {x:?}: {c:?}");
            }
        }
    }
    println!("exact: worst relative Jacobian error {worst:.2e}");
    let c = check_measurement_jacobian(&m, &SVector::<f64, 4>::new(1.0, -2.0, 300.0, 1.0));
    assert!(c.max_rel_error < 1e-9, "{c:?}");
}

#[test]
fn declared_structure_holds_for_every_discretisation() {
    // The filter reads F and H through these declarations; a wrong one would go unnoticed in release.
    let p = MotorParams::<f64>::chbeb2009();
    let x = SVector::<f64, 4>::new(4.0, -3.0, 1500.0, 2.0);
    let u = Vector2::new(60.0, -90.0);
    for d in [Discretisation::ForwardEuler, RK4X2, Discretisation::Exact] {
        let m = PmsmModel::new(&p, d).unwrap();
        let f = m.process_jacobian(&x, &u, TS);
        assert_eq!(PmsmModel::<f64>::PROCESS_PATTERN.violation(&f, 0.0), None, "{d:?}: {f}");
        assert_eq!(f[(3, 2)], TS);
        let h = m.measurement_jacobian(&x);
        assert_eq!(PmsmModel::<f64>::MEASUREMENT_PATTERN.violation(&h, 0.0), None, "{d:?}: {h}");
    }
    assert!(<PmsmModel<f64> as MeasurementModel<f64, 4, 2>>::MEASUREMENT_PATTERN.is_constant());
}

#[test]
fn the_series_and_the_library_functions_meet() {
    // The oscillation is summed as a series up to |y| = 2.5 and taken from sin/cos beyond: the map
    // and its Jacobian must not jump there.
    let p = MotorParams::<f64>::chbeb2009();
    let m = PmsmModel::new(&p, Discretisation::Exact).unwrap();
    let u = Vector2::new(150.0, 40.0);
    let at = |y: f64| {
        let x = SVector::<f64, 4>::new(2.0, 6.0, speed_at(&p, y, TS), 0.4);
        m.predict_with_jacobian(&x, &u, TS)
    };
    let ((below, fb), (above, fa)) = (at(2.5 * (1.0 - 1e-15)), at(2.5 * (1.0 + 1e-15)));
    assert!((below - above).amax() < 1e-12 * below.amax(), "{below} {above}");
    assert!((fb - fa).amax() < 1e-12 * fb.amax(), "{fb} {fa}");
}

#[test]
fn non_salient_motor_gives_the_textbook_solution() {
    // With Ld = Lq the αβ currents decay with Rs/L under v − ω ψf e'(θ): a closed form of its own,
    // i(T) = e^{−aT} i₀ + (1 − e^{−aT}) v/Rs − (ω ψf / L) j e^{jθ₀} (e^{jωT} − e^{−aT}) / (a + jω).
    let spec =
        MotorSpec { lq: MotorParams::<f64>::chbeb2009().ld(), ..MotorParams::<f64>::chbeb2009().spec() };
    let p = MotorParams::new(spec).unwrap();
    let m = PmsmModel::new(&p, Discretisation::Exact).unwrap();
    let (l, a) = (p.ld(), p.rs() / p.ld());
    for rpm in [0.0, 700.0, -2500.0, 4000.0] {
        let w = rpm_to_electrical(&p, rpm);
        let (theta, i0, v) = (1.1, AlphaBeta::new(3.0, -5.0), AlphaBeta::new(-70.0, 120.0));
        let y = m.predict(
            &SVector::<f64, 4>::new(i0.alpha, i0.beta, w, theta),
            &Vector2::new(v.alpha, v.beta),
            TS,
        );
        let decay = (-a * TS).exp();
        // (e^{jωT} − e^{−aT}) / (a + jω), then times j e^{jθ₀}.
        let (nr, ni) = ((w * TS).cos() - decay, (w * TS).sin());
        let den = a * a + w * w;
        let (qr, qi) = ((nr * a + ni * w) / den, (ni * a - nr * w) / den);
        let (er, ei) = (-theta.sin(), theta.cos());
        let emf = AlphaBeta::new(er * qr - ei * qi, er * qi + ei * qr) * (w * p.psi_f() / l);
        let want = i0 * decay + v * ((1.0 - decay) / p.rs()) - emf;
        assert!(
            (AlphaBeta::new(y[0], y[1]) - want).norm() < 1e-12 * want.norm().max(1.0),
            "{rpm} rpm: {y} {want:?}"
        );
    }
}

#[test]
fn f32_model_is_as_accurate_as_its_rounding() {
    // The closed form subtracts steady states of up to v/Rs (130 A here) to get the current change:
    // in f32 that costs a few ulp of those, still far below RK4x2's error at speed.
    let p = MotorParams::<f64>::chbeb2009();
    let (m64, m32) = (
        PmsmModel::new(&p, Discretisation::Exact).unwrap(),
        PmsmModel::new(&p.cast::<f32>(), Discretisation::Exact).unwrap(),
    );
    let rk4x2 = PmsmModel::new(&p.cast::<f32>(), RK4X2).unwrap();
    for rpm in [-4000.0, 0.0, 500.0, 2000.0, 4000.0, 6000.0, 8000.0] {
        let w = rpm_to_electrical(&p, rpm);
        let (mut worst, mut worst_rk4) = (0.0_f64, 0.0_f64);
        for k in 0..12 {
            let theta = f64::from(k) * 0.5;
            let (i, v) = operating_point(&p, w, theta);
            let i0 = i.to_alpha_beta(theta);
            let x = SVector::<f64, 4>::new(i0.alpha, i0.beta, w, theta);
            let u = Vector2::new(v.alpha, v.beta);
            let y64 = m64.predict(&x, &u, TS);
            let (y32, j32) = m32.predict_with_jacobian(&x.cast::<f32>(), &u.cast::<f32>(), 500e-6_f32);
            let r32 = rk4x2.predict(&x.cast::<f32>(), &u.cast::<f32>(), 500e-6_f32);
            worst = worst.max((y32.cast::<f64>() - y64).fixed_rows::<2>(0).amax());
            worst_rk4 = worst_rk4.max((r32.cast::<f64>() - y64).fixed_rows::<2>(0).amax());
            let j64 = m64.process_jacobian(&x, &u, TS);
            assert!((j32.cast::<f64>() - j64).amax() < 1e-5 * j64.amax(), "{rpm} rpm: {j32} {j64}");
        }
        println!(
            "{rpm:6.0} rpm: f32 one-sample difference to f64: exact {worst:.1e} A, RK4x2 {worst_rk4:.1e} A"
        );
        assert!(worst < 1e-4, "{rpm} rpm: {worst} A");
        if rpm.abs() >= 2000.0 {
            assert!(worst < worst_rk4, "{rpm} rpm: {worst} A against RK4x2's {worst_rk4} A");
        }
    }
}

#[test]
fn prediction_is_the_state_of_the_jacobian_pass_and_wraps_the_angle() {
    // The filter evaluates the model again on its diagnosing pass: every evaluation must give the same
    // bits. The angle ends in [0, 2π) from a start anywhere the update may leave it.
    let p = MotorParams::<f64>::chbeb2009();
    let m = PmsmModel::new(&p, Discretisation::Exact).unwrap();
    let u = Vector2::new(-30.0, 150.0);
    for (w, theta) in
        [(2094.0, 6.0), (2094.0, 0.1), (-2094.0, 0.2), (300.0, -0.3), (5.0, 12.0), (-9000.0, -40.0)]
    {
        let x = SVector::<f64, 4>::new(2.0, -4.0, w, theta);
        let y = m.predict(&x, &u, TS);
        assert_eq!(y, m.predict_with_jacobian(&x, &u, TS).0);
        assert!((0.0..std::f64::consts::TAU).contains(&y[3]), "{y}");
        assert_eq!(y[3], pmsm_model::frames::wrap_2pi(theta + w * TS), "{theta} + {w} Ts");
        // The same state a whole number of turns on predicts the same currents (the reduction).
        let turned =
            m.predict(&SVector::<f64, 4>::new(2.0, -4.0, w, theta + 4.0 * std::f64::consts::TAU), &u, TS);
        assert!((turned - y).fixed_rows::<2>(0).amax() < 1e-12, "{turned} {y}");
    }
}
