//! Dynamic-size backend on [faer], for state dimensions where fixed-size matrices stop paying off
//! (augmented states, many targets: see the crate documentation for the measured crossover).
//!
//! The fixed-size traits describe their dimensions in the type, which a run-time size cannot satisfy, so
//! this module has dynamic twins of them, [`DynProcessModel`] and [`DynMeasurementModel`], writing into
//! caller-provided faer views (no allocation per call). [`Fixed`] adapts any fixed-size model to them, so
//! one model can be run on both backends. [`DynEkf`] follows [`Ekf`](crate::Ekf) step for step: the same
//! checks, the same covariance forms, the same guarantee that an error changes nothing. It keeps its
//! work matrices between steps; an update allocates only the `M × M` Cholesky factor.

use core::marker::PhantomData;

/// The faer version this backend is built on, re-exported so that models use matching types.
pub use faer;

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::{Llt, Solve};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, Col, ColMut, ColRef, Mat, MatMut, MatRef, Par, Side};
use nalgebra::{SMatrix, SVector};

use crate::error::{Error, Quantity};
use crate::filter::CovarianceForm;
use crate::linalg::{c, check_finite_values, check_symmetric_by, is_positive, report, semidefinite_ridge};
use crate::model::{MeasurementModel, ProcessModel};

/// Scalars the faer backend works with: `f32` and `f64` (anything that is both a nalgebra and a faer
/// real field).
pub trait DynScalar: nalgebra::RealField + faer::traits::RealField + Copy {}
impl<T: nalgebra::RealField + faer::traits::RealField + Copy> DynScalar for T {}

/// A process model of run-time dimension: the dynamic twin of [`ProcessModel`].
///
/// ```
/// use ekf::dynamic::DynProcessModel;
/// use faer::{ColMut, ColRef};
///
/// /// `n` independent random walks.
/// struct Walks(usize);
/// impl DynProcessModel<f64> for Walks {
///     fn state_dim(&self) -> usize { self.0 }
///     fn input_dim(&self) -> usize { 0 }
///     fn predict(&self, x: ColRef<'_, f64>, _u: ColRef<'_, f64>, _dt: f64, mut out: ColMut<'_, f64>) {
///         out.copy_from(x);
///     }
/// }
/// let mut f = faer::Mat::<f64>::zeros(3, 3);
/// let x = faer::Col::<f64>::zeros(3);
/// let u = faer::Col::<f64>::zeros(0);
/// Walks(3).process_jacobian(x.as_ref(), u.as_ref(), 0.1, f.as_mut());
/// assert!((f[(1, 1)] - 1.0).abs() < 1e-9 && f[(0, 1)].abs() < 1e-9);
/// ```
pub trait DynProcessModel<T: DynScalar> {
    /// Number of states.
    fn state_dim(&self) -> usize;
    /// Number of inputs.
    fn input_dim(&self) -> usize;
    /// Writes `f(x, u, dt)` into `out` (length [`state_dim`](Self::state_dim)).
    fn predict(&self, x: ColRef<'_, T>, u: ColRef<'_, T>, dt: T, out: ColMut<'_, T>);
    /// Writes `∂f/∂x` into `out` (`state_dim × state_dim`). Defaults to central differences, with the
    /// step rule of [`numerical_process_jacobian`](crate::numerical_process_jacobian).
    fn process_jacobian(&self, x: ColRef<'_, T>, u: ColRef<'_, T>, dt: T, out: MatMut<'_, T>) {
        central_difference(x, out, |xs, o| self.predict(xs, u, dt, o));
    }
}

/// A measurement model of run-time dimension: the dynamic twin of [`MeasurementModel`].
pub trait DynMeasurementModel<T: DynScalar> {
    /// Number of states.
    fn state_dim(&self) -> usize;
    /// Number of measured quantities.
    fn measurement_dim(&self) -> usize;
    /// Writes `h(x)` into `out` (length [`measurement_dim`](Self::measurement_dim)).
    fn measure(&self, x: ColRef<'_, T>, out: ColMut<'_, T>);
    /// Writes `∂h/∂x` into `out` (`measurement_dim × state_dim`). Defaults to central differences.
    fn measurement_jacobian(&self, x: ColRef<'_, T>, out: MatMut<'_, T>) {
        central_difference(x, out, |xs, o| self.measure(xs, o));
    }
}

fn central_difference<T: DynScalar>(
    x: ColRef<'_, T>,
    mut out: MatMut<'_, T>,
    g: impl Fn(ColRef<'_, T>, ColMut<'_, T>),
) {
    let base = <T as nalgebra::ComplexField>::cbrt(T::default_epsilon());
    let rows = out.nrows();
    let (mut xs, mut gp, mut gm) = (x.to_owned(), Col::<T>::zeros(rows), Col::<T>::zeros(rows));
    for j in 0..x.nrows() {
        let xj = x[j];
        let h = (xj + base * nalgebra::ComplexField::abs(xj).max(T::one())) - xj;
        xs[j] = xj + h;
        g(xs.as_ref(), gp.as_mut());
        xs[j] = xj - h;
        g(xs.as_ref(), gm.as_mut());
        xs[j] = xj;
        for i in 0..rows {
            out[(i, j)] = (gp[i] - gm[i]) / (h + h);
        }
    }
}

/// Runs a fixed-size model on the dynamic backend: `Fixed::<_, N, U>::new(&model)` is a
/// [`DynProcessModel`] when `model` is a [`ProcessModel<T, N, U>`], and `Fixed::<_, N, M>::new(&model)` a
/// [`DynMeasurementModel`] when it is a [`MeasurementModel<T, N, M>`]. Copies in and out cost `O(N²)`.
#[derive(Debug)]
pub struct Fixed<'a, P: ?Sized, const A: usize, const B: usize> {
    model: &'a P,
    _dims: PhantomData<([(); A], [(); B])>,
}

