//! The model traits the filter is written against, the finite-difference Jacobians that serve as their
//! default, and a checker that compares an analytic Jacobian with them.
//!
//! A model is any type that can map a state forward ([`ProcessModel`]) or predict a measurement from a
//! state ([`MeasurementModel`]). The two traits are separate so that one process model can be combined
//! with several sensors arriving at different rates, and their method names differ so that one type can
//! implement both without ambiguity.
//!
//! A model may also declare the structure of its Jacobian ([`Pattern`]): entries that are always zero or
//! always one. The filter then skips the products with them, and a measurement whose Jacobian is wholly
//! declared (a selection of states, `H = [I 0]`) is never asked for it. The checkers compare the
//! Jacobian *as the filter uses it* with finite differences, so a declaration that lies fails them.

use nalgebra::{RealField, SMatrix, SVector};

/// What a model declares about one entry of its Jacobian, for every state, input and time step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Entry {
    /// Always exactly zero: the filter never reads it and skips every product with it.
    Zero,
    /// Always exactly one: the filter never reads it and adds where it would multiply.
    One,
    /// Any value: read from the Jacobian the model returns.
    Any,
}

/// The declared structure of an `R × C` Jacobian: which entries are structurally zero or one.
///
/// A model declares it once, as an associated constant ([`ProcessModel::PROCESS_PATTERN`],
/// [`MeasurementModel::MEASUREMENT_PATTERN`]); the filter's kernels are unrolled over it at compile time,
/// so a declared zero costs nothing and a declared one costs an addition. The default,
/// [`DENSE`](Self::DENSE), declares nothing and keeps the general path. A declaration is a promise about
/// the model at *every* point: check it with [`check_process_jacobian`] / [`check_measurement_jacobian`],
/// which see the Jacobian through it (and debug builds of the filter assert it on every step).
///
/// ```
/// use ekf::{Entry::{Any, One, Zero}, Pattern};
/// // ∂f/∂x of a constant-velocity model [position, velocity]: [[1, dt], [0, 1]].
/// const CV: Pattern<2, 2> = Pattern::from_rows([[One, Any], [Zero, One]]);
/// assert_eq!(CV.entry(1, 0), Zero);
/// // Measuring the states 1 and 2 of 4: H = [0 I 0], nothing left to evaluate.
/// const H: Pattern<2, 4> = Pattern::selection(1);
/// assert!(H.is_constant() && H.entry(1, 2) == One);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Pattern<const R: usize, const C: usize> {
    rows: [[Entry; C]; R],
}

impl<const R: usize, const C: usize> Pattern<R, C> {
    /// Nothing declared: every entry is read from the model (the general path).
    pub const DENSE: Self = Self { rows: [[Entry::Any; C]; R] };

    /// The pattern with these rows (row-major, as a matrix is written).
    pub const fn from_rows(rows: [[Entry; C]; R]) -> Self {
        Self { rows }
    }

    /// `[I 0]`-like selection of `R` consecutive states from `first` on: row `i` is the unit row
    /// `e_{first+i}`. Panics (at compile time, in a constant) when the states do not fit.
    pub const fn selection(first: usize) -> Self {
        let mut states = [0; R];
        let mut i = 0;
        while i < R {
            states[i] = first + i;
            i += 1;
        }
        Self::select(states)
    }

    /// Selection of any `R` states: row `i` is the unit row `e_{states[i]}`. Panics (at compile time, in
    /// a constant) on a state index out of range.
    pub const fn select(states: [usize; R]) -> Self {
        let mut rows = [[Entry::Zero; C]; R];
        let mut i = 0;
        while i < R {
            assert!(states[i] < C, "selected state out of range");
            rows[i][states[i]] = Entry::One;
            i += 1;
        }
        Self { rows }
    }

    /// The declaration for entry (`row`, `col`).
    #[inline(always)]
    pub const fn entry(&self, row: usize, col: usize) -> Entry {
        self.rows[row][col]
    }

    /// True when some entry of column `col` is not a structural zero: a product with the matrix reads
    /// that column of the other factor.
    pub const fn reads_column(&self, col: usize) -> bool {
        let mut i = 0;
        while i < R {
            if !matches!(self.rows[i][col], Entry::Zero) {
                return true;
            }
            i += 1;
        }
        false
    }

