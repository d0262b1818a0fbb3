//! The standstill resistance measurement with hand-made samples: what a broken winding does.

use foc_controller::{FocConfig, FocController};
use pmsm_model::frames::Abc;
use sensorless_drive::{CommissionSettings, FaultReason, ResistanceMeasurement};

#[test]
fn no_current_response_is_a_fault_that_names_the_span() {
    let mut foc = FocController::new(FocConfig::chbeb2009()).unwrap();
    let mut m = ResistanceMeasurement::new(0.3, CommissionSettings::chbeb2009(), 500e-6, 18.0).unwrap();
    // An open winding: the measured current stays at zero whatever the voltage.
    let fault = loop {
        match m.step(&mut foc, Abc::new(0.0, 0.0, 0.0), 316.0) {
            Ok(Some(out)) => assert!(
                out.v_dq.is_some_and(|v: pmsm_model::frames::Dq<f64>| v.d.abs() > 0.0)
                    || out.i_dq_ref.d == 0.0
            ),
            Ok(None) => panic!("completed without a current"),
            Err(f) => break f,
        }
    };
    let FaultReason::ResistanceMeasurement { current_span, commanded_span, .. } = fault else {
        panic!("{fault:?}")
    };
    assert_eq!((current_span, commanded_span), (0.0, 4.0));
    assert!(m.estimate().is_none());
}

#[test]
fn settings_out_of_range_name_their_field() {
    let bad = CommissionSettings { settle: -1.0, ..CommissionSettings::chbeb2009() };
    let e = ResistanceMeasurement::new(0.3, bad, 500e-6, 18.0).unwrap_err();
    assert_eq!(e.field, "settings.settle");
    let e = ResistanceMeasurement::new(f64::NAN, CommissionSettings::chbeb2009(), 500e-6, 18.0).unwrap_err();
    assert_eq!(e.field, "angle");
}
