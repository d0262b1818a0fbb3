//! Dead-time compensation: corrects the duties so that the inverter produces the commanded voltage.
//!
//! **The error.** While both switches of a leg are off (the dead time `td`, once per edge pair), the
//! phase current flows through a diode: the lower one for positive current, the upper one for negative
//! current. Per carrier period a leg carrying positive current therefore loses `td·fc` of its duty and
//! a leg carrying negative current gains it — the model of `pmsm_model::inverter` (both its
//! `averaged_phase_voltages` and the switching `Carrier`). With `td` = 1 µs at 5 kHz that is 0.5 % of
//! duty, 1.6 V of phase voltage from 316 V: small against the rated voltage, but larger than the back-EMF
//! of the built-in motor below about 50 rpm, and an observer fed with the command cannot tell it from a
//! rotor error.
//!
//! **The correction.** Each leg's duty gets `td·fc·sat(i_k / band)`, `sat` clipping to `[−1, 1]`, then
//! the three duties are shifted by a common offset if that keeps them inside `[0, 1]` (a common shift
//! changes no phase voltage of a star load with floating neutral, so near full modulation the correction
//! is not lost to the clamp) and clamped. Above the band this cancels the error exactly; inside it the
//! correction is linear, because a hard sign at zero current chatters: with measurement noise and the
//! current ripple the sign of a current near zero is not known, and a wrong sign doubles the error.
//!
//! **Which current.** The correction is for the coming hold, so [`crate::CurrentController`] uses the
//! phase currents expected at its middle: the measured current rotated with the rotor to the advanced
//! angle of its inverse Park (`θ + k_adv ω Ts`). During the hold the current also moves, by
//! `±ω·Ts/2·|i|` in each direction (1.8 A over a 500 µs hold at 1000 rpm and 7 A). A phase current that
//! crosses zero meanwhile spends only part of the hold on each side, and for a current linear in time
//! the mean of its sign over the hold is `i_k/|swing_k|`; so each phase uses the wider of the band and
//! its swing ([`DeadTimeCompensator::compensate_over_hold`]). The controller's reported αβ voltage
//! (`FocOutput::v_ab`) stays the command — the voltage the compensated inverter is expected to produce,
//! which is what an observer must be given.
//!
//! **The band.** It must cover what makes the sign of a current near zero uncertain at standstill and
//! low speed, where the swing is small: sensor noise and quantisation, and on hardware the ripple and
//! the switching transients. Too narrow and the correction jitters with the noise; too wide and every
//! zero crossing is under-compensated, which at a few rpm, where the back-EMF is a fraction of a volt,
//! biases an observer by tens of degrees. The drive uses 50 mA, 2.5 times the 20 mA rms noise of its
//! current sensor (`sensorless_drive::DEAD_TIME_BAND`, where the choice is measured).

use crate::error::{check, non_negative, positive};
use pmsm_model::frames::{Abc, AlphaBeta};
use pmsm_model::{FieldError, Real};

/// Settings of the dead-time compensator (all SI). Validated by [`DeadTimeCompensator::new`] (and by
/// [`crate::FocController::new`] when set in [`crate::FocConfig::dead_time_compensation`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadTimeCompensation<T> {
    /// Dead time `td` per switching edge pair (s), `0 ≤ td` and `td·fc < 1/2`.
    pub dead_time: T,
    /// Carrier (PWM) frequency `fc` (Hz).
    pub pwm_frequency: T,
    /// Phase current (A, > 0) below which the correction is scaled linearly instead of by the sign.
    pub current_band: T,
}

