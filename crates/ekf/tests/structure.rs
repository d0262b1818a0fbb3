//! Declared Jacobian structure: the `Pattern` API, and that a model whose declaration lies is caught,
//! by the Jacobian checkers (which see the Jacobian as the filter uses it) and by the filter's run-time
//! pattern check, which then changes nothing.

mod common;

use common::pmsm::{Currents, Pmsm};
use ekf::Entry::{Any, One, Zero};
use ekf::{
    Ekf, Error, MeasurementModel, Pattern, ProcessModel, Quantity, check_measurement_jacobian,
    check_process_jacobian,
};
use nalgebra::{SMatrix, SVector, Vector1, Vector2, Vector4};

#[test]
fn patterns_say_what_they_declare() {
    const H: Pattern<2, 4> = Pattern::selection(1);
    assert_eq!(H, Pattern::select([1, 2]));
    assert!(H.is_constant() && !Pattern::<2, 4>::DENSE.is_constant());
    assert_eq!((H.entry(0, 1), H.entry(1, 2), H.entry(0, 0)), (One, One, Zero));
    assert_eq!((0..4).map(|j| H.reads_column(j)).collect::<Vec<_>>(), [false, true, true, false]);
    assert_eq!(
        H.apply(&SMatrix::<f64, 2, 4>::from_element(7.0)),
        SMatrix::<f64, 2, 4>::new(0., 1., 0., 0., 0., 0., 1., 0.)
    );
    let f = Pattern::from_rows([[Any, Zero], [One, Any]]);
    let j = SMatrix::<f64, 2, 2>::new(3.0, 0.0, 1.0, -2.0);
    assert_eq!(f.apply(&j), j);
    assert_eq!(f.violation(&j, 0.0), None);
    // Only declared entries are looked at, and a non-finite declared entry is a violation.
    assert_eq!(f.violation(&SMatrix::<f64, 2, 2>::new(f64::NAN, 0.0, 1.0, 5.0), 0.0), None);
    assert_eq!(f.violation(&SMatrix::<f64, 2, 2>::new(3.0, 1e-3, 1.0, -2.0), 1e-6), Some((0, 1)));
    assert_eq!(f.violation(&SMatrix::<f64, 2, 2>::new(3.0, 0.0, f64::NAN, -2.0), 1e-6), Some((1, 0)));
}

#[test]
#[should_panic(expected = "selected state out of range")]
fn a_selection_past_the_state_is_refused() {
    // In a constant this is a compile-time error.
    let _ = Pattern::<2, 4>::selection(3);
}

/// `x' = [x₀ + dt·x₁², x₁]`, declaring ∂f₀/∂x₁ zero: a lie wherever x₁ ≠ 0.
struct LyingZero;
impl ProcessModel<f64, 2, 0> for LyingZero {
    const PROCESS_PATTERN: Pattern<2, 2> = Pattern::from_rows([[One, Zero], [Zero, One]]);
    fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, dt: f64) -> Vector2<f64> {
        Vector2::new(x[0] + dt * x[1] * x[1], x[1])
    }
    fn process_jacobian(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, dt: f64) -> SMatrix<f64, 2, 2> {
        SMatrix::<f64, 2, 2>::new(1.0, 2.0 * dt * x[1], 0.0, 1.0)
    }
}

/// `x' = [0.9·x₀, x₁]`, declaring ∂f₀/∂x₀ one.
struct LyingOne;
impl ProcessModel<f64, 2, 0> for LyingOne {
    const PROCESS_PATTERN: Pattern<2, 2> = Pattern::from_rows([[One, Zero], [Zero, One]]);
    fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, _dt: f64) -> Vector2<f64> {
        Vector2::new(0.9 * x[0], x[1])
    }
    // The central-difference default: the model's own Jacobian is right, only the declaration lies.
}

/// Measures x₁ while declaring that it measures x₀.
struct LyingSelection;
impl MeasurementModel<f64, 2, 1> for LyingSelection {
    const MEASUREMENT_PATTERN: Pattern<1, 2> = Pattern::selection(0);
    fn measure(&self, x: &Vector2<f64>) -> Vector1<f64> {
        Vector1::new(x[1])
    }
}

struct Position;
impl MeasurementModel<f64, 2, 1> for Position {
    const MEASUREMENT_PATTERN: Pattern<1, 2> = Pattern::selection(0);
    fn measure(&self, x: &Vector2<f64>) -> Vector1<f64> {
        Vector1::new(x[0])
    }
}

fn filter() -> Ekf<f64, 2, 1> {
    Ekf::new(
        Vector2::new(0.5, 2.0),
        SMatrix::identity(),
        SMatrix::identity() * 0.01,
        SMatrix::identity() * 0.1,
    )
    .expect("valid")
}

