//! Least squares and sample statistics for the commissioning fits, without allocation.

use nalgebra::{SMatrix, SVector};
use num_traits::Float;

use crate::model::Scalar;

/// A running mean and variance (Welford's update).
///
/// ```
/// use sensorless_drive::commission::lsq::Mean;
/// let mut m = Mean::<f64>::new();
/// for x in [1.0, 2.0, 3.0, 4.0] {
///     m.push(x);
/// }
/// assert_eq!(m.mean(), 2.5);
/// assert!((m.std_error() - (5.0f64 / 3.0 / 4.0).sqrt()).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mean<T> {
    n: usize,
    mean: T,
    m2: T,
}

impl<T: Scalar> Default for Mean<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Scalar> Mean<T> {
    /// No samples yet.
    pub fn new() -> Self {
        Self { n: 0, mean: T::zero(), m2: T::zero() }
    }

    /// Adds a sample.
    pub fn push(&mut self, x: T) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / T::of(self.n as f64);
        self.m2 += d * (x - self.mean);
    }

    /// Samples so far.
    pub fn count(&self) -> usize {
        self.n
    }

    /// The mean (zero before the first sample).
    pub fn mean(&self) -> T {
        self.mean
    }

    /// The sample standard deviation (zero below two samples).
    pub fn std(&self) -> T {
        if self.n < 2 { T::zero() } else { Float::sqrt(self.m2 / T::of((self.n - 1) as f64)) }
    }

    /// The standard error of the mean, `std/√n`, for independent samples.
    pub fn std_error(&self) -> T {
        if self.n < 2 { T::zero() } else { self.std() / Float::sqrt(T::of(self.n as f64)) }
    }
}

/// The normal equations of a linear least-squares fit `y ≈ a·β` with `N` coefficients, accumulated one
/// row at a time.
///
/// ```
/// use sensorless_drive::commission::lsq::Normal;
/// // y = 2 x + 1, exactly.
/// let mut n = Normal::<f64, 2>::new();
/// for x in [0.0, 1.0, 2.0, 3.0] {
///     n.push([x, 1.0], 2.0 * x + 1.0, 1.0);
/// }
/// let fit = n.solve().unwrap();
/// assert!((fit.beta[0] - 2.0).abs() < 1e-12 && (fit.beta[1] - 1.0).abs() < 1e-12);
/// assert!(fit.sigma[0] < 1e-6);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normal<T: Scalar, const N: usize> {
    ata: SMatrix<T, N, N>,
    aty: SVector<T, N>,
    yty: T,
    rows: usize,
}

/// A solved fit: the coefficients and their standard deviations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit<T, const N: usize> {
    /// The coefficients.
    pub beta: [T; N],
    /// Their standard deviations: from the residual scatter ([`Normal::solve`]), or from the rows'
    /// weights taken as inverse variances ([`Normal::solve_weighted`]).
    pub sigma: [T; N],
}

impl<T: Scalar, const N: usize> Default for Normal<T, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Scalar, const N: usize> Normal<T, N> {
    /// No rows yet.
    pub fn new() -> Self {
        Self { ata: SMatrix::zeros(), aty: SVector::zeros(), yty: T::zero(), rows: 0 }
    }

    /// Adds the row `a` with observation `y` and weight `w` (≥ 0).
    pub fn push(&mut self, a: [T; N], y: T, w: T) {
        let a = SVector::<T, N>::from(a);
        self.ata += a * a.transpose() * w;
        self.aty += a * (y * w);
        self.yty += y * y * w;
        self.rows += 1;
    }

    /// Rows so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    fn beta(&self) -> Option<(SVector<T, N>, SMatrix<T, N, N>)> {
        let inv = self.ata.try_inverse()?;
        let beta = inv * self.aty;
        beta.iter().all(|b| Float::is_finite(*b)).then_some((beta, inv))
    }

    /// The fit with the standard deviations from the residual scatter, `σ̂² (AᵀA)⁻¹` with
    /// `σ̂² = RSS / (rows − N)`; `None` when the rows do not determine the coefficients or there are no
    /// more rows than coefficients.
    pub fn solve(&self) -> Option<Fit<T, N>> {
        if self.rows <= N {
            return None;
        }
        let (beta, inv) = self.beta()?;
        let rss = Float::max(self.yty - beta.dot(&self.aty), T::zero());
        let s2 = rss / T::of((self.rows - N) as f64);
        Some(Fit {
            beta: beta.into(),
            sigma: core::array::from_fn(|k| Float::sqrt(Float::max(inv[(k, k)] * s2, T::zero()))),
        })
    }

    /// The fit with the weights taken as inverse variances of the observations, `(AᵀWA)⁻¹`.
    pub fn solve_weighted(&self) -> Option<Fit<T, N>> {
        let (beta, inv) = self.beta()?;
        Some(Fit {
            beta: beta.into(),
            sigma: core::array::from_fn(|k| Float::sqrt(Float::max(inv[(k, k)], T::zero()))),
        })
    }
}
