//! Fixed-step Runge–Kutta integration, generic over the state size.
//!
//! Models here are smooth between switching instants, so a classical fourth-order step with a fixed
//! size chosen from the fastest dynamics (the electrical angle advance `ω h`) is both accurate and
//! cheap; the simulator aligns steps with every inverter edge so no discontinuity falls inside a step.

use crate::Real;

/// One classical RK4 step of `dx/dt = f(t, x)` from `(t, x)` with step `h`.
///
/// ```
/// use pmsm_model::integrate::rk4_step;
/// // dx/dt = -x, one step of 0.1 from x = 1: RK4 matches e^-0.1 to 1e-7.
/// let x = rk4_step(&mut |_t, x: &[f64; 1]| [-x[0]], 0.0, &[1.0], 0.1);
/// assert!((x[0] - (-0.1_f64).exp()).abs() < 1e-7);
/// ```
#[inline]
pub fn rk4_step<T: Real, const N: usize>(
    f: &mut impl FnMut(T, &[T; N]) -> [T; N],
    t: T,
    x: &[T; N],
    h: T,
) -> [T; N] {
    let half = T::of(0.5) * h;
    let axpy = |x: &[T; N], k: &[T; N], a: T| core::array::from_fn(|j| x[j] + a * k[j]);
    let k1 = f(t, x);
    let k2 = f(t + half, &axpy(x, &k1, half));
    let k3 = f(t + half, &axpy(x, &k2, half));
    let k4 = f(t + h, &axpy(x, &k3, h));
    let sixth = h * T::of(1.0 / 6.0);
    core::array::from_fn(|j| x[j] + sixth * (k1[j] + T::of(2.0) * (k2[j] + k3[j]) + k4[j]))
}

/// Integrates over `[t, t + dt]` in `ceil(dt / max_step)` equal RK4 steps and returns the final state.
#[inline]
pub fn rk4<T: Real, const N: usize>(
    f: &mut impl FnMut(T, &[T; N]) -> [T; N],
    t: T,
    x: &[T; N],
    dt: T,
    max_step: T,
) -> [T; N] {
    let n = substeps(dt, max_step);
    let h = dt / T::of(n as f64);
    let mut x = *x;
    for k in 0..n {
        x = rk4_step(f, t + h * T::of(k as f64), &x, h);
    }
    x
}

/// Number of equal steps of at most `max_step` covering `dt` (at least one).
#[inline]
pub fn substeps<T: Real>(dt: T, max_step: T) -> usize {
    let n = (dt / max_step).ceil();
    if n >= T::one() { n.to_usize().unwrap_or(1) } else { 1 }
}
