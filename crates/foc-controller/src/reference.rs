//! Current references: from a signed current amplitude to a dq current, by `id = 0` or MTPA.
//!
//! The speed loop commands a signed current *amplitude* `is ∈ [−Im, Im]`; the strategy splits it into
//! `id`, `iq` with `id² + iq² = is²`, so the current limit holds in both strategies.
//!
//! **MTPA** (maximum torque per ampere). With `Te = 1.5 np (ψf iq + (Ld − Lq) id iq)`, put
//! `id = −I sin β`, `iq = I cos β` at fixed `I`. Setting `dTe/dβ = 0` gives
//! `−ψf I sin β + (Lq − Ld) I² cos 2β = 0`, a quadratic in `sin β` whose root near `β = 0` is
//!
//! `id = (ψf − √(ψf² + 8 (Lq − Ld)² I²)) / (4 (Lq − Ld)) = −2 (Lq − Ld) I² / (ψf + √(ψf² + 8 (Lq − Ld)² I²))`.
//!
//! The second form is used: it has no cancellation, tends to `id = 0` for a non-salient motor and
//! gives the correct (positive) `id` for `Ld > Lq`.

use pmsm_model::Real;
use pmsm_model::frames::Dq;

/// How the current amplitude is split between the d and q axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CurrentStrategy {
    /// `id = 0`, `iq = is` (the paper's choice): torque is linear in the current.
    #[default]
    ZeroD,
    /// Maximum torque per ampere for a salient motor (uses the reluctance torque).
    Mtpa,
}

/// Maps a signed current amplitude to a dq current reference (constants precomputed).
///
/// ```
/// use foc_controller::{CurrentReference, CurrentStrategy};
/// let r = CurrentReference::new(CurrentStrategy::Mtpa, 5.47e-3, 7.58e-3, 0.061467_f64);
/// let i = r.dq(15.0);
/// assert!((i.d.hypot(i.q) - 15.0).abs() < 1e-12 && i.d < 0.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentReference<T> {
    strategy: CurrentStrategy,
    /// `2 (Lq − Ld)`.
    two_dl: T,
    /// `8 (Lq − Ld)²`.
    eight_dl2: T,
    psi_f: T,
    psi_f2: T,
}

impl<T: Real> CurrentReference<T> {
    /// A reference generator for a motor with inductances `ld`, `lq` (H) and magnet flux `psi_f`
    /// (Wb); the values are taken as given (the controller's configuration validates them).
    pub fn new(strategy: CurrentStrategy, ld: T, lq: T, psi_f: T) -> Self {
        let dl = lq - ld;
        Self {
            strategy,
            two_dl: T::of(2.0) * dl,
            eight_dl2: T::of(8.0) * dl * dl,
            psi_f,
            psi_f2: psi_f * psi_f,
        }
    }

    /// The strategy in use.
    pub fn strategy(&self) -> CurrentStrategy {
        self.strategy
    }

    /// The dq current for the signed amplitude `is` (A): the sign of `is` is the sign of the torque.
    #[inline]
    pub fn dq(&self, is: T) -> Dq<T> {
        match self.strategy {
            CurrentStrategy::ZeroD => Dq::new(T::zero(), is),
            CurrentStrategy::Mtpa => {
                let i2 = is * is;
                let id = -self.two_dl * i2 / (self.psi_f + (self.psi_f2 + self.eight_dl2 * i2).sqrt());
                // |id| < |is| always (the root is sin β with |β| < 45°); max() guards rounding.
                let iq = (i2 - id * id).max(T::zero()).sqrt();
                Dq::new(id, if is < T::zero() { -iq } else { iq })
            }
        }
    }

    /// `iq (ψf + (Ld − Lq) id)` (Wb A): the torque of `i` divided by `1.5 np`.
    #[inline]
    pub(crate) fn flux_torque(&self, i: Dq<T>) -> T {
        i.q * (self.psi_f - T::of(0.5) * self.two_dl * i.d)
    }

    /// The signed amplitude whose reference [`dq`](Self::dq) has the flux torque `t` (Wb A): the inverse
    /// the speed loop's anti-windup needs when a later limit cut the torque.
    ///
    /// Along MTPA the torque is convex in the amplitude (a maximum over the current angle of functions
    /// convex in it) and at least `ψf I` (the torque of `id = 0`), so Newton's method started from
    /// `|t|/ψf` descends monotonically onto the root; its slope is `iq (ψf + 2 (Ld − Lq) id) / I` (the
    /// angle is optimal, so only the amplitude's own derivative is left).
    pub(crate) fn amplitude_for(&self, t: T) -> T {
        let target = t.abs();
        let mut i = target / self.psi_f;
        if self.strategy == CurrentStrategy::Mtpa {
            for _ in 0..NEWTON_STEPS {
                let c = self.dq(i);
                let slope = c.q * (self.psi_f - self.two_dl * c.d) / i;
                // Zero torque, or a slope lost to rounding: `i` is already the answer.
                if !(slope > T::zero()) {
                    break;
                }
                let step = (self.flux_torque(c) - target) / slope;
                i = i - step;
                if !(step > T::epsilon() * i) {
                    break;
                }
            }
        }
        if t < T::zero() { -i } else { i }
    }
}

/// Newton steps of [`CurrentReference::amplitude_for`]: from `|t|/ψf` (10 % high at 15 A on the
/// Table III motor) the relative error is about squared at each step, so five reach `f64` rounding;
/// the rest is margin for more salient motors.
const NEWTON_STEPS: usize = 8;

/// A current reference held to the current limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Limited<T> {
    /// The reference, scaled down to the amplitude `Im` if it was longer (direction kept).
    pub(crate) dq: Dq<T>,
    /// Its signed amplitude, `min(|i|, Im)` with the sign of `iq` (the speed loop's output variable).
    pub(crate) amplitude: T,
    /// Whether it was scaled.
    pub(crate) limited: bool,
}

/// `r` held to the amplitude `im` (A); the scaling keeps the direction, so the current angle the
/// caller chose (MTPA, field weakening) survives the limit.
#[inline]
pub(crate) fn limit_current<T: Real>(r: Dq<T>, im: T) -> Limited<T> {
    let norm = r.norm();
    let limited = norm > im;
    let dq = if limited { r * (im / norm) } else { r };
    let amplitude = if dq.q < T::zero() { -norm.min(im) } else { norm.min(im) };
    Limited { dq, amplitude, limited }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The inverse gives back the amplitude, for both strategies, both saliencies and both signs.
    #[test]
    fn amplitude_for_inverts_the_reference() {
        for strategy in [CurrentStrategy::ZeroD, CurrentStrategy::Mtpa] {
            for (ld, lq) in [(5.47e-3, 7.58e-3), (7.58e-3, 5.47e-3), (5.47e-3, 3.0 * 5.47e-3)] {
                let r = CurrentReference::new(strategy, ld, lq, 0.061467_f64);
                for k in -30..=30 {
                    let is = 0.5 * f64::from(k);
                    let back = r.amplitude_for(r.flux_torque(r.dq(is)));
                    assert!(
                        (back - is).abs() < 1e-12 * (1.0 + is.abs()),
                        "{strategy:?} {ld} {lq}: {is} → {back}"
                    );
                }
            }
        }
    }
}
