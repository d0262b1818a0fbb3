//! Construction checks, typed errors, Jacobian checking, chi-square quantiles and the NIS monitor.

mod common;

use common::pmsm::{Currents, Pmsm};
use ekf::{
    CovarianceForm, Ekf, Error, MeasurementModel, NisMonitor, NisStatus, ProcessModel, Quantity,
    check_measurement_jacobian, check_process_jacobian, chi_square_quantile, normal_quantile,
};
use nalgebra::{SMatrix, SVector, Vector1, Vector2, Vector4};

fn ok_filter() -> Ekf<f64, 2, 1> {
    Ekf::new(Vector2::zeros(), SMatrix::identity(), SMatrix::identity() * 0.1, SMatrix::identity())
        .expect("valid")
}

#[test]
fn construction_rejects_invalid_matrices_and_names_them() {
    let i2 = SMatrix::<f64, 2, 2>::identity();
    let r = SMatrix::<f64, 1, 1>::identity();
    let asym = SMatrix::<f64, 2, 2>::new(1.0, 0.5, 0.4, 1.0);
    let indefinite = SMatrix::<f64, 2, 2>::new(1.0, 2.0, 2.0, 1.0);
    let nan = SMatrix::<f64, 2, 2>::new(1.0, 0.0, 0.0, f64::NAN);
    let e = Ekf::new(Vector2::zeros(), asym, i2, r).unwrap_err();
    assert!(matches!(e, Error::NotSymmetric { what: Quantity::Covariance, row: 1, col: 0, .. }), "{e}");
    assert!((matches!(e, Error::NotSymmetric { difference, .. } if (difference - 0.1).abs() < 1e-12)));
    let e = Ekf::new(Vector2::zeros(), i2, indefinite, r).unwrap_err();
    assert!(
        matches!(e, Error::NotPositiveDefinite { what: Quantity::ProcessNoise, value } if value < 0.0),
        "{e}"
    );
    let e = Ekf::new(Vector2::zeros(), i2, nan, r).unwrap_err();
    assert_eq!(e.to_string(), "process noise covariance[3] is not finite (NaN)");
    let e = Ekf::new(Vector2::zeros(), i2, i2, SMatrix::<f64, 1, 1>::zeros()).unwrap_err();
    assert_eq!(e.quantity(), Quantity::MeasurementNoise);
    let e = Ekf::new(Vector2::new(0.0, f64::INFINITY), i2, i2, r).unwrap_err();
    assert!(
        matches!(e, Error::NonFinite { what: Quantity::State, index: 1, value } if value == f64::INFINITY)
    );
    // A singular (semidefinite) Q is valid, a singular P or R is not.
    let singular = SMatrix::<f64, 2, 2>::new(1.0, 1.0, 1.0, 1.0);
    assert!(Ekf::new(Vector2::zeros(), i2, singular, r).is_ok());
    assert!(Ekf::new(Vector2::zeros(), i2, SMatrix::zeros(), r).is_ok());
    assert!(Ekf::new(Vector2::zeros(), singular, i2, r).is_err());
}

struct Huge;
impl MeasurementModel<f64, 2, 1> for Huge {
    fn measure(&self, x: &Vector2<f64>) -> Vector1<f64> {
        Vector1::new(x[0])
    }
    fn measurement_jacobian(&self, _x: &Vector2<f64>) -> SMatrix<f64, 1, 2> {
        SMatrix::<f64, 1, 2>::new(1e200, 0.0)
    }
}

struct Position;
impl MeasurementModel<f64, 2, 1> for Position {
    fn measure(&self, x: &Vector2<f64>) -> Vector1<f64> {
        Vector1::new(x[0])
    }
}

struct Drift;
impl ProcessModel<f64, 2, 0> for Drift {
    fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, dt: f64) -> Vector2<f64> {
        Vector2::new(x[0] + dt * x[1], x[1])
    }
}

struct Blows;
impl ProcessModel<f64, 2, 0> for Blows {
    fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, _dt: f64) -> Vector2<f64> {
        Vector2::new(x[0], f64::NAN)
    }
    fn process_jacobian(&self, _x: &Vector2<f64>, _u: &SVector<f64, 0>, _dt: f64) -> SMatrix<f64, 2, 2> {
        SMatrix::identity()
    }
}

