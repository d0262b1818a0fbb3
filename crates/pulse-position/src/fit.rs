//! The pulse test fitted to a motor and its DC link ([`DetectorConfig::fitted`]).
//!
//! A pulse of switch state (100) puts the DC link across phase a in series with b and c in parallel, so
//! the pulsed phase sees `(2/3)·Vdc` behind `L` and `Rs` of the per-phase model: from rest its current is
//! the RL response `i(t) = (V/Rs)·(1 − e^(−t·Rs/L))` with `V = (2/3)·Vdc`, which starts at
//! `di/dt = V/L` and cannot exceed the resistive limit `V/Rs`. The rule inverts it:
//!
//! - **Short pulse**: the largest short-pulse peak (on the axis of the smaller inductance) at 10 % of the
//!   current limit — far below saturation, so the peaks follow the saliency alone, and still well above
//!   the noise of a sensor sized for the limit.
//! - **Long pulse**: the d-axis peak at twice the rated current, bounded to [60 %, 75 %] of the current
//!   limit: high enough that the magnet's saturation shows (the drive requires half the limit), low
//!   enough that the read-back current stays clear of the detector's abort at the limit.
//! - **Decay timeout**: four long pulses, and at least 0.4 of the winding's largest time constant
//!   `max(Ld, Lq)/Rs`. The active decay (the opposite vector at full voltage, then a current regulator)
//!   undoes a pulse in about the time it took to build; the `L/R` floor covers a motor whose own time
//!   constant is long against its pulses, where the regulated tail is slow. The factor 0.4 places the
//!   built-in motor's 2 ms (τq = 5.4 ms) on the rule.
//!
//! A target current beyond 90 % of the resistive limit cannot be reached in useful time; it is cut to that
//! (a pulse of `ln 10 ≈ 2.3` time constants), and the drive's own checks then say whether it suffices.
//!
//! On the built-in motor (Table III: Ld 5.47 mH, Lq 7.58 mH, Rs 1.4 Ω, 316 V, 15 A, 3.3 N m at 0.461 N m/A)
//! the rule gives a 39 µs short pulse (the paper's 30 µs: +30 %), a 304 µs long pulse (300 µs: +1 %) and a
//! 2.17 ms decay timeout (2 ms: +8 %). [`DetectorConfig::default`] keeps the paper's values.

use crate::{DetectorConfig, Scalar, of};

/// What the pulse test is fitted to: the motor's winding, its current limits and the DC link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PulseFit<T> {
    /// d-axis inductance (H).
    pub ld: T,
    /// q-axis inductance (H).
    pub lq: T,
    /// Stator resistance per phase (Ω).
    pub rs: T,
    /// DC-link voltage (V).
    pub dc_voltage: T,
    /// Current limit (A peak): also the detector's abort level.
    pub max_current: T,
    /// Rated current (A peak), for example rated torque over the torque constant.
    pub rated_current: T,
}

/// Fraction of the current limit the largest short-pulse peak is fitted to.
pub const SHORT_PEAK_OF_LIMIT: f64 = 0.1;
/// The long pulse's d-axis peak, in rated currents.
pub const LONG_PEAK_OF_RATED: f64 = 2.0;
/// Bounds of the long pulse's peak, in fractions of the current limit.
pub const LONG_PEAK_BOUNDS: (f64, f64) = (0.6, 0.75);
/// The decay timeout in long pulses.
pub const DECAY_PER_LONG_PULSE: f64 = 4.0;
/// The decay timeout's floor in time constants `max(Ld, Lq)/Rs`.
pub const DECAY_PER_TIME_CONSTANT: f64 = 0.4;

impl<T: Scalar> PulseFit<T> {
    /// The voltage behind the pulsed phase, `(2/3)·Vdc` (V).
    pub fn pulse_voltage(&self) -> T {
        of::<T>(2.0 / 3.0) * self.dc_voltage
    }

    /// The phase current at the end of a pulse of `duration` (s) from rest on an axis of inductance `l`
    /// (H): `(V/Rs)·(1 − e^(−t·Rs/L))`.
    pub fn peak(&self, l: T, duration: T) -> T {
        let v = self.pulse_voltage();
        v / self.rs * (T::one() - (-duration * self.rs / l).exp())
    }

    /// The pulse (s) that reaches `current` (A) from rest on an axis of inductance `l` (H):
    /// `−(L/Rs)·ln(1 − I·Rs/V)`, the target cut to 90 % of the resistive limit `V/Rs`.
    pub fn pulse_for(&self, l: T, current: T) -> T {
        let x = (current * self.rs / self.pulse_voltage()).min(of(0.9));
        -(l / self.rs) * (-x).ln_1p()
    }

