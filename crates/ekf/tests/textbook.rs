//! The optimised step (LDLᵀ solves, committed temporaries, the models' declared structure) against a
//! plain textbook EKF written here with an explicit inverse, on many random nonlinear models, for every
//! covariance form, in f64 and f32, on the fast path and on the checked (diagnosing) path. Models that
//! declare their structure are also run with the declarations hidden: the structured path must give the
//! general path's result exactly, since it only leaves out products with exact zeros and ones.

mod common;

use common::{General, Rng, cast};
use ekf::Entry::{Any, One, Zero};
use ekf::{CovarianceForm, Ekf, MeasurementModel, Pattern, ProcessModel};
use nalgebra::{RealField, SMatrix, SVector};

const N: usize = 5;
const M: usize = 3;
const U: usize = 2;

/// `x' = A x + B u + a·sin(x)`, `z = C x + c·x³` (elementwise on the first M states).
#[derive(Clone, Copy)]
struct Random<T: RealField + Copy> {
    a: SMatrix<T, N, N>,
    b: SMatrix<T, N, U>,
    c: SMatrix<T, M, N>,
    bend: T,
    cube: T,
}

impl<T: RealField + Copy> ProcessModel<T, N, U> for Random<T> {
    fn predict(&self, x: &SVector<T, N>, u: &SVector<T, U>, dt: T) -> SVector<T, N> {
        self.a * x + self.b * u + x.map(|v| v.sin()) * (self.bend * dt)
    }
    fn process_jacobian(&self, x: &SVector<T, N>, _u: &SVector<T, U>, dt: T) -> SMatrix<T, N, N> {
        self.a + SMatrix::from_diagonal(&x.map(|v| v.cos())) * (self.bend * dt)
    }
}

impl<T: RealField + Copy> MeasurementModel<T, N, M> for Random<T> {
    fn measure(&self, x: &SVector<T, N>) -> SVector<T, M> {
        self.c * x + SVector::<T, M>::from_fn(|i, _| self.cube * x[i] * x[i] * x[i])
    }
    fn measurement_jacobian(&self, x: &SVector<T, N>) -> SMatrix<T, M, N> {
        let three = nalgebra::convert::<f64, T>(3.0);
        self.c
            + SMatrix::<T, M, N>::from_fn(
                |i, j| if i == j { three * self.cube * x[i] * x[i] } else { T::zero() },
            )
    }
}

impl<T: RealField + Copy> Random<T> {
    fn new(rng: &mut Rng) -> Self {
        let a = rng.matrix::<N, N>(0.15) + SMatrix::identity() * 0.6;
        Self {
            a: cast(&a),
            b: cast(&rng.matrix(1.0)),
            c: cast(&rng.matrix(1.0)),
            bend: nalgebra::convert(rng.range(-0.5, 0.5)),
            cube: nalgebra::convert(rng.range(-0.1, 0.1)),
        }
    }
}

/// The process Jacobian's declared structure: the sine bends only the states whose diagonal entry is
/// `Any`; rows 2 and 3 integrate other states (ones on the diagonal).
const SPARSE: Pattern<N, N> = Pattern::from_rows([
    [Any, Zero, Any, Zero, Zero],
    [Zero, Any, Zero, Any, Zero],
    [Zero, Zero, One, Any, Zero],
    [Any, Zero, Zero, One, Zero],
    [Zero, Any, Zero, Zero, Any],
]);

/// `x' = A x + B u + a·sin(x)` with `A` and the sine following [`SPARSE`].
#[derive(Clone, Copy)]
struct Sparse<T: RealField + Copy>(Random<T>);

impl<T: RealField + Copy> Sparse<T> {
    fn new(rng: &mut Rng) -> Self {
        let mut m = Random::new(rng);
        m.a = SPARSE.apply(&m.a);
        Self(m)
    }
    /// The sine's weight on each state: only where the diagonal is `Any`.
    fn bent(&self, x: &SVector<T, N>) -> SVector<T, N> {
        SVector::from_fn(|i, _| if SPARSE.entry(i, i) == Any { x[i] } else { T::zero() })
    }
}

impl<T: RealField + Copy> ProcessModel<T, N, U> for Sparse<T> {
    const PROCESS_PATTERN: Pattern<N, N> = SPARSE;
    fn predict(&self, x: &SVector<T, N>, u: &SVector<T, U>, dt: T) -> SVector<T, N> {
        let bent = self.bent(x).map(|v| v.sin());
        let bent =
            SVector::<T, N>::from_fn(|i, _| if SPARSE.entry(i, i) == Any { bent[i] } else { T::zero() });
        self.0.a * x + self.0.b * u + bent * (self.0.bend * dt)
    }
    fn process_jacobian(&self, x: &SVector<T, N>, _u: &SVector<T, U>, dt: T) -> SMatrix<T, N, N> {
        let d =
            SVector::<T, N>::from_fn(|i, _| if SPARSE.entry(i, i) == Any { x[i].cos() } else { T::zero() });
        self.0.a + SMatrix::from_diagonal(&d) * (self.0.bend * dt)
    }
}

