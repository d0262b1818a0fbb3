//! The small dense kernels the fixed-size filter needs and nalgebra does not give in the form wanted:
//! checks that name the offending entry, an LDLᵀ factorisation that reports the failing pivot, and the
//! products of a step written so that, at the sizes of a filter, the compiler inlines and vectorises them
//! (symmetric results computed on one triangle and mirrored).
//!
//! Everything works on stack-allocated `SMatrix`, so it runs without an allocator.

use nalgebra::{RealField, SMatrix, SVector};

use crate::error::{Error, Quantity};
use crate::model::{Entry, Pattern};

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

/// Fails on the first entry of `values` that is NaN or infinite, naming its position. Out of line: the
/// tests call it only once a fast test has failed.
#[cold]
#[inline(never)]
pub(crate) fn check_finite_values<T: RealField + Copy>(
    values: impl IntoIterator<Item = T>,
    what: Quantity,
) -> Result<(), Error> {
    match values.into_iter().enumerate().find(|(_, v)| !v.is_finite()) {
        None => Ok(()),
        Some((index, v)) => Err(Error::NonFinite { what, index, value: report(v) }),
    }
}

/// `v − v`: zero for a finite `v`, NaN for an infinite or NaN one. A sum of such differences is zero
/// exactly when every term is finite (it cannot overflow), and the test stays in floating-point
/// arithmetic: `|v| < ∞` per entry compiles to integer code of five instructions a value.
#[inline(always)]
// `v − v` is the point: it is not zero for every `v`.
#[allow(clippy::eq_op)]
pub(crate) fn non_finite_part<T: RealField + Copy>(v: T) -> T {
    v - v
}

/// True when every entry of each row of `m` from row `first(j)` of column `j` on is finite. Sums
/// `v − v` per row: the rows are independent lanes, so for fixed sizes the compiler vectorises the
/// sums, and the chain of each is only as long as the number of columns.
#[inline(always)]
fn finite_from<T: RealField + Copy, const R: usize, const C: usize>(
    m: &SMatrix<T, R, C>,
    mut sums: SVector<T, R>,
    first: impl Fn(usize) -> usize,
) -> bool {
    for j in 0..C {
        for i in first(j)..R {
            sums[i] += non_finite_part(m[(i, j)]);
        }
    }
    sums.iter().fold(true, |ok, &v| ok & (v == T::zero()))
}

/// True when every entry is finite.
#[inline]
pub(crate) fn all_finite<T: RealField + Copy, const R: usize, const C: usize>(m: &SMatrix<T, R, C>) -> bool {
    finite_from(m, SVector::zeros(), |_| 0)
}

/// True when `x` and the lower triangle of `p` (what the lower-triangle kernels computed, before
/// [`mirror_lower`] copied it up) are finite: the whole test of a prediction.
#[inline]
pub(crate) fn finite_lower<T: RealField + Copy, const N: usize>(
    x: &SVector<T, N>,
    p: &SMatrix<T, N, N>,
) -> bool {
    finite_from(p, x.map(non_finite_part), lower_start::<T>)
}

/// True when `x` and the lower triangle of `p` are finite and the diagonal of `p` positive: the whole
/// test of an update. The diagonal is tested through its minimum, one comparison.
#[inline]
pub(crate) fn finite_lower_diagonal_positive<T: RealField + Copy, const N: usize>(
    x: &SVector<T, N>,
    p: &SMatrix<T, N, N>,
) -> bool {
    let min = (1..N).fold(p[(0, 0)], |min, i| if p[(i, i)] < min { p[(i, i)] } else { min });
    finite_lower(x, p) & is_positive(min)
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
    if non_finite_part(v) == T::zero() { Ok(()) } else { check_finite_values([v], what) }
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
    d: SVector<T, N>,
    inv_d: SVector<T, N>,
}

/// Factors `A` (only its lower triangle is read) without testing it: a pivot that is not positive
/// makes the factors meaningless (not a trap), and [`Ldl::failed_pivot`] or [`Ldl::is_definite`] says
/// so. Branch-free, so that a caller can leave the test to the end of its computation: a branch in the
/// middle of a step makes the compiler move the model's library calls below it, where every live
/// matrix has to be saved around them.
#[inline]
pub(crate) fn factor<T: RealField + Copy, const N: usize>(a: &SMatrix<T, N, N>) -> Ldl<T, N> {
    if N == 2 {
        return factor2(a);
    }
    let mut l = SMatrix::<T, N, N>::identity();
    let mut d = SVector::<T, N>::zeros();
    let mut inv_d = SVector::<T, N>::zeros();
    for j in 0..N {
        let mut dj = a[(j, j)];
        for k in 0..j {
            dj -= l[(j, k)] * l[(j, k)] * d[k];
        }
        let inv = T::one() / dj;
        d[j] = dj;
        inv_d[j] = inv;
        for i in (j + 1)..N {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)] * d[k];
            }
            l[(i, j)] = s * inv;
        }
    }
    Ldl { l, d, inv_d }
}