impl<'a, P: ?Sized, const A: usize, const B: usize> Fixed<'a, P, A, B> {
    /// Wraps a fixed-size model.
    pub fn new(model: &'a P) -> Self {
        Self { model, _dims: PhantomData }
    }
}

fn to_svector<T: DynScalar, const N: usize>(v: ColRef<'_, T>) -> SVector<T, N> {
    SVector::from_fn(|i, _| v[i])
}

fn write_matrix<T: DynScalar, const R: usize, const C: usize>(m: &SMatrix<T, R, C>, mut out: MatMut<'_, T>) {
    for j in 0..C {
        for i in 0..R {
            out[(i, j)] = m[(i, j)];
        }
    }
}

impl<T: DynScalar, P: ProcessModel<T, N, U> + ?Sized, const N: usize, const U: usize> DynProcessModel<T>
    for Fixed<'_, P, N, U>
{
    fn state_dim(&self) -> usize {
        N
    }
    fn input_dim(&self) -> usize {
        U
    }
    fn predict(&self, x: ColRef<'_, T>, u: ColRef<'_, T>, dt: T, out: ColMut<'_, T>) {
        let v = self.model.predict(&to_svector(x), &to_svector(u), dt);
        write_matrix(&v, out.as_mat_mut());
    }
    fn process_jacobian(&self, x: ColRef<'_, T>, u: ColRef<'_, T>, dt: T, out: MatMut<'_, T>) {
        write_matrix(&self.model.process_jacobian(&to_svector(x), &to_svector(u), dt), out);
    }
}

impl<T: DynScalar, H: MeasurementModel<T, N, M> + ?Sized, const N: usize, const M: usize>
    DynMeasurementModel<T> for Fixed<'_, H, N, M>
{
    fn state_dim(&self) -> usize {
        N
    }
    fn measurement_dim(&self) -> usize {
        M
    }
    fn measure(&self, x: ColRef<'_, T>, out: ColMut<'_, T>) {
        write_matrix(&self.model.measure(&to_svector(x)), out.as_mat_mut());
    }
    fn measurement_jacobian(&self, x: ColRef<'_, T>, out: MatMut<'_, T>) {
        write_matrix(&self.model.measurement_jacobian(&to_svector(x)), out);
    }
}

fn mat_values<T: DynScalar>(m: MatRef<'_, T>) -> impl Iterator<Item = T> + '_ {
    (0..m.ncols()).flat_map(move |j| (0..m.nrows()).map(move |i| m[(i, j)]))
}

fn check_dim(what: Quantity, expected: usize, found: usize) -> Result<(), Error> {
    if expected == found { Ok(()) } else { Err(Error::DimensionMismatch { what, expected, found }) }
}

/// Cholesky test with the failing pivot's diagonal entry as the reported value.
fn llt<T: DynScalar>(m: MatRef<'_, T>, what: Quantity) -> Result<Llt<T>, Error> {
    Llt::new(m, Side::Lower).map_err(|e| {
        let faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index } = e;
        Error::NotPositiveDefinite { what, value: report(m[(index, index)]) }
    })
}

