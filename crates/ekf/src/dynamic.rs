//! Dynamic-size backend on [faer], for state dimensions where fixed-size matrices stop paying off
//! (augmented states, many targets: see the crate documentation for the measured crossover).
//!
//! The fixed-size traits describe their dimensions in the type, which a run-time size cannot satisfy, so
//! this module has dynamic twins of them, [`DynProcessModel`] and [`DynMeasurementModel`], writing into
//! caller-provided faer views (no allocation per call). [`Fixed`] adapts any fixed-size model to them, so
//! one model can be run on both backends. [`DynEkf`] follows [`Ekf`](crate::Ekf) step for step and
//! between steps (the estimate set or reset, the covariance scaled, sheared or a variance added, the
//! noise replaced): the same checks, the same covariance forms, the same errors (and
//! [`Error::DimensionMismatch`] for a vector or matrix of the wrong size), the same guarantee that an
//! error changes nothing. It keeps its work matrices between steps; an update allocates only the
//! `M × M` Cholesky factor, and the changes between steps that need no factorisation allocate nothing.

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
use crate::uncertainty::{self, check_scaling};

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

/// Checks an estimate given by the user: `n` entries, all finite.
fn check_state<T: DynScalar>(x: ColRef<'_, T>, n: usize) -> Result<(), Error> {
    check_dim(Quantity::State, n, x.nrows())?;
    check_finite_values((0..n).map(|i| x[i]), Quantity::State)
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
        check_state(x0.as_ref(), n)?;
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

    /// Switches the covariance update form for the following updates.
    ///
    /// ```
    /// use ekf::CovarianceForm;
    /// use ekf::dynamic::DynEkf;
    /// let (p, r) = (faer::Mat::<f64>::identity(2, 2), faer::Mat::<f64>::identity(1, 1));
    /// let mut f = DynEkf::new(faer::Col::zeros(2), p, faer::Mat::zeros(2, 2), r)?;
    /// f.set_form(CovarianceForm::Symmetrised);
    /// assert_eq!(f.form(), CovarianceForm::Symmetrised);
    /// # Ok::<(), ekf::Error>(())
    /// ```
    pub fn set_form(&mut self, form: CovarianceForm) {
        self.form = form;
    }

    /// The covariance update form in use ([`CovarianceForm::Joseph`] unless changed).
    ///
    /// ```
    /// use ekf::CovarianceForm;
    /// use ekf::dynamic::DynEkf;
    /// let (p, r) = (faer::Mat::<f64>::identity(2, 2), faer::Mat::<f64>::identity(1, 1));
    /// let f = DynEkf::new(faer::Col::zeros(2), p, faer::Mat::zeros(2, 2), r)?;
    /// assert_eq!(f.form(), CovarianceForm::Joseph);
    /// assert_eq!(f.with_form(CovarianceForm::Symmetrised).form(), CovarianceForm::Symmetrised);
    /// # Ok::<(), ekf::Error>(())
    /// ```
    pub fn form(&self) -> CovarianceForm {
        self.form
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

    /// The process noise covariance `Q`.
    ///
    /// ```
    /// use ekf::dynamic::DynEkf;
    /// let (p, r) = (faer::Mat::<f64>::identity(2, 2), faer::Mat::<f64>::identity(1, 1));
    /// let q = faer::Mat::<f64>::from_fn(2, 2, |i, j| if i == j { 1e-3 } else { 0.0 });
    /// let f = DynEkf::new(faer::Col::zeros(2), p, q.clone(), r)?;
    /// assert_eq!(f.process_noise(), q.as_ref());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    pub fn process_noise(&self) -> MatRef<'_, T> {
        self.q.as_ref()
    }

    /// The measurement noise covariance `R`.
    ///
    /// ```
    /// use ekf::dynamic::DynEkf;
    /// let p = faer::Mat::<f64>::identity(2, 2);
    /// let r = faer::Mat::<f64>::from_fn(1, 1, |_, _| 0.01);
    /// let f = DynEkf::new(faer::Col::zeros(2), p, faer::Mat::zeros(2, 2), r.clone())?;
    /// assert_eq!(f.measurement_noise(), r.as_ref());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    pub fn measurement_noise(&self) -> MatRef<'_, T> {
        self.r.as_ref()
    }

    /// The innovation of the last successful update, if any.
    pub fn innovation(&self) -> Option<&DynInnovation<T>> {
        self.innovation.as_ref()
    }

    /// Replaces the estimate and keeps its covariance and the stored innovation, as
    /// [`Ekf::set_state`](crate::Ekf::set_state): only the new state's size and finiteness are
    /// checked. Copied into the filter's own storage; nothing is allocated.
    ///
    /// ```
    /// use ekf::dynamic::DynEkf;
    /// let (p, r) = (faer::Mat::<f64>::identity(2, 2), faer::Mat::<f64>::identity(1, 1));
    /// let mut f = DynEkf::new(faer::Col::zeros(2), p, faer::Mat::zeros(2, 2), r)?;
    /// f.set_state(faer::Col::from_fn(2, |i| [1.0, 2.0][i]).as_ref())?;
    /// assert_eq!((f.state()[1], f.covariance()[(1, 1)]), (2.0, 1.0));
    /// assert!(f.set_state(faer::Col::from_fn(2, |i| [f64::NAN, 0.0][i]).as_ref()).is_err());
    /// assert!(f.set_state(faer::Col::zeros(3).as_ref()).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] (`what` [`Quantity::State`]) for a state of the wrong size,
    /// [`Error::NonFinite`] (`what` [`Quantity::State`]) for one that is not finite; on error nothing
    /// changes.
    pub fn set_state(&mut self, x: ColRef<'_, T>) -> Result<(), Error> {
        check_state(x, self.state_dim())?;
        self.x.copy_from(x);
        Ok(())
    }

    /// Replaces the estimate and its covariance (e.g. to re-seed the filter), with the checks of
    /// [`new`](Self::new), as [`Ekf::reset`](crate::Ekf::reset). Clears the stored innovation.
    ///
    /// ```
    /// use ekf::dynamic::DynEkf;
    /// let (p, r) = (faer::Mat::<f64>::identity(2, 2), faer::Mat::<f64>::identity(1, 1));
    /// let mut f = DynEkf::new(faer::Col::zeros(2), p, faer::Mat::zeros(2, 2), r)?;
    /// let p = faer::Mat::<f64>::from_fn(2, 2, |i, j| [[4.0, 1.0], [1.0, 9.0]][i][j]);
    /// f.reset(faer::Col::from_fn(2, |i| [1.0, 2.0][i]).as_ref(), p.as_ref())?;
    /// assert_eq!((f.state()[1], f.covariance()[(0, 1)]), (2.0, 1.0));
    /// assert!(f.reset(faer::Col::zeros(2).as_ref(), faer::Mat::zeros(2, 2).as_ref()).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] for a state or covariance of the wrong size, otherwise as
    /// [`new`](Self::new); on error nothing changes.
    pub fn reset(&mut self, x: ColRef<'_, T>, p: MatRef<'_, T>) -> Result<(), Error> {
        let n = self.state_dim();
        check_state(x, n)?;
        self.p = checked_covariance(p, n, Quantity::Covariance, false)?;
        self.x.copy_from(x);
        self.innovation = None;
        Ok(())
    }

    /// Scales the covariance by a congruence with a positive diagonal, `P ← D P D` with
    /// `D = diag(factors)`, as [`Ekf::scale_covariance`](crate::Ekf::scale_covariance): each state's
    /// standard deviation by its factor, every correlation coefficient kept, and only the factors and
    /// the result's finiteness checked (no factorisation). The estimate and the stored innovation
    /// stay; nothing is allocated.
    ///
    /// ```
    /// use ekf::dynamic::DynEkf;
    /// let p = faer::Mat::<f64>::from_fn(2, 2, |i, j| [[4.0, 1.0], [1.0, 9.0]][i][j]);
    /// let r = faer::Mat::<f64>::identity(1, 1);
    /// let mut f = DynEkf::new(faer::Col::zeros(2), p, faer::Mat::zeros(2, 2), r)?;
    /// f.scale_covariance(faer::Col::from_fn(2, |i| [0.5, 1.0][i]).as_ref())?;
    /// assert_eq!(f.covariance(), faer::Mat::from_fn(2, 2, |i, j| [[1.0, 0.5], [0.5, 9.0]][i][j]));
    /// assert!(f.scale_covariance(faer::Col::from_fn(2, |i| [0.0, 1.0][i]).as_ref()).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] (`what` [`Quantity::Scaling`]) for factors of the wrong size,
    /// otherwise as [`Ekf::scale_covariance`](crate::Ekf::scale_covariance):
    /// [`Error::NotPositiveDefinite`] (`what` [`Quantity::Scaling`], `value` the factor) for a factor
    /// that is not positive, [`Error::NonFinite`] for one that is not finite or for a scaled
    /// covariance that overflows; on error nothing changes.
    pub fn scale_covariance(&mut self, factors: ColRef<'_, T>) -> Result<(), Error> {
        let n = self.state_dim();
        check_dim(Quantity::Scaling, n, factors.nrows())?;
        check_scaling((0..n).map(|i| factors[i]))?;
        let w = &mut self.work;
        for j in 0..n {
            for i in 0..n {
                // `dᵢ dⱼ` first, as the fixed-size filter does: `P` stays exactly symmetric.
                w.p[(i, j)] = self.p[(i, j)] * (factors[i] * factors[j]);
            }
        }
        check_finite_values(mat_values(w.p.as_ref()), Quantity::UpdatedCovariance)?;
        core::mem::swap(&mut self.p, &mut w.p);
        Ok(())
    }

    /// Adds `v` to the variance of state `i`, `P ← P + v eᵢ eᵢᵀ`, as
    /// [`Ekf::add_variance`](crate::Ekf::add_variance): only the arguments and the result's
    /// finiteness are checked (no factorisation). The estimate and the stored innovation stay.
    ///
    /// ```
    /// use ekf::dynamic::DynEkf;
    /// let p = faer::Mat::<f64>::from_fn(2, 2, |i, j| [[4.0, 1.0], [1.0, 9.0]][i][j]);
    /// let r = faer::Mat::<f64>::identity(1, 1);
    /// let mut f = DynEkf::new(faer::Col::zeros(2), p, faer::Mat::zeros(2, 2), r)?;
    /// f.add_variance(1, 0.5)?;
    /// assert_eq!(f.covariance(), faer::Mat::from_fn(2, 2, |i, j| [[4.0, 1.0], [1.0, 9.5]][i][j]));
    /// assert!(f.add_variance(1, -0.5).is_err() && f.add_variance(2, 0.5).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// As [`Ekf::add_variance`](crate::Ekf::add_variance): [`Error::OutOfRange`] (`what`
    /// [`Quantity::Scaling`], `value` the index) for `i` not a state; [`Error::NotPositiveDefinite`]
    /// (`value` `v`) for a negative `v`; [`Error::NonFinite`] for `v` not finite or a variance that
    /// overflows; on error nothing changes.
    pub fn add_variance(&mut self, i: usize, v: T) -> Result<(), Error> {
        let n = self.state_dim();
        uncertainty::add_variance(&mut self.p, n, i, v)
    }

    /// Replaces, in the covariance, the deviation of state `i` by `a` times itself plus `b` times that
    /// of state `j`, `P ← E P Eᵀ` with `E` the identity but for `E[i,i] = a` and `E[i,j] = b`, as
    /// [`Ekf::shear_covariance`](crate::Ekf::shear_covariance): with `a > 0` the congruence keeps `P`
    /// symmetric positive definite, so only the arguments and the result's finiteness are checked. The
    /// estimate and the stored innovation stay; nothing is allocated.
    ///
    /// ```
    /// use ekf::dynamic::DynEkf;
    /// let p = faer::Mat::<f64>::from_fn(2, 2, |i, j| [[4.0, 1.0], [1.0, 9.0]][i][j]);
    /// let r = faer::Mat::<f64>::identity(1, 1);
    /// let mut f = DynEkf::new(faer::Col::zeros(2), p.clone(), faer::Mat::zeros(2, 2), r)?;
    /// f.shear_covariance(1, 0, 0.5, 0.25)?;
    /// let e = faer::Mat::<f64>::from_fn(2, 2, |i, j| [[1.0, 0.0], [0.25, 0.5]][i][j]);
    /// assert_eq!(f.covariance(), &e * &p * e.transpose());
    /// assert!(f.shear_covariance(1, 1, 0.5, 0.25).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// As [`Ekf::shear_covariance`](crate::Ekf::shear_covariance): [`Error::OutOfRange`] (`what`
    /// [`Quantity::Scaling`], `value` the index) for `i` or `j` not a state, or `j` equal to `i`;
    /// [`Error::NotPositiveDefinite`] (`value` `a`) for `a` not positive; [`Error::NonFinite`] for
    /// `a` (index 0) or `b` (index 1) not finite, or for a result that overflows; on error nothing
    /// changes.
    pub fn shear_covariance(&mut self, i: usize, j: usize, a: T, b: T) -> Result<(), Error> {
        // The prediction's state buffer holds the new row until it is checked.
        let n = self.state_dim();
        uncertainty::shear(&mut self.p, &mut self.work.x, n, i, j, a, b)
    }

    /// Replaces `Q` (finite, symmetric, positive semidefinite), with the checks of [`new`](Self::new).
    ///
    /// ```
    /// use ekf::dynamic::DynEkf;
    /// let (p, r) = (faer::Mat::<f64>::identity(2, 2), faer::Mat::<f64>::identity(1, 1));
    /// let mut f = DynEkf::new(faer::Col::zeros(2), p, faer::Mat::zeros(2, 2), r)?;
    /// let q = faer::Mat::<f64>::from_fn(2, 2, |i, j| if i == j { 1e-3 } else { 0.0 });
    /// f.set_process_noise(q.as_ref())?;
    /// assert_eq!(f.process_noise(), q.as_ref());
    /// assert!(f.set_process_noise(faer::Mat::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 3.0 }).as_ref()).is_err());
    /// assert!(f.set_process_noise(faer::Mat::zeros(3, 3).as_ref()).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// As [`new`](Self::new) ([`Error::DimensionMismatch`] for a matrix that is not
    /// [`state_dim`](Self::state_dim) square); on error nothing changes.
    pub fn set_process_noise(&mut self, q: MatRef<'_, T>) -> Result<(), Error> {
        self.q = checked_covariance(q, self.state_dim(), Quantity::ProcessNoise, true)?;
        Ok(())
    }

    /// Replaces `R` (finite, symmetric, positive definite), with the checks of [`new`](Self::new).
    ///
    /// ```
    /// use ekf::dynamic::DynEkf;
    /// let (p, r) = (faer::Mat::<f64>::identity(2, 2), faer::Mat::<f64>::identity(1, 1));
    /// let mut f = DynEkf::new(faer::Col::zeros(2), p, faer::Mat::zeros(2, 2), r)?;
    /// let r = faer::Mat::<f64>::from_fn(1, 1, |_, _| 0.01);
    /// f.set_measurement_noise(r.as_ref())?;
    /// assert_eq!(f.measurement_noise(), r.as_ref());
    /// assert!(f.set_measurement_noise(faer::Mat::zeros(1, 1).as_ref()).is_err());
    /// assert!(f.set_measurement_noise(faer::Mat::identity(2, 2).as_ref()).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// As [`new`](Self::new) ([`Error::DimensionMismatch`] for a matrix that is not
    /// [`measurement_dim`](Self::measurement_dim) square); on error nothing changes.
    pub fn set_measurement_noise(&mut self, r: MatRef<'_, T>) -> Result<(), Error> {
        self.r = checked_covariance(r, self.measurement_dim(), Quantity::MeasurementNoise, false)?;
        Ok(())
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
