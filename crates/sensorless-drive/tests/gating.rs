//! The innovation gate of the drive's EKF: a measurement hundreds of standard deviations from the
//! prediction is not used (the prediction alone goes on, the estimate stays finite), and a run of them
//! longer than `EkfTuning::max_rejected` is refused with the count, which the drive turns into a fault.

use pmsm_model::frames::AlphaBeta;
use sensorless_drive::{DriveSettings, EkfEstimator, EkfEstimatorError, Estimator, EstimatorInput, Seed};

fn estimator() -> EkfEstimator<f64, sensorless_drive::PmsmModel<f64>, 4> {
    let s = DriveSettings::<f64>::chbeb2009();
    let mut e = EkfEstimator::pmsm(&s.motor, s.ekf).unwrap();
    e.seed(Seed { angle: 1.0, omega: 500.0, sigma: 0.01, speed_sigma: Some(1.0), currents: None }).unwrap();
    e
}

fn sample(i: AlphaBeta<f64>) -> EstimatorInput<f64> {
    EstimatorInput { i_ab: i, v_ab: Some(AlphaBeta::new(0.0, 0.0)), dt: 500e-6 }
}

#[test]
fn an_absurd_measurement_is_rejected_and_a_run_of_them_refused() {
    let mut e = estimator();
    let quiet = e.update(&sample(AlphaBeta::new(0.0, 0.0))).unwrap();
    // A value no sensor gives: before the gate it was taken, leaving NIS = inf and a state of 1e199.
    for k in 1..=5 {
        let est = e.update(&sample(AlphaBeta::new(1e200, 0.0))).unwrap();
        assert!(est.nis.unwrap() > 1e5, "{k}: {est:?}");
        assert!(e.state().iter().all(|v| v.is_finite() && v.abs() < 1e4), "{k}: {}", e.state());
        // The estimate is the prediction: the angle moved on by ω Ts.
        assert!((est.omega - quiet.omega).abs() < 1.0, "{k}: {est:?}");
    }
    let err = e.update(&sample(AlphaBeta::new(1e200, 0.0))).unwrap_err();
    assert!(matches!(err, EkfEstimatorError::Rejected { count: 6, .. }), "{err:?}");
    assert!(err.to_string().contains("6 measurements in a row"), "{err}");
    // The state survives the refusal, and a sound sample is taken again.
    assert!(e.state().iter().all(|v| v.is_finite()));
    assert!(e.update(&sample(AlphaBeta::new(0.0, 0.0))).unwrap().nis.unwrap() < 1e5);
}