#[test]
fn failing_steps_report_the_cause_and_change_nothing() {
    let mut f = ok_filter();
    f.step(&Drift, &SVector::zeros(), 0.1, &Position, &Vector1::new(1.0)).expect("step");
    let before = f;
    let e = f.update(&Huge, &Vector1::new(1.0)).unwrap_err();
    assert!(matches!(e, Error::NotPositiveDefinite { what: Quantity::InnovationCovariance, .. }), "{e}");
    let e = f.predict(&Blows, &SVector::zeros(), 0.1).unwrap_err();
    assert!(matches!(e, Error::NonFinite { what: Quantity::PredictedState, index: 1, .. }), "{e}");
    // A combined step whose update fails does not keep its prediction.
    let e = f.step(&Drift, &SVector::zeros(), 0.1, &Position, &Vector1::new(f64::NAN)).unwrap_err();
    assert_eq!(e.quantity(), Quantity::Measurement);
    let e = f.update_with(&Position, &Vector1::new(0.0), &SMatrix::<f64, 1, 1>::new(-1.0)).unwrap_err();
    assert_eq!(e.quantity(), Quantity::MeasurementNoise);
    assert_eq!(before, f);
    assert!(f.set_process_noise(SMatrix::<f64, 2, 2>::new(1.0, 3.0, 3.0, 1.0)).is_err());
    assert_eq!(before, f);
}

/// A state set names a non-finite entry and changes nothing; a good one keeps the covariance and the
/// last innovation.
#[test]
fn a_set_state_checks_it_and_keeps_the_covariance_and_the_innovation() {
    let mut f = ok_filter();
    f.step(&Drift, &SVector::zeros(), 0.1, &Position, &Vector1::new(1.0)).expect("step");
    let before = f;
    let e = f.set_state(Vector2::new(0.0, f64::INFINITY)).unwrap_err();
    assert!(matches!(e, Error::NonFinite { what: Quantity::State, index: 1, .. }), "{e}");
    assert_eq!(before, f);
    f.set_state(Vector2::new(3.0, -1.0)).expect("set");
    assert_eq!(*f.state(), Vector2::new(3.0, -1.0));
    assert_eq!((f.covariance(), f.innovation()), (before.covariance(), before.innovation()));
}

/// An added variance names a bad index or value (or an overflowing result) and changes nothing; a
/// good one changes that variance alone and keeps the estimate and the last innovation.
#[test]
fn an_added_variance_checks_its_arguments_and_changes_that_variance_alone() {
    let mut f = ok_filter();
    f.step(&Drift, &SVector::zeros(), 0.1, &Position, &Vector1::new(1.0)).expect("step");
    let before = f;
    assert_eq!(
        f.add_variance(2, 0.1).unwrap_err(),
        Error::OutOfRange { what: Quantity::Scaling, value: 2.0 }
    );
    assert_eq!(
        f.add_variance(0, -0.1).unwrap_err(),
        Error::NotPositiveDefinite { what: Quantity::Scaling, value: -0.1 }
    );
    for bad in [f64::NAN, f64::INFINITY] {
        let e = f.add_variance(0, bad).unwrap_err();
        assert!(matches!(e, Error::NonFinite { what: Quantity::Scaling, .. }), "{e}");
    }
    assert_eq!(before, f);
    let mut huge = f;
    huge.add_variance(1, f64::MAX).expect("the largest finite variance");
    let at_max = huge;
    let e = huge.add_variance(1, f64::MAX).unwrap_err();
    assert!(matches!(e, Error::NonFinite { what: Quantity::UpdatedCovariance, index: 3, .. }), "{e}");
    assert_eq!(at_max, huge);
    f.add_variance(1, 0.25).expect("added");
    assert_eq!((f.state(), f.innovation()), (before.state(), before.innovation()));
    let mut expected = *before.covariance();
    expected[(1, 1)] += 0.25;
    assert_eq!(*f.covariance(), expected);
}

/// A covariance shear names a bad index or factor (or an overflowing result) and changes nothing; a
/// good one is the congruence `E P Eᵀ` and keeps the estimate and the last innovation.
#[test]
fn a_covariance_shear_checks_its_arguments_and_is_the_congruence() {
    let mut f = ok_filter();
    f.step(&Drift, &SVector::zeros(), 0.1, &Position, &Vector1::new(1.0)).expect("step");
    let before = f;
    let range = |value: f64| Error::OutOfRange { what: Quantity::Scaling, value };
    assert_eq!(f.shear_covariance(2, 0, 0.5, 0.1).unwrap_err(), range(2.0));
    assert_eq!(f.shear_covariance(0, 2, 0.5, 0.1).unwrap_err(), range(2.0));
    assert_eq!(f.shear_covariance(1, 1, 0.5, 0.1).unwrap_err(), range(1.0));
    for bad in [0.0, -2.0] {
        let e = f.shear_covariance(1, 0, bad, 0.1).unwrap_err();
        assert_eq!(e, Error::NotPositiveDefinite { what: Quantity::Scaling, value: bad });
    }
    for (a, b, index) in [(f64::NAN, 0.1, 0), (0.5, f64::INFINITY, 1)] {
        let e = f.shear_covariance(1, 0, a, b).unwrap_err();
        assert!(matches!(e, Error::NonFinite { what: Quantity::Scaling, index: i, .. } if i == index), "{e}");
    }
    let e = f.shear_covariance(1, 0, 1e200, 1e200).unwrap_err();
    assert_eq!(e.quantity(), Quantity::UpdatedCovariance, "{e}");
    assert_eq!(before, f);
    f.shear_covariance(1, 0, 0.6, -0.3).expect("sheared");
    assert_eq!((f.state(), f.innovation()), (before.state(), before.innovation()));
    let e = SMatrix::<f64, 2, 2>::new(1.0, 0.0, -0.3, 0.6);
    let expected = e * before.covariance() * e.transpose();
    assert!((f.covariance() - expected).amax() <= 1e-15 * expected.amax(), "{}", f.covariance());
    assert_eq!(f.covariance()[(0, 1)], f.covariance()[(1, 0)]);
}

