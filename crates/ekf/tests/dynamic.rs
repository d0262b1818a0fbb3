//! The faer backend follows the fixed-size filter step for step (same model through the `Fixed`
//! adapter) and between steps (the same changes of the estimate, the covariance and the noise, with
//! the same errors), and refuses mismatched dimensions without changing anything.
#![cfg(feature = "faer")]

mod common;

use common::Rng;
use common::pmsm::{Currents, Pmsm, Trace};
use ekf::dynamic::faer::{Col, ColRef, Mat, MatRef};
use ekf::dynamic::{DynEkf, Fixed};
use ekf::{CovarianceForm, Ekf, Error, Quantity};
use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;

const N: usize = 4;
const M: usize = 2;

fn to_mat<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> Mat<f64> {
    Mat::from_fn(R, C, |i, j| m[(i, j)])
}

fn to_col<const R: usize>(v: &[f64; R]) -> Col<f64> {
    Col::from_fn(R, |i| v[i])
}

fn to_smatrix<const R: usize, const C: usize>(m: MatRef<'_, f64>) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|i, j| m[(i, j)])
}

fn to_svector<const R: usize>(v: ColRef<'_, f64>) -> SVector<f64, R> {
    SVector::from_fn(|i, _| v[i])
}

#[test]
fn faer_backend_matches_fixed_size_filter() {
    let (q, r, p0) = common::pmsm::noise::<f64>();
    let x0 = nalgebra::Vector4::new(0.0, 0.0, 0.0, 0.3);
    let model = Pmsm::<f64>::chbeb2009();
    for form in [CovarianceForm::Joseph, CovarianceForm::Symmetrised] {
        let mut fixed = Ekf::new(x0, p0, q, r).expect("valid").with_form(form);
        let mut dynamic = DynEkf::new(Col::from_fn(4, |i| x0[i]), to_mat(&p0), to_mat(&q), to_mat(&r))
            .expect("valid")
            .with_form(form);
        let mut trace = Trace::new(9);
        for _ in 0..2000 {
            let s = trace.next_sample();
            let inn = fixed.step(&model, &s.u, 5e-4, &Currents, &s.z).expect("fixed step");
            dynamic
                .predict(&Fixed::<_, 4, 2>::new(&model), Col::from_fn(2, |i| s.u[i]).as_ref(), 5e-4)
                .expect("predict");
            let nis = dynamic
                .update(&Fixed::<_, 4, 2>::new(&Currents), Col::from_fn(2, |i| s.z[i]).as_ref())
                .expect("update");
            assert!((nis - inn.nis).abs() <= 1e-9 * (1.0 + inn.nis), "{form:?}: NIS {nis} vs {}", inn.nis);
        }
        let scale = fixed.covariance().amax();
        for i in 0..4 {
            assert!((dynamic.state()[i] - fixed.state()[i]).abs() < 1e-9 * (1.0 + fixed.state()[i].abs()));
            for j in 0..4 {
                assert!((dynamic.covariance()[(i, j)] - fixed.covariance()[(i, j)]).abs() < 1e-9 * scale);
            }
        }
    }
}

#[test]
fn dimension_mismatch_and_bad_data_change_nothing() {
    let (q, r, p0) = common::pmsm::noise::<f64>();
    let mut f = DynEkf::new(Col::zeros(4), to_mat(&p0), to_mat(&q), to_mat(&r)).expect("valid");
    let before = (f.state().to_owned(), f.covariance().to_owned());
    let model = Pmsm::<f64>::chbeb2009();
    let e = f.predict(&Fixed::<_, 4, 2>::new(&model), Col::<f64>::zeros(3).as_ref(), 5e-4).unwrap_err();
    assert!(matches!(e, Error::DimensionMismatch { expected: 2, found: 3, .. }), "{e}");
    let e = f
        .update(&Fixed::<_, 4, 2>::new(&Currents), Col::from_fn(2, |i| [0.0, f64::NAN][i]).as_ref())
        .unwrap_err();
    assert!(matches!(e, Error::NonFinite { index: 1, .. }), "{e}");
    assert_eq!(before, (f.state().to_owned(), f.covariance().to_owned()));
    assert!(DynEkf::new(Col::zeros(4), to_mat(&p0), to_mat(&q), Mat::<f64>::zeros(2, 2)).is_err());
}

