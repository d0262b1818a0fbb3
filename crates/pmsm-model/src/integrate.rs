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
    let k1 = f(t, x);
    rk4_step_from(&k1, f, t, x, h)
}

/// The right-hand side `f(t, x)` of `dx/dt = f(t, x)`, for [`rk4_step_from`]; every closure of the
/// right shape is one.
///
/// A type of its own can mark its method `#[inline(always)]`: the compiler leaves a large closure
/// that is called from three stages out of line, and the stages' values then pass through memory.
pub trait Rate<T, const N: usize> {
    /// `dx/dt` at `(t, x)`.
    fn rate(&mut self, t: T, x: &[T; N]) -> [T; N];
}

impl<T, const N: usize, F: FnMut(T, &[T; N]) -> [T; N]> Rate<T, N> for F {
    #[inline(always)]
    fn rate(&mut self, t: T, x: &[T; N]) -> [T; N] {
        self(t, x)
    }
}

/// [`rk4_step`] given the derivative `k1 = f(t, x)` at the start: a caller that already holds it (the
/// end of its previous step is this step's start) saves one evaluation.
///
/// ```
/// use pmsm_model::integrate::{rk4_step, rk4_step_from};
/// let mut f = |_t, x: &[f64; 1]| [-x[0]];
/// assert_eq!(rk4_step_from(&[-1.0], &mut f, 0.0, &[1.0], 0.1), rk4_step(&mut f, 0.0, &[1.0], 0.1));
/// ```
#[inline]
pub fn rk4_step_from<T: Real, const N: usize>(
    k1: &[T; N],
    f: &mut impl Rate<T, N>,
    t: T,
    x: &[T; N],
    h: T,
) -> [T; N] {
    let half = T::of(0.5) * h;
    let axpy = |x: &[T; N], k: &[T; N], a: T| core::array::from_fn(|j| x[j] + a * k[j]);
    let k2 = f.rate(t + half, &axpy(x, k1, half));
    let k3 = f.rate(t + half, &axpy(x, &k2, half));
    let k4 = f.rate(t + h, &axpy(x, &k3, h));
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
    // Most intervals of a switching inverter are shorter than a sub-step: those skip the division.
    if dt <= max_step {
        return 1;
    }
    let q = dt / max_step;
    if !(q > T::one()) {
        return 1;
    }
    // The ceiling by truncation: `ceil` is a library call on x86-64 without SSE4.1, and the simulator
    // asks for every interval of constant voltage.
    match q.to_usize() {
        Some(n) if T::of(n as f64) < q => n + 1,
        Some(n) => n,
        None => 1,
    }
}
