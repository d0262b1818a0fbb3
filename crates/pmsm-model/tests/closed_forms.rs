//! The simulator against closed-form solutions: RL step responses, the steady-state phasor solution,
//! short-pulse peaks at standstill and the 120° symmetry of the winding.

use pmsm_model::frames::{Abc, Dq};
use pmsm_model::inverter::SwitchState;
use pmsm_model::magnetics::Linear;
use pmsm_model::params::{MotorParams, chbeb2009::TABLE_III};
use pmsm_model::sim::{RotorMode, Simulator};
use pmsm_model::{dq, frames::AlphaBeta};

fn locked(theta: f64) -> Simulator<f64, Linear<f64>> {
    let p = MotorParams::chbeb2009();
    let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Locked);
    sim.set_angle(theta);
    sim.set_max_substep(5e-6);
    sim
}

/// `i(t) = V/R (1 − e^{−R t / L})`.
fn rl(v: f64, r: f64, l: f64, t: f64) -> f64 {
    v / r * (1.0 - (-r * t / l).exp())
}

#[test]
fn locked_rotor_step_follows_the_rl_solution_on_each_axis() {
    let p = MotorParams::<f64>::chbeb2009();
    for theta in [0.0, 0.4, 2.0, 4.5] {
        let mut sim = locked(theta);
        let v = Dq::new(6.0, -4.0);
        let v_abc = v.to_alpha_beta(theta).to_abc();
        let mut worst = 0.0_f64;
        for k in 1..=400 {
            sim.step_voltages(v_abc, 50e-6);
            let t = k as f64 * 50e-6;
            let i = sim.currents_dq();
            worst = worst
                .max((i.d - rl(v.d, p.rs(), p.ld(), t)).abs())
                .max((i.q - rl(v.q, p.rs(), p.lq(), t)).abs());
        }
        // 20 ms ≈ 4 τd: the currents reach 98 % of V/R, so this covers the whole curve.
        assert!(worst < 1e-10, "θ = {theta}: worst deviation {worst:e} A");
    }
}

#[test]
fn constant_speed_currents_converge_to_the_phasor_solution() {
    let p = MotorParams::<f64>::chbeb2009();
    for (rpm, v) in
        [(1000.0, Dq::new(-10.0, 40.0)), (4000.0, Dq::new(-60.0, 140.0)), (-2500.0, Dq::new(5.0, -90.0))]
    {
        let omega = pmsm_model::mechanics::rpm_to_electrical(&p, rpm);
        let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::FixedSpeed);
        sim.set_speed(omega);
        sim.set_max_substep(0.5e-6);
        // A voltage vector locked to the rotor: constant in dq, rotating in αβ, held over each step at the
        // mid-step angle.
        let dt = 0.5e-6;
        for _ in 0..(0.1 / dt) as usize {
            let theta = sim.angle_unwrapped() + 0.5 * omega * dt;
            sim.step_voltages(v.to_alpha_beta(theta).to_abc(), dt);
        }
        let i = sim.currents_dq();
        // The zero-order hold of a rotating vector is O((ω dt)²) off the continuous voltage (≈ 1e-6 at
        // 4000 rpm with dt = 0.5 µs), and after 100 ms ≈ 18 τ the transient is e^-18 ≈ 2e-8 of its start.
        let expect = dq::steady_state_current(&p, omega, v);
        let tol = 1e-6 * expect.norm().max(1.0);
        assert!(
            (i.d - expect.d).abs() < tol && (i.q - expect.q).abs() < tol,
            "{rpm} rpm: {i:?} vs {expect:?}"
        );
    }
}

/// Closed form of a voltage vector applied from zero current to the stopped linear machine: in dq the
/// axes decouple into two RL circuits.
fn pulse_closed_form(p: &MotorParams<f64>, s: SwitchState, theta: f64, t: f64) -> Abc<f64> {
    let v = s.phase_voltages(TABLE_III.dc_voltage).to_alpha_beta().to_dq(theta);
    Dq::new(rl(v.d, p.rs(), p.ld(), t), rl(v.q, p.rs(), p.lq(), t)).to_alpha_beta(theta).to_abc()
}