/// A covariance scaling names a bad factor (or an overflowing result) and changes nothing; a good one
/// keeps the estimate and the last innovation.
#[test]
fn a_covariance_scaling_checks_its_factors_and_keeps_the_innovation() {
    let mut f = ok_filter();
    f.step(&Drift, &SVector::zeros(), 0.1, &Position, &Vector1::new(1.0)).expect("step");
    let before = f;
    for (bad, nan) in [(0.0, false), (-2.0, false), (f64::NAN, true), (f64::INFINITY, true)] {
        let e = f.scale_covariance(&Vector2::new(1.0, bad)).unwrap_err();
        if nan {
            assert!(matches!(e, Error::NonFinite { what: Quantity::Scaling, index: 1, .. }), "{e}");
        } else {
            assert_eq!(e, Error::NotPositiveDefinite { what: Quantity::Scaling, value: bad });
        }
        assert_eq!(before, f);
    }
    let e = f.scale_covariance(&Vector2::new(1e200, 1.0)).unwrap_err();
    assert_eq!(e.quantity(), Quantity::UpdatedCovariance, "{e}");
    assert_eq!(before, f);
    f.scale_covariance(&Vector2::new(0.5, 2.0)).expect("scaled");
    assert_eq!((f.state(), f.innovation()), (before.state(), before.innovation()));
    assert_eq!(f.covariance()[(0, 1)], before.covariance()[(0, 1)]);
    assert_eq!(f.covariance()[(1, 1)], 4.0 * before.covariance()[(1, 1)]);
}

#[test]
fn innovation_is_exposed_and_consistent() {
    let mut f = ok_filter().with_form(CovarianceForm::Symmetrised);
    let p = *f.covariance();
    let inn = f.update(&Position, &Vector1::new(2.0)).expect("update");
    // S = P₀₀ + R = 2, y = 2, NIS = y²/S.
    assert_eq!(inn.covariance[(0, 0)], p[(0, 0)] + 1.0);
    assert!((inn.nis - 2.0).abs() < 1e-12);
    assert_eq!(f.innovation(), Some(&inn));
}

#[test]
fn pmsm_bench_jacobian_matches_finite_differences() {
    let model = Pmsm::<f64>::chbeb2009();
    let x = Vector4::new(1.2, -0.7, 900.0, 2.1);
    let u = Vector2::new(30.0, -12.0);
    let check = check_process_jacobian(&model, &x, &u, 5e-4);
    assert!(check.max_rel_error < 1e-9, "{check:?}");
    assert!(check_measurement_jacobian(&Currents, &x).max_rel_error < 1e-12);
}

#[test]
fn a_wrong_jacobian_is_caught() {
    struct Wrong;
    impl ProcessModel<f64, 2, 0> for Wrong {
        fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, dt: f64) -> Vector2<f64> {
            Vector2::new(x[0] + dt * x[1].sin(), x[1])
        }
        fn process_jacobian(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, dt: f64) -> SMatrix<f64, 2, 2> {
            SMatrix::<f64, 2, 2>::new(1.0, dt * x[1].sin(), 0.0, 1.0) // sin instead of cos
        }
    }
    let check = check_process_jacobian(&Wrong, &Vector2::new(0.0, 0.5), &SVector::zeros(), 0.1);
    assert_eq!((check.row, check.col), (0, 1));
    assert!(check.max_rel_error > 0.03, "{check:?}");
}

