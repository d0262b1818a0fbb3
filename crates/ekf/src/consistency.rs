//! Filter consistency: chi-square quantiles without a statistics crate, and a windowed NIS monitor.
//!
//! A consistent filter's normalised innovation squared (NIS) is chi-square distributed with `M` degrees of
//! freedom, so the mean of `W` successive values times `W` is chi-square with `W·M`. A window whose mean
//! leaves the two-sided interval says the filter's covariance no longer describes its errors: too large
//! a mean means it is overconfident (diverging, or `Q`/`R` too small), too small a mean that it is
//! pessimistic (`Q`/`R` too large).
//!
//! Quantiles use the Wilson–Hilferty cube-root normal approximation with Acklam's rational normal
//! quantile. Against tables, the 97.5 % point is within 0.1 % from 5 degrees of freedom up; the 2.5 %
//! point is within 1 % from 10 and 0.2 % from 20 degrees of freedom (4 % low at 5, useless below), so
//! give a monitor a window with `W·M ≥ 20`.

use nalgebra::RealField;

use crate::error::{Error, Quantity};
use crate::linalg::c;

/// Evaluates a polynomial with coefficients from the highest degree down.
fn horner<T: RealField + Copy>(coeffs: &[f64], x: T) -> T {
    coeffs.iter().fold(T::zero(), |acc, &k| acc * x + c::<T>(k))
}

/// The standard normal quantile `Φ⁻¹(p)` for `0 < p < 1` (Acklam's algorithm, relative error below
/// 1.2e-9 in `f64`). Returns NaN outside `(0, 1)`.
///
/// ```
/// assert!((ekf::normal_quantile(0.975_f64) - 1.959964).abs() < 1e-6);
/// ```
// The coefficients are Acklam's published values, kept digit for digit.
#[allow(clippy::excessive_precision)]
pub fn normal_quantile<T: RealField + Copy>(p: T) -> T {
    const A: [f64; 6] = [
        -3.969683028665376e+01,
        2.209460984245205e+02,
        -2.759285104469687e+02,
        1.383577518672690e+02,
        -3.066479806614716e+01,
        2.506628277459239e+00,
    ];
    const B: [f64; 6] = [
        -5.447609879822406e+01,
        1.615858368580409e+02,
        -1.556989798598866e+02,
        6.680131188771972e+01,
        -1.328068155288572e+01,
        1.0,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-03,
        -3.223964580411365e-01,
        -2.400758277161838e+00,
        -2.549732539343734e+00,
        4.374664141464968e+00,
        2.938163982698783e+00,
    ];
    const D: [f64; 5] =
        [7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00, 1.0];
    let p_low = c::<T>(0.02425);
    if !(p > T::zero() && p < T::one()) {
        return c(f64::NAN);
    }
    let tail = |p: T| {
        let q = (c::<T>(-2.0) * p.ln()).sqrt();
        horner(&C, q) / horner(&D, q)
    };
    if p < p_low {
        tail(p)
    } else if p > T::one() - p_low {
        -tail(T::one() - p)
    } else {
        let q = p - c(0.5);
        let r = q * q;
        horner(&A, r) * q / horner(&B, r)
    }
}

/// The chi-square quantile with `dof` degrees of freedom at probability `p` (Wilson–Hilferty:
/// `k (1 − 2/(9k) + z_p √(2/(9k)))³`, clamped at 0). Returns NaN for `p` outside `(0, 1)` or `dof ≤ 0`.
///
/// ```
/// // Tabulated: χ²₀.₉₇₅(20) = 34.170.
/// assert!((ekf::chi_square_quantile(0.975_f64, 20.0) - 34.170).abs() < 0.05);
/// ```
pub fn chi_square_quantile<T: RealField + Copy>(p: T, dof: T) -> T {
    if !crate::linalg::is_positive(dof) {
        return c(f64::NAN);
    }
    let a = c::<T>(2.0) / (c::<T>(9.0) * dof);
    let t = (T::one() - a + normal_quantile(p) * a.sqrt()).max(T::zero());
    dof * t * t * t
}

