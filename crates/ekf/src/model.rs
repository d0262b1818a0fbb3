//! The model traits the filter is written against, the finite-difference Jacobians that serve as their
//! default, and a checker that compares an analytic Jacobian with them.
//!
//! A model is any type that can map a state forward ([`ProcessModel`]) or predict a measurement from a
//! state ([`MeasurementModel`]). The two traits are separate so that one process model can be combined
//! with several sensors arriving at different rates, and their method names differ so that one type can
//! implement both without ambiguity.

use nalgebra::{RealField, SMatrix, SVector};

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

/// Compares a process model's [`process_jacobian`](ProcessModel::process_jacobian) with
/// [`numerical_process_jacobian`] at one point. Expect `max_rel_error` near `1e-9` in `f64` for a
/// correct analytic Jacobian and of order 1 for a wrong entry; see [`ProcessModel`] for an example.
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
    compare(&model.process_jacobian(x, u, dt), &numerical_process_jacobian(model, x, u, dt))
}

/// Compares a measurement model's [`measurement_jacobian`](MeasurementModel::measurement_jacobian) with
/// [`numerical_measurement_jacobian`] at one point.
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
    compare(&model.measurement_jacobian(x), &numerical_measurement_jacobian(model, x))
}
