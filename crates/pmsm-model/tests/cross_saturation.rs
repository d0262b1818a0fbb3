//! The cross-saturating magnetic model: an invertible, conservative map (Maxwell's reciprocity), the
//! base model when uncoupled, and the saliency-axis shift its parameterisation promises.

use pmsm_model::frames::Dq;
use pmsm_model::magnetics::{CHBEB2009_AXIS_SHIFT, CrossSaturating, MagneticModel, SaturatingD};
use pmsm_model::params::{MotorParams, chbeb2009::TABLE_III};

/// Currents over the drive's range and somewhat beyond (the limit is 15 A).
fn grid() -> impl Iterator<Item = Dq<f64>> {
    (-20..=20).flat_map(|a| (-20..=20).map(move |b| Dq::new(0.9 * f64::from(a), 0.9 * f64::from(b))))
}

#[test]
fn flux_and_current_are_inverse() {
    let m = CrossSaturating::<f64>::chbeb2009();
    let mut worst = 0.0_f64;
    for i in grid() {
        let psi = m.flux(i);
        let back = m.current(psi);
        let err = ((back.d - i.d).abs()).max((back.q - i.q).abs()) / (1.0 + i.d.abs().max(i.q.abs()));
        worst = worst.max(err);
        // And the other way round: the flux of the current of a flux.
        let again = m.flux(back);
        assert!((again.d - psi.d).abs() <= 1e-13 && (again.q - psi.q).abs() <= 1e-13, "{i:?}");
    }
    println!("round trip: worst relative error {worst:.1e}");
    assert!(worst < 1e-12, "{worst:e}");
}

#[test]
fn the_map_is_reciprocal_and_its_inductances_are_the_jacobian() {
    let m = CrossSaturating::<f64>::chbeb2009();
    let h = 1e-4;
    let mut worst = (0.0_f64, 0.0_f64);
    for i in grid() {
        let psi = m.flux(i);
        let fd = |di: Dq<f64>| {
            let (p, n) = (m.flux(i + di), m.flux(i - di));
            Dq::new((p.d - n.d) / (2.0 * h), (p.q - n.q) / (2.0 * h))
        };
        let (by_d, by_q) = (fd(Dq::new(h, 0.0)), fd(Dq::new(0.0, h)));
        // ∂ψd/∂iq = ∂ψq/∂id (central differences: O(h²) of the third derivatives, ~1e-13 H here; the mutual inductance itself is ~2e-4 H).
        worst.0 = worst.0.max((by_q.d - by_d.q).abs());
        let l = m.incremental_inductance(psi);
        let mutual = m.incremental_mutual_inductance(psi);
        let analytic = [l.d, l.q, mutual, mutual];
        let numeric = [by_d.d, by_q.q, by_q.d, by_d.q];
        for (a, n) in analytic.iter().zip(numeric) {
            worst.1 = worst.1.max((a - n).abs());
        }
    }
    println!(
        "reciprocity: |∂ψd/∂iq − ∂ψq/∂id| ≤ {:.1e} H; analytic against numeric ≤ {:.1e} H",
        worst.0, worst.1
    );
    assert!(worst.0 < 1e-11 && worst.1 < 1e-11, "{worst:?}");
}

#[test]
fn the_currents_are_the_gradient_of_the_field_energy() {
    let m = CrossSaturating::<f64>::chbeb2009();
    assert!(m.energy(m.flux(Dq::default())).abs() < 1e-15);
    let h = 1e-6;
    let mut worst = 0.0_f64;
    for i in grid() {
        let psi = m.flux(i);
        let w = |d: f64, q: f64| m.energy(psi + Dq::new(d, q));
        let grad = Dq::new((w(h, 0.0) - w(-h, 0.0)) / (2.0 * h), (w(0.0, h) - w(0.0, -h)) / (2.0 * h));
        let i = m.current(psi);
        worst =
            worst.max((grad.d - 1.5 * i.d).abs().max((grad.q - 1.5 * i.q).abs()) / (1.0 + i.d.hypot(i.q)));
    }
    println!("dW/dψ = 1.5 i within {worst:.1e}");
    assert!(worst < 1e-7, "{worst:e}");
}

