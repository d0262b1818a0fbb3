//! Calibration targets of the d-axis saturation model and the polarity effect it produces.

use pmsm_model::frames::Dq;
use pmsm_model::inverter::SwitchState;
use pmsm_model::magnetics::{
    CHBEB2009_B, Linear, MagneticModel, SATURATION_EXPONENT, SaturatingD, calibrate_b,
};
use pmsm_model::params::{MotorParams, chbeb2009::TABLE_III};
use pmsm_model::sim::{RotorMode, Simulator};

fn target_peak() -> f64 {
    2.0 * TABLE_III.rated_current()
}

#[test]
fn calibration_reproduces_the_built_in_constant() {
    let p = MotorParams::<f64>::chbeb2009();
    let vd = 2.0 / 3.0 * TABLE_III.dc_voltage;
    let b = calibrate_b(&p, vd, TABLE_III.long_pulse, target_peak(), SATURATION_EXPONENT, 3000).unwrap();
    println!("calibrated B = {b:.10}");
    assert!((b - CHBEB2009_B).abs() < 1e-8 * CHBEB2009_B, "B = {b}");
}

#[test]
fn incremental_ld_at_the_magnet_flux_equals_table_iii() {
    let p = MotorParams::<f64>::chbeb2009();
    let m = SaturatingD::<f64>::chbeb2009();
    let l = m.incremental_inductance(Dq::new(p.psi_f(), 0.0));
    assert!((l.d - p.ld()).abs() < 1e-12 && (l.q - p.lq()).abs() < 1e-15);
    // And by finite differences of the flux map around zero current.
    let h = 1e-4;
    let fd = (m.flux(Dq::new(h, 0.0)).d - m.flux(Dq::new(-h, 0.0)).d) / (2.0 * h);
    assert!((fd - p.ld()).abs() < 1e-9 * 1e3, "{fd}");
}

#[test]
fn flux_and_current_maps_are_inverse() {
    let m = SaturatingD::<f64>::chbeb2009();
    for k in -300..=300 {
        let i = Dq::new(k as f64 * 0.1, -0.07 * k as f64);
        let back = m.current(m.flux(i));
        assert!((back.d - i.d).abs() < 1e-10 && (back.q - i.q).abs() < 1e-12, "{i:?} -> {back:?}");
    }
}

/// Peak phase-a current of a (100) pulse of `duration` on the locked rotor at electrical angle `theta`.
fn peak<M: MagneticModel<f64>>(mag: M, theta: f64, duration: f64) -> f64 {
    let p = MotorParams::<f64>::chbeb2009();
    let mut sim = Simulator::new(p, mag, RotorMode::Locked);
    sim.set_angle(theta);
    sim.set_max_substep(1e-6);
    sim.step_switch_state(SwitchState::S100, TABLE_III.dc_voltage, duration);
    sim.currents().a
}

#[test]
fn long_pulse_at_theta_zero_peaks_at_twice_rated_current() {
    let i = peak(SaturatingD::chbeb2009(), 0.0, TABLE_III.long_pulse);
    assert!((i - target_peak()).abs() < 1e-3, "{i} A vs {} A", target_peak());
}

#[test]
fn saturation_makes_the_long_pulse_see_the_magnet_polarity() {
    let p = MotorParams::<f64>::chbeb2009();
    let (north, south) = (0.0, std::f64::consts::PI);
    let sat_n = peak(SaturatingD::chbeb2009(), north, TABLE_III.long_pulse);
    let sat_s = peak(SaturatingD::chbeb2009(), south, TABLE_III.long_pulse);
    let lin_n = peak(Linear::new(&p), north, TABLE_III.long_pulse);
    let lin_s = peak(Linear::new(&p), south, TABLE_III.long_pulse);
    println!(
        "long pulse peaks: saturating N {sat_n:.3} A / S {sat_s:.3} A, linear N {lin_n:.3} / S {lin_s:.3}"
    );
    assert!(sat_n > sat_s + 2.0, "saturating: N {sat_n} vs S {sat_s}");
    assert!((lin_n - lin_s).abs() < 1e-12, "linear: N {lin_n} vs S {lin_s}");
    // Opposing the magnet, the d axis stays nearly linear: within 5 % of the linear peak.
    assert!((sat_s - lin_s).abs() < 0.05 * lin_s, "S {sat_s} vs linear {lin_s}");
}

