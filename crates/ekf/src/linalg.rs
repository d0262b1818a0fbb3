//! The small dense kernels the fixed-size filter needs and nalgebra does not give in the form wanted:
//! checks that name the offending entry, and a Cholesky factorisation that reports the failing pivot.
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

/// Fails on the first entry of `values` that is NaN or infinite, naming its position.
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
pub(crate) fn check_finite<T: RealField + Copy, const R: usize, const C: usize>(
    m: &SMatrix<T, R, C>,
    what: Quantity,
) -> Result<(), Error> {
    check_finite_values(m.iter().copied(), what)
}

/// Fails on a scalar that is NaN or infinite.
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

/// Lower Cholesky factor `L` of a symmetric matrix (`A = L Lᵀ`, only the lower triangle of `A` is read).
///
/// On failure returns the first pivot that is not strictly positive (or not finite).
pub(crate) fn cholesky<T: RealField + Copy, const N: usize>(
    a: &SMatrix<T, N, N>,
) -> Result<SMatrix<T, N, N>, T> {
    let mut l = SMatrix::<T, N, N>::zeros();
    for j in 0..N {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        // `!(d > 0)` also catches NaN.
        if !(d > T::zero()) || !d.is_finite() {
            return Err(d);
        }
        let ljj = d.sqrt();
        l[(j, j)] = ljj;
        let inv = T::one() / ljj;
        for i in (j + 1)..N {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s * inv;
        }
    }
    Ok(l)
}

/// Solves `L w = b` in place for lower-triangular `L`, for every column of `b`.
pub(crate) fn solve_lower<T: RealField + Copy, const N: usize, const C: usize>(
    l: &SMatrix<T, N, N>,
    b: &mut SMatrix<T, N, C>,
) {
    for col in 0..C {
        for i in 0..N {
            let mut s = b[(i, col)];
            for k in 0..i {
                s -= l[(i, k)] * b[(k, col)];
            }
            b[(i, col)] = s / l[(i, i)];
        }
    }
}

/// Solves `Lᵀ w = b` in place for lower-triangular `L`, for every column of `b`.
pub(crate) fn solve_lower_transpose<T: RealField + Copy, const N: usize, const C: usize>(
    l: &SMatrix<T, N, N>,
    b: &mut SMatrix<T, N, C>,
) {
    for col in 0..C {
        for i in (0..N).rev() {
            let mut s = b[(i, col)];
            for k in (i + 1)..N {
                s -= l[(k, i)] * b[(k, col)];
            }
            b[(i, col)] = s / l[(i, i)];
        }
    }
}

/// Replaces `A` by `(A + Aᵀ) / 2`, which removes the asymmetry round-off leaves after products.
pub(crate) fn symmetrise<T: RealField + Copy, const N: usize>(a: &mut SMatrix<T, N, N>) {
    let half = c::<T>(0.5);
    for j in 0..N {
        for i in (j + 1)..N {
            let m = (a[(i, j)] + a[(j, i)]) * half;
            a[(i, j)] = m;
            a[(j, i)] = m;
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
    cholesky(&a).map(|_| ()).map_err(|pivot| Error::NotPositiveDefinite { what, value: report(pivot) })
}

/// `yᵀ S⁻¹ y` from the Cholesky factor of `S`.
pub(crate) fn mahalanobis_squared<T: RealField + Copy, const M: usize>(
    l: &SMatrix<T, M, M>,
    y: &SVector<T, M>,
) -> T {
    let mut w = *y;
    solve_lower(l, &mut w);
    w.norm_squared()
}