/// Verdict of a [`NisMonitor`] after a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NisStatus {
    /// Fewer than `W` samples seen yet.
    Filling,
    /// The windowed mean NIS lies inside its interval.
    Consistent,
    /// The mean is above the interval: innovations are larger than the filter predicts. The filter is
    /// overconfident, diverging or its noise model too small.
    TooLarge,
    /// The mean is below the interval: the filter is pessimistic, its noise model too large.
    TooSmall,
}

/// Windowed mean of the last `W` NIS values, tested against two-sided chi-square bounds.
///
/// ```
/// use ekf::{NisMonitor, NisStatus};
/// // Two measured quantities, 95 % interval over 25 samples.
/// let mut monitor = NisMonitor::<f64, 25>::new(2, 0.95)?;
/// let (lo, hi) = monitor.bounds();
/// assert!(lo < 2.0 && 2.0 < hi);
/// for _ in 0..25 { monitor.push(2.0); }
/// assert_eq!(monitor.status(), NisStatus::Consistent);
/// for _ in 0..25 { monitor.push(40.0); } // innovations far larger than S predicts
/// assert_eq!(monitor.status(), NisStatus::TooLarge);
/// # Ok::<(), ekf::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NisMonitor<T: RealField + Copy, const W: usize> {
    window: [T; W],
    next: usize,
    seen: usize,
    lower: T,
    upper: T,
}

impl<T: RealField + Copy, const W: usize> NisMonitor<T, W> {
    /// A monitor for NIS values with `measurement_dim` degrees of freedom and a two-sided interval of
    /// probability `confidence` (e.g. 0.95).
    ///
    /// # Errors
    /// [`Error::OutOfRange`] for `W = 0`, `measurement_dim = 0` or `confidence` outside `(0, 1)`.
    pub fn new(measurement_dim: usize, confidence: T) -> Result<Self, Error> {
        let what = Quantity::ConsistencyParameter;
        if W == 0 || measurement_dim == 0 {
            return Err(Error::OutOfRange { what, value: (W * measurement_dim) as f64 });
        }
        if !(confidence > T::zero() && confidence < T::one()) {
            return Err(Error::OutOfRange { what, value: crate::linalg::report(confidence) });
        }
        let tail = (T::one() - confidence) * c(0.5);
        let dof = c::<T>((W * measurement_dim) as f64);
        let w = c::<T>(W as f64);
        Ok(Self {
            window: [T::zero(); W],
            next: 0,
            seen: 0,
            lower: chi_square_quantile(tail, dof) / w,
            upper: chi_square_quantile(T::one() - tail, dof) / w,
        })
    }

    /// The interval `(lower, upper)` the windowed mean NIS must lie in.
    pub fn bounds(&self) -> (T, T) {
        (self.lower, self.upper)
    }

    /// Adds one NIS value (e.g. [`Innovation::nis`](crate::Innovation::nis)) and returns the verdict.
    /// A non-finite value counts as infinitely large.
    pub fn push(&mut self, nis: T) -> NisStatus {
        self.window[self.next] = if nis.is_finite() { nis } else { T::max_value().unwrap_or(nis) };
        self.next = (self.next + 1) % W;
        self.seen = self.seen.saturating_add(1);
        self.status()
    }

    /// Forgets all samples.
    pub fn clear(&mut self) {
        self.next = 0;
        self.seen = 0;
    }

    /// The mean NIS over the window, once it is full.
    pub fn mean(&self) -> Option<T> {
        // Summing the window afresh, rather than keeping a running sum, avoids drift over long runs.
        (self.seen >= W).then(|| self.window.iter().fold(T::zero(), |s, &v| s + v) / c::<T>(W as f64))
    }

    /// The verdict for the current window.
    pub fn status(&self) -> NisStatus {
        match self.mean() {
            None => NisStatus::Filling,
            Some(m) if m > self.upper => NisStatus::TooLarge,
            Some(m) if m < self.lower => NisStatus::TooSmall,
            Some(_) => NisStatus::Consistent,
        }
    }
}
