//! Phase-current sensors: gain and offset errors, seeded Gaussian noise and ADC quantization.
//!
//! Estimators are tested against what a real drive measures, reproducibly: the same seed gives the same
//! noise sequence on every run and platform.

use crate::Real;
use crate::error::{FieldError, non_negative, positive};
use crate::frames::Abc;
use crate::rng::SplitMix64;

/// Description of one phase-current channel (all three phases use the same one).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentSensorSpec<T> {
    /// Gain (1 = exact).
    pub gain: T,
    /// Offset added after the gain (A).
    pub offset: T,
    /// Standard deviation of the additive white Gaussian noise (A rms).
    pub noise_rms: T,
    /// ADC resolution in bits; 0 disables quantization and clipping.
    pub adc_bits: u32,
    /// ADC range `±full_scale` (A): readings clip there.
    pub full_scale: T,
}

impl<T: Real> CurrentSensorSpec<T> {
    /// A perfect sensor: unit gain, no offset, no noise, no ADC.
    pub fn ideal() -> Self {
        Self { gain: T::one(), offset: T::zero(), noise_rms: T::zero(), adc_bits: 0, full_scale: T::of(1e9) }
    }

    /// The drive's default: 12-bit ADC over ±20 A with the given noise (A rms).
    pub fn adc12(noise_rms: T) -> Self {
        Self { gain: T::one(), offset: T::zero(), noise_rms, adc_bits: 12, full_scale: T::of(20.0) }
    }

    /// One least-significant bit of the ADC (A), or zero without ADC.
    pub fn lsb(&self) -> T {
        if self.adc_bits == 0 {
            T::zero()
        } else {
            self.full_scale * T::of(2.0) / T::of((1u64 << self.adc_bits) as f64)
        }
    }
}

/// A seeded three-phase current sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct CurrentSensor<T> {
    spec: CurrentSensorSpec<T>,
    lsb: T,
    rng: SplitMix64,
}

impl<T: Real> CurrentSensor<T> {
    /// Validates the specification (finite gain ≠ 0, finite offset, noise ≥ 0, 0 ≤ bits ≤ 24, full scale > 0).
    ///
    /// ```
    /// use pmsm_model::frames::Abc;
    /// use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
    /// let mut s = CurrentSensor::new(CurrentSensorSpec::adc12(0.0_f64), 1).unwrap();
    /// let m = s.measure(Abc::new(1.0, -0.5, 25.0));
    /// assert!((m.a - 1.0).abs() <= 0.5 * 40.0 / 4096.0);
    /// assert!(m.c <= 20.0); // clipped at full scale
    /// ```
    pub fn new(spec: CurrentSensorSpec<T>, seed: u64) -> Result<Self, FieldError> {
        if !spec.gain.is_finite() || spec.gain == T::zero() {
            return Err(FieldError::new("gain", spec.gain.to_f64(), "finite and != 0"));
        }
        if !spec.offset.is_finite() {
            return Err(FieldError::new("offset", spec.offset.to_f64(), "finite"));
        }
        non_negative("noise_rms", spec.noise_rms)?;
        positive("full_scale", spec.full_scale)?;
        if spec.adc_bits > 24 {
            return Err(FieldError::new("adc_bits", f64::from(spec.adc_bits), "<= 24"));
        }
        Ok(Self { lsb: spec.lsb(), spec, rng: SplitMix64::new(seed) })
    }

    /// The specification.
    pub fn spec(&self) -> &CurrentSensorSpec<T> {
        &self.spec
    }

    /// One reading of one channel.
    pub fn measure_one(&mut self, i: T) -> T {
        let mut y = self.spec.gain * i + self.spec.offset;
        if self.spec.noise_rms > T::zero() {
            y = y + self.spec.noise_rms * self.rng.gaussian::<T>();
        }
        if self.spec.adc_bits == 0 {
            return y;
        }
        let fs = self.spec.full_scale;
        // Mid-tread quantizer; the top code is fs − 1 LSB as on a real two's-complement ADC.
        let code = (y.max(-fs).min(fs - self.lsb) / self.lsb).round();
        code * self.lsb
    }

    /// One simultaneous reading of the three phase currents.
    pub fn measure(&mut self, i: Abc<T>) -> Abc<T> {
        Abc::new(self.measure_one(i.a), self.measure_one(i.b), self.measure_one(i.c))
    }
}
