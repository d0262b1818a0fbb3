//! A voltage injected through `CurrentSample::v_injection` reaches the modulator and nothing else: the
//! modulated voltage differs by exactly the injection (turned by the advanced angle), the loops are left
//! as they would be without it, and a controller that cannot inject refuses it.

use foc_controller::{
    CurrentControl, CurrentController, CurrentSample, FocConfig, HysteresisConfig, HysteresisController,
};
use pmsm_model::frames::{AlphaBeta, Dq, Rotation};

fn sample(v_injection: Dq<f64>) -> CurrentSample<f64> {
    CurrentSample {
        i_ab: AlphaBeta::new(1.0, -0.5),
        theta: 0.8,
        omega: 40.0,
        i_dq_ref: Dq::new(-1.0, 4.0),
        dc_voltage: 316.0,
        v_injection,
    }
}

#[test]
fn the_injection_is_modulated_and_the_loops_do_not_see_it() {
    let cfg = FocConfig::<f64>::chbeb2009();
    let mut plain = CurrentController::new(&cfg).unwrap();
    let mut injected = plain;
    let v = Dq::new(24.0, 0.0);
    for k in 0..20 {
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        let a = plain.sample(&sample(Dq::default())).unwrap();
        let b = injected.sample(&sample(v * sign)).unwrap();
        let advanced = Rotation::new(0.8 + cfg.angle_advance * cfg.sample_time * 40.0);
        let expected = advanced.inverse_park(v * sign);
        let diff = b.v_ab.unwrap() - a.v_ab.unwrap();
        assert!((diff - expected).norm() < 1e-9, "sample {k}: {diff:?} vs {expected:?}");
        // The PI states agree: without the injection both give the same command next.
        let (mut p, mut q) = (plain, injected);
        let next = |c: &mut CurrentController<f64>| c.sample(&sample(Dq::default())).unwrap().v_ab;
        assert_eq!(next(&mut p), next(&mut q), "sample {k}");
    }
}

#[test]
fn a_hysteresis_controller_refuses_an_injection() {
    let mut c = HysteresisController::new(HysteresisConfig { band: 0.5, max_current: 15.0 }).unwrap();
    let e = c.sample(&sample(Dq::new(5.0, 0.0))).unwrap_err();
    assert_eq!((e.field, e.value), ("v_injection", 5.0));
    assert!(c.sample(&sample(Dq::default())).is_ok());
}