/// Factors `A` (only its lower triangle is read). `A` is positive definite exactly when every pivot
/// `d_j` is positive; on failure returns the first pivot that is not (or is not finite).
#[inline]
pub(crate) fn ldl<T: RealField + Copy, const N: usize>(a: &SMatrix<T, N, N>) -> Result<Ldl<T, N>, T> {
    let f = factor(a);
    match f.failed_pivot() {
        None => Ok(f),
        Some(pivot) => Err(pivot),
    }
}

/// True when `d` is a valid pivot, positive and finite, given `inv = 1/d`: `d > 0` excludes NaN and
/// the negatives, `1/d > 0` then excludes `+∞` (whose reciprocal is `0`). Two comparisons, no integer
/// code, and the divisions need not wait for the test.
#[inline(always)]
fn is_pivot<T: RealField + Copy>(d: T, inv: T) -> bool {
    is_positive(d) & is_positive(inv)
}

/// The `2 × 2` case in closed form, chosen by the caller's constant `N`: the generic loop divides by
/// `d₀` and then by `d₁ = a₁₁ − a₁₀²/a₀₀`, two divisions in one dependency chain; here `1/a₀₀` and
/// `1/det` are independent, and `d₁ = det/a₀₀`. Only called with `N == 2`.
#[inline]
fn factor2<T: RealField + Copy, const N: usize>(a: &SMatrix<T, N, N>) -> Ldl<T, N> {
    let (a00, a10, a11) = (a[(0, 0)], a[(1, 0)], a[(1, 1)]);
    let det = a00 * a11 - a10 * a10;
    let (inv0, inv_det) = (T::one() / a00, T::one() / det);
    let mut l = SMatrix::<T, N, N>::identity();
    l[(1, 0)] = a10 * inv0;
    let mut d = SVector::<T, N>::zeros();
    let mut inv_d = SVector::<T, N>::zeros();
    (d[0], d[1]) = (a00, det * inv0);
    (inv_d[0], inv_d[1]) = (inv0, a00 * inv_det);
    Ldl { l, d, inv_d }
}

impl<T: RealField + Copy, const N: usize> Ldl<T, N> {
    /// The first pivot that is not positive and finite, if any.
    pub(crate) fn failed_pivot(&self) -> Option<T> {
        (0..N).map(|j| (self.d[j], self.inv_d[j])).find(|&(d, inv)| !is_pivot(d, inv)).map(|(d, _)| d)
    }

    /// True when every pivot is positive and finite: `A` is positive definite. Independent tests.
    #[inline]
    pub(crate) fn is_definite(&self) -> bool {
        (0..N).fold(true, |ok, j| ok & is_pivot(self.d[j], self.inv_d[j]))
    }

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

/// The multiplier an entry declared as `e` contributes, with `v` its value in the model's matrix: none
/// for a structural zero, the constant one (a product with it folds into an addition) or `v`.
#[inline(always)]
fn multiplier<T: RealField + Copy>(e: Entry, v: T) -> Option<T> {
    match e {
        Entry::Zero => None,
        Entry::One => Some(T::one()),
        Entry::Any => Some(v),
    }
}

/// Adds `A B` to the rows `first(j)..R` of each column `j` of `C`, with `A` read through its declared
/// pattern: column by column as a sum of scaled columns of `A`. nalgebra's product is the same
/// arithmetic, but it is not inlined at the filter's sizes, and at `N = 4` the call and the round trip
/// of the operands and the result through memory cost a good part of the product itself. The pattern is
/// a constant, so the unrolled loops keep only the declared products; beyond [`UNROLLED`] multiply-adds
/// (a 6-state `F (P Fᵀ)`) the loops stay loops and the product goes row by row instead.
#[inline(always)]
pub(crate) fn add_ab_rows<T: RealField + Copy, const R: usize, const K: usize, const C: usize>(
    c: &mut SMatrix<T, R, C>,
    a: &SMatrix<T, R, K>,
    pattern: &Pattern<R, K>,
    b: &SMatrix<T, K, C>,
    first: impl Fn(usize) -> usize,
) {
    if R * K * C <= UNROLLED {
        for j in 0..C {
            for k in 0..K {
                let bkj = b[(k, j)];
                for i in first(j)..R {
                    if let Some(aik) = multiplier(pattern.entry(i, k), a[(i, k)]) {
                        c[(i, j)] += aik * bkj;
                    }
                }
            }
        }
        return;
    }
    // Too large for the compiler to unroll: each declaration is then read at run time, so it is read
    // once per entry of `A` (row by row, scaling a row of `B`), not once per product. Each entry of
    // `C` sums the same products in the same order.
    for i in 0..R {
        // `first` rises with `j`: the columns whose rows from `first(j)` on include `i`.
        let end = (0..C).take_while(|&j| first(j) <= i).count();
        for k in 0..K {
            if let Some(aik) = multiplier(pattern.entry(i, k), a[(i, k)]) {
                for j in 0..end {
                    c[(i, j)] += aik * b[(k, j)];
                }
            }
        }
    }
}

/// The largest product (`R·K·C` multiply-adds) whose loops [`add_ab_rows`] leaves for the compiler to
/// unroll whole, declarations and all: that of a 4-state filter's `F (P Fᵀ)`.
const UNROLLED: usize = 64;

/// `A B` with `A` read through its declared pattern.
#[inline(always)]
pub(crate) fn mul_structured<T: RealField + Copy, const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<T, R, K>,
    pattern: &Pattern<R, K>,
    b: &SMatrix<T, K, C>,
) -> SMatrix<T, R, C> {
    let mut out = negative_zeros();
    add_ab_rows(&mut out, a, pattern, b, |_| 0);
    out
}

