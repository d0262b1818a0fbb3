//! SVPWM: duties in [0, 1], and the period-average phase voltages — computed from the switch states
//! by the inverter model of `pmsm-model`, not by the modulator — equal the command in the linear range.

use foc_controller::Svpwm;
use pmsm_model::frames::{Abc, AlphaBeta};
use pmsm_model::inverter::SwitchState;
use proptest::prelude::*;

const VDC: f64 = 316.0;

/// Period average of the phase voltages of the seven segments, from the inverter model.
fn period_average(m: &foc_controller::Modulation<f64>) -> Abc<f64> {
    m.segments().iter().fold(Abc::new(0.0, 0.0, 0.0), |acc, s| {
        acc + SwitchState::from_bits(s.bits).phase_voltages(VDC) * s.fraction
    })
}

proptest! {
    #[test]
    fn linear_range_is_reproduced(angle in 0.0..core::f64::consts::TAU, r in 0.0..1.0_f64) {
        let svm = Svpwm::new(VDC).unwrap();
        let v = AlphaBeta::from_angle(angle) * (r * svm.linear_limit());
        let m = svm.modulate(v);
        prop_assert!(m.duties.to_array().iter().all(|d| (0.0..=1.0).contains(d)));
        prop_assert_eq!(m.scale, 1.0);
        let avg = period_average(&m);
        let want = v.to_abc();
        for k in 0..3 {
            prop_assert!((avg.phase(k) - want.phase(k)).abs() < 1e-9, "phase {k}: {} vs {}", avg.phase(k), want.phase(k));
        }
        let f: f64 = m.segments().iter().map(|s| s.fraction).sum();
        prop_assert!((f - 1.0).abs() < 1e-12 && m.segments().iter().all(|s| s.fraction >= 0.0));
    }

    #[test]
    fn outside_the_hexagon_the_angle_is_kept(angle in 0.0..core::f64::consts::TAU, r in 1.0..5.0_f64) {
        let svm = Svpwm::new(VDC).unwrap();
        // 2 Vdc / 3 is the hexagon's vertex radius: r ≥ 1 of it is outside (or on) the hexagon everywhere.
        let v = AlphaBeta::from_angle(angle) * (r * 2.0 * VDC / 3.0);
        let m = svm.modulate(v);
        prop_assert!(m.duties.to_array().iter().all(|d| (0.0..=1.0).contains(d)));
        prop_assert!(m.scale <= 1.0);
        let avg = period_average(&m).to_alpha_beta();
        // Same direction as the command, magnitude on the hexagon: one leg at 0 and one at 1.
        prop_assert!(pmsm_model::frames::angle_diff(avg.angle(), angle).abs() < 1e-9);
        prop_assert!((avg.alpha - m.v_ab.alpha).abs() < 1e-9 && (avg.beta - m.v_ab.beta).abs() < 1e-9);
        let d = m.duties.to_array();
        let (hi, lo) = (d.iter().cloned().fold(0.0, f64::max), d.iter().cloned().fold(1.0, f64::min));
        prop_assert!((hi - 1.0).abs() < 1e-12 && lo.abs() < 1e-12);
        prop_assert!(avg.norm() >= svm.linear_limit() * (1.0 - 1e-12) && avg.norm() <= 2.0 * VDC / 3.0 * (1.0 + 1e-12));
    }

    #[test]
    fn edges_agree_with_the_duties(angle in 0.0..core::f64::consts::TAU, r in 0.0..1.0_f64) {
        let svm = Svpwm::new(VDC).unwrap();
        let m = svm.modulate(AlphaBeta::from_angle(angle) * (r * svm.linear_limit()));
        let period = 200e-6;
        let e = m.edges(period);
        for (edge, d) in [(e.a, m.duties.a), (e.b, m.duties.b), (e.c, m.duties.c)] {
            prop_assert!(((edge.off - edge.on) - d * period).abs() < 1e-15);
            prop_assert!((edge.on + edge.off - period).abs() < 1e-15); // centred
        }
    }
}

#[test]
fn vertices_of_the_hexagon_are_reached_exactly() {
    let svm = Svpwm::new(VDC).unwrap();
    for s in SwitchState::ACTIVE {
        let v = s.phase_voltages(VDC).to_alpha_beta();
        let m = svm.modulate(v);
        assert!((m.scale - 1.0).abs() < 1e-12, "{s}: scale {}", m.scale);
        let avg = period_average(&m).to_alpha_beta();
        assert!((avg.alpha - v.alpha).abs() < 1e-9 && (avg.beta - v.beta).abs() < 1e-9, "{s}");
    }
}

#[test]
fn non_finite_command_gives_zero_voltage() {
    let m = Svpwm::new(VDC).unwrap().modulate(AlphaBeta::new(f64::NAN, 1.0));
    assert_eq!(m.duties, Abc::new(0.5, 0.5, 0.5));
    assert!(Svpwm::new(-1.0_f64).is_err());
}