/// Checks a covariance as [`Ekf::new`](crate::Ekf::new) does and returns it symmetrised.
fn checked_covariance<T: DynScalar>(
    m: MatRef<'_, T>,
    n: usize,
    what: Quantity,
    semidefinite: bool,
) -> Result<Mat<T>, Error> {
    check_dim(what, n, m.nrows())?;
    check_dim(what, n, m.ncols())?;
    check_finite_values(mat_values(m), what)?;
    check_symmetric_by(n, |i, j| m[(i, j)], what)?;
    let mut a = m.to_owned();
    symmetrise(a.as_mut());
    let mut test = a.clone();
    if semidefinite {
        let scale = mat_values(a.as_ref()).fold(T::zero(), |s, v| s.max(nalgebra::ComplexField::abs(v)));
        if scale == T::zero() {
            return Ok(a);
        }
        let ridge = semidefinite_ridge(scale, n);
        for i in 0..n {
            test[(i, i)] += ridge;
        }
    }
    llt(test.as_ref(), what)?;
    Ok(a)
}

fn symmetrise<T: DynScalar>(mut a: MatMut<'_, T>) {
    let half = c::<T>(0.5);
    for j in 0..a.ncols() {
        for i in (j + 1)..a.nrows() {
            let m = (a[(i, j)] + a[(j, i)]) * half;
            a[(i, j)] = m;
            a[(j, i)] = m;
        }
    }
}

/// `dst = beta·dst + alpha·lhs·rhs`, single-threaded (the filter steps are too small to gain from
/// threads up to N = 256, and a control loop wants predictable timing).
fn gemm<T: DynScalar>(dst: MatMut<'_, T>, accum: Accum, lhs: MatRef<'_, T>, rhs: MatRef<'_, T>, alpha: T) {
    matmul(dst, accum, lhs, rhs, alpha, Par::Seq);
}

/// The innovation of the last update of a [`DynEkf`].
#[derive(Debug, Clone)]
pub struct DynInnovation<T: DynScalar> {
    /// `y = z − h(x⁻)`.
    pub residual: Col<T>,
    /// `S = H P⁻ Hᵀ + R`.
    pub covariance: Mat<T>,
    /// `yᵀ S⁻¹ y`.
    pub nis: T,
}

/// Work matrices reused from step to step, so that a step allocates no `N × N` storage.
#[derive(Debug, Clone)]
struct Work<T: DynScalar> {
    x: Col<T>,
    f: Mat<T>,
    fp: Mat<T>,
    p: Mat<T>,
    zhat: Col<T>,
    h: Mat<T>,
    pht: Mat<T>,
    kt: Mat<T>,
    kr: Mat<T>,
}

impl<T: DynScalar> Work<T> {
    fn new(n: usize, m: usize) -> Self {
        Self {
            x: Col::zeros(n),
            f: Mat::zeros(n, n),
            fp: Mat::zeros(n, n),
            p: Mat::zeros(n, n),
            zhat: Col::zeros(m),
            h: Mat::zeros(m, n),
            pht: Mat::zeros(n, m),
            kt: Mat::zeros(m, n),
            kr: Mat::zeros(n, m),
        }
    }
}