/// A change between steps, applied to both filters with the same data.
#[derive(Debug, Clone)]
enum Op {
    SetState([f64; N]),
    Reset([f64; N], SMatrix<f64, N, N>),
    Scale([f64; N]),
    AddVariance(usize, f64),
    Shear { i: usize, j: usize, a: f64, b: f64 },
    ProcessNoise(SMatrix<f64, N, N>),
    MeasurementNoise(SMatrix<f64, M, M>),
    Form(CovarianceForm),
}

/// Applies `op` to both filters: the fixed-size result first.
fn apply(fixed: &mut Ekf<f64, N, M>, dynamic: &mut DynEkf<f64>, op: &Op) -> [Result<(), Error>; 2] {
    match op {
        Op::SetState(x) => [fixed.set_state(SVector::from(*x)), dynamic.set_state(to_col(x).as_ref())],
        Op::Reset(x, p) => {
            [fixed.reset(SVector::from(*x), *p), dynamic.reset(to_col(x).as_ref(), to_mat(p).as_ref())]
        }
        Op::Scale(d) => {
            [fixed.scale_covariance(&SVector::from(*d)), dynamic.scale_covariance(to_col(d).as_ref())]
        }
        Op::AddVariance(i, v) => [fixed.add_variance(*i, *v), dynamic.add_variance(*i, *v)],
        Op::Shear { i, j, a, b } => {
            [fixed.shear_covariance(*i, *j, *a, *b), dynamic.shear_covariance(*i, *j, *a, *b)]
        }
        Op::ProcessNoise(q) => [fixed.set_process_noise(*q), dynamic.set_process_noise(to_mat(q).as_ref())],
        Op::MeasurementNoise(r) => {
            [fixed.set_measurement_noise(*r), dynamic.set_measurement_noise(to_mat(r).as_ref())]
        }
        Op::Form(form) => {
            fixed.set_form(*form);
            dynamic.set_form(*form);
            [Ok(()), Ok(())]
        }
    }
}

/// Everything a change between steps may change in a dynamic filter.
type Snapshot = (Col<f64>, Mat<f64>, Mat<f64>, Mat<f64>, CovarianceForm, Option<(f64, Col<f64>, Mat<f64>)>);

fn snapshot(f: &DynEkf<f64>) -> Snapshot {
    let innovation = f.innovation().map(|i| (i.nis, i.residual.clone(), i.covariance.clone()));
    let (x, p) = (f.state().to_owned(), f.covariance().to_owned());
    (x, p, f.process_noise().to_owned(), f.measurement_noise().to_owned(), f.form(), innovation)
}

/// A dynamic filter with a correlated covariance and a stored innovation, and the fixed-size filter
/// on the same estimate, covariance and noise.
fn pair(seed: u64) -> (Ekf<f64, N, M>, DynEkf<f64>) {
    let mut rng = Rng::new(seed);
    let (x0, p0) = (rng.matrix::<N, 1>(1.0), rng.spd::<N>(0.01, 1.0));
    let (q, r) = (rng.spd::<N>(1e-4, 1e-3), rng.spd::<M>(1e-2, 0.1));
    let mut dynamic =
        DynEkf::new(to_mat(&x0).col(0).to_owned(), to_mat(&p0), to_mat(&q), to_mat(&r)).expect("valid");
    let z = to_mat(&rng.matrix::<M, 1>(1.0)).col(0).to_owned();
    dynamic.update(&Fixed::<_, N, M>::new(&Currents), z.as_ref()).expect("update");
    let fixed = Ekf::new(to_svector(dynamic.state()), to_smatrix(dynamic.covariance()), q, r).expect("valid");
    (fixed, dynamic)
}

/// `max |a − b| / max |b|` over the entries of `a` (column by column) and `b` (nalgebra's storage).
fn relative_difference(a: MatRef<'_, f64>, b: &[f64]) -> f64 {
    let a = (0..a.ncols()).flat_map(|j| (0..a.nrows()).map(move |i| a[(i, j)]));
    let (d, s) = a.zip(b).fold((0.0f64, 0.0f64), |(d, s), (a, b)| (d.max((a - b).abs()), s.max(b.abs())));
    if d == 0.0 { 0.0 } else { d / s }
}