#[test]
fn quantiles_match_tables() {
    // Φ⁻¹ at standard points (tables to 6 digits).
    for (p, z) in
        [(0.5f64, 0.0f64), (0.975, 1.959964), (0.995, 2.575829), (0.01, -2.326348), (1e-4, -3.719016)]
    {
        assert!((normal_quantile(p) - z).abs() < 2e-6, "Φ⁻¹({p}) = {}", normal_quantile(p));
    }
    assert!(normal_quantile(0.0f64).is_nan() && normal_quantile(1.0f64).is_nan());
    // χ² quantiles from standard tables: (dof, χ²₀.₀₂₅, χ²₀.₉₇₅), with the accuracy the crate documents
    // for Wilson–Hilferty: the lower point to 1 % from 10 degrees of freedom and 0.2 % from 20, the
    // upper point to 0.1 % from 5.
    let table = [
        (5.0f64, 0.831f64, 12.833f64, 0.05),
        (10.0, 3.247, 20.483, 0.01),
        (20.0, 9.591, 34.170, 0.002),
        (50.0, 32.357, 71.420, 0.002),
        (100.0, 74.222, 129.561, 0.002),
        (500.0, 439.936, 563.852, 0.002),
    ];
    for (dof, lo, hi, tol) in table {
        let (l, h) = (chi_square_quantile(0.025, dof), chi_square_quantile(0.975, dof));
        assert!(((l - lo) / lo).abs() < tol, "χ²₀.₀₂₅({dof}) = {l}, table {lo}");
        assert!(((h - hi) / hi).abs() < 1e-3, "χ²₀.₉₇₅({dof}) = {h}, table {hi}");
    }
    assert!((chi_square_quantile(0.975f32, 20.0) - 34.170).abs() < 0.05);
}

#[test]
fn nis_monitor_flags_divergence() {
    assert!(NisMonitor::<f64, 0>::new(2, 0.95).is_err());
    assert!(NisMonitor::<f64, 10>::new(2, 1.5).is_err());
    let mut m = NisMonitor::<f64, 20>::new(2, 0.95).expect("valid");
    let (lo, hi) = m.bounds();
    // χ²(40) quantiles 24.433 and 59.342, divided by the window.
    assert!((lo - 24.433 / 20.0).abs() < 0.01 && (hi - 59.342 / 20.0).abs() < 0.01, "{lo} {hi}");
    for _ in 0..19 {
        assert_eq!(m.push(2.0), NisStatus::Filling);
    }
    assert_eq!(m.push(2.0), NisStatus::Consistent);
    assert_eq!(m.push(f64::NAN), NisStatus::TooLarge);
    m.clear();
    for _ in 0..20 {
        m.push(0.2);
    }
    assert_eq!(m.status(), NisStatus::TooSmall);
}

/// A model that gives different answers through its separate methods and its combined one: the filter
/// must use only the combined call, once per prediction (no hidden cache needed to keep the two
/// consistent).
struct Combined {
    calls: core::cell::Cell<u32>,
}
impl ProcessModel<f64, 2, 0> for Combined {
    fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, _dt: f64) -> Vector2<f64> {
        x * 100.0
    }
    fn process_jacobian(&self, _x: &Vector2<f64>, _u: &SVector<f64, 0>, _dt: f64) -> SMatrix<f64, 2, 2> {
        SMatrix::identity() * 100.0
    }
    fn predict_with_jacobian(
        &self,
        x: &Vector2<f64>,
        _u: &SVector<f64, 0>,
        dt: f64,
    ) -> (Vector2<f64>, SMatrix<f64, 2, 2>) {
        self.calls.set(self.calls.get() + 1);
        (Vector2::new(x[0] + dt * x[1], x[1]), SMatrix::<f64, 2, 2>::new(1.0, dt, 0.0, 1.0))
    }
}

#[test]
fn a_prediction_is_one_call_of_the_model() {
    let mut f: Ekf<f64, 2, 1> =
        Ekf::new(Vector2::new(1.0, 2.0), SMatrix::identity(), SMatrix::zeros(), SMatrix::identity())
            .expect("valid");
    let model = Combined { calls: core::cell::Cell::new(0) };
    f.predict(&model, &SVector::zeros(), 0.5).unwrap();
    assert_eq!(model.calls.get(), 1);
    assert_eq!(*f.state(), Vector2::new(2.0, 2.0));
    // P = F I Fᵀ with F = [[1, 0.5], [0, 1]].
    assert_eq!(*f.covariance(), SMatrix::<f64, 2, 2>::new(1.25, 0.5, 0.5, 1.0));
}

#[test]
fn the_default_combined_call_is_the_two_separate_ones() {
    let (m, x, u) = (Pmsm::<f64>::chbeb2009(), Vector4::new(1.0, -2.0, 300.0, 0.7), Vector2::new(20.0, -5.0));
    let (y, j) = m.predict_with_jacobian(&x, &u, 1e-4);
    assert_eq!(y, m.predict(&x, &u, 1e-4));
    assert_eq!(j, m.process_jacobian(&x, &u, 1e-4));
}
