//! The speed loop: a PI on the electrical speed error whose output, the signed current amplitude, is
//! limited to `±Im` and split into a dq reference by the [`CurrentStrategy`](crate::CurrentStrategy),
//! or, with field weakening configured, by [`crate::field_weakening`] at the voltage limit.

use crate::field_weakening::{FieldWeakeningStatus, OperatingRegion, Weakener};
use crate::pi::{Pi, PiGains};
use crate::reference::{CurrentReference, LowSpeedCurrent};
use pmsm_model::frames::{AlphaBeta, Dq};
use pmsm_model::{FieldError, Real};

/// What one speed-loop sample produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedStep<T> {
    /// Signed current amplitude commanded (A), in `[−Im, Im]`: with field weakening, the amplitude
    /// whose base reference has the torque commanded (the reference itself may be longer).
    pub amplitude: T,
    /// The dq current reference for the current loop (A).
    pub i_dq_ref: Dq<T>,
    /// Whether the reference sat at the current limit (the amplitude at `Im`, or field weakening's
    /// torque cut on the current circle).
    pub current_limited: bool,
    /// What field weakening did; `None` when it is off.
    pub field_weakening: Option<FieldWeakeningStatus<T>>,
}

/// The state a speed sample changes ([`SpeedController::undo_point`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SpeedUndo<T> {
    integral: T,
    low_speed_level: T,
    weakening: Option<(T, OperatingRegion)>,
}

/// Speed PI with current limit and current-reference strategy (and field weakening and the low-speed
/// d current if configured).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedController<T> {
    pi: Pi<T>,
    reference: CurrentReference<T>,
    max_current: T,
    weakening: Option<Weakener<T>>,
    low_speed: Option<LowSpeedCurrent<T>>,
    /// How far into the low-speed current's ramp (0 after a reset, 1 at the full current).
    low_speed_level: T,
    /// The level gained per sample.
    low_speed_rate: T,
}

impl<T: Real> SpeedController<T> {
    pub(crate) fn new(
        gains: PiGains<T>,
        ts: T,
        max_current: T,
        reference: CurrentReference<T>,
        weakening: Option<Weakener<T>>,
        low_speed: Option<LowSpeedCurrent<T>>,
    ) -> Result<Self, FieldError> {
        let pi = Pi::new(gains, ts, -max_current, max_current)?;
        // A ramp shorter than a sample is a step.
        let low_speed_rate = low_speed.map_or(T::one(), |l| (ts / l.ramp).min(T::one()));
        Ok(Self {
            pi,
            reference,
            max_current,
            weakening,
            low_speed,
            low_speed_level: T::zero(),
            low_speed_rate,
        })
    }

    /// `i` with the low-speed d current, if configured, at speed `omega`; one sample further into its
    /// ramp.
    #[inline]
    fn floored(&mut self, i: Dq<T>, omega: T) -> Dq<T> {
        let Some(l) = &self.low_speed else { return i };
        self.low_speed_level = (self.low_speed_level + self.low_speed_rate).min(T::one());
        l.apply(i, omega, self.max_current, self.low_speed_level)
    }

    /// One sample for the speed reference `speed_ref` and measured speed `omega` (electrical rad/s),
    /// with the strategy's reference (field weakening, which needs the DC link, is not applied: the
    /// controller's [`step`](crate::FocController::step) applies it).
    #[inline]
    pub fn step(&mut self, speed_ref: T, omega: T) -> SpeedStep<T> {
        let amplitude = self.pi.step(speed_ref - omega);
        let i_dq_ref = self.floored(self.reference.dq(amplitude), omega);
        SpeedStep {
            amplitude,
            i_dq_ref,
            current_limited: amplitude.abs() >= self.max_current,
            field_weakening: None,
        }
    }

    /// [`step`](Self::step) with field weakening, if configured, for the voltage circle `circle` (V)
    /// of this sample's DC link and the share `used` of the circle the last sample's voltage took.
    #[inline]
    pub(crate) fn step_weakened(
        &mut self,
        speed_ref: T,
        omega: T,
        circle: T,
        used: Option<T>,
    ) -> SpeedStep<T> {
        let im = self.max_current;
        let Some(w) = self.weakening.as_mut() else { return self.step(speed_ref, omega) };
        let e = speed_ref - omega;
        // As `Pi::step`, but the amplitude tracked is the one the torque cut left.
        let is = self.pi.unlimited(e).max(-im).min(im);
        let fw = w.step(is, omega, circle, im, used);
        self.pi.track(e, fw.amplitude);
        let s = fw.status;
        let i_dq_ref = self.floored(fw.i_dq, omega);
        SpeedStep {
            amplitude: fw.amplitude,
            i_dq_ref,
            current_limited: is.abs() >= im
                || (s.torque_limited && s.region == OperatingRegion::FieldWeakening),
            field_weakening: Some(s),
        }
    }

    /// What a sample of [`step`](Self::step) or [`step_weakened`](Self::step_weakened) changes, to put
    /// back with [`undo`](Self::undo) when the current controller refuses the sample: a few numbers,
    /// where a copy of the whole controller (its gains, references and limits) cost a library `memcpy`
    /// on every sample.
    pub(crate) fn undo_point(&self) -> SpeedUndo<T> {
        SpeedUndo {
            integral: self.pi.integral(),
            low_speed_level: self.low_speed_level,
            weakening: self.weakening.as_ref().map(Weakener::undo_point),
        }
    }

    /// Puts back what the samples since `point` changed.
    pub(crate) fn undo(&mut self, point: SpeedUndo<T>) {
        self.pi.restore_integral(point.integral);
        self.low_speed_level = point.low_speed_level;
        if let (Some(w), Some(p)) = (self.weakening.as_mut(), point.weakening) {
            w.undo(p);
        }
    }

    /// Whether field weakening is configured.
    pub(crate) fn weakens(&self) -> bool {
        self.weakening.is_some()
    }

    /// The share of the voltage circle the last sample used, for field weakening's feedback: `ticks`
    /// is a switching current controller's mean voltage since that sample.
    pub(crate) fn voltage_used(&self, ticks: Option<AlphaBeta<T>>) -> Option<T> {
        self.weakening.as_ref().and_then(|w| w.used(ticks))
    }

    /// Tells field weakening (if configured) the voltage of the command just given against the
    /// circle `circle` (V) of its sample.
    pub(crate) fn observe(&mut self, v_ab: Option<AlphaBeta<T>>, circle: T) {
        if let Some(w) = self.weakening.as_mut() {
            w.observe(v_ab, circle);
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

    /// Clears the integrator (and field weakening's voltage trim), and starts the low-speed current's
    /// ramp again.
    pub fn reset(&mut self) {
        self.pi.reset();
        self.low_speed_level = T::zero();
        if let Some(w) = self.weakening.as_mut() {
            w.reset();
        }
    }
}