#[test]
fn short_pulse_peaks_equal_the_closed_form_at_every_angle() {
    let p = MotorParams::<f64>::chbeb2009();
    let mut worst = 0.0_f64;
    let mut spread = (f64::MAX, f64::MIN);
    for deg in 0..360 {
        let theta = (deg as f64).to_radians();
        for s in SwitchState::ACTIVE {
            let mut sim = locked(theta);
            sim.step_switch_state(s, TABLE_III.dc_voltage, TABLE_III.short_pulse);
            let d = sim.currents() - pulse_closed_form(&p, s, theta, TABLE_III.short_pulse);
            worst = worst.max(d.a.abs()).max(d.b.abs()).max(d.c.abs());
            if s == SwitchState::S100 {
                let ia = sim.currents().a;
                spread = (spread.0.min(ia), spread.1.max(ia));
            }
        }
    }
    assert!(worst < 1e-12, "worst deviation {worst:e} A");
    // Saliency modulates the (100) peak between the d-axis (max) and q-axis (min) values:
    // (2/3 Vdc Tc) / Ld ≈ 1.155 A and / Lq ≈ 0.834 A, less the small resistive droop.
    assert!((spread.1 - 1.1519).abs() < 2e-3 && (spread.0 - 0.8323).abs() < 2e-3, "{spread:?}");
}

#[test]
fn rotating_the_rotor_by_120_degrees_permutes_the_phase_currents() {
    let third = 2.0 * std::f64::consts::FRAC_PI_3;
    for deg in (0..360).step_by(7) {
        let theta = (deg as f64).to_radians();
        let mut a = locked(theta);
        let mut b = locked(theta + third);
        // (100) at θ is (010) at θ + 120°: phase a's role passes to phase b.
        a.step_switch_state(SwitchState::S100, 316.0, 30e-6);
        b.step_switch_state(SwitchState::S010, 316.0, 30e-6);
        let (ia, ib) = (a.currents(), b.currents());
        for (x, y) in [(ia.a, ib.b), (ia.b, ib.c), (ia.c, ib.a)] {
            assert!((x - y).abs() < 1e-12, "θ = {deg}°: {ia:?} vs {ib:?}");
        }
    }
}

#[test]
fn inverse_clarke_puts_phase_b_at_plus_120_degrees() {
    for deg in (0..360).step_by(15) {
        let th = (deg as f64).to_radians();
        let abc = (AlphaBeta::from_angle(th) * 7.0).to_abc();
        let third = 2.0 * std::f64::consts::FRAC_PI_3;
        assert!((abc.a - 7.0 * th.cos()).abs() < 1e-12);
        assert!((abc.b - 7.0 * (th - third).cos()).abs() < 1e-12);
        assert!((abc.c - 7.0 * (th + third).cos()).abs() < 1e-12);
    }
}

/// The paper's eq. 22: with the (100) vector on the stopped motor and no leakage,
/// `dia/dt = 4/9 (L0 + L2 cos 2θ) / (L0² − L2²) · Vab`. It holds (our L2 has the paper's sign: positive
/// for Lq > Ld); the abc model with its floating-neutral solution reproduces it at every angle.
#[test]
fn paper_eq_22_initial_current_slope_holds_without_leakage() {
    let p = MotorParams::<f64>::chbeb2009();
    assert_eq!(p.leakage(), 0.0);
    let vdc = TABLE_III.dc_voltage;
    let v = SwitchState::S100.phase_voltages(vdc);
    for deg in 0..360 {
        let th = (deg as f64).to_radians();
        let slope = pmsm_model::abc::current_derivative(&p, Abc::default(), 0.0, th, v).a;
        let (l0, l2) = (p.l0(), p.l2());
        let eq22 = 4.0 / 9.0 * (l0 + l2 * (2.0 * th).cos()) / (l0 * l0 - l2 * l2) * vdc;
        assert!((slope - eq22).abs() < 1e-9 * eq22, "θ = {deg}°: {slope} vs {eq22}");
    }
}