    /// True when no entry is [`Entry::Any`]: the Jacobian is a constant matrix, fully given by the
    /// declaration, and the filter never evaluates it.
    pub const fn is_constant(&self) -> bool {
        let mut i = 0;
        while i < R {
            let mut j = 0;
            while j < C {
                if matches!(self.rows[i][j], Entry::Any) {
                    return false;
                }
                j += 1;
            }
            i += 1;
        }
        true
    }

    /// The Jacobian as the filter uses it: the declared zeros and ones in place of `jacobian`'s entries.
    pub fn apply<T: RealField + Copy>(&self, jacobian: &SMatrix<T, R, C>) -> SMatrix<T, R, C> {
        SMatrix::from_fn(|i, j| match self.rows[i][j] {
            Entry::Zero => T::zero(),
            Entry::One => T::one(),
            Entry::Any => jacobian[(i, j)],
        })
    }

    /// The first entry (`row`, `col`, column-major order) declared zero or one where `jacobian`
    /// differs from the declaration by more than `tolerance` (absolute) or is not finite; `None` when
    /// it agrees. Entries declared [`Entry::Any`] are not looked at.
    pub fn violation<T: RealField + Copy>(
        &self,
        jacobian: &SMatrix<T, R, C>,
        tolerance: T,
    ) -> Option<(usize, usize)> {
        let declared = self.apply(jacobian);
        (0..C)
            .flat_map(|j| (0..R).map(move |i| (i, j)))
            .filter(|&(i, j)| self.rows[i][j] != Entry::Any)
            .find(|&ij| !((declared[ij] - jacobian[ij]).abs() <= tolerance))
    }
}

/// A discrete-time process model `x_{k+1} = f(x_k, u_k, dt)` with `N` states and `U` inputs.
///
/// Implement [`predict`](Self::predict); override [`process_jacobian`](Self::process_jacobian) with the
/// analytic `∂f/∂x` for speed and accuracy (and check it with [`check_process_jacobian`]), or leave the
/// default central-difference one. The filter asks for both through
/// [`predict_with_jacobian`](Self::predict_with_jacobian), which a model may override to share work.
///
/// ```
/// use ekf::ProcessModel;
/// use nalgebra::{SMatrix, SVector};
///
/// /// A pendulum: state [angle, rate], input [torque], explicit Euler.
/// struct Pendulum;
/// impl ProcessModel<f64, 2, 1> for Pendulum {
///     fn predict(&self, x: &SVector<f64, 2>, u: &SVector<f64, 1>, dt: f64) -> SVector<f64, 2> {
///         SVector::<f64, 2>::new(x[0] + dt * x[1], x[1] + dt * (u[0] - 9.81 * x[0].sin()))
///     }
///     fn process_jacobian(&self, x: &SVector<f64, 2>, _u: &SVector<f64, 1>, dt: f64) -> SMatrix<f64, 2, 2> {
///         SMatrix::<f64, 2, 2>::new(1.0, dt, -dt * 9.81 * x[0].cos(), 1.0)
///     }
/// }
/// let x = SVector::<f64, 2>::new(0.3, -0.1);
/// let u = SVector::<f64, 1>::new(0.2);
/// let check = ekf::check_process_jacobian(&Pendulum, &x, &u, 0.01);
/// assert!(check.max_rel_error < 1e-8);
/// ```
pub trait ProcessModel<T: RealField + Copy, const N: usize, const U: usize> {
    /// The structure of [`process_jacobian`](Self::process_jacobian): its entries that are zero or one
    /// at every point. The filter skips them in `F P Fᵀ` (and never reads them from the returned
    /// Jacobian). Defaults to [`Pattern::DENSE`], the general path.
    ///
    /// ```
    /// use ekf::{Entry::{Any, One, Zero}, Pattern, ProcessModel};
    /// use nalgebra::{SMatrix, SVector};
    ///
    /// /// Constant velocity, Euler: ∂f/∂x = [[1, dt], [0, 1]].
    /// struct Cv;
    /// impl ProcessModel<f64, 2, 0> for Cv {
    ///     const PROCESS_PATTERN: Pattern<2, 2> = Pattern::from_rows([[One, Any], [Zero, One]]);
    ///     fn predict(&self, x: &SVector<f64, 2>, _u: &SVector<f64, 0>, dt: f64) -> SVector<f64, 2> {
    ///         SVector::<f64, 2>::new(x[0] + dt * x[1], x[1])
    ///     }
    ///     fn process_jacobian(&self, _x: &SVector<f64, 2>, _u: &SVector<f64, 0>, dt: f64) -> SMatrix<f64, 2, 2> {
    ///         SMatrix::<f64, 2, 2>::new(1.0, dt, 0.0, 1.0)
    ///     }
    /// }
    /// let check = ekf::check_process_jacobian(&Cv, &SVector::<f64, 2>::new(1.0, 2.0), &SVector::zeros(), 0.1);
    /// assert!(check.max_rel_error < 1e-9);
    /// ```
    const PROCESS_PATTERN: Pattern<N, N> = Pattern::DENSE;