/// The two filters hold the same estimate, covariance and noise (to 1e-12 relative) and form.
fn assert_same(fixed: &Ekf<f64, N, M>, dynamic: &DynEkf<f64>, op: &Op) {
    let pairs = [
        (dynamic.state().as_mat(), fixed.state().as_slice()),
        (dynamic.covariance(), fixed.covariance().as_slice()),
        (dynamic.process_noise(), fixed.process_noise().as_slice()),
        (dynamic.measurement_noise(), fixed.measurement_noise().as_slice()),
    ];
    for (k, (d, f)) in pairs.into_iter().enumerate() {
        let diff = relative_difference(d, f);
        assert!(diff <= 1e-12, "after {op:?}: quantity {k} differs by {diff:e} relative");
    }
    assert_eq!(fixed.form(), dynamic.form(), "after {op:?}");
}

/// Every change between steps gives the dynamic filter the estimate, covariance and noise it gives the
/// fixed-size one, and keeps the stored innovation (a reset clears it).
#[test]
fn changes_between_steps_match_the_fixed_size_filter() {
    let (mut fixed, mut dynamic) = pair(11);
    let mut rng = Rng::new(12);
    let ops = [
        Op::SetState([1.0, -2.0, 3.0, 0.5]),
        Op::Scale([0.5, 1.0, 2.0, 0.9]),
        Op::AddVariance(2, 0.25),
        Op::AddVariance(0, 0.0),
        Op::Shear { i: 1, j: 3, a: 0.6, b: -0.3 },
        Op::Shear { i: 3, j: 0, a: 1.4, b: 2.0 },
        Op::ProcessNoise(rng.spd::<N>(1e-5, 1e-2)),
        Op::ProcessNoise(SMatrix::zeros()),
        Op::MeasurementNoise(rng.spd::<M>(1e-3, 1.0)),
        Op::Form(CovarianceForm::Symmetrised),
        Op::Reset([0.1, 0.2, 0.3, 0.4], rng.spd::<N>(0.1, 2.0)),
        Op::Shear { i: 0, j: 2, a: 0.9, b: 0.1 },
    ];
    for op in &ops {
        let before = snapshot(&dynamic);
        assert_eq!(apply(&mut fixed, &mut dynamic, op), [Ok(()), Ok(())], "{op:?}");
        assert_same(&fixed, &dynamic, op);
        let after = snapshot(&dynamic);
        let kept = if matches!(op, Op::Reset(..)) { None } else { before.5 };
        assert_eq!(after.5, kept, "{op:?}: the stored innovation");
    }
    // The noise and the form set are the ones the next step uses.
    let model = Pmsm::<f64>::chbeb2009();
    let (u, z) = (nalgebra::Vector2::new(1.0, -1.0), nalgebra::Vector2::new(0.2, 0.1));
    let inn = fixed.step(&model, &u, 5e-4, &Currents, &z).expect("fixed step");
    dynamic
        .predict(&Fixed::<_, N, 2>::new(&model), Col::from_fn(2, |i| u[i]).as_ref(), 5e-4)
        .expect("predict");
    let nis = dynamic
        .update(&Fixed::<_, N, M>::new(&Currents), Col::from_fn(2, |i| z[i]).as_ref())
        .expect("update");
    assert!((nis - inn.nis).abs() <= 1e-9 * (1.0 + inn.nis), "NIS {nis} vs {}", inn.nis);
}

