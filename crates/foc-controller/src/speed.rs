//! The speed loop: a PI on the electrical speed error whose output, the signed current amplitude, is
//! limited to `±Im` and split into a dq reference by the [`CurrentStrategy`](crate::CurrentStrategy).

use crate::pi::{Pi, PiGains};
use crate::reference::CurrentReference;
use pmsm_model::frames::Dq;
use pmsm_model::{FieldError, Real};

/// What one speed-loop sample produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedStep<T> {
    /// Signed current amplitude commanded (A), in `[−Im, Im]`.
    pub amplitude: T,
    /// The dq current reference for the current loop (A).
    pub i_dq_ref: Dq<T>,
    /// Whether the amplitude sat at the current limit.
    pub current_limited: bool,
}

/// Speed PI with current limit and current-reference strategy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedController<T> {
    pi: Pi<T>,
    reference: CurrentReference<T>,
    max_current: T,
}

impl<T: Real> SpeedController<T> {
    pub(crate) fn new(
        gains: PiGains<T>,
        ts: T,
        max_current: T,
        reference: CurrentReference<T>,
    ) -> Result<Self, FieldError> {
        Ok(Self { pi: Pi::new(gains, ts, -max_current, max_current)?, reference, max_current })
    }

    /// One sample for the speed reference `speed_ref` and measured speed `omega` (electrical rad/s).
    #[inline]
    pub fn step(&mut self, speed_ref: T, omega: T) -> SpeedStep<T> {
        let amplitude = self.pi.step(speed_ref - omega);
        SpeedStep {
            amplitude,
            i_dq_ref: self.reference.dq(amplitude),
            current_limited: amplitude.abs() >= self.max_current,
        }
    }

    /// Presets the integrator so that the loop starts from `amplitude` (A) — a bumpless hand-over
    /// from current control.
    pub fn preset(&mut self, amplitude: T) {
        self.pi.set_integral(amplitude);
    }

    /// The current-reference generator.
    pub fn reference(&self) -> &CurrentReference<T> {
        &self.reference
    }

    /// The speed PI (for inspection).
    pub fn pi(&self) -> &Pi<T> {
        &self.pi
    }

    /// The current limit `Im` (A).
    pub fn max_current(&self) -> T {
        self.max_current
    }

    /// Clears the integrator.
    pub fn reset(&mut self) {
        self.pi.reset();
    }
}
