//! The small dense kernels the fixed-size filter needs and nalgebra does not give in the form wanted:
//! checks that name the offending entry, an LDLᵀ factorisation that reports the failing pivot, and the
//! products of a step written so that, at the sizes of a filter, the compiler inlines and vectorises them
//! (symmetric results computed on one triangle and mirrored).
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

/// True when every entry is finite.
///
/// An `&` of per-entry tests, not a short-circuiting search and not a sum: the tests are independent, so
/// for fixed sizes the compiler evaluates them as a few vector compares, off the step's critical path.
#[inline]
pub(crate) fn all_finite<T: RealField + Copy, const R: usize, const C: usize>(m: &SMatrix<T, R, C>) -> bool {
    m.iter().fold(true, |ok, v| ok & v.is_finite())
}

/// Fails on the first entry (column-major) that is NaN or infinite.
#[inline]
pub(crate) fn check_finite<T: RealField + Copy, const R: usize, const C: usize>(
    m: &SMatrix<T, R, C>,
    what: Quantity,
) -> Result<(), Error> {
    if all_finite(m) { Ok(()) } else { check_finite_values(m.iter().copied(), what) }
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
    if N == 2 {
        return ldl2(a);
    }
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

/// The `2 × 2` case in closed form, chosen by the caller's constant `N`: the generic loop divides by
/// `d₀` and then by `d₁ = a₁₁ − a₁₀²/a₀₀`, two divisions in one dependency chain; here `1/a₀₀` and
/// `1/det` are independent, and `d₁ = det/a₀₀` has the sign of `det`. Only called with `N == 2`.
#[inline]
fn ldl2<T: RealField + Copy, const N: usize>(a: &SMatrix<T, N, N>) -> Result<Ldl<T, N>, T> {
    let (a00, a10, a11) = (a[(0, 0)], a[(1, 0)], a[(1, 1)]);
    let det = a00 * a11 - a10 * a10;
    let (inv0, inv_det) = (T::one() / a00, T::one() / det);
    if !is_positive(a00) || !a00.is_finite() {
        return Err(a00);
    }
    let d1 = det * inv0;
    if !is_positive(d1) || !d1.is_finite() {
        return Err(d1);
    }
    let mut l = SMatrix::<T, N, N>::identity();
    l[(1, 0)] = a10 * inv0;
    let mut inv_d = SVector::<T, N>::zeros();
    inv_d[0] = inv0;
    inv_d[1] = a00 * inv_det;
    Ok(Ldl { l, inv_d })
}

impl<T: RealField + Copy, const N: usize> Ldl<T, N> {
    /// `B A⁻¹` for `B` with `N` columns, column by column so that each operation is on a whole
    /// column of `B` (contiguous, so vectorised): `W Lᵀ = B` forward, `V = W D⁻¹`, `X L = V` backward.
    #[inline]
    pub(crate) fn solve_right<const R: usize>(&self, b: &SMatrix<T, R, N>) -> SMatrix<T, R, N> {
        let mut x = *b;
        for j in 1..N {
            for k in 0..j {
                let ljk = self.l[(j, k)];
                for i in 0..R {
                    x[(i, j)] = x[(i, j)] - x[(i, k)] * ljk;
                }
            }
        }
        for j in 0..N {
            let inv = self.inv_d[j];
            for i in 0..R {
                x[(i, j)] *= inv;
            }
        }
        for j in (0..N).rev() {
            for k in (j + 1)..N {
                let lkj = self.l[(k, j)];
                for i in 0..R {
                    x[(i, j)] = x[(i, j)] - x[(i, k)] * lkj;
                }
            }
        }
        x
    }

    /// `yᵀ A⁻¹ y = Σ w_i² / d_i` with `L w = y`.
    #[inline]
    pub(crate) fn mahalanobis_squared(&self, y: &SVector<T, N>) -> T {
        let mut w = *y;
        for i in 1..N {
            for k in 0..i {
                w[i] = w[i] - self.l[(i, k)] * w[k];
            }
        }
        (0..N).fold(T::zero(), |acc, i| acc + w[i] * w[i] * self.inv_d[i])
    }
}

/// Replaces `A` by `(A + Aᵀ) / 2`, which removes the asymmetry round-off leaves in a user's matrix.
#[inline]
pub(crate) fn symmetrise<T: RealField + Copy, const N: usize>(a: &mut SMatrix<T, N, N>) {
    *a = (*a + a.transpose()) * c::<T>(0.5);
}

/// Copies the strict lower triangle onto the upper one, making `A` exactly symmetric.
///
/// For the filter's products, which are symmetric in exact arithmetic, the two triangles differ only by
/// round-off; keeping the computed lower one is as accurate as averaging and costs no arithmetic.
#[inline]
pub(crate) fn mirror_lower<T: RealField + Copy, const N: usize>(a: &mut SMatrix<T, N, N>) {
    for j in 1..N {
        for i in 0..j {
            a[(i, j)] = a[(j, i)];
        }
    }
}

/// A matrix of `−0`, the start of a sum: `−0 + v` is `v` for every `v` (`+0 + v` is not, for `v = −0`),
/// so the compiler drops the first addition, which it must keep when the sum starts from `+0`.
#[inline]
pub(crate) fn negative_zeros<T: RealField + Copy, const R: usize, const C: usize>() -> SMatrix<T, R, C> {
    SMatrix::from_element(-T::zero())
}

/// `A B`, column by column as a sum of scaled columns of `A`. nalgebra's product is the same
/// arithmetic, but it is not inlined at the filter's sizes, and at `N = 4` the call and the round trip of
/// the operands and the result through memory cost a good part of the product itself.
#[inline(always)]
pub(crate) fn mul<T: RealField + Copy, const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<T, R, K>,
    b: &SMatrix<T, K, C>,
) -> SMatrix<T, R, C> {
    let mut out = negative_zeros();
    for j in 0..C {
        for k in 0..K {
            let bkj = b[(k, j)];
            for i in 0..R {
                out[(i, j)] += a[(i, k)] * bkj;
            }
        }
    }
    out
}

