//! The inductances every pulse test measures, and how the drive weighs them against the ones it was
//! told.
//!
//! Why: a fundamental-model estimator reads the rotor angle from the flux `ψs − Lq·is` (the active
//! flux, along d), so an error of `Lq` turns the current into an angle error of about `ΔLq·iq / ψa`:
//! 10 % of `Lq` costs about 5° at rated load on the built-in motor, and no online adaptation of `Rs` or
//! `ψf` can take it up (`docs/results.md`, the inductance grid). The short pulses of the pulse test,
//! which run before every start at standstill anyway, measure both axes' inductances: the mean and the
//! modulation of the peaks are `(2/3)·Vdc·t·(1/Ld ± 1/Lq)/2` ([`Detection::inductances`]), whatever the
//! angle.
//!
//! How: on each axis a measurement within [`InductanceUpdate::agreement`] of its own standard deviations
//! (from the sensor's noise on the peaks, [`relative_sigma`]) of the told value does not contradict it,
//! and the told value stays: believing the measurement there would only add its noise (0.3 % of `Lq`,
//! 0.15° of angle). Beyond, the axis is the inverse-variance blend of the told value (relative standard
//! deviation [`InductanceUpdate::told_sigma`]) and the measured one. A measurement farther from the told value than
//! [`InductanceUpdate::max_deviation`] on either axis is not used: a pulse test that read it was
//! disturbed (a rotor not quite still, a sensor fault), or the motor is not the one described, and
//! neither is fixed by believing it. The drive hands the result to its estimator through
//! [`Estimator::set_motor`](crate::Estimator::set_motor), as it does with a commissioned resistance.
//! A start by the catch (a turning rotor, no pulse test) keeps the inductances the drive believes: the
//! told ones, or those of its last pulse test.
//!
//! The d-axis pulses saturate the iron on one side and not on the other; the axis peaks average a pulse
//! and its opposite, so the measured `Ld` is the incremental one at the magnet's flux to the third
//! order in the pulse's flux (2 % of the saturation's share at a tenth of `ψf`).

use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::error::check;
use pulse_position::Detection;

use crate::model::Scalar;

/// Short-pulse sets the drive's pulse test averages (the paper's test has two). The peaks' noise falls
/// as the square root of the sets, and every 1 % of `Lq` costs about 0.5° of angle at rated load on the
/// built-in motor, and, with `Rs` learned at 800 rpm, about 1.4 % of `Rs`. With 20 mA of sensor noise
/// (one standard deviation): `Lq` to 1.2 % from two sets, 0.45 % from twelve and 0.3 % from 32. With
/// every measurement believed, twelve still let the thermal scenario's worst seed read `Rs` 3.9 % off
/// (the issue allows 3 %) with `Lq` measured 1.2 % high; 32 keep it within 2.9 % (2.7 % with the told
/// value kept where the measurement agrees with it). The test then takes 30 ms on the built-in motor
/// instead of 12.5 ms, 88 ms on the 2.2 kW preset, and hardly turns the rotor: opposite pulses follow
/// each other, at 10 % of the current limit.
pub const SHORT_SETS: u16 = 32;

/// How the drive uses the inductances each pulse test measures ([`DriveSettings::inductances`]).
///
/// [`DriveSettings::inductances`]: crate::DriveSettings::inductances
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InductanceUpdate<T> {
    /// Relative standard deviation of the told `Ld` and `Lq` (a nameplate or a datasheet): the weight
    /// of the told values against the measured ones.
    pub told_sigma: T,
    /// Largest relative difference between a measured and a told inductance that the drive believes.
    pub max_deviation: T,
    /// A measurement within this many of its own standard deviations of the told value does not
    /// contradict it, and the told value is kept on that axis.
    pub agreement: T,
}

impl<T: Scalar> InductanceUpdate<T> {
    /// Told values within ±10 % at two standard deviations (`told_sigma` 5 %); measurements within
    /// ±30 % of them believed, and kept from within two of their standard deviations. With
    /// [`SHORT_SETS`] on the built-in motor the pulse test measures `Lq` to 0.3 % (one standard
    /// deviation, 20 mA of sensor noise): told right, 19 starts in 20 keep it; told more than 0.6 % off,
    /// the blend takes 99.6 % of the measured value.
    pub fn chbeb2009() -> Self {
        Self { told_sigma: T::of(0.05), max_deviation: T::of(0.3), agreement: T::of(2.0) }
    }

