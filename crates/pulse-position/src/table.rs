//! The detection table: θ modulo 180° in 15° sectors from the signs and order of the short-pulse ΔI.
//!
//! This is the paper's table method (its Table 1) with a table that is proven, not transcribed. With
//! `ΔIk = ΔI0·cos(2θ − 2φk)` the three deltas sum to zero, so the largest is always positive and the smallest
//! always negative; the boundaries where two deltas are equal or one is zero fall on multiples of 15°. In each
//! of the twelve sectors of [0°, 180°) the order of the deltas and the sign of the middle one are constant,
//! and those twelve (order, sign) pairs are all different: the rows below (largest > middle, middle > smallest,
//! sign of the middle) are mutually exclusive and cover the half turn. The crate's `tables` test proves both
//! on the simulated machine; the paper's printed Table 1 holds on each of its own sectors but six of its rows
//! also hold on two neighbouring sectors, so it does not decide (see `docs/initial-position.md`).

use crate::{Phase, Scalar, of};

/// One test on the short-pulse deltas `[ΔIa, ΔIb, ΔIc]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Condition {
    /// `ΔIx > ΔIy`.
    Greater(Phase, Phase),
    /// `ΔIx > 0`.
    Positive(Phase),
    /// `ΔIx < 0`.
    Negative(Phase),
}

impl Condition {
    /// How far the condition is from failing: positive when it holds, negative when it does not (A).
    pub fn slack<T: Scalar>(self, deltas: [T; 3]) -> T {
        match self {
            Condition::Greater(x, y) => deltas[x.index()] - deltas[y.index()],
            Condition::Positive(x) => deltas[x.index()],
            Condition::Negative(x) => -deltas[x.index()],
        }
    }

    /// `true` when the condition holds strictly.
    pub fn holds<T: Scalar>(self, deltas: [T; 3]) -> bool {
        self.slack(deltas) > T::zero()
    }
}

/// A row of a detection table: a sector of θ (degrees) and the conditions that identify it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TableRow {
    /// Sector start (degrees, inclusive).
    pub from_deg: u16,
    /// Sector end (degrees, exclusive).
    pub to_deg: u16,
    /// All three must hold.
    pub conditions: [Condition; 3],
}

impl TableRow {
    /// The smallest slack of the row's conditions: positive exactly when the row holds.
    pub fn slack<T: Scalar>(&self, deltas: [T; 3]) -> T {
        self.conditions.iter().map(|c| c.slack(deltas)).fold(T::infinity(), T::min)
    }

    /// `true` when every condition holds.
    pub fn holds<T: Scalar>(&self, deltas: [T; 3]) -> bool {
        self.slack(deltas) > T::zero()
    }

    /// The centre of the sector (radians).
    pub fn centre<T: Scalar>(&self) -> T {
        of::<T>(0.5 * f64::from(self.from_deg + self.to_deg)).to_radians()
    }

    /// `true` when `theta_deg` (any real angle) falls in the sector modulo 180°.
    pub fn contains_deg(&self, theta_deg: f64) -> bool {
        let r = theta_deg % 180.0;
        let t = if r < 0.0 { r + 180.0 } else { r };
        t >= f64::from(self.from_deg) && t < f64::from(self.to_deg)
    }
}

use Condition::{Greater as Gt, Negative as Neg, Positive as Pos};
use Phase::{A, B, C};

/// The verified detection table over [0°, 180°): order of the deltas and sign of the middle one.
pub const SECTOR_TABLE: [TableRow; 12] = [
    row(0, [Gt(A, C), Gt(C, B), Neg(C)]),
    row(15, [Gt(A, C), Gt(C, B), Pos(C)]),
    row(30, [Gt(C, A), Gt(A, B), Pos(A)]),
    row(45, [Gt(C, A), Gt(A, B), Neg(A)]),
    row(60, [Gt(C, B), Gt(B, A), Neg(B)]),
    row(75, [Gt(C, B), Gt(B, A), Pos(B)]),
    row(90, [Gt(B, C), Gt(C, A), Pos(C)]),
    row(105, [Gt(B, C), Gt(C, A), Neg(C)]),
    row(120, [Gt(B, A), Gt(A, C), Neg(A)]),
    row(135, [Gt(B, A), Gt(A, C), Pos(A)]),
    row(150, [Gt(A, B), Gt(B, C), Pos(B)]),
    row(165, [Gt(A, B), Gt(B, C), Neg(B)]),
];

const fn row(from_deg: u16, conditions: [Condition; 3]) -> TableRow {
    TableRow { from_deg, to_deg: from_deg + 15, conditions }
}

/// The row of [`SECTOR_TABLE`] that the deltas satisfy with the largest slack.
///
/// Inside a sector exactly one row holds; on a boundary (or with all deltas zero) the best-placed row is
/// returned rather than none, so the lookup never fails.
///
/// ```
/// use pulse_position::table;
/// let th = 50f64.to_radians();
/// let d = [0.0, 120.0, 240.0].map(|a: f64| (2.0 * (th - a.to_radians())).cos());
/// assert_eq!(table::lookup(d).from_deg, 45);
/// ```
pub fn lookup<T: Scalar>(deltas: [T; 3]) -> &'static TableRow {
    let mut best = &SECTOR_TABLE[0];
    let mut best_slack = best.slack(deltas);
    for r in &SECTOR_TABLE[1..] {
        let s = r.slack(deltas);
        if s > best_slack {
            best = r;
            best_slack = s;
        }
    }
    best
}