/// Adds `A Bᵀ` to `C`, as sums of scaled columns of `A`; `Bᵀ` is never formed.
#[inline]
pub(crate) fn add_abt<T: RealField + Copy, const R: usize, const K: usize, const C: usize>(
    c: &mut SMatrix<T, R, C>,
    a: &SMatrix<T, R, K>,
    b: &SMatrix<T, C, K>,
) {
    for j in 0..C {
        for k in 0..K {
            let bjk = b[(j, k)];
            for i in 0..R {
                c[(i, j)] += a[(i, k)] * bjk;
            }
        }
    }
}

/// Rows per block of [`add_abt_lower`]: one 128-bit vector of `T` (2 `f64`, 4 `f32`).
const fn block<T>() -> usize {
    let b = 16 / core::mem::size_of::<T>();
    if b == 0 { 1 } else { b }
}

/// Adds `A Bᵀ` to the lower triangle of `C` (diagonal included), for a product known to be symmetric
/// in exact arithmetic; [`mirror_lower`] completes the result.
///
/// Column `j` starts at the first row of its block of [`block`] rows rather than at row `j`: the few
/// extra entries above the diagonal are overwritten by the mirror, and in exchange every column is a
/// whole number of vectors (a ragged triangle would fall back to scalar code).
#[inline]
pub(crate) fn add_abt_lower<T: RealField + Copy, const N: usize, const K: usize>(
    c: &mut SMatrix<T, N, N>,
    a: &SMatrix<T, N, K>,
    b: &SMatrix<T, N, K>,
) {
    let block = block::<T>();
    for j in 0..N {
        for k in 0..K {
            let bjk = b[(j, k)];
            for i in (j - j % block)..N {
                c[(i, j)] += a[(i, k)] * bjk;
            }
        }
    }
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