/// The validated compensator: adds `td·fc·sat(i_k/band)` to each leg's duty.
///
/// ```
/// use foc_controller::{DeadTimeCompensation, DeadTimeCompensator};
/// use pmsm_model::frames::{Abc, AlphaBeta};
/// let c = DeadTimeCompensator::<f64>::new(DeadTimeCompensation {
///     dead_time: 1e-6,
///     pwm_frequency: 5e3,
///     current_band: 0.2,
/// })
/// .unwrap();
/// // 5 A along +a: phase a carries +5 A, b and c −2.5 A each.
/// let d = c.compensate(Abc::new(0.5, 0.5, 0.5), AlphaBeta::new(5.0, 0.0));
/// assert!((d.a - 0.505).abs() < 1e-12 && (d.b - 0.495).abs() < 1e-12 && (d.c - 0.495).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadTimeCompensator<T> {
    fraction: T,
    band: T,
}

impl<T: Real> DeadTimeCompensator<T> {
    /// Validates `settings`; the error names the field of
    /// [`FocConfig::dead_time_compensation`](crate::FocConfig::dead_time_compensation).
    ///
    /// ```
    /// use foc_controller::{DeadTimeCompensation, DeadTimeCompensator};
    /// let bad = DeadTimeCompensation { dead_time: 1e-6, pwm_frequency: 5e3, current_band: 0.0 };
    /// let e = DeadTimeCompensator::new(bad).unwrap_err();
    /// assert_eq!(e.field, "dead_time_compensation.current_band");
    /// assert_eq!(e.value, 0.0);
    /// ```
    pub fn new(settings: DeadTimeCompensation<T>) -> Result<Self, FieldError> {
        let fc = positive("dead_time_compensation.pwm_frequency", settings.pwm_frequency)?;
        let td = non_negative("dead_time_compensation.dead_time", settings.dead_time)?;
        check(
            "dead_time_compensation.dead_time",
            td,
            |td| td * fc * T::of(2.0) < T::one(),
            "finite, >= 0 and shorter than half a PWM period",
        )?;
        let band = positive("dead_time_compensation.current_band", settings.current_band)?;
        Ok(Self { fraction: td * fc, band })
    }

    /// The duty lost (positive current) or gained (negative current) per leg, `td·fc`.
    pub fn duty_fraction(&self) -> T {
        self.fraction
    }

    /// The current band (A).
    pub fn current_band(&self) -> T {
        self.band
    }

    /// The compensated duties for `duties` (each in `[0, 1]`) when the stator current is `i_ab` (A, αβ):
    /// `d_k + td·fc·sat(i_k/band)`, shifted in common mode back into `[0, 1]` where the span allows,
    /// then clamped to `[0, 1]`.
    #[inline]
    pub fn compensate(&self, duties: Abc<T>, i_ab: AlphaBeta<T>) -> Abc<T> {
        self.compensate_over_hold(duties, i_ab, AlphaBeta::default())
    }

    /// [`compensate`](Self::compensate) for a current that moves during the hold: `i_ab` is the current
    /// at the middle of the hold and `swing_ab` how far it moves from there to either end (A, αβ). A
    /// phase current that crosses zero during the hold spends only part of it on each side, and the
    /// mean of its sign over the hold is `i_k/|swing_k|` (the current being linear in time): the
    /// correction uses the wider of the band and `|swing_k|`.
    #[inline]
    pub fn compensate_over_hold(&self, duties: Abc<T>, i_ab: AlphaBeta<T>, swing_ab: AlphaBeta<T>) -> Abc<T> {
        let i = i_ab.to_abc();
        let s = swing_ab.to_abc();
        let one = T::one();
        let band = self.band;
        let corr = |x: T, s: T| self.fraction * (x / band.max(s.abs())).max(-one).min(one);
        let d = Abc::new(duties.a + corr(i.a, s.a), duties.b + corr(i.b, s.b), duties.c + corr(i.c, s.c));
        let max = d.a.max(d.b).max(d.c);
        let min = d.a.min(d.b).min(d.c);
        let shift = if max > one {
            (one - max).max(-min)
        } else if min < T::zero() {
            (-min).min(one - max)
        } else {
            T::zero()
        };
        d.map(|x| (x + shift).max(T::zero()).min(one))
    }
}