/// The extended Kalman filter on heap-allocated faer matrices, with dimensions fixed at construction.
///
/// ```
/// use ekf::dynamic::{DynEkf, Fixed};
/// use ekf::{MeasurementModel, ProcessModel};
/// use nalgebra::{SVector, Vector1, Vector2};
///
/// struct Cv;
/// impl ProcessModel<f64, 2, 0> for Cv {
///     fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, dt: f64) -> Vector2<f64> {
///         Vector2::new(x[0] + dt * x[1], x[1])
///     }
/// }
/// struct Pos;
/// impl MeasurementModel<f64, 2, 1> for Pos {
///     fn measure(&self, x: &Vector2<f64>) -> Vector1<f64> { Vector1::new(x[0]) }
/// }
///
/// let q = faer::Mat::<f64>::from_fn(2, 2, |i, j| if i == j { 1e-3 } else { 0.0 });
/// let r = faer::Mat::<f64>::from_fn(1, 1, |_, _| 0.01);
/// let mut f = DynEkf::new(faer::Col::zeros(2), faer::Mat::identity(2, 2), q, r)?;
/// let u = faer::Col::<f64>::zeros(0);
/// for k in 1..=50 {
///     f.predict(&Fixed::<_, 2, 0>::new(&Cv), u.as_ref(), 0.1)?;
///     let z = faer::Col::<f64>::from_fn(1, |_| 0.05 * k as f64);
///     f.update(&Fixed::<_, 2, 1>::new(&Pos), z.as_ref())?;
/// }
/// assert!((f.state()[1] - 0.5).abs() < 0.05);
/// # Ok::<(), ekf::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct DynEkf<T: DynScalar> {
    x: Col<T>,
    p: Mat<T>,
    q: Mat<T>,
    r: Mat<T>,
    form: CovarianceForm,
    innovation: Option<DynInnovation<T>>,
    work: Work<T>,
}

impl<T: DynScalar> DynEkf<T> {
    /// A filter of dimension `x0.nrows()` with measurement dimension `r.nrows()`; the checks on `p0`,
    /// `q` and `r` are those of [`Ekf::new`](crate::Ekf::new), plus matching sizes.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`], [`Error::NonFinite`], [`Error::NotSymmetric`] or
    /// [`Error::NotPositiveDefinite`] naming the matrix.
    pub fn new(x0: Col<T>, p0: Mat<T>, q: Mat<T>, r: Mat<T>) -> Result<Self, Error> {
        let (n, m) = (x0.nrows(), r.nrows());
        check_finite_values((0..n).map(|i| x0[i]), Quantity::State)?;
        let p = checked_covariance(p0.as_ref(), n, Quantity::Covariance, false)?;
        let q = checked_covariance(q.as_ref(), n, Quantity::ProcessNoise, true)?;
        let r = checked_covariance(r.as_ref(), m, Quantity::MeasurementNoise, false)?;
        Ok(Self { x: x0, p, q, r, form: CovarianceForm::default(), innovation: None, work: Work::new(n, m) })
    }

    /// The same filter with another covariance update form.
    #[must_use]
    pub fn with_form(mut self, form: CovarianceForm) -> Self {
        self.form = form;
        self
    }

    /// The state dimension.
    pub fn state_dim(&self) -> usize {
        self.x.nrows()
    }

    /// The measurement dimension.
    pub fn measurement_dim(&self) -> usize {
        self.r.nrows()
    }