/// Every bad argument of a change between steps gives the documented error, the one the fixed-size
/// filter gives, and changes nothing.
#[test]
fn bad_changes_between_steps_give_the_documented_error_and_change_nothing() {
    let (mut fixed, mut dynamic) = pair(21);
    let (nan, inf) = (f64::NAN, f64::INFINITY);
    let p = *fixed.covariance();
    let mut asymmetric = p;
    asymmetric[(0, 3)] += 0.5;
    let indefinite = SMatrix::<f64, N, N>::from_diagonal(&SVector::from([1.0, 1.0, -1.0, 1.0]));
    let mut q_nan = SMatrix::<f64, N, N>::identity();
    q_nan[(2, 1)] = nan;
    type Expected = fn(&Error) -> bool;
    let cases: Vec<(Op, Expected)> = vec![
        (Op::SetState([0.0, nan, 0.0, 0.0]), |e| {
            matches!(e, Error::NonFinite { what: Quantity::State, index: 1, .. })
        }),
        (Op::Reset([0.0, 0.0, inf, 0.0], p), |e| {
            matches!(e, Error::NonFinite { what: Quantity::State, index: 2, .. })
        }),
        (Op::Reset([0.0; N], asymmetric), |e| {
            matches!(e, Error::NotSymmetric { what: Quantity::Covariance, row: 3, col: 0, .. })
        }),
        (Op::Reset([0.0; N], indefinite), |e| {
            matches!(e, Error::NotPositiveDefinite { what: Quantity::Covariance, .. })
        }),
        (Op::Scale([1.0, 0.0, 1.0, 1.0]), |e| {
            *e == Error::NotPositiveDefinite { what: Quantity::Scaling, value: 0.0 }
        }),
        (Op::Scale([1.0, 1.0, -2.0, 1.0]), |e| {
            *e == Error::NotPositiveDefinite { what: Quantity::Scaling, value: -2.0 }
        }),
        (Op::Scale([1.0, 1.0, 1.0, nan]), |e| {
            matches!(e, Error::NonFinite { what: Quantity::Scaling, index: 3, .. })
        }),
        // Finiteness before sign: the infinite factor is named, not the negative one before it.
        (Op::Scale([-1.0, inf, 1.0, 1.0]), |e| {
            matches!(e, Error::NonFinite { what: Quantity::Scaling, index: 1, .. })
        }),
        (Op::Scale([1e200, 1.0, 1.0, 1.0]), |e| {
            matches!(e, Error::NonFinite { what: Quantity::UpdatedCovariance, .. })
        }),
        (Op::AddVariance(N, 0.1), |e| *e == Error::OutOfRange { what: Quantity::Scaling, value: 4.0 }),
        (Op::AddVariance(0, -0.1), |e| {
            *e == Error::NotPositiveDefinite { what: Quantity::Scaling, value: -0.1 }
        }),
        (Op::AddVariance(1, nan), |e| {
            matches!(e, Error::NonFinite { what: Quantity::Scaling, index: 0, .. })
        }),
        (Op::AddVariance(1, inf), |e| {
            matches!(e, Error::NonFinite { what: Quantity::Scaling, index: 0, .. })
        }),
        (Op::Shear { i: N, j: 0, a: 0.5, b: 0.1 }, |e| {
            *e == Error::OutOfRange { what: Quantity::Scaling, value: 4.0 }
        }),
        (Op::Shear { i: 0, j: N, a: 0.5, b: 0.1 }, |e| {
            *e == Error::OutOfRange { what: Quantity::Scaling, value: 4.0 }
        }),
        (Op::Shear { i: 2, j: 2, a: 0.5, b: 0.1 }, |e| {
            *e == Error::OutOfRange { what: Quantity::Scaling, value: 2.0 }
        }),
        (Op::Shear { i: 1, j: 0, a: 0.0, b: 0.1 }, |e| {
            *e == Error::NotPositiveDefinite { what: Quantity::Scaling, value: 0.0 }
        }),
        (Op::Shear { i: 1, j: 0, a: -2.0, b: 0.1 }, |e| {
            *e == Error::NotPositiveDefinite { what: Quantity::Scaling, value: -2.0 }
        }),
        (Op::Shear { i: 1, j: 0, a: nan, b: 0.1 }, |e| {
            matches!(e, Error::NonFinite { what: Quantity::Scaling, index: 0, .. })
        }),
        (Op::Shear { i: 1, j: 0, a: 0.5, b: inf }, |e| {
            matches!(e, Error::NonFinite { what: Quantity::Scaling, index: 1, .. })
        }),
        // Row 1 overflows on the diagonal first: (1, 1), column-major position 1·4 + 1.
        (Op::Shear { i: 1, j: 0, a: 1e200, b: 1e200 }, |e| {
            matches!(e, Error::NonFinite { what: Quantity::UpdatedCovariance, index: 5, .. })
        }),
        (Op::ProcessNoise(asymmetric), |e| {
            matches!(e, Error::NotSymmetric { what: Quantity::ProcessNoise, .. })
        }),
        (Op::ProcessNoise(indefinite), |e| {
            matches!(e, Error::NotPositiveDefinite { what: Quantity::ProcessNoise, .. })
        }),
        (Op::ProcessNoise(q_nan), |e| {
            matches!(e, Error::NonFinite { what: Quantity::ProcessNoise, index: 6, .. })
        }),
        (Op::MeasurementNoise(SMatrix::zeros()), |e| {
            matches!(e, Error::NotPositiveDefinite { what: Quantity::MeasurementNoise, .. })
        }),
    ];
    for (op, expected) in &cases {
        let (fixed_before, dynamic_before) = (fixed, snapshot(&dynamic));
        let [rf, rd] = apply(&mut fixed, &mut dynamic, op);
        let e = rd.expect_err("a bad argument");
        assert!(expected(&e), "{op:?} gave {e:?}");
        // Errors carry NaN values, which do not compare equal: compare what they print.
        assert_eq!(format!("{rf:?}"), format!("{:?}", Err::<(), _>(e)), "{op:?}: the backends disagree");
        assert_eq!(snapshot(&dynamic), dynamic_before, "{op:?} changed the filter");
        assert_eq!(fixed, fixed_before);
    }
    // A variance that overflows only once added: its position in `P` is named.
    let op = Op::AddVariance(1, f64::MAX);
    assert_eq!(apply(&mut fixed, &mut dynamic, &op), [Ok(()), Ok(())]);
    let at_max = snapshot(&dynamic);
    let [rf, rd] = apply(&mut fixed, &mut dynamic, &op);
    assert!(
        matches!(rd, Err(Error::NonFinite { what: Quantity::UpdatedCovariance, index: 5, .. })),
        "{rd:?}"
    );
    assert_eq!(format!("{rf:?}"), format!("{rd:?}"));
    assert_eq!(snapshot(&dynamic), at_max);
}