#[test]
fn without_coupling_it_is_the_saturating_model_to_the_bit() {
    let base = SaturatingD::<f64>::chbeb2009();
    let m = CrossSaturating::new(base, 0.0).unwrap();
    for i in grid() {
        let psi = base.flux(i);
        assert_eq!(m.flux(i), psi, "{i:?}");
        assert_eq!(m.current(psi), base.current(psi), "{i:?}");
        assert_eq!(m.energy(psi).to_bits(), base.energy(psi).to_bits(), "{i:?}");
        assert_eq!(m.incremental_inductance(psi), base.incremental_inductance(psi), "{i:?}");
        assert_eq!(m.incremental_mutual_inductance(psi), 0.0);
        assert_eq!(m.saliency_axis_shift(psi), 0.0);
    }
}

#[test]
fn the_preset_turns_the_saliency_axis_by_its_shift_at_rated_current() {
    let p = MotorParams::<f64>::chbeb2009();
    let m = CrossSaturating::<f64>::chbeb2009();
    let rated = TABLE_III.rated_current();
    // Exact at the flux point of the parameterisation.
    let at_flux_point = m.saliency_axis_shift(Dq::new(p.psi_f(), p.lq() * rated));
    assert!((at_flux_point - CHBEB2009_AXIS_SHIFT).abs() < 1e-12, "{}°", at_flux_point.to_degrees());
    // Near it at the current (0, I), towards +q (the estimate leads) for motoring, and odd in iq.
    let shift = |id: f64, iq: f64| m.saliency_axis_shift(m.flux(Dq::new(id, iq))).to_degrees();
    let (motoring, braking) = (shift(0.0, rated), shift(0.0, -rated));
    println!(
        "shift at rated current: {motoring:.3}° (flux point {:.3}°), at −rated {braking:.3}°, at half {:.3}°, \
         at (−2 A, rated) {:.3}°; coupling c = {:.5}",
        at_flux_point.to_degrees(),
        shift(0.0, rated / 2.0),
        shift(-2.0, rated),
        m.coupling()
    );
    assert!((motoring - 5.0).abs() < 0.1, "{motoring}°");
    assert!((motoring + braking).abs() < 1e-12);
    // Proportional to iq where the shift is small: half the current, about half the shift.
    assert!((shift(0.0, rated / 2.0) - motoring / 2.0).abs() < 0.05);
    // The physics: q current lowers the d flux, and the magnet's flux linkage drops under load.
    let loaded = m.flux(Dq::new(0.0, rated));
    assert!(m.incremental_mutual_inductance(loaded) < 0.0 && loaded.d < p.psi_f());
}

#[test]
fn f32_round_trip() {
    let m = CrossSaturating::<f32>::chbeb2009();
    for i in grid() {
        let i = Dq::new(i.d as f32, i.q as f32);
        let back = m.current(m.flux(i));
        assert!(
            (back.d - i.d).abs() < 2e-5 * (1.0 + i.d.abs())
                && (back.q - i.q).abs() < 2e-5 * (1.0 + i.q.abs())
        );
    }
}

#[test]
fn invalid_couplings_are_rejected_by_name() {
    let base = SaturatingD::<f64>::chbeb2009();
    for c in [-0.01, 1.0, f64::NAN, f64::INFINITY] {
        assert_eq!(CrossSaturating::new(base, c).unwrap_err().field, "c", "{c}");
    }
    // A shift against the saliency's sign, one too large for a coupling below 1, and no current.
    for (shift, current, field) in
        [(-0.05, 7.0, "shift"), (0.7, 7.0, "shift"), (f64::NAN, 7.0, "shift"), (0.05, -1.0, "current")]
    {
        assert_eq!(CrossSaturating::with_axis_shift(base, shift, current).unwrap_err().field, field);
    }
}
