//! The start-up state machine and the control step's fault handling, on the simulated motor.

use pmsm_model::frames::Abc;
use pmsm_model::magnetics::{Linear, SaturatingD};
use pmsm_model::params::MotorParams;
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::SimProbe;
use pulse_position::{Detector, DetectorConfig};
use sensorless_drive::{ControllerConfig, DriveError, FaultReason, Phase, PhaseKind, SensorlessDrive};

fn drive() -> SensorlessDrive<f64> {
    SensorlessDrive::new(ControllerConfig::chbeb2009()).unwrap()
}

#[test]
fn detect_seed_run_on_the_saturating_motor() {
    let mut d = drive();
    let p = MotorParams::chbeb2009();
    let theta = 4.0; // beyond 180°: the polarity test must flip the modulo-180° angle
    let mut sim = Simulator::new(p, SaturatingD::chbeb2009(), RotorMode::Free);
    sim.set_angle(theta);
    let mut probe = SimProbe::new(sim, 316.0);
    let det = Detector::new(DetectorConfig::default()).unwrap();
    let phase = d.detect(&det, &mut probe, 0.0).unwrap().clone();
    let Phase::Seed { angle, sigma } = phase else { panic!("expected Seed, got {phase:?}") };
    assert!(pmsm_model::frames::angle_diff(angle, theta).abs() < 5f64.to_radians(), "angle {angle}");
    // Noise-free read-back: the seed's uncertainty is the configured floor.
    assert_eq!(sigma, d.config().ekf.min_seed_sigma);
    d.seed_detected().unwrap();
    assert_eq!(d.phase(), &Phase::Run);
    assert!((d.filter().state()[3] - angle).abs() < 1e-12);
    assert!((d.filter().covariance()[(3, 3)] - sigma * sigma).abs() < 1e-15);
}

#[test]
fn ambiguous_polarity_faults_and_restart_returns_to_detect() {
    // Without saturation the long pulses cannot tell north from south.
    let mut d = drive();
    let p = MotorParams::chbeb2009();
    let mut probe = SimProbe::new(Simulator::new(p, Linear::new(&p), RotorMode::Locked), 316.0);
    let det = Detector::new(DetectorConfig::default()).unwrap();
    let phase = d.detect(&det, &mut probe, 0.0).unwrap().clone();
    assert!(matches!(phase, Phase::Fault(FaultReason::AmbiguousPolarity { .. })), "{phase:?}");
    assert!(matches!(d.seed_detected(), Err(DriveError::Phase { phase: PhaseKind::Fault, .. })));
    d.restart().unwrap();
    assert_eq!(d.phase(), &Phase::Detect);
}

#[test]
fn outside_run_the_step_holds_zero_voltage() {
    let mut d = drive();
    let out = d.step(Abc::new(1.0, -0.5, -0.5), 100.0);
    assert_eq!(out.duties, Abc::new(0.5, 0.5, 0.5));
    assert_eq!(d.phase(), &Phase::Detect);
}

#[test]
fn overcurrent_trips_with_the_value() {
    let mut d = drive();
    d.seed(0.0, 0.01).unwrap();
    d.step(Abc::new(0.0, 0.0, 0.0), 100.0);
    let out = d.step(Abc::new(19.0, -9.5, -9.5), 100.0);
    assert_eq!(out.duties, Abc::new(0.5, 0.5, 0.5));
    assert_eq!(d.phase(), &Phase::Fault(FaultReason::Overcurrent { current: 19.0, limit: 18.0 }));
    assert!(matches!(d.seed(0.0, 0.1), Err(DriveError::Phase { operation: "seed", .. })));
}

#[test]
fn non_finite_sample_is_a_numerical_fault_not_a_panic() {
    let mut d = drive();
    d.seed(0.0, 0.01).unwrap();
    let before = *d.filter().state();
    d.step(Abc::new(f64::NAN, 0.0, 0.0), 100.0);
    assert!(matches!(d.phase(), Phase::Fault(FaultReason::Numerical { .. })), "{:?}", d.phase());
    assert_eq!(*d.filter().state(), before);
}

#[test]
fn innovations_far_beyond_the_model_trip_the_divergence_monitor() {
    // Currents that no motor at standstill with zero voltage history could produce: a rotating 10 A
    // vector at 50 Hz seen by a filter seeded at rest.
    let mut d = drive();
    d.seed(0.0, 0.01).unwrap();
    let mut tripped = None;
    for k in 0..200_u32 {
        let a = f64::from(k) * 0.157;
        let i = pmsm_model::frames::AlphaBeta::new(10.0 * a.cos(), 10.0 * a.sin()).to_abc();
        d.step(i, 0.0);
        if let Phase::Fault(reason) = d.phase() {
            tripped = Some((k, reason.clone()));
            break;
        }
    }
    let (k, reason) = tripped.expect("the monitor must trip");
    assert!(matches!(reason, FaultReason::Divergence { mean_nis, limit } if mean_nis > limit), "{reason:?}");
    // The window must be full before it can trip.
    assert!(k as usize + 1 >= sensorless_drive::drive::NIS_WINDOW, "tripped after {k} samples");
}

#[test]
fn invalid_settings_name_their_field() {
    let mut c = ControllerConfig::<f64>::chbeb2009();
    c.ekf.r_current = 0.0;
    let Err(DriveError::Config(e)) = SensorlessDrive::new(c) else { panic!() };
    assert_eq!((e.field.as_str(), e.value), ("ekf.r_current", 0.0));
    let mut c = ControllerConfig::<f64>::chbeb2009();
    c.monitor.nis_limit = f64::INFINITY;
    let Err(DriveError::Config(e)) = SensorlessDrive::new(c) else { panic!() };
    assert_eq!(e.field, "monitor.nis_limit");
    let mut c = ControllerConfig::<f64>::chbeb2009();
    c.foc.max_current = -1.0;
    let Err(DriveError::Config(e)) = SensorlessDrive::new(c) else { panic!() };
    assert_eq!(e.field, "foc.max_current");
    let mut c = ControllerConfig::<f64>::chbeb2009();
    c.ekf.discretisation = sensorless_drive::model::Discretisation::Rk4 { substeps: 0 };
    let Err(DriveError::Config(e)) = SensorlessDrive::new(c) else { panic!() };
    assert_eq!(e.field, "ekf.discretisation.substeps");
    assert!(e.to_string().contains("1 to 16"), "{e}");
}

#[test]
fn f32_drive_runs_the_same_step() {
    let mut d = SensorlessDrive::new(ControllerConfig::<f32>::chbeb2009()).unwrap();
    d.seed(0.3, 0.05).unwrap();
    let out = d.step(Abc::new(0.1, -0.05, -0.05), 100.0);
    assert_eq!(d.phase(), &Phase::Run);
    assert!(out.duties.to_array().iter().all(|x| (0.0..=1.0).contains(x)));
}
