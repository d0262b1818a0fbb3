//! Parameter validation and property tests of the frame transforms, for both scalar types.

use pmsm_model::Real;
use pmsm_model::frames::{Abc, AlphaBeta, Dq, Rotation, angle_diff, wrap_2pi, wrap_pi};
use pmsm_model::params::{InverterParams, MotorParams, MotorSpec};
use proptest::prelude::*;

#[test]
fn table_iii_preset_and_derived_flux() {
    let p = MotorParams::<f64>::chbeb2009();
    assert!((p.psi_f() - 0.061467).abs() < 1e-6);
    assert!((p.torque_constant() - 0.461).abs() < 1e-12);
    // Ld = ls + 1.5 (L0 − L2), Lq = ls + 1.5 (L0 + L2).
    assert!((p.leakage() + 1.5 * (p.l0() - p.l2()) - p.ld()).abs() < 1e-15);
    assert!((p.leakage() + 1.5 * (p.l0() + p.l2()) - p.lq()).abs() < 1e-15);
    // SPEC's sanity figures: back-EMF at 4000 rpm ≈ 129 V peak, under the ≈ 182 V SVPWM gives from 316 V.
    let omega = pmsm_model::mechanics::rpm_to_electrical(&p, 4000.0);
    assert!((omega * p.psi_f() - 128.7).abs() < 0.1);
    assert!(omega * p.psi_f() < 316.0 / 3f64.sqrt());
}

#[test]
fn every_bad_field_is_named_with_its_value() {
    let good = MotorParams::<f64>::chbeb2009().spec();
    type Edit = fn(&mut MotorSpec<f64>);
    let cases: [(&str, f64, Edit); 9] = [
        ("rs", 0.0, |s| s.rs = 0.0),
        ("rs", f64::NAN, |s| s.rs = f64::NAN),
        ("ld", -1e-3, |s| s.ld = -1e-3),
        ("lq", f64::INFINITY, |s| s.lq = f64::INFINITY),
        ("psi_f", 0.0, |s| s.psi_f = 0.0),
        ("inertia", -2.0, |s| s.inertia = -2.0),
        ("friction", -1e-4, |s| s.friction = -1e-4),
        ("leakage", 0.01, |s| s.leakage = 0.01),
        ("pole_pairs", 0.0, |s| s.pole_pairs = 0),
    ];
    for (field, value, edit) in cases {
        let mut s = good;
        edit(&mut s);
        let e = MotorParams::new(s).unwrap_err();
        assert_eq!(e.field, field);
        assert!(e.value == value || (value.is_nan() && e.value.is_nan()), "{e}");
        assert!(e.to_string().contains(field), "{e}");
    }
    assert!(MotorParams::new(good).is_ok());
    assert_eq!(InverterParams::new(-316.0, 5e3, 0.0).unwrap_err().field, "dc_voltage");
    assert_eq!(InverterParams::new(316.0, 0.0, 0.0).unwrap_err().field, "pwm_frequency");
    assert_eq!(InverterParams::new(316.0, 5e3, -1e-6).unwrap_err().field, "dead_time");
}

fn tol<T: Real>() -> f64 {
    if core::mem::size_of::<T>() == 4 { 2e-4 } else { 1e-11 }
}

/// The same properties for each scalar type, as nalgebra's suite does.
macro_rules! frame_properties {
    ($modname:ident, $t:ty) => {
        mod $modname {
            use super::*;
            proptest! {
                #[test]
                fn clarke_round_trip_of_zero_sum_sets(a in -100.0..100.0f64, b in -100.0..100.0f64) {
                    let abc = Abc::new(a as $t, b as $t, (-a - b) as $t);
                    let back = abc.to_alpha_beta().to_abc();
                    for k in 0..3 {
                        prop_assert!(((back.phase(k) - abc.phase(k)) as f64).abs() < tol::<$t>() * 100.0);
                    }
                }

                #[test]
                fn clarke_drops_the_zero_sequence(a in -50.0..50.0f64, b in -50.0..50.0f64, c in -50.0..50.0f64, z in -50.0..50.0f64) {
                    let x = Abc::new(a as $t, b as $t, c as $t);
                    let y = x.map(|v| v + z as $t);
                    let (p, q) = (x.to_alpha_beta(), y.to_alpha_beta());
                    prop_assert!(((p.alpha - q.alpha) as f64).abs() < tol::<$t>() * 100.0);
                    prop_assert!(((p.beta - q.beta) as f64).abs() < tol::<$t>() * 100.0);
                }

                #[test]
                fn park_preserves_norm_and_inverts(al in -100.0..100.0f64, be in -100.0..100.0f64, th in -20.0..20.0f64) {
                    let v = AlphaBeta::new(al as $t, be as $t);
                    let d = v.to_dq(th as $t);
                    let back = d.to_alpha_beta(th as $t);
                    prop_assert!(((d.norm() - v.norm()) as f64).abs() < tol::<$t>() * 100.0);
                    prop_assert!(((back.alpha - v.alpha) as f64).abs() < tol::<$t>() * 100.0);
                    prop_assert!(((back.beta - v.beta) as f64).abs() < tol::<$t>() * 100.0);
                }

                #[test]
                fn park_of_the_rotor_angle_turns_the_angle_into_zero(th in -20.0..20.0f64, m in 0.1..100.0f64) {
                    // A vector on the d axis has q = 0 and d = |v| in its own rotor frame.
                    let v = AlphaBeta::from_angle(th as $t) * (m as $t);
                    let d = Rotation::new(th as $t).park(v);
                    prop_assert!(((d.d - m as $t) as f64).abs() < tol::<$t>() * 100.0);
                    prop_assert!((d.q as f64).abs() < tol::<$t>() * 100.0);
                }

                #[test]
                fn wrapping_lands_in_range_and_keeps_the_angle(th in -1000.0..1000.0f64) {
                    let w = wrap_2pi(th as $t);
                    prop_assert!(w >= 0.0 && w < std::f64::consts::TAU as $t);
                    let p = wrap_pi(th as $t);
                    prop_assert!(p >= -(std::f64::consts::PI as $t) && p < std::f64::consts::PI as $t);
                    prop_assert!(((angle_diff(w, th as $t)) as f64).abs() < tol::<$t>() * 1e4);
                }

                #[test]
                fn dq_rotation_commutes_with_angle_offsets(d in -10.0..10.0f64, q in -10.0..10.0f64, th in -6.0..6.0f64, off in -6.0..6.0f64) {
                    // Rotating a dq vector into αβ by θ + φ equals rotating by φ the vector rotated by θ.
                    let v = Dq::new(d as $t, q as $t);
                    let direct = v.to_alpha_beta((th + off) as $t);
                    let twice = v.to_alpha_beta(th as $t).to_dq(-(off as $t));
                    prop_assert!(((direct.alpha - twice.d) as f64).abs() < tol::<$t>() * 100.0);
                    prop_assert!(((direct.beta - twice.q) as f64).abs() < tol::<$t>() * 100.0);
                }
            }
        }
    };
}
frame_properties!(f64_frames, f64);
frame_properties!(f32_frames, f32);