    /// The state estimate.
    pub fn state(&self) -> ColRef<'_, T> {
        self.x.as_ref()
    }

    /// The state covariance.
    pub fn covariance(&self) -> MatRef<'_, T> {
        self.p.as_ref()
    }

    /// The innovation of the last successful update, if any.
    pub fn innovation(&self) -> Option<&DynInnovation<T>> {
        self.innovation.as_ref()
    }

    /// Time update, as [`Ekf::predict`](crate::Ekf::predict).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] for a model or input of the wrong size, otherwise as
    /// [`Ekf::predict`](crate::Ekf::predict); on error nothing changes.
    pub fn predict<P: DynProcessModel<T> + ?Sized>(
        &mut self,
        model: &P,
        u: ColRef<'_, T>,
        dt: T,
    ) -> Result<(), Error> {
        let n = self.state_dim();
        check_dim(Quantity::PredictedState, n, model.state_dim())?;
        check_dim(Quantity::Input, model.input_dim(), u.nrows())?;
        check_finite_values((0..u.nrows()).map(|i| u[i]), Quantity::Input)?;
        check_finite_values([dt], Quantity::TimeStep)?;
        let w = &mut self.work;
        model.process_jacobian(self.x.as_ref(), u, dt, w.f.as_mut());
        check_finite_values(mat_values(w.f.as_ref()), Quantity::ProcessJacobian)?;
        model.predict(self.x.as_ref(), u, dt, w.x.as_mut());
        check_finite_values((0..n).map(|i| w.x[i]), Quantity::PredictedState)?;
        gemm(w.fp.as_mut(), Accum::Replace, w.f.as_ref(), self.p.as_ref(), T::one());
        w.p.copy_from(&self.q);
        gemm(w.p.as_mut(), Accum::Add, w.fp.as_ref(), w.f.transpose(), T::one());
        symmetrise(w.p.as_mut());
        check_finite_values(mat_values(w.p.as_ref()), Quantity::UpdatedCovariance)?;
        core::mem::swap(&mut self.x, &mut w.x);
        core::mem::swap(&mut self.p, &mut w.p);
        Ok(())
    }

    /// Measurement update, as [`Ekf::update`](crate::Ekf::update). Returns the NIS; the full innovation
    /// is in [`innovation`](Self::innovation).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] for a model or measurement of the wrong size, otherwise as
    /// [`Ekf::update`](crate::Ekf::update); on error nothing changes.
    pub fn update<H: DynMeasurementModel<T> + ?Sized>(
        &mut self,
        model: &H,
        z: ColRef<'_, T>,
    ) -> Result<T, Error> {
        let (n, m) = (self.state_dim(), self.measurement_dim());
        check_dim(Quantity::MeasurementJacobian, n, model.state_dim())?;
        check_dim(Quantity::PredictedMeasurement, m, model.measurement_dim())?;
        check_dim(Quantity::Measurement, m, z.nrows())?;
        check_finite_values((0..m).map(|i| z[i]), Quantity::Measurement)?;
        let w = &mut self.work;
        model.measure(self.x.as_ref(), w.zhat.as_mut());
        check_finite_values((0..m).map(|i| w.zhat[i]), Quantity::PredictedMeasurement)?;
        model.measurement_jacobian(self.x.as_ref(), w.h.as_mut());
        check_finite_values(mat_values(w.h.as_ref()), Quantity::MeasurementJacobian)?;

        let y = Col::<T>::from_fn(m, |i| z[i] - w.zhat[i]);
        gemm(w.pht.as_mut(), Accum::Replace, self.p.as_ref(), w.h.transpose(), T::one());
        let mut s = self.r.clone();
        gemm(s.as_mut(), Accum::Add, w.h.as_ref(), w.pht.as_ref(), T::one());
        symmetrise(s.as_mut());
        let chol = llt(s.as_ref(), Quantity::InnovationCovariance)?;

        w.kt.copy_from(w.pht.transpose());
        chol.solve_in_place(w.kt.as_mut());
        let mut wy = y.clone();
        solve_lower_triangular_in_place(chol.L(), wy.as_mat_mut(), Par::Seq);
        let nis = (0..m).fold(T::zero(), |acc, i| acc + wy[i] * wy[i]);

        w.x.copy_from(&self.x);
        gemm(w.x.as_mat_mut(), Accum::Add, w.kt.transpose(), y.as_mat(), T::one());
        match self.form {
            CovarianceForm::Joseph => {
                // A = I − K H, then P⁺ = A P Aᵀ + K R Kᵀ.
                w.f.copy_from(Mat::<T>::identity(n, n));
                gemm(w.f.as_mut(), Accum::Add, w.kt.transpose(), w.h.as_ref(), -T::one());
                gemm(w.fp.as_mut(), Accum::Replace, w.f.as_ref(), self.p.as_ref(), T::one());
                gemm(w.p.as_mut(), Accum::Replace, w.fp.as_ref(), w.f.transpose(), T::one());
                gemm(w.kr.as_mut(), Accum::Replace, w.kt.transpose(), self.r.as_ref(), T::one());
                gemm(w.p.as_mut(), Accum::Add, w.kr.as_ref(), w.kt.as_ref(), T::one());
            }
            CovarianceForm::Symmetrised => {
                w.p.copy_from(&self.p);
                gemm(w.p.as_mut(), Accum::Add, w.kt.transpose(), w.pht.transpose(), -T::one());
            }
        }
        symmetrise(w.p.as_mut());
        check_finite_values((0..n).map(|i| w.x[i]), Quantity::State)?;
        check_finite_values(mat_values(w.p.as_ref()), Quantity::UpdatedCovariance)?;
        if let Some(i) = (0..n).find(|&i| !is_positive(w.p[(i, i)])) {
            return Err(Error::NotPositiveDefinite {
                what: Quantity::UpdatedCovariance,
                value: report(w.p[(i, i)]),
            });
        }
        core::mem::swap(&mut self.x, &mut w.x);
        core::mem::swap(&mut self.p, &mut w.p);
        self.innovation = Some(DynInnovation { residual: y, covariance: s, nis });
        Ok(nis)
    }
}