/// A 30 µs pulse moves ψd by about 10 % of ψf, where the u⁵ term already bends the curve slightly:
/// the peak differs from the linear one by ≈ 1.3 % at θ = 0 (1.166 A vs 1.151 A).
#[test]
fn short_pulses_stay_nearly_linear() {
    let p = MotorParams::<f64>::chbeb2009();
    for theta in [0.0, std::f64::consts::PI] {
        let sat = peak(SaturatingD::chbeb2009(), theta, TABLE_III.short_pulse);
        let lin = peak(Linear::new(&p), theta, TABLE_III.short_pulse);
        assert!((sat - lin).abs() < 0.015 * lin, "θ = {theta}: {sat} vs {lin}");
    }
}

#[test]
fn invalid_saturation_coefficients_are_rejected() {
    let p = MotorParams::<f64>::chbeb2009();
    assert_eq!(SaturatingD::new(-1.0, 0.1, 5, &p).unwrap_err().field, "a");
    assert_eq!(SaturatingD::new(1.0, f64::NAN, 5, &p).unwrap_err().field, "b");
    assert_eq!(SaturatingD::new(1.0, 0.1, 1, &p).unwrap_err().field, "n");
    // B too large for the Ld constraint makes A negative.
    assert_eq!(SaturatingD::with_ld_and_b(&p, 5.0, 5).unwrap_err().field, "a");
}

/// A magnet of another flux (a warmer or colder one): no current at the new flux, the maps still
/// inverse, the energy still the integral of the current, the iron's curve unchanged; bad fluxes
/// refused by name.
#[test]
fn a_changed_magnet_keeps_the_iron_and_moves_the_zero_current_flux() {
    let p = MotorParams::<f64>::chbeb2009();
    let nominal = SaturatingD::<f64>::chbeb2009();
    for k in [0.9, 1.0, 1.05] {
        let psi_f = k * p.psi_f();
        let sat = nominal.with_magnet_flux(psi_f).unwrap();
        let lin = Linear::new(&p).with_magnet_flux(psi_f).unwrap();
        for m in [&sat as &dyn MagneticModel<f64>, &lin] {
            assert!((m.flux(Dq::new(0.0, 0.0)).d - psi_f).abs() < 1e-12 * psi_f, "×{k}");
            assert!(m.energy(Dq::new(psi_f, 0.0)).abs() < 1e-12);
            for j in -50..=50 {
                let i = Dq::new(0.3 * f64::from(j), 0.2 * f64::from(j));
                let back = m.current(m.flux(i));
                assert!((back.d - i.d).abs() < 1e-10 && (back.q - i.q).abs() < 1e-12, "×{k}: {i:?}");
                // dW/dψd = 1.5 id.
                let (psi, h) = (m.flux(i), 1e-7);
                let dw =
                    (m.energy(Dq::new(psi.d + h, psi.q)) - m.energy(Dq::new(psi.d - h, psi.q))) / (2.0 * h);
                assert!((dw - 1.5 * i.d).abs() < 1e-6 * (1.0 + i.d.abs()), "×{k}: {dw} vs {}", 1.5 * i.d);
            }
        }
        // The same iron: the incremental inductance at a given total flux does not depend on the magnet.
        for psi_d in [0.04, 0.06, 0.07] {
            let (a, b) = (
                nominal.incremental_inductance(Dq::new(psi_d, 0.0)),
                sat.incremental_inductance(Dq::new(psi_d, 0.0)),
            );
            assert_eq!(a, b);
        }
    }
    // A weaker magnet saturates the iron less: Ld at no current rises a little.
    let hot = nominal.with_magnet_flux(0.9 * p.psi_f()).unwrap();
    let ld = hot.incremental_inductance(Dq::new(0.9 * p.psi_f(), 0.0)).d;
    assert!(ld > p.ld() && ld < 1.03 * p.ld(), "{ld}");
    for bad in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        assert_eq!(nominal.with_magnet_flux(bad).unwrap_err().field, "psi_f");
        assert_eq!(Linear::new(&p).with_magnet_flux(bad).unwrap_err().field, "psi_f");
    }
}