/// Measures states 4, 0 and 2 (in that order), linearly: a constant, declared `H`.
#[derive(Clone, Copy)]
struct Selected;

impl<T: RealField + Copy> MeasurementModel<T, N, M> for Selected {
    const MEASUREMENT_PATTERN: Pattern<M, N> = Pattern::select([4, 0, 2]);
    fn measure(&self, x: &SVector<T, N>) -> SVector<T, M> {
        SVector::<T, M>::new(x[4], x[0], x[2])
    }
    fn measurement_jacobian(&self, _x: &SVector<T, N>) -> SMatrix<T, M, N> {
        <Self as MeasurementModel<T, N, M>>::MEASUREMENT_PATTERN.apply(&SMatrix::zeros())
    }
}

/// `z = C x + c·x³` with `C` sparse and the cube on states 0 and 1: a declared `H` that is not constant.
#[derive(Clone, Copy)]
struct SparseH<T: RealField + Copy>(Random<T>);

const SPARSE_H: Pattern<M, N> = Pattern::from_rows([
    [Any, Zero, Any, Zero, Zero],
    [Zero, Any, Zero, One, Zero],
    [Zero, Zero, Zero, Any, Any],
]);

impl<T: RealField + Copy> SparseH<T> {
    fn new(rng: &mut Rng) -> Self {
        let mut m = Random::new(rng);
        m.c = SPARSE_H.apply(&m.c);
        Self(m)
    }
}

impl<T: RealField + Copy> MeasurementModel<T, N, M> for SparseH<T> {
    const MEASUREMENT_PATTERN: Pattern<M, N> = SPARSE_H;
    fn measure(&self, x: &SVector<T, N>) -> SVector<T, M> {
        let cube = |i: usize| self.0.cube * x[i] * x[i] * x[i];
        self.0.c * x + SVector::<T, M>::new(cube(0), cube(1), T::zero())
    }
    fn measurement_jacobian(&self, x: &SVector<T, N>) -> SMatrix<T, M, N> {
        let three = nalgebra::convert::<f64, T>(3.0);
        let mut h = self.0.c;
        h[(0, 0)] += three * self.0.cube * x[0] * x[0];
        h[(1, 1)] += three * self.0.cube * x[1] * x[1];
        h
    }
}

/// One textbook EKF step.
fn textbook<T: RealField + Copy>(
    (process, measurement): (&impl ProcessModel<T, N, U>, &impl MeasurementModel<T, N, M>),
    form: CovarianceForm,
    (x, p): (SVector<T, N>, SMatrix<T, N, N>),
    (q, r): (&SMatrix<T, N, N>, &SMatrix<T, M, M>),
    (u, dt, z): (&SVector<T, U>, T, &SVector<T, M>),
) -> (SVector<T, N>, SMatrix<T, N, N>, T) {
    let half = nalgebra::convert::<f64, T>(0.5);
    let f = process.process_jacobian(&x, u, dt);
    let x = process.predict(&x, u, dt);
    let p = f * p * f.transpose() + q;
    let p = (p + p.transpose()) * half;
    let h = measurement.measurement_jacobian(&x);
    let y = z - measurement.measure(&x);
    let s = h * p * h.transpose() + r;
    let s_inv = s.try_inverse().expect("S invertible");
    let k = p * h.transpose() * s_inv;
    let i_kh = SMatrix::<T, N, N>::identity() - k * h;
    let p_new = match form {
        CovarianceForm::Joseph => i_kh * p * i_kh.transpose() + k * r * k.transpose(),
        CovarianceForm::Symmetrised => i_kh * p,
    };
    (x + k * y, (p_new + p_new.transpose()) * half, (y.transpose() * s_inv * y)[0])
}

