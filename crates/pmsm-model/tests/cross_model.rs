//! The dq, αβ and abc formulations and the simulator's flux-state model are four independent ways of
//! writing the same machine; fed the same voltages they must agree to round-off.

use pmsm_model::frames::{Abc, AlphaBeta, Dq};
use pmsm_model::integrate::rk4;
use pmsm_model::magnetics::Linear;
use pmsm_model::mechanics::{Load, speed_derivative};
use pmsm_model::params::MotorParams;
use pmsm_model::sim::{RotorMode, Simulator};
use pmsm_model::{abc, alpha_beta, dq};

/// Piecewise-constant phase voltages: a vector of 60 V rotating at an accelerating rate plus a
/// negative-sequence ripple, so currents, speed and angle all move through a rich transient.
fn voltage(t: f64) -> Abc<f64> {
    let phase = 2.0 * std::f64::consts::PI * (5.0 * t + 150.0 * t * t);
    let mag = 40.0 + 100.0 * t;
    let pos = AlphaBeta::new(mag * phase.cos(), mag * phase.sin());
    let neg = AlphaBeta::new(8.0 * (3.0 * phase).cos(), -8.0 * (3.0 * phase).sin());
    (pos + neg).to_abc()
}

#[test]
fn dq_alpha_beta_abc_and_flux_state_models_agree_over_a_turning_transient() {
    let p = MotorParams::<f64>::chbeb2009();
    let load = Load { constant: 0.3, viscous: 2e-3 };
    let (hold, h, duration) = (50e-6, 2e-6, 0.25);

    let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Free);
    sim.set_load(load);
    sim.set_max_substep(h);
    // States: dq [id, iq, ω, θ]; αβ [iα, iβ, ω, θ]; abc [ia, ib, ic, ω, θ].
    let mut xdq = [0.0; 4];
    let mut xab = [0.0; 4];
    let mut xabc = [0.0; 5];
    let (mut max_di, mut max_dw, mut max_dth) = (0.0_f64, 0.0_f64, 0.0_f64);
    let mut max_speed = 0.0_f64;
    let steps = (duration / hold) as usize;
    for k in 0..steps {
        let t = k as f64 * hold;
        let v = voltage(t);
        let v_ab = v.to_alpha_beta();
        xdq = rk4(
            &mut |_t, x: &[f64; 4]| {
                let i = Dq::new(x[0], x[1]);
                let di = dq::current_derivative(&p, i, x[2], v_ab.to_dq(x[3]));
                let dw = speed_derivative(&p, dq::torque_linear(&p, i), x[2], &load);
                [di.d, di.q, dw, x[2]]
            },
            t,
            &xdq,
            hold,
            h,
        );
        xab = rk4(
            &mut |_t, x: &[f64; 4]| {
                let i = AlphaBeta::new(x[0], x[1]);
                let di = alpha_beta::current_derivative(&p, i, x[2], x[3], v_ab);
                let dw = speed_derivative(&p, alpha_beta::torque(&p, i, x[3]), x[2], &load);
                [di.alpha, di.beta, dw, x[2]]
            },
            t,
            &xab,
            hold,
            h,
        );
        xabc = rk4(
            &mut |_t, x: &[f64; 5]| {
                let i = Abc::new(x[0], x[1], x[2]);
                let di = abc::current_derivative(&p, i, x[3], x[4], v);
                let dw = speed_derivative(&p, abc::torque(&p, i, x[4]), x[3], &load);
                [di.a, di.b, di.c, dw, x[3]]
            },
            t,
            &xabc,
            hold,
            h,
        );
        sim.step_voltages(v, hold);

        let i_ref = sim.currents();
        let from_dq = Dq::new(xdq[0], xdq[1]).to_alpha_beta(xdq[3]).to_abc();
        let from_ab = AlphaBeta::new(xab[0], xab[1]).to_abc();
        let from_abc = Abc::new(xabc[0], xabc[1], xabc[2]);
        for other in [from_dq, from_ab, from_abc] {
            let d = other - i_ref;
            max_di = max_di.max(d.a.abs()).max(d.b.abs()).max(d.c.abs());
        }
        for (w, th) in [(xdq[2], xdq[3]), (xab[2], xab[3]), (xabc[3], xabc[4])] {
            max_dw = max_dw.max((w - sim.speed()).abs());
            max_dth = max_dth.max((th - sim.angle_unwrapped()).abs());
        }
        max_speed = max_speed.max(sim.speed().abs());
    }
    println!(
        "max |Δi| {max_di:.2e} A, |Δθ| {max_dth:.2e} rad, |Δω| {max_dw:.2e} rad/s; peak ω {max_speed:.0} rad/s, θ end {:.1} rad",
        sim.angle_unwrapped()
    );
    // The transient must really turn the rotor and drive currents, or the comparison says nothing.
    assert!(max_speed > 300.0, "rotor barely moved: {max_speed} rad/s");
    assert!(sim.angle_unwrapped().abs() > 20.0, "rotor turned only {} rad", sim.angle_unwrapped());
    assert!(max_di < 1e-9, "current mismatch {max_di:e} A");
    assert!(max_dth < 1e-9, "angle mismatch {max_dth:e} rad");
    assert!(max_dw < 1e-7, "speed mismatch {max_dw:e} rad/s");
}

#[test]
fn zero_sum_is_kept_and_common_mode_voltage_does_nothing() {
    let p = MotorParams::<f64>::chbeb2009();
    let i = Abc::new(3.0, -1.0, -2.0);
    let v = Abc::new(50.0, -20.0, 10.0);
    let d1 = abc::current_derivative(&p, i, 400.0, 0.7, v);
    let d2 = abc::current_derivative(&p, i, 400.0, 0.7, v.map(|x| x + 123.0));
    assert!((d1.a + d1.b + d1.c).abs() < 1e-9);
    assert!((d1 - d2).to_array().iter().all(|x| x.abs() < 1e-9));
}
