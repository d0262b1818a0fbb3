//! Configuration errors name the field and value; non-finite inputs are rejected without touching
//! the controller state.

use foc_controller::{CurrentStrategy, FieldError, FocConfig, FocController, FocInput, Machine, Tuning};
use pmsm_model::frames::AlphaBeta;

fn rejects(mut edit: impl FnMut(&mut FocConfig<f64>)) -> FieldError {
    let mut cfg = FocConfig::chbeb2009();
    edit(&mut cfg);
    FocController::new(cfg).unwrap_err()
}

#[test]
fn invalid_configurations_are_named() {
    assert_eq!(rejects(|c| c.sample_time = 0.0).field, "sample_time");
    assert_eq!(rejects(|c| c.dc_voltage = f64::NAN).field, "dc_voltage");
    assert_eq!(rejects(|c| c.modulation_limit = 0.0).field, "modulation_limit");
    assert_eq!(rejects(|c| c.machine.lq = -1e-3).field, "machine.lq");
    assert_eq!(rejects(|c| c.machine.pole_pairs = 0.5).field, "machine.pole_pairs");
    assert_eq!(rejects(|c| c.max_current = 0.0).field, "max_current");
    assert_eq!(rejects(|c| c.angle_advance = -0.5).field, "angle_advance");
    let e = rejects(|c| c.speed.ki = -3.0);
    assert_eq!(e.field, "speed.ki");
    assert_eq!(e.value, -3.0);
    assert!(e.to_string().contains("speed.ki"));
}

#[test]
fn tuned_validates_its_inputs() {
    let m = Machine::from_params(&pmsm_model::params::MotorParams::<f64>::chbeb2009());
    let bad = Tuning { current_bandwidth: 1000.0, speed_spacing: 1.0 };
    assert_eq!(FocConfig::tuned(m, 316.0, 500e-6, 15.0, bad).unwrap_err().field, "speed_spacing");
    // The preset is exactly the tuning rule applied to Table III.
    let t = FocConfig::tuned(m, 316.0, 500e-6, 15.0, Tuning::chbeb2009()).unwrap();
    assert_eq!(t, FocConfig::chbeb2009());
    assert_eq!(t.with_strategy(CurrentStrategy::Mtpa).strategy, CurrentStrategy::Mtpa);
}

#[test]
fn non_finite_inputs_leave_the_state_untouched() {
    let mut foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    let good = FocInput {
        i_ab: AlphaBeta::new(1.0, 0.5),
        theta: 0.3,
        omega: 100.0,
        speed_ref: 200.0,
        dc_voltage: 316.0,
        v_injection: Default::default(),
    };
    foc.step(good).unwrap();
    let before = foc;
    for (field, bad) in [
        ("i_alpha", FocInput { i_ab: AlphaBeta::new(f64::NAN, 0.5), ..good }),
        ("theta", FocInput { theta: f64::INFINITY, ..good }),
        ("omega", FocInput { omega: f64::NAN, ..good }),
        ("speed_ref", FocInput { speed_ref: f64::NEG_INFINITY, ..good }),
        ("dc_voltage", FocInput { dc_voltage: f64::NAN, ..good }),
        ("dc_voltage", FocInput { dc_voltage: 0.0, ..good }),
        ("dc_voltage", FocInput { dc_voltage: -316.0, ..good }),
    ] {
        let e = foc.step(bad).unwrap_err();
        assert_eq!(e.field, field);
        assert_eq!(foc, before);
    }
}
