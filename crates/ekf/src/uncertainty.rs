//! The changes of the uncertainty between steps that need no factorisation, shared by the fixed-size
//! [`Ekf`](crate::Ekf) and the dynamic-size `DynEkf`: the checks of their arguments, the arithmetic
//! that goes entry by entry, and the errors, in the order [`Ekf`](crate::Ekf) documents them. Each
//! checks everything before it writes, so an error changes nothing.
//!
//! The covariance is read and written through `(row, column)` indexing, which both nalgebra's and
//! faer's matrices give, and its dimension is passed at run time. The operations are inlined, so that
//! in the fixed-size filter the dimension is its constant again and the loops compile as its own.

use core::ops::IndexMut;

use nalgebra::{RealField, SVector};

use crate::error::{Error, Quantity};
use crate::linalg::{
    check_finite, check_finite_scalar, check_finite_values, is_positive, non_finite_part, report,
};

/// `Ok` for the index of one of `n` states, else [`Error::OutOfRange`] naming it (as a covariance
/// change's argument, [`Quantity::Scaling`]).
pub(crate) fn state_index(i: usize, n: usize) -> Result<(), Error> {
    if i < n { Ok(()) } else { Err(Error::OutOfRange { what: Quantity::Scaling, value: i as f64 }) }
}

/// The error for an argument of a covariance change that is out of its positive range.
fn not_positive<T: RealField + Copy>(v: T) -> Error {
    Error::NotPositiveDefinite { what: Quantity::Scaling, value: report(v) }
}

/// Fails on the first entry of row `i` of an `n × n` covariance being computed, given as
/// `(column, value)`, that is not finite, naming its column-major position.
fn check_row_finite<T: RealField + Copy>(
    n: usize,
    i: usize,
    entries: impl IntoIterator<Item = (usize, T)>,
) -> Result<(), Error> {
    match entries.into_iter().find(|(_, v)| !v.is_finite()) {
        None => Ok(()),
        Some((k, v)) => {
            Err(Error::NonFinite { what: Quantity::UpdatedCovariance, index: k * n + i, value: report(v) })
        }
    }
}

/// Checks the factors of a covariance scaling (`P ← D P D`): [`Error::NonFinite`] for the first one
/// that is not finite, else [`Error::NotPositiveDefinite`] for the first that is not positive. One test
/// of them all first; the named passes run only when it fails.
#[inline(always)]
pub(crate) fn check_scaling<T: RealField + Copy>(
    mut factors: impl Iterator<Item = T> + Clone,
) -> Result<(), Error> {
    let (finite, positive) = factors.clone().fold((T::zero(), true), |(finite, positive), d| {
        (finite + non_finite_part(d), positive & is_positive(d))
    });
    if (finite == T::zero()) & positive {
        return Ok(());
    }
    check_finite_values(factors.clone(), Quantity::Scaling)?;
    factors.find(|d| *d <= T::zero()).map_or(Ok(()), |d| Err(not_positive(d)))
}

/// `P ← P + v eᵢ eᵢᵀ` on the `n × n` covariance `p`, with the checks and errors of
/// [`Ekf::add_variance`](crate::Ekf::add_variance).
#[inline(always)]
pub(crate) fn add_variance<T, P>(p: &mut P, n: usize, i: usize, v: T) -> Result<(), Error>
where
    T: RealField + Copy,
    P: IndexMut<(usize, usize), Output = T>,
{
    state_index(i, n)?;
    check_finite_scalar(v, Quantity::Scaling)?;
    if v < T::zero() {
        return Err(not_positive(v));
    }
    let sum = p[(i, i)] + v;
    check_row_finite(n, i, [(i, sum)])?;
    p[(i, i)] = sum;
    Ok(())
}

/// `P ← E P Eᵀ` on the `n × n` covariance `p`, `E` the identity but for `E[i,i] = a` and `E[i,j] = b`,
/// with the checks and errors of [`Ekf::shear_covariance`](crate::Ekf::shear_covariance). `row` (`n`
/// entries, its contents ignored) holds the new row `i` until it is checked.
#[inline(always)]
pub(crate) fn shear<T, P, R>(
    p: &mut P,
    row: &mut R,
    n: usize,
    i: usize,
    j: usize,
    a: T,
    b: T,
) -> Result<(), Error>
where
    T: RealField + Copy,
    P: IndexMut<(usize, usize), Output = T>,
    R: IndexMut<usize, Output = T>,
{
    state_index(i, n)?;
    state_index(j, n)?;
    if j == i {
        return Err(Error::OutOfRange { what: Quantity::Scaling, value: j as f64 });
    }
    check_finite(&SVector::<T, 2>::new(a, b), Quantity::Scaling)?;
    if a <= T::zero() {
        return Err(not_positive(a));
    }
    // Only row and column `i` change: the new row first, checked, then written to both, so `P` stays
    // exactly symmetric.
    for k in 0..n {
        row[k] = a * p[(i, k)] + b * p[(j, k)];
    }
    row[i] = a * (a * p[(i, i)] + b * p[(j, i)]) + b * (a * p[(i, j)] + b * p[(j, j)]);
    check_row_finite(n, i, (0..n).map(|k| (k, row[k])))?;
    for k in 0..n {
        let v = row[k];
        p[(i, k)] = v;
        p[(k, i)] = v;
    }
    Ok(())
}