/// A vector or matrix of the wrong size is refused with `DimensionMismatch` naming it, and changes
/// nothing.
#[test]
fn changes_between_steps_of_the_wrong_size_change_nothing() {
    let (_, mut f) = pair(31);
    let before = snapshot(&f);
    let mismatch = |what, expected, found| Err(Error::DimensionMismatch { what, expected, found });
    let (x3, p3) = (Col::<f64>::zeros(3), Mat::<f64>::identity(3, 3));
    let (x4, p4) = (Col::<f64>::zeros(4), Mat::<f64>::identity(4, 4));
    assert_eq!(f.set_state(x3.as_ref()), mismatch(Quantity::State, 4, 3));
    assert_eq!(f.reset(Col::<f64>::zeros(5).as_ref(), p4.as_ref()), mismatch(Quantity::State, 4, 5));
    assert_eq!(f.reset(x4.as_ref(), p3.as_ref()), mismatch(Quantity::Covariance, 4, 3));
    assert_eq!(f.reset(x4.as_ref(), Mat::identity(4, 3).as_ref()), mismatch(Quantity::Covariance, 4, 3));
    assert_eq!(f.scale_covariance(Col::from_fn(3, |_| 1.0).as_ref()), mismatch(Quantity::Scaling, 4, 3));
    assert_eq!(f.set_process_noise(p3.as_ref()), mismatch(Quantity::ProcessNoise, 4, 3));
    assert_eq!(f.set_process_noise(Mat::zeros(4, 5).as_ref()), mismatch(Quantity::ProcessNoise, 4, 5));
    assert_eq!(f.set_measurement_noise(p3.as_ref()), mismatch(Quantity::MeasurementNoise, 2, 3));
    assert_eq!(snapshot(&f), before);
}

/// A covariance change, valid or not: indices from one past the last state, factors that are
/// sometimes zero, negative or not finite.
fn covariance_op() -> impl Strategy<Value = Op> {
    let factor = || prop_oneof![8 => 0.3f64..1.5, 1 => Just(0.0), 1 => Just(-0.5), 1 => Just(f64::NAN)];
    let index = || prop_oneof![9 => 0..N, 1 => Just(N)];
    prop_oneof![
        prop::array::uniform4(factor()).prop_map(Op::Scale),
        (index(), prop_oneof![8 => 0.0f64..1.0, 1 => Just(-0.1), 1 => Just(f64::INFINITY)])
            .prop_map(|(i, v)| Op::AddVariance(i, v)),
        (index(), index(), factor(), -2.0f64..2.0).prop_map(|(i, j, a, b)| Op::Shear { i, j, a, b }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Over any sequence of scalings, added variances and shears, the two backends give the same
    /// covariance and the same errors, and a refused change leaves the dynamic filter as it was.
    #[test]
    fn covariance_changes_agree_between_backends(seed in any::<u64>(), ops in prop::collection::vec(covariance_op(), 1..40)) {
        let (mut fixed, mut dynamic) = pair(seed);
        for op in &ops {
            let before = snapshot(&dynamic);
            let [rf, rd] = apply(&mut fixed, &mut dynamic, op);
            prop_assert_eq!(format!("{rf:?}"), format!("{rd:?}"), "{:?}: the backends disagree", op);
            if rd.is_err() {
                prop_assert_eq!(snapshot(&dynamic), before, "{:?} changed the filter", op);
            }
            assert_same(&fixed, &dynamic, op);
        }
    }
}