/// Worst relative difference, over `models` random models × 20 steps, both forms, fast and checked
/// path, between the filter and the textbook step; and that the filter on the models as given equals,
/// exactly, the filter on the models with their declarations hidden.
fn compare<T, P, H>(tol: f64, seed: u64, make: impl Fn(&mut Rng) -> (P, H))
where
    T: RealField + Copy,
    P: ProcessModel<T, N, U> + Copy,
    H: MeasurementModel<T, N, M> + Copy,
{
    let mut rng = Rng::new(seed);
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        let (process, measurement) = make(&mut rng);
        let (q, r, p0) =
            (cast(&rng.spd::<N>(0.01, 0.2)), cast(&rng.spd::<M>(0.05, 0.5)), cast(&rng.spd::<N>(0.1, 1.0)));
        let x0: SVector<T, N> = cast(&rng.matrix::<N, 1>(1.0));
        for form in [CovarianceForm::Joseph, CovarianceForm::Symmetrised] {
            let filter =
                |check| Ekf::new(x0, p0, q, r).expect("valid").with_form(form).with_pattern_check(check);
            let (mut fast, mut checked, mut general) = (filter(false), filter(true), filter(false));
            let (mut x, mut p) = (x0, p0);
            for _ in 0..20 {
                let u: SVector<T, U> = cast(&rng.matrix::<U, 1>(1.0));
                let z: SVector<T, M> = cast(&rng.matrix::<M, 1>(1.0));
                let dt = nalgebra::convert::<f64, T>(0.1);
                let inn =
                    fast.step(&process, &u, dt, &measurement, &z).unwrap_or_else(|e| panic!("{form:?}: {e}"));
                let inn_checked = checked.step(&process, &u, dt, &measurement, &z).expect("checked step");
                let inn_general =
                    general.step(&General(process), &u, dt, &General(measurement), &z).expect("general step");
                // The checked path computes the same arithmetic; hiding declarations only adds products
                // with exact zeros and ones.
                assert_eq!(
                    (fast.state(), fast.covariance(), inn),
                    (checked.state(), checked.covariance(), inn_checked)
                );
                assert_eq!(
                    (fast.state(), fast.covariance(), inn),
                    (general.state(), general.covariance(), inn_general)
                );
                let nis;
                (x, p, nis) = textbook((&process, &measurement), form, (x, p), (&q, &r), (&u, dt, &z));
                let rel = |d: T, s: T| (d / (T::one() + s)).to_subset().unwrap_or(f64::INFINITY);
                let e = rel((fast.state() - x).amax(), x.amax())
                    .max(rel((fast.covariance() - p).amax(), p.amax()))
                    .max(rel((inn.nis - nis).abs(), nis));
                worst = worst.max(e);
                // Restart from the optimised filter's values so round-off does not compound.
                (x, p) = (*fast.state(), *fast.covariance());
            }
        }
    }
    assert!(worst < tol, "worst relative difference {worst:e} exceeds {tol:e}");
}

// Differences are round-off of a few hundred flops on O(1) numbers, amplified by the conditioning of S.
const TOL_F64: f64 = 1e-12;
const TOL_F32: f64 = 5e-5;

#[test]
fn optimised_step_equals_textbook_f64() {
    compare::<f64, _, _>(TOL_F64, 21, |rng| (Random::new(rng), Random::new(rng)));
}

#[test]
fn optimised_step_equals_textbook_f32() {
    compare::<f32, _, _>(TOL_F32, 22, |rng| (Random::new(rng), Random::new(rng)));
}

#[test]
fn declared_sparse_process_and_selected_states_equal_textbook() {
    compare::<f64, _, _>(TOL_F64, 23, |rng| (Sparse::new(rng), Selected));
    compare::<f32, _, _>(TOL_F32, 24, |rng| (Sparse::new(rng), Selected));
}

#[test]
fn declared_sparse_measurement_equals_textbook() {
    compare::<f64, _, _>(TOL_F64, 25, |rng| (Sparse::new(rng), SparseH::new(rng)));
    compare::<f32, _, _>(TOL_F32, 26, |rng| (Random::new(rng), SparseH::new(rng)));
}

#[test]
fn the_declarations_are_true() {
    let mut rng = Rng::new(27);
    for _ in 0..20 {
        let (process, measurement) = (Sparse::<f64>::new(&mut rng), SparseH::<f64>::new(&mut rng));
        let (x, u) = (rng.matrix::<N, 1>(1.0), rng.matrix::<U, 1>(1.0));
        assert!(ekf::check_process_jacobian(&process, &x, &u, 0.1).max_rel_error < 1e-8);
        assert!(ekf::check_measurement_jacobian(&measurement, &x).max_rel_error < 1e-8);
        assert!(ekf::check_measurement_jacobian(&Selected, &x).max_rel_error < 1e-12);
    }
}

/// A measurement much more precise than the prior, in f32: the case the Joseph form is for. Its
/// posterior variance of the measured state (≈ R) must stay accurate where the standard form's, a
/// difference of two numbers of the prior's size, keeps only the leading digits.
#[test]
fn joseph_form_keeps_a_precise_measurement_accurate() {
    struct First;
    impl<T: RealField + Copy> MeasurementModel<T, 2, 1> for First {
        const MEASUREMENT_PATTERN: Pattern<1, 2> = Pattern::selection(0);
        fn measure(&self, x: &SVector<T, 2>) -> SVector<T, 1> {
            SVector::<T, 1>::new(x[0])
        }
    }
    let (p0, r) = (SMatrix::<f64, 2, 2>::new(1.0, 0.3, 0.3, 0.7), SMatrix::<f64, 1, 1>::new(3e-6));
    let error = |form| {
        let mut f =
            Ekf::new(SVector::<f32, 2>::zeros(), cast(&p0), SMatrix::zeros(), cast(&r)).expect("valid");
        f.set_form(form);
        f.update(&First, &SVector::<f32, 1>::new(0.5)).expect("update");
        // Exact: 1/P⁺₀₀ = 1/P₀₀ + 1/R.
        let exact = 1.0 / (1.0 / p0[(0, 0)] + 1.0 / r[(0, 0)]);
        (f64::from(f.covariance()[(0, 0)]) - exact).abs() / exact
    };
    let (joseph, standard) = (error(CovarianceForm::Joseph), error(CovarianceForm::Symmetrised));
    assert!(joseph < 1e-5, "Joseph relative error {joseph:e}");
    assert!(
        standard > 10.0 * joseph,
        "standard {standard:e} vs Joseph {joseph:e}: the case does not test the form"
    );
}