    /// The predicted state `f(x, u, dt)`.
    fn predict(&self, x: &SVector<T, N>, u: &SVector<T, U>, dt: T) -> SVector<T, N>;

    /// The Jacobian `∂f/∂x` at `(x, u, dt)`. Defaults to [`numerical_process_jacobian`].
    fn process_jacobian(&self, x: &SVector<T, N>, u: &SVector<T, U>, dt: T) -> SMatrix<T, N, N> {
        numerical_process_jacobian(self, x, u, dt)
    }

    /// The predicted state and the Jacobian at the same point, `(f(x, u, dt), ∂f/∂x)`: the one call
    /// the filter makes per prediction. The default calls [`predict`](Self::predict) and
    /// [`process_jacobian`](Self::process_jacobian); a model whose Jacobian is computed alongside the
    /// prediction (forward-mode differentiation through an integrator, shared sines) overrides it to do
    /// the work once, without caching anything between calls.
    fn predict_with_jacobian(
        &self,
        x: &SVector<T, N>,
        u: &SVector<T, U>,
        dt: T,
    ) -> (SVector<T, N>, SMatrix<T, N, N>) {
        (self.predict(x, u, dt), self.process_jacobian(x, u, dt))
    }
}

/// A measurement model `z = h(x)` with `N` states and `M` measured quantities.
///
/// Implement [`measure`](Self::measure); override
/// [`measurement_jacobian`](Self::measurement_jacobian) with the analytic `∂h/∂x` or leave the
/// central-difference default.
///
/// ```
/// use ekf::MeasurementModel;
/// use nalgebra::{SMatrix, SVector};
///
/// /// Range to the origin of a planar position [x, y].
/// struct Range;
/// impl MeasurementModel<f64, 2, 1> for Range {
///     fn measure(&self, x: &SVector<f64, 2>) -> SVector<f64, 1> {
///         SVector::<f64, 1>::new(x.norm())
///     }
/// }
/// let h = Range.measurement_jacobian(&SVector::<f64, 2>::new(3.0, 4.0));
/// assert!((h[(0, 0)] - 0.6).abs() < 1e-8 && (h[(0, 1)] - 0.8).abs() < 1e-8);
/// ```
pub trait MeasurementModel<T: RealField + Copy, const N: usize, const M: usize> {
    /// The structure of [`measurement_jacobian`](Self::measurement_jacobian). When it is
    /// [constant](Pattern::is_constant) — a selection of states, `H = [I 0]`, built with
    /// [`Pattern::selection`] — the filter takes `H` from it and never calls `measurement_jacobian`;
    /// `P Hᵀ` and `H P Hᵀ` are then copies of entries of `P`. Defaults to [`Pattern::DENSE`].
    ///
    /// ```
    /// use ekf::{MeasurementModel, Pattern};
    /// use nalgebra::{SVector, Vector2, Vector4};
    ///
    /// /// Measures the first two of four states.
    /// struct Currents;
    /// impl MeasurementModel<f64, 4, 2> for Currents {
    ///     const MEASUREMENT_PATTERN: Pattern<2, 4> = Pattern::selection(0);
    ///     fn measure(&self, x: &Vector4<f64>) -> Vector2<f64> {
    ///         Vector2::new(x[0], x[1])
    ///     }
    /// }
    /// let check = ekf::check_measurement_jacobian(&Currents, &Vector4::new(1.0, 2.0, 3.0, 4.0));
    /// assert!(check.max_rel_error < 1e-12);
    /// ```
    const MEASUREMENT_PATTERN: Pattern<M, N> = Pattern::DENSE;

