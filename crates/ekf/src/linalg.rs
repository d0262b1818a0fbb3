//! The small dense kernels the fixed-size filter needs and nalgebra does not give in the form wanted:
//! checks that name the offending entry, and an LDLᵀ factorisation that reports the failing pivot.
//!
//! Everything works on stack-allocated `SMatrix`, so it runs without an allocator.

use nalgebra::{RealField, SMatrix, SVector};

use crate::error::{Error, Quantity};

/// Converts a scalar to `f64` for error reports.
pub(crate) fn report<T: RealField + Copy>(v: T) -> f64 {
    v.to_subset().unwrap_or(f64::NAN)
}

/// `T::from(f64)`, for constants.
pub(crate) fn c<T: RealField + Copy>(v: f64) -> T {
    nalgebra::convert(v)
}

/// `v > 0`, false for NaN: the form every definiteness test here needs.
#[inline]
pub(crate) fn is_positive<T: RealField + Copy>(v: T) -> bool {
    v > T::zero()
}

/// Fails on the first entry of `values` that is NaN or infinite, naming its position.
#[inline]
pub(crate) fn check_finite_values<T: RealField + Copy>(
    values: impl IntoIterator<Item = T>,
    what: Quantity,
) -> Result<(), Error> {
    match values.into_iter().enumerate().find(|(_, v)| !v.is_finite()) {
        None => Ok(()),
        Some((index, v)) => Err(Error::NonFinite { what, index, value: report(v) }),
    }
}

/// Fails on the first entry (column-major) that is NaN or infinite.
#[inline]
pub(crate) fn check_finite<T: RealField + Copy, const R: usize, const C: usize>(
    m: &SMatrix<T, R, C>,
    what: Quantity,
) -> Result<(), Error> {
    // `v·0` is 0 for finite `v` and NaN otherwise: one branch-free pass on the fast path.
    let probe = m.iter().fold(T::zero(), |acc, &v| acc + v * T::zero());
    if probe == T::zero() { Ok(()) } else { check_finite_values(m.iter().copied(), what) }
}

/// Fails on a scalar that is NaN or infinite.
#[inline]
pub(crate) fn check_finite_scalar<T: RealField + Copy>(v: T, what: Quantity) -> Result<(), Error> {
    check_finite_values([v], what)
}

/// Fails if `A[i, j]` and `A[j, i]` of the `n × n` matrix read through `get` differ by more than `√ε`
/// relative to the larger of the two.
///
/// `√ε` accepts matrices assembled by products such as `G Q Gᵀ`, whose round-off is a few ε, while it
/// rejects a mistyped entry.
pub(crate) fn check_symmetric_by<T: RealField + Copy>(
    n: usize,
    get: impl Fn(usize, usize) -> T,
    what: Quantity,
) -> Result<(), Error> {
    let tol = T::default_epsilon().sqrt();
    for j in 0..n {
        for i in (j + 1)..n {
            let (a, b) = (get(i, j), get(j, i));
            let d = (a - b).abs();
            if d > tol * a.abs().max(b.abs()) {
                return Err(Error::NotSymmetric { what, row: i, col: j, difference: report(d) });
            }
        }
    }
    Ok(())
}

/// The diagonal shift that makes a positive *semi*definite `n × n` matrix with largest entry `scale`
/// pass a Cholesky test: a few ε of `scale` turns exact zero eigenvalues positive and leaves a genuinely
/// negative eigenvalue negative.
pub(crate) fn semidefinite_ridge<T: RealField + Copy>(scale: T, n: usize) -> T {
    scale * T::default_epsilon() * c::<T>(8.0 * n as f64)
}

/// Square-root-free Cholesky factorisation `A = L D Lᵀ` (`L` unit lower triangular, `D` diagonal), kept
/// with `D⁻¹` so that the solves only multiply. Avoiding square roots and divisions matters at the small
/// sizes of a measurement update, where their latency dominates.
pub(crate) struct Ldl<T: RealField + Copy, const N: usize> {
    l: SMatrix<T, N, N>,
    inv_d: SVector<T, N>,
}