/// `A B` for dense operands.
#[inline(always)]
pub(crate) fn mul<T: RealField + Copy, const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<T, R, K>,
    b: &SMatrix<T, K, C>,
) -> SMatrix<T, R, C> {
    mul_structured(a, &Pattern::DENSE, b)
}

/// `A R` for a covariance `R` (exactly symmetric, or at least with a zero strict lower triangle only
/// when it is diagonal). A diagonal `R`, the usual noise of independent sensors, scales the columns of
/// `A`: half the work of the product, for a few comparisons and a predictable branch.
#[inline(always)]
pub(crate) fn mul_covariance<T: RealField + Copy, const R: usize, const M: usize>(
    a: &SMatrix<T, R, M>,
    r: &SMatrix<T, M, M>,
) -> SMatrix<T, R, M> {
    let diagonal = (0..M).fold(true, |ok, j| (0..j).fold(ok, |ok, i| ok & (r[(j, i)] == T::zero())));
    if diagonal {
        let mut out = *a;
        for j in 0..M {
            for i in 0..R {
                out[(i, j)] *= r[(j, j)];
            }
        }
        out
    } else {
        mul(a, r)
    }
}

/// Adds `A Bᵀ` to the rows `first(j)..R` of each column `j` of `C`, with `B` read through its declared
/// pattern: sums of scaled columns of `A`, `Bᵀ` never formed. An entry of `B` scales a whole column of
/// `A`, so a structural zero drops a whole vector operation and the inner loop stays uniform.
#[inline(always)]
pub(crate) fn add_abt_rows<T: RealField + Copy, const R: usize, const K: usize, const C: usize>(
    c: &mut SMatrix<T, R, C>,
    a: &SMatrix<T, R, K>,
    b: &SMatrix<T, C, K>,
    pattern: &Pattern<C, K>,
    first: impl Fn(usize) -> usize,
) {
    for j in 0..C {
        for k in 0..K {
            if let Some(bjk) = multiplier(pattern.entry(j, k), b[(j, k)]) {
                for i in first(j)..R {
                    c[(i, j)] += a[(i, k)] * bjk;
                }
            }
        }
    }
}

/// Adds `A Bᵀ` to `C`, `B` read through its declared pattern.
#[inline]
pub(crate) fn add_abt_structured<T: RealField + Copy, const R: usize, const K: usize, const C: usize>(
    c: &mut SMatrix<T, R, C>,
    a: &SMatrix<T, R, K>,
    b: &SMatrix<T, C, K>,
    pattern: &Pattern<C, K>,
) {
    add_abt_rows(c, a, b, pattern, |_| 0);
}

/// Rows per block of [`add_abt_lower`]: one 128-bit vector of `T` (2 `f64`, 4 `f32`).
const fn block<T>() -> usize {
    let b = 16 / core::mem::size_of::<T>();
    if b == 0 { 1 } else { b }
}

/// The first row of column `j` that a lower-triangle kernel computes: the first row of `j`'s block of
/// [`block`] rows rather than row `j`. The few extra entries above the diagonal are overwritten by
/// [`mirror_lower`], and in exchange every column is a whole number of vectors (a ragged triangle would
/// fall back to scalar code).
#[inline(always)]
pub(crate) fn lower_start<T>(j: usize) -> usize {
    j - j % block::<T>()
}

/// Adds `A Bᵀ` to the lower triangle of `C` (diagonal included), `B` read through its declared pattern,
/// for a product known to be symmetric in exact arithmetic; [`mirror_lower`] completes the result.
#[inline]
pub(crate) fn add_abt_lower_structured<T: RealField + Copy, const N: usize, const K: usize>(
    c: &mut SMatrix<T, N, N>,
    a: &SMatrix<T, N, K>,
    b: &SMatrix<T, N, K>,
    pattern: &Pattern<N, K>,
) {
    add_abt_rows(c, a, b, pattern, lower_start::<T>);
}

/// Adds `A Bᵀ` to the lower triangle of `C` for dense operands.
#[inline]
pub(crate) fn add_abt_lower<T: RealField + Copy, const N: usize, const K: usize>(
    c: &mut SMatrix<T, N, N>,
    a: &SMatrix<T, N, K>,
    b: &SMatrix<T, N, K>,
) {
    add_abt_lower_structured(c, a, b, &Pattern::DENSE);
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