    /// The predicted measurement `h(x)`.
    fn measure(&self, x: &SVector<T, N>) -> SVector<T, M>;

    /// The Jacobian `∂h/∂x` at `x`. Defaults to [`numerical_measurement_jacobian`].
    fn measurement_jacobian(&self, x: &SVector<T, N>) -> SMatrix<T, M, N> {
        numerical_measurement_jacobian(self, x)
    }
}

/// Central-difference Jacobian of `g` at `x`, column by column.
///
/// The step for state `j` is `ε^{1/3}·max(|x_j|, 1)`, which balances truncation (`O(h²)`) against
/// round-off (`O(ε/h)`) for central differences; it is rounded so that `x_j ± h` is exact.
fn central_difference<T: RealField + Copy, const N: usize, const R: usize>(
    x: &SVector<T, N>,
    mut g: impl FnMut(&SVector<T, N>) -> SVector<T, R>,
) -> SMatrix<T, R, N> {
    let base = T::default_epsilon().cbrt();
    let mut jac = SMatrix::<T, R, N>::zeros();
    for j in 0..N {
        let xj = x[j];
        let h = (xj + base * xj.abs().max(T::one())) - xj;
        let mut xp = *x;
        xp[j] = xj + h;
        let mut xm = *x;
        xm[j] = xj - h;
        let col = (g(&xp) - g(&xm)) / (h + h);
        jac.set_column(j, &col);
    }
    jac
}

/// Central-difference approximation of a process model's Jacobian `∂f/∂x` (relative accuracy about
/// `ε^{2/3}`: 1e-10 in `f64`, 5e-5 in `f32`, for smooth models of moderate curvature).
///
/// ```
/// # use ekf::ProcessModel;
/// # use nalgebra::{SMatrix, SVector};
/// struct Scale;
/// impl ProcessModel<f64, 2, 0> for Scale {
///     fn predict(&self, x: &SVector<f64, 2>, _u: &SVector<f64, 0>, dt: f64) -> SVector<f64, 2> {
///         x * (1.0 + dt)
///     }
/// }
/// let f = ekf::numerical_process_jacobian(&Scale, &SVector::<f64, 2>::new(1.0, 2.0), &SVector::zeros(), 0.5);
/// assert!((f - SMatrix::<f64, 2, 2>::identity() * 1.5).amax() < 1e-9);
/// ```
pub fn numerical_process_jacobian<T, P, const N: usize, const U: usize>(
    model: &P,
    x: &SVector<T, N>,
    u: &SVector<T, U>,
    dt: T,
) -> SMatrix<T, N, N>
where
    T: RealField + Copy,
    P: ProcessModel<T, N, U> + ?Sized,
{
    central_difference(x, |xs| model.predict(xs, u, dt))
}

/// Central-difference approximation of a measurement model's Jacobian `∂h/∂x`.
///
/// ```
/// # use ekf::MeasurementModel;
/// # use nalgebra::SVector;
/// struct Square;
/// impl MeasurementModel<f64, 1, 1> for Square {
///     fn measure(&self, x: &SVector<f64, 1>) -> SVector<f64, 1> { x.component_mul(x) }
/// }
/// let h = ekf::numerical_measurement_jacobian(&Square, &SVector::<f64, 1>::new(3.0));
/// assert!((h[(0, 0)] - 6.0).abs() < 1e-8);
/// ```
pub fn numerical_measurement_jacobian<T, H, const N: usize, const M: usize>(
    model: &H,
    x: &SVector<T, N>,
) -> SMatrix<T, M, N>
where
    T: RealField + Copy,
    H: MeasurementModel<T, N, M> + ?Sized,
{
    central_difference(x, |xs| model.measure(xs))
}