#[test]
fn the_checkers_catch_a_declaration_that_lies() {
    let x = Vector2::new(0.5, 2.0);
    let check = check_process_jacobian(&LyingZero, &x, &SVector::zeros(), 0.1);
    assert_eq!((check.row, check.col), (0, 1));
    assert!(check.max_rel_error > 0.1, "{check:?}");
    let check = check_process_jacobian(&LyingOne, &x, &SVector::zeros(), 0.1);
    assert_eq!((check.row, check.col), (0, 0));
    assert!(check.max_rel_error > 0.05, "{check:?}");
    let check = check_measurement_jacobian(&LyingSelection, &x);
    assert!(check.max_rel_error > 0.5, "{check:?}");
    // The truthful declarations pass.
    assert!(check_measurement_jacobian(&Position, &x).max_rel_error < 1e-12);
    let (pmsm, x4, u) =
        (Pmsm::<f64>::chbeb2009(), Vector4::new(1.2, -0.7, 900.0, 2.1), Vector2::new(30.0, -12.0));
    assert!(check_process_jacobian(&pmsm, &x4, &u, 5e-4).max_rel_error < 1e-9);
    assert!(check_measurement_jacobian(&Currents, &x4).max_rel_error < 1e-12);
}

#[test]
fn the_pattern_check_refuses_a_declaration_that_lies_and_changes_nothing() {
    let mut f = filter().with_pattern_check(true);
    let before = f;
    let e = f.predict(&LyingZero, &SVector::zeros(), 0.1).unwrap_err();
    assert_eq!(e, Error::PatternViolation { what: Quantity::ProcessJacobian, row: 0, col: 1, value: 0.4 });
    assert_eq!(e.to_string(), "process Jacobian contradicts its declared pattern: entry (0, 1) is 4e-1");
    let e = f.predict(&LyingOne, &SVector::zeros(), 0.1).unwrap_err();
    assert!(
        matches!(e, Error::PatternViolation { what: Quantity::ProcessJacobian, row: 0, col: 0, .. }),
        "{e}"
    );
    let e = f.update(&LyingSelection, &Vector1::new(1.0)).unwrap_err();
    assert!(matches!(e, Error::PatternViolation { what: Quantity::MeasurementJacobian, row: 0, .. }), "{e}");
    let e = f.step(&LyingZero, &SVector::zeros(), 0.1, &Position, &Vector1::new(1.0)).unwrap_err();
    assert_eq!(e.quantity(), Quantity::ProcessJacobian);
    assert_eq!(before, f);
    // Without the check the filter trusts the declaration, by design: that is what the checkers and
    // the check are for.
    f.set_pattern_check(false);
    assert!(f.predict(&LyingZero, &SVector::zeros(), 0.1).is_ok());
}

#[test]
fn the_pattern_check_is_on_in_debug_builds_and_changes_no_result() {
    assert_eq!(filter().pattern_check(), cfg!(debug_assertions));
    struct Cv;
    impl ProcessModel<f64, 2, 0> for Cv {
        const PROCESS_PATTERN: Pattern<2, 2> = Pattern::from_rows([[One, Any], [Zero, One]]);
        fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, dt: f64) -> Vector2<f64> {
            Vector2::new(x[0] + dt * x[1], x[1])
        }
    }
    let (mut on, mut off) = (filter().with_pattern_check(true), filter().with_pattern_check(false));
    for k in 0..50 {
        let z = Vector1::new(0.1 * f64::from(k));
        let a = on.step(&Cv, &SVector::zeros(), 0.1, &Position, &z).expect("checked step");
        let b = off.step(&Cv, &SVector::zeros(), 0.1, &Position, &z).expect("fast step");
        assert_eq!(a, b);
    }
    assert_eq!(on.with_pattern_check(false), off);
}

#[test]
fn a_non_finite_jacobian_entry_is_reported_as_such_with_the_check_on() {
    struct Nan;
    impl ProcessModel<f64, 2, 0> for Nan {
        const PROCESS_PATTERN: Pattern<2, 2> = Pattern::from_rows([[One, Any], [Zero, One]]);
        fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, _dt: f64) -> Vector2<f64> {
            *x
        }
        fn process_jacobian(&self, _x: &Vector2<f64>, _u: &SVector<f64, 0>, _dt: f64) -> SMatrix<f64, 2, 2> {
            SMatrix::<f64, 2, 2>::new(1.0, f64::NAN, 0.0, 1.0)
        }
    }
    for check in [false, true] {
        let e = filter().with_pattern_check(check).predict(&Nan, &SVector::zeros(), 0.1).unwrap_err();
        assert!(matches!(e, Error::NonFinite { what: Quantity::ProcessJacobian, index: 2, .. }), "{e}");
    }
}