    /// The long pulse's target peak (A): twice the rated current within [60 %, 75 %] of the limit.
    pub fn long_target(&self) -> T {
        let (lo, hi) = LONG_PEAK_BOUNDS;
        (of::<T>(LONG_PEAK_OF_RATED) * self.rated_current)
            .max(of::<T>(lo) * self.max_current)
            .min(of::<T>(hi) * self.max_current)
    }
}

impl<T: Scalar> DetectorConfig<T> {
    /// The pulse test fitted to `motor` (the rule of the [module documentation](self)): the short and
    /// long pulses, the decay timeout and the abort current; the other settings are the defaults.
    ///
    /// ```
    /// use pulse_position::{DetectorConfig, PulseFit};
    /// // The built-in motor: close to the paper's 30 µs, 300 µs and the 2 ms timeout.
    /// let m = PulseFit { ld: 5.47e-3, lq: 7.58e-3, rs: 1.4, dc_voltage: 316.0, max_current: 15.0,
    ///                    rated_current: 3.3 / 0.461 };
    /// let d = DetectorConfig::<f64>::fitted(&m);
    /// assert!((d.short_pulse - 39.1e-6).abs() < 0.5e-6);
    /// assert!((d.long_pulse - 303.6e-6).abs() < 0.5e-6);
    /// assert!((d.decay_timeout - 2.166e-3).abs() < 1e-6);
    /// ```
    pub fn fitted(motor: &PulseFit<T>) -> Self {
        let m = motor;
        let short_pulse = m.pulse_for(m.ld.min(m.lq), of::<T>(SHORT_PEAK_OF_LIMIT) * m.max_current);
        // The d axis is where the magnet's saturation decides the polarity, whichever side the
        // saliency is on.
        let long_pulse = m.pulse_for(m.ld, m.long_target());
        let tau = m.ld.max(m.lq) / m.rs;
        let decay_timeout =
            (of::<T>(DECAY_PER_LONG_PULSE) * long_pulse).max(of::<T>(DECAY_PER_TIME_CONSTANT) * tau);
        Self { short_pulse, long_pulse, decay_timeout, max_current: m.max_current, ..Self::default() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn built_in() -> PulseFit<f64> {
        PulseFit {
            ld: 5.47e-3,
            lq: 7.58e-3,
            rs: 1.4,
            dc_voltage: 316.0,
            max_current: 15.0,
            rated_current: 3.3 / 0.461,
        }
    }

    fn motors() -> [PulseFit<f64>; 4] {
        [
            built_in(),
            // A 2.2 kW interior-magnet motor on 540 V.
            PulseFit {
                ld: 22e-3,
                lq: 52e-3,
                rs: 2.4,
                dc_voltage: 540.0,
                max_current: 16.0,
                rated_current: 7.5,
            },
            // A small 48 V motor.
            PulseFit {
                ld: 1.2e-3,
                lq: 1.9e-3,
                rs: 0.25,
                dc_voltage: 48.0,
                max_current: 16.0,
                rated_current: 8.0,
            },
            // Inverse saliency.
            PulseFit { ld: 7.58e-3, lq: 5.47e-3, ..built_in() },
        ]
    }

    #[test]
    fn the_built_in_motor_comes_out_near_the_papers_test() {
        let d = DetectorConfig::fitted(&built_in());
        let p = DetectorConfig::<f64>::default();
        assert!((d.short_pulse / p.short_pulse - 1.30).abs() < 0.01, "{}", d.short_pulse);
        assert!((d.long_pulse / p.long_pulse - 1.012).abs() < 0.005, "{}", d.long_pulse);
        assert!((d.decay_timeout / p.decay_timeout - 1.083).abs() < 0.005, "{}", d.decay_timeout);
        assert_eq!(d.max_current, 15.0);
        assert_eq!(
            DetectorConfig {
                short_pulse: p.short_pulse,
                long_pulse: p.long_pulse,
                decay_timeout: p.decay_timeout,
                ..d
            },
            p
        );
    }

    #[test]
    fn the_peaks_land_in_their_bands() {
        for m in motors() {
            let d = DetectorConfig::fitted(&m);
            let (small, large) = (m.ld.min(m.lq), m.ld.max(m.lq));
            // The largest short peak at 10 % of the limit, the smallest in proportion to the saliency.
            assert!((m.peak(small, d.short_pulse) / m.max_current - 0.1).abs() < 1e-9, "{m:?}");
            assert!(m.peak(large, d.short_pulse) < 0.1 * m.max_current);
            // The long pulse at twice the rated current, within 60–75 % of the limit.
            let long = m.peak(m.ld, d.long_pulse);
            assert!(
                long >= 0.6 * m.max_current - 1e-9 && long <= 0.75 * m.max_current + 1e-9,
                "{m:?}: {long}"
            );
            if (0.6..=0.75).contains(&(2.0 * m.rated_current / m.max_current)) {
                assert!((long - 2.0 * m.rated_current).abs() < 1e-9);
            }
            // The drive's own check (linear, without the resistance) passes: at least half the limit.
            assert!(m.pulse_voltage() * d.long_pulse / m.ld >= 0.5 * m.max_current);
            // The active decay needs about the long pulse; the timeout allows four.
            assert!(d.decay_timeout >= 4.0 * d.long_pulse);
        }
    }

    #[test]
    fn the_durations_are_times_and_scale_as_they_should() {
        let m = motors()[1];
        let d = DetectorConfig::fitted(&m);
        // Dimensions: every current of the rule goes as V/R and every time as L/R, so inductance,
        // resistance and voltage all times k leave the times unchanged ...
        let k = 3.0;
        let scaled = PulseFit { rs: m.rs * k, dc_voltage: m.dc_voltage * k, ..m };
        let ds = DetectorConfig::fitted(&PulseFit { ld: m.ld * k, lq: m.lq * k, ..scaled });
        assert!((ds.short_pulse / d.short_pulse - 1.0).abs() < 1e-12);
        assert!((ds.long_pulse / d.long_pulse - 1.0).abs() < 1e-12);
        // ... and currents times k with R over k (V unchanged) keep every I·R/V, so the times scale with
        // L/R: times k.
        let c = PulseFit {
            rs: m.rs / k,
            max_current: m.max_current * k,
            rated_current: m.rated_current * k,
            ..m
        };
        let dc = DetectorConfig::fitted(&c);
        assert!((dc.short_pulse / d.short_pulse - k).abs() < 1e-9);
        assert!((dc.long_pulse / d.long_pulse - k).abs() < 1e-9);
        for t in [d.short_pulse, d.long_pulse, d.decay_timeout] {
            assert!(t.is_finite() && t > 0.0 && t < 0.1);
        }
        assert!(d.short_pulse < d.long_pulse && d.long_pulse < d.decay_timeout);
    }

    #[test]
    fn longer_with_inductance_shorter_with_voltage() {
        for m in motors() {
            let d = DetectorConfig::fitted(&m);
            let more_l = DetectorConfig::fitted(&PulseFit { ld: m.ld * 1.2, lq: m.lq * 1.2, ..m });
            let more_v = DetectorConfig::fitted(&PulseFit { dc_voltage: m.dc_voltage * 1.2, ..m });
            assert!(more_l.short_pulse > d.short_pulse && more_l.long_pulse > d.long_pulse);
            assert!(more_l.decay_timeout >= d.decay_timeout);
            assert!(more_v.short_pulse < d.short_pulse && more_v.long_pulse < d.long_pulse);
            assert!(more_v.decay_timeout <= d.decay_timeout);
        }
    }

    #[test]
    fn a_target_beyond_the_resistive_limit_is_cut() {
        // 10 V across 1 Ω: 6.7 A at most; a 6 A long pulse target is cut to 90 % of it.
        let m: PulseFit<f64> =
            PulseFit { ld: 1e-3, lq: 2e-3, rs: 1.0, dc_voltage: 10.0, max_current: 10.0, rated_current: 5.0 };
        let d = DetectorConfig::fitted(&m);
        assert!(d.long_pulse.is_finite());
        assert!((m.peak(m.ld, d.long_pulse) - 0.9 * m.pulse_voltage() / m.rs).abs() < 1e-9);
    }

    #[test]
    fn f32_gives_the_same_rule() {
        let m = built_in();
        let m32 = PulseFit {
            ld: m.ld as f32,
            lq: m.lq as f32,
            rs: m.rs as f32,
            dc_voltage: m.dc_voltage as f32,
            max_current: m.max_current as f32,
            rated_current: m.rated_current as f32,
        };
        let (d, d32) = (DetectorConfig::fitted(&m), DetectorConfig::fitted(&m32));
        assert!((f64::from(d32.long_pulse) / d.long_pulse - 1.0).abs() < 1e-5);
    }
}
