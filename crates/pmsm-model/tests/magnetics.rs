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