/// The result of comparing an analytic Jacobian with the finite-difference one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JacobianCheck<T> {
    /// Largest absolute difference of an entry.
    pub max_abs_error: T,
    /// `max_abs_error` divided by the largest entry of the numerical Jacobian (norm-wise relative error;
    /// `max_abs_error` itself when that Jacobian is zero).
    pub max_rel_error: T,
    /// Row of the worst entry.
    pub row: usize,
    /// Column of the worst entry.
    pub col: usize,
}

fn compare<T: RealField + Copy, const R: usize, const C: usize>(
    analytic: &SMatrix<T, R, C>,
    numerical: &SMatrix<T, R, C>,
) -> JacobianCheck<T> {
    let (mut worst, mut row, mut col) = (T::zero(), 0, 0);
    for j in 0..C {
        for i in 0..R {
            let d = (analytic[(i, j)] - numerical[(i, j)]).abs();
            // NaN in either Jacobian must show up as a failure, not be skipped by `>`.
            if !d.is_finite() {
                return JacobianCheck { max_abs_error: d, max_rel_error: d, row: i, col: j };
            }
            if d > worst {
                (worst, row, col) = (d, i, j);
            }
        }
    }
    let scale = numerical.amax();
    let rel = if scale > T::zero() { worst / scale } else { worst };
    JacobianCheck { max_abs_error: worst, max_rel_error: rel, row, col }
}

/// Compares a process model's Jacobian as the filter uses it —
/// [`process_jacobian`](ProcessModel::process_jacobian) with the declared
/// [`PROCESS_PATTERN`](ProcessModel::PROCESS_PATTERN) applied — with [`numerical_process_jacobian`] at
/// one point. Expect `max_rel_error` near `1e-9` in `f64` for a correct analytic Jacobian and a true
/// declaration, and of order 1 for a wrong entry or a wrongly declared zero or one; see [`ProcessModel`]
/// for an example.
pub fn check_process_jacobian<T, P, const N: usize, const U: usize>(
    model: &P,
    x: &SVector<T, N>,
    u: &SVector<T, U>,
    dt: T,
) -> JacobianCheck<T>
where
    T: RealField + Copy,
    P: ProcessModel<T, N, U> + ?Sized,
{
    compare(
        &P::PROCESS_PATTERN.apply(&model.process_jacobian(x, u, dt)),
        &numerical_process_jacobian(model, x, u, dt),
    )
}

/// Compares a measurement model's Jacobian as the filter uses it —
/// [`measurement_jacobian`](MeasurementModel::measurement_jacobian) with the declared
/// [`MEASUREMENT_PATTERN`](MeasurementModel::MEASUREMENT_PATTERN) applied (the declaration alone, when
/// it is constant) — with [`numerical_measurement_jacobian`] at one point.
///
/// ```
/// # use ekf::MeasurementModel;
/// # use nalgebra::{SMatrix, SVector};
/// struct Wrong;
/// impl MeasurementModel<f64, 1, 1> for Wrong {
///     fn measure(&self, x: &SVector<f64, 1>) -> SVector<f64, 1> { x * 2.0 }
///     fn measurement_jacobian(&self, _x: &SVector<f64, 1>) -> SMatrix<f64, 1, 1> {
///         SMatrix::<f64, 1, 1>::new(3.0) // should be 2
///     }
/// }
/// let check = ekf::check_measurement_jacobian(&Wrong, &SVector::<f64, 1>::new(1.0));
/// assert!((check.max_rel_error - 0.5).abs() < 1e-6);
/// ```
pub fn check_measurement_jacobian<T, H, const N: usize, const M: usize>(
    model: &H,
    x: &SVector<T, N>,
) -> JacobianCheck<T>
where
    T: RealField + Copy,
    H: MeasurementModel<T, N, M> + ?Sized,
{
    compare(
        &H::MEASUREMENT_PATTERN.apply(&model.measurement_jacobian(x)),
        &numerical_measurement_jacobian(model, x),
    )
}
