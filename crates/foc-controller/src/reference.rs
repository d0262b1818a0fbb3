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
//!
//! **The low-speed current** ([`LowSpeedCurrent`]). A sensorless drive at low speed and light load
//! carries phase currents of a few hundred mA that cross zero all the time. There the inverter's
//! dead-time error (1.6 V at 1 µs, 5 kHz, 316 V) is as large as the back-EMF (1.6 V at 50 rpm on the
//! built-in motor), and its compensation, which needs the sign of each phase current, is least sure of
//! it; an observer fed with the commanded voltage then errs by several degrees (7° at 50 rpm without
//! load, 2.5° with 3 A flowing, on the simulated drive). A d current of a few amperes below a speed
//! keeps the phases out of that band most of the time at the price of a little copper loss; negative,
//! so that it weakens the magnet rather than strengthening it, and, with `Lq > Ld`, its reluctance
//! torque helps the q current's.

use crate::error::{check, non_negative, positive};
use pmsm_model::frames::Dq;
use pmsm_model::{FieldError, Real};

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

/// A negative d current held below a speed, fading linearly to nothing there (see the module doc), and
/// brought in over `ramp` after every (re)start of the loops: a step of it at the instant a sensorless
/// drive takes over would kick its observer, whose seed is not yet confirmed.
///
/// ```
/// use foc_controller::LowSpeedCurrent;
/// use pmsm_model::frames::Dq;
/// let floor = LowSpeedCurrent { current: 2.0_f64, speed: 200.0, ramp: 0.01 };
/// assert_eq!(floor.apply(Dq::new(0.0, 1.0), 0.0, 15.0, 1.0), Dq::new(-2.0, 1.0));
/// assert_eq!(floor.apply(Dq::new(0.0, 1.0), -100.0, 15.0, 1.0), Dq::new(-1.0, 1.0)); // half way
/// assert_eq!(floor.apply(Dq::new(0.0, 1.0), 0.0, 15.0, 0.25), Dq::new(-0.5, 1.0)); // ramping in
/// assert_eq!(floor.apply(Dq::new(0.0, 1.0), 300.0, 15.0, 1.0), Dq::new(0.0, 1.0)); // above the speed
/// let i = floor.apply(Dq::new(0.0, 15.0), 0.0, 15.0, 1.0); // the limit holds: iq gives way
/// assert!((i.d.hypot(i.q) - 15.0).abs() < 1e-12 && i.d == -2.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowSpeedCurrent<T> {
    /// The d current's magnitude at standstill (A, ≥ 0, below the current limit).
    pub current: T,
    /// Electrical speed (rad/s, > 0) at which it has faded to zero.
    pub speed: T,
    /// Time from a (re)start of the loops to the full current (s, ≥ 0).
    pub ramp: T,
}

impl<T: Real> LowSpeedCurrent<T> {
    /// 1 A below 300 rad/s electrical (570 rpm on 5 pole pairs), brought in over 5 ms. On the built-in
    /// motor: 2 W of copper loss at standstill; a rotor caught at ±50 rpm is then held within 3.9°
    /// instead of 8.5° (`sensorless-sim`'s flying-start test, 1 µs dead time). More current would
    /// help the dead time further but costs robustness to a wrong `Rs` at standstill: its resistive
    /// drop error grows with the current (at 2 A an `Rs` 20 % high loses the rotor at start-up).
    pub fn chbeb2009() -> Self {
        Self { current: T::of(1.0), speed: T::of(300.0), ramp: T::of(0.005) }
    }

    /// Checks the fields against the current limit `max_current`; the error names the field.
    ///
    /// # Errors
    /// `current` negative, not finite or not below `max_current`; `speed` not finite and positive;
    /// `ramp` negative or not finite.
    pub fn validate(&self, max_current: T) -> Result<(), FieldError> {
        check("current", self.current, |v| v >= T::zero() && v < max_current, "in [0, max_current)")?;
        positive("speed", self.speed)?;
        non_negative("ramp", self.ramp)?;
        Ok(())
    }

    /// The reference `i` at electrical speed `omega`, `level` (in `[0, 1]`) of the way into the ramp:
    /// `id` at most `−current·level·(1 − |ω|/speed)`, and `iq` shortened if need be to keep
    /// `|i| ≤ max_current`.
    #[inline]
    pub fn apply(&self, i: Dq<T>, omega: T, max_current: T, level: T) -> Dq<T> {
        let floor = self.current * level * (T::one() - omega.abs() / self.speed).max(T::zero());
        if -i.d >= floor {
            return i;
        }
        let id = -floor;
        let room = (max_current * max_current - id * id).max(T::zero()).sqrt();
        Dq::new(id, i.q.max(-room).min(room))
    }
}