/// Factors `A` (only its lower triangle is read). `A` is positive definite exactly when every pivot
/// `d_j` is positive; on failure returns the first pivot that is not (or is not finite).
#[inline]
pub(crate) fn ldl<T: RealField + Copy, const N: usize>(a: &SMatrix<T, N, N>) -> Result<Ldl<T, N>, T> {
    let mut l = SMatrix::<T, N, N>::identity();
    let mut d = SVector::<T, N>::zeros();
    let mut inv_d = SVector::<T, N>::zeros();
    for j in 0..N {
        let mut dj = a[(j, j)];
        for k in 0..j {
            dj -= l[(j, k)] * l[(j, k)] * d[k];
        }
        if !is_positive(dj) || !dj.is_finite() {
            return Err(dj);
        }
        d[j] = dj;
        let inv = T::one() / dj;
        inv_d[j] = inv;
        for i in (j + 1)..N {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)] * d[k];
            }
            l[(i, j)] = s * inv;
        }
    }
    Ok(Ldl { l, inv_d })
}

impl<T: RealField + Copy, const N: usize> Ldl<T, N> {
    /// Solves `L w = b` in place (unit diagonal), for every column of `b`.
    #[inline]
    fn forward<const C: usize>(&self, b: &mut SMatrix<T, N, C>) {
        for col in 0..C {
            for i in 1..N {
                let mut s = b[(i, col)];
                for k in 0..i {
                    s -= self.l[(i, k)] * b[(k, col)];
                }
                b[(i, col)] = s;
            }
        }
    }

    /// Solves `A w = b` in place, for every column of `b`.
    #[inline]
    pub(crate) fn solve<const C: usize>(&self, b: &mut SMatrix<T, N, C>) {
        self.forward(b);
        for col in 0..C {
            for i in 0..N {
                b[(i, col)] *= self.inv_d[i];
            }
            for i in (0..N).rev() {
                let mut s = b[(i, col)];
                for k in (i + 1)..N {
                    s -= self.l[(k, i)] * b[(k, col)];
                }
                b[(i, col)] = s;
            }
        }
    }

    /// `yᵀ A⁻¹ y = Σ w_i² / d_i` with `L w = y`.
    #[inline]
    pub(crate) fn mahalanobis_squared(&self, y: &SVector<T, N>) -> T {
        let mut w = *y;
        self.forward(&mut w);
        (0..N).fold(T::zero(), |acc, i| acc + w[i] * w[i] * self.inv_d[i])
    }
}

/// Replaces `A` by `(A + Aᵀ) / 2`, which removes the asymmetry round-off leaves after products.
#[inline]
pub(crate) fn symmetrise<T: RealField + Copy, const N: usize>(a: &mut SMatrix<T, N, N>) {
    *a = (*a + a.transpose()) * c::<T>(0.5);
}

/// Checks a user-supplied covariance: finite, symmetric and positive definite (or, with
/// `semidefinite`, positive semidefinite up to round-off).
pub(crate) fn check_covariance<T: RealField + Copy, const N: usize>(
    m: &SMatrix<T, N, N>,
    what: Quantity,
    semidefinite: bool,
) -> Result<(), Error> {
    check_finite(m, what)?;
    check_symmetric_by(N, |i, j| m[(i, j)], what)?;
    let mut a = *m;
    symmetrise(&mut a);
    if semidefinite {
        let scale = a.amax();
        if scale == T::zero() {
            return Ok(());
        }
        let ridge = semidefinite_ridge(scale, N);
        for i in 0..N {
            a[(i, i)] += ridge;
        }
    }
    ldl(&a).map(|_| ()).map_err(|pivot| Error::NotPositiveDefinite { what, value: report(pivot) })
}
