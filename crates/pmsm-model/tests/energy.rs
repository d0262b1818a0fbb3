//! Torque from three formulations, and the power balance
//! `∫ p_in = ∫ p_copper + ΔW_magnetic + ∫ Te Ω` over a free-rotor transient.

use pmsm_model::frames::{Abc, AlphaBeta, Dq};
use pmsm_model::magnetics::{CrossSaturating, Linear, MagneticModel, SaturatingD};
use pmsm_model::mechanics::Load;
use pmsm_model::params::MotorParams;
use pmsm_model::sim::{RotorMode, Simulator};
use pmsm_model::{abc, alpha_beta, dq};

#[test]
fn torque_in_dq_alpha_beta_and_from_abc_co_energy_agree() {
    let p = MotorParams::<f64>::chbeb2009();
    let mut worst = 0.0_f64;
    for k in 0..500 {
        let theta = 0.0137 * k as f64 * 7.0;
        let i_dq = Dq::new(-8.0 + 0.031 * k as f64, 12.0 - 0.05 * k as f64);
        let i_ab = i_dq.to_alpha_beta(theta);
        let reference = dq::torque_linear(&p, i_dq);
        let psi = Linear::new(&p).flux(i_dq);
        for t in [
            dq::torque(&p, psi, i_dq),
            alpha_beta::torque(&p, i_ab, theta),
            abc::torque(&p, i_ab.to_abc(), theta),
        ] {
            worst = worst.max((t - reference).abs());
        }
    }
    assert!(worst < 1e-12, "{worst:e} N m");
}

fn power_balance<M: MagneticModel<f64> + Clone>(mag: M) -> (f64, f64, f64) {
    power_balance_with(mag, None)
}

/// The balance with phase resistances `r` (Ω; `None`: `Rs` in every phase).
fn power_balance_with<M: MagneticModel<f64> + Clone>(mag: M, r: Option<Abc<f64>>) -> (f64, f64, f64) {
    let p = MotorParams::<f64>::chbeb2009();
    let mut sim = Simulator::new(p, mag, RotorMode::Free);
    sim.set_phase_resistances(r);
    let r = r.unwrap_or(Abc::new(p.rs(), p.rs(), p.rs()));
    sim.set_load(Load { constant: 0.5, viscous: 1e-3 });
    sim.set_max_substep(2e-6);
    let w0 = sim.magnetic_energy();
    let (dt, mut e_in, mut e_cu, mut e_mech) = (2e-6, 0.0, 0.0, 0.0);
    // Powers are integrated by the trapezoid rule on the 2 µs steps: O(dt²), far below the tolerance.
    let sample = |sim: &Simulator<f64, M>, v: Abc<f64>| {
        let i = sim.currents();
        let p_in = v.a * i.a + v.b * i.b + v.c * i.c;
        let p_cu = r.a * i.a * i.a + r.b * i.b * i.b + r.c * i.c * i.c;
        (p_in, p_cu, sim.torque() * sim.speed_mech())
    };
    for k in 0..50_000 {
        let t = k as f64 * dt;
        let ph = 2.0 * std::f64::consts::PI * 120.0 * t * t * 2.0;
        let v = (AlphaBeta::from_angle(ph) * (50.0 + 300.0 * t)).to_abc();
        let a = sample(&sim, v);
        sim.step_voltages(v, dt);
        let b = sample(&sim, v);
        e_in += 0.5 * dt * (a.0 + b.0);
        e_cu += 0.5 * dt * (a.1 + b.1);
        e_mech += 0.5 * dt * (a.2 + b.2);
    }
    let dw = sim.magnetic_energy() - w0;
    (e_in, e_cu + dw + e_mech, e_mech)
}

#[test]
fn power_balance_holds_for_linear_saturating_and_cross_saturating_magnetics() {
    let p = MotorParams::<f64>::chbeb2009();
    for (name, (input, accounted, mech)) in [
        ("linear", power_balance(Linear::new(&p))),
        ("saturating", power_balance(SaturatingD::chbeb2009())),
        ("cross-saturating", power_balance(CrossSaturating::chbeb2009())),
    ] {
        assert!(mech.abs() > 0.5, "{name}: the transient must do mechanical work ({mech} J)");
        let rel = (input - accounted).abs() / input.abs();
        println!(
            "{name}: input {input:.6} J, accounted {accounted:.6} J, mechanical {mech:.4} J, rel {rel:.1e}"
        );
        assert!(rel < 1e-6, "{name}: in {input} J vs accounted {accounted} J (rel {rel:e})");
    }
}

#[test]
fn unequal_phase_resistances_dissipate_their_own_losses() {
    // A bad connection in phase b (+3 Ω) and a nearly open phase c (60 Ω, L/R ≈ 0.1 ms ≫ the 2 µs step):
    // the neutral shifts, and the balance must still close with Σ R_k i_k².
    let p = MotorParams::<f64>::chbeb2009();
    let r = Abc::new(p.rs(), p.rs() + 3.0, 60.0);
    let (input, accounted, mech) = power_balance_with(Linear::new(&p), Some(r));
    let rel = (input - accounted).abs() / input.abs();
    println!(
        "unequal phases: input {input:.6} J, accounted {accounted:.6} J, mechanical {mech:.4} J, rel {rel:.1e}"
    );
    assert!(rel < 1e-6, "in {input} J vs accounted {accounted} J (rel {rel:e})");
}