    /// Checks the settings; the error names the field.
    ///
    /// ```
    /// let mut u = sensorless_drive::InductanceUpdate::<f64>::chbeb2009();
    /// u.max_deviation = 1.5;
    /// assert_eq!(u.validate().unwrap_err().field, "max_deviation");
    /// ```
    ///
    /// # Errors
    /// `told_sigma` not finite and positive, `max_deviation` outside `(0, 1)`, or `agreement` negative
    /// or not finite.
    pub fn validate(&self) -> Result<(), FieldError> {
        check("told_sigma", self.told_sigma, |s| s > T::zero() && s.is_finite(), "finite and > 0")?;
        check("max_deviation", self.max_deviation, |d| d > T::zero() && d < T::one(), "in (0, 1)")?;
        check("agreement", self.agreement, |a| a >= T::zero() && a.is_finite(), "finite and >= 0")?;
        Ok(())
    }

    /// The inductances `(Ld, Lq)` (H) to believe, from the told ones `told` and the pulse test's
    /// measurement `measured` of relative standard deviations `sigma`: per axis the told value where the
    /// measurement agrees with it, else the blend; `None` when the measurement is not believed (see the
    /// module documentation).
    ///
    /// ```
    /// let u = sensorless_drive::InductanceUpdate::<f64>::chbeb2009();
    /// // Told about 10 % high, measured to 1 % against the told 5 %: the blend keeps 1/26 of the
    /// // difference.
    /// let (ld, lq) = u.blend((6.0e-3, 8.0e-3), (5.47e-3, 7.27e-3), (0.01, 0.01)).unwrap();
    /// assert!((lq - (7.27e-3 + 0.73e-3 / 26.0)).abs() < 1e-12);
    /// assert!((ld - (5.47e-3 + 0.53e-3 / 26.0)).abs() < 1e-12);
    /// // Measured 40 % off: not believed.
    /// assert_eq!(u.blend((6.0e-3, 8.0e-3), (6.0e-3, 4.8e-3), (0.01, 0.01)), None);
    /// ```
    pub fn blend(&self, told: (T, T), measured: (T, T), sigma: (T, T)) -> Option<(T, T)> {
        let axis = |told: T, measured: T, sigma: T| -> Option<T> {
            let deviation = measured / told - T::one();
            if !(Float::abs(deviation) <= self.max_deviation) || !sigma.is_finite() {
                return None;
            }
            if Float::abs(deviation) <= self.agreement * sigma {
                return Some(told);
            }
            let (vt, vm) = (self.told_sigma * self.told_sigma, sigma * sigma);
            Some(told * (T::one() + deviation * vt / (vt + vm)))
        };
        Some((axis(told.0, measured.0, sigma.0)?, axis(told.1, measured.1, sigma.1)?))
    }
}

/// Relative standard deviations of the `Ld` and `Lq` that `d` measured, from the sensor's noise
/// `noise_rms` (A rms per phase) on the short pulses' peaks over `short_repeats` sets: each axis
/// admittance is the fit's mean plus or minus its modulation, whose noise adds up to that of one axis
/// peak (`σ/√n` for `n` read-backs per axis).
///
/// ```
/// use pulse_position::{Detector, DetectorConfig};
/// # use pulse_position::{PhaseCurrents, Probe, SwitchVector};
/// # struct Linear;
/// # impl Probe<f64> for Linear {
/// #     type Error = core::convert::Infallible;
/// #     fn pulse(&mut self, v: SwitchVector, t: f64) -> Result<PhaseCurrents<f64>, Self::Error> {
/// #         let (ld, lq, vp, e) = (5.47e-3, 7.58e-3, 2.0 / 3.0 * 316.0, 1.0 - v.angle::<f64>());
/// #         let along = vp * t * (e.cos().powi(2) / ld + e.sin().powi(2) / lq);
/// #         let across = vp * t * (1.0 / ld - 1.0 / lq) * e.sin() * e.cos();
/// #         let (s, c) = v.angle::<f64>().sin_cos();
/// #         let (al, be) = (along * c + across * s, along * s - across * c);
/// #         let k = 0.5 * 3f64.sqrt();
/// #         Ok(PhaseCurrents::new(al, -0.5 * al + k * be, -0.5 * al - k * be))
/// #     }
/// #     fn decay(&mut self, _: f64) -> Result<f64, Self::Error> { Ok(50e-6) }
/// #     fn short(&mut self, _: f64) -> Result<PhaseCurrents<f64>, Self::Error> {
/// #         Ok(PhaseCurrents::new(0.0, 0.0, 0.0))
/// #     }
/// # }
/// let config = DetectorConfig::default();
/// let d = Detector::new(config).unwrap().detect(&mut Linear).unwrap();
/// // The paper's pulse test on the built-in motor with a 20 mA sensor: Ld to 0.9 %, Lq to 1.2 %.
/// let (sd, sq) = sensorless_drive::inductance::relative_sigma(&d, config.short_repeats, 0.02);
/// assert!((sd - 0.0087).abs() < 3e-4 && (sq - 0.0120).abs() < 3e-4, "{sd} {sq}");
/// ```
pub fn relative_sigma<T: Scalar>(d: &Detection<T>, short_repeats: u16, noise_rms: T) -> (T, T) {
    let per_axis = d.vectors.vectors().len() / 3 * usize::from(short_repeats);
    let sigma = noise_rms / Float::sqrt(T::of(per_axis.max(1) as f64));
    let (d_axis, q_axis) = match d.saliency {
        pulse_position::Saliency::QAboveD => {
            (d.short.mean + d.short.modulation, d.short.mean - d.short.modulation)
        }
        // The fit's larger admittance lies on q.
        pulse_position::Saliency::DAboveQ => {
            (d.short.mean - d.short.modulation, d.short.mean + d.short.modulation)
        }
    };
    (sigma / Float::abs(d_axis), sigma / Float::abs(q_axis))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_blend_weighs_each_axis_by_inverse_variance() {
        let u = InductanceUpdate { told_sigma: 0.05, max_deviation: 0.3, agreement: 0.0 };
        // Agreement changes nothing.
        assert_eq!(u.blend((5e-3, 7e-3), (5e-3, 7e-3), (0.01, 0.02)), Some((5e-3, 7e-3)));
        // Equal uncertainties: half way, in relative terms.
        let (ld, lq) = u.blend((5e-3, 7e-3), (5.5e-3, 6.3e-3), (0.05, 0.05)).unwrap();
        assert!((ld - 5.25e-3).abs() < 1e-15 && (lq - 6.65e-3).abs() < 1e-15, "{ld} {lq}");
        // A measurement four times as precise takes 16/17 of the way.
        let (_, lq) = u.blend((5e-3, 7e-3), (5e-3, 6.3e-3), (0.01, 0.0125)).unwrap();
        assert!((lq - (7e-3 - 0.7e-3 * 16.0 / 17.0)).abs() < 1e-15, "{lq}");
    }

    #[test]
    fn a_measurement_that_agrees_with_the_told_value_keeps_it() {
        let u = InductanceUpdate::<f64>::chbeb2009();
        // 1.9 and 2.1 standard deviations off on Lq: kept, then blended; Ld agrees.
        assert_eq!(u.blend((5e-3, 7e-3), (5.001e-3, 7e-3 * 1.019), (0.01, 0.01)), Some((5e-3, 7e-3)));
        let (ld, lq) = u.blend((5e-3, 7e-3), (5.001e-3, 7e-3 * 1.021), (0.01, 0.01)).unwrap();
        assert_eq!(ld, 5e-3);
        assert!((lq - 7e-3 * (1.0 + 0.021 * 25.0 / 26.0)).abs() < 1e-15, "{lq}");
    }

    #[test]
    fn a_measurement_out_of_the_band_or_not_finite_is_refused() {
        let u = InductanceUpdate::<f64>::chbeb2009();
        let told = (5e-3, 7e-3);
        assert_eq!(u.blend(told, (5e-3, 7e-3 * 1.31), (0.01, 0.01)), None);
        assert_eq!(u.blend(told, (5e-3 * 0.69, 7e-3), (0.01, 0.01)), None);
        assert!(u.blend(told, (5e-3 * 0.71, 7e-3 * 1.29), (0.01, 0.01)).is_some());
        assert_eq!(u.blend(told, (f64::NAN, 7e-3), (0.01, 0.01)), None);
        assert_eq!(u.blend(told, (5e-3, f64::INFINITY), (0.01, 0.01)), None);
        assert_eq!(u.blend(told, (5e-3, 7e-3), (0.01, f64::NAN)), None);
    }

    #[test]
    fn settings_out_of_range_name_the_field() {
        for (u, field) in [
            (InductanceUpdate { told_sigma: 0.0, max_deviation: 0.3, agreement: 2.0 }, "told_sigma"),
            (InductanceUpdate { told_sigma: f64::NAN, max_deviation: 0.3, agreement: 2.0 }, "told_sigma"),
            (InductanceUpdate { told_sigma: 0.05, max_deviation: 1.0, agreement: 2.0 }, "max_deviation"),
            (InductanceUpdate { told_sigma: 0.05, max_deviation: f64::NAN, agreement: 2.0 }, "max_deviation"),
            (InductanceUpdate { told_sigma: 0.05, max_deviation: 0.3, agreement: -1.0 }, "agreement"),
        ] {
            assert_eq!(u.validate().unwrap_err().field, field);
        }
        assert!(InductanceUpdate::<f32>::chbeb2009().validate().is_ok());
    }
}
