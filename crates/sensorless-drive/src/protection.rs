//! What stops the drive and what lets it start again: the checks of every board sample, the
//! overcurrent trip, the estimator's divergence monitor, and the restart policy of the fault phase.
//!
//! Every check works on what a board measures (phase currents, DC-link voltage, time step) and on the
//! estimator's innovations; none reads anything a board could not know.

use ekf::NisMonitor;
use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::error::{non_negative, positive};
use pmsm_model::frames::Abc;

use crate::fault::FaultReason;
use crate::model::Scalar;

/// Samples in the NIS divergence window (20 ms at `Ts` = 500 µs).
pub const NIS_WINDOW: usize = 40;

/// Limits that move the drive to the fault phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorConfig<T> {
    /// Largest mean NIS over the last [`NIS_WINDOW`] samples (a consistent filter averages 2, the
    /// number of measured currents).
    pub nis_limit: T,
    /// Largest measured phase current, A.
    pub overcurrent: T,
}

impl<T: Scalar> MonitorConfig<T> {
    /// `nis_limit` = 200 (100 times the consistent mean: above the 10–135 that the ±10 % parameter
    /// mismatch scenarios settle at, far below the thousands of a filter that has lost the rotor),
    /// `overcurrent` = 18 A (1.2 × Im, inside the ±20 A sensor range).
    pub fn chbeb2009() -> Self {
        Self { nis_limit: T::of(200.0), overcurrent: T::of(18.0) }
    }

    /// Checks the limits; the error names the field.
    ///
    /// # Errors
    /// A limit that is not finite and positive.
    pub fn validate(&self) -> Result<(), FieldError> {
        positive("nis_limit", self.nis_limit)?;
        positive("overcurrent", self.overcurrent)?;
        Ok(())
    }
}

/// When the drive leaves the fault phase by itself: after the phase currents at zero voltage have
/// stayed below `standstill_current` for `delay` (a turning rotor drives current into the shorted
/// winding, so this waits for standstill), at most `max_restarts` times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestartPolicy<T> {
    /// Restarts allowed (0: a fault is final until [`Drive::restart`](crate::Drive::restart)).
    pub max_restarts: u32,
    /// Time at standstill before a restart (s).
    pub delay: T,
    /// Phase current (A) below which the machine held at zero voltage is taken to be at standstill.
    pub standstill_current: T,
}

impl<T: Scalar> RestartPolicy<T> {
    /// Two restarts, each after 0.2 s below 0.1 A (10 rpm gives about 0.2 A of short-circuit current on
    /// the built-in motor).
    pub fn chbeb2009() -> Self {
        Self { max_restarts: 2, delay: T::of(0.2), standstill_current: T::of(0.1) }
    }

    /// Checks the policy; the error names the field.
    ///
    /// # Errors
    /// A delay or current that is negative or not finite.
    pub fn validate(&self) -> Result<(), FieldError> {
        non_negative("delay", self.delay)?;
        positive("standstill_current", self.standstill_current)?;
        Ok(())
    }
}

/// The fault, if any, in measured phase currents `i_abc` (A): a non-finite sample, or a phase above
/// `limit` (A).
#[inline]
pub(crate) fn current_fault<T: Scalar>(i_abc: Abc<T>, limit: T) -> Option<FaultReason<T>> {
    if let Some(&bad) = i_abc.to_array().iter().find(|i| !Float::is_finite(**i)) {
        return Some(FaultReason::InvalidSample { input: "currents", value: bad });
    }
    let peak = Float::max(Float::max(Float::abs(i_abc.a), Float::abs(i_abc.b)), Float::abs(i_abc.c));
    (peak > limit).then_some(FaultReason::Overcurrent { current: peak, limit })
}

/// The fault, if any, in a DC-link voltage or a time step that is not finite and positive.
#[inline]
pub(crate) fn sample_fault<T: Scalar>(dc_voltage: T, dt: T) -> Option<FaultReason<T>> {
    let bad = |v: T| !(Float::is_finite(v) && v > T::zero());
    if bad(dc_voltage) {
        Some(FaultReason::InvalidSample { input: "dc_voltage", value: dc_voltage })
    } else if bad(dt) {
        Some(FaultReason::InvalidSample { input: "dt", value: dt })
    } else {
        None
    }
}

/// The divergence monitor: the mean NIS over a sliding window against its limit.
#[derive(Debug, Clone)]
pub(crate) struct Divergence<T: Scalar> {
    window: NisMonitor<T, NIS_WINDOW>,
    limit: T,
}

impl<T: Scalar> Divergence<T> {
    pub(crate) fn new(limit: T) -> Result<Self, ekf::Error> {
        Ok(Self { window: NisMonitor::new(2, T::of(0.99))?, limit })
    }

    /// Takes this sample's NIS; the fault once the window is full and its mean is above the limit.
    #[inline]
    pub(crate) fn push(&mut self, nis: T) -> Option<FaultReason<T>> {
        self.window.push(nis);
        let mean = self.window.mean()?;
        (mean > self.limit).then_some(FaultReason::Divergence { mean_nis: mean, limit: self.limit })
    }

    pub(crate) fn clear(&mut self) {
        self.window.clear();
    }
}

/// The fault phase's wait for standstill.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StandstillWait<T> {
    /// Time the currents have stayed below the standstill level, counted to the end of the coming hold.
    quiet: T,
}

impl<T: Scalar> StandstillWait<T> {
    pub(crate) fn new() -> Self {
        Self { quiet: T::zero() }
    }

    /// One fault-phase sample with measured currents `i_abc`, followed by a hold of `hold` seconds at
    /// zero voltage.
    pub(crate) fn sample(&mut self, policy: &RestartPolicy<T>, i_abc: Abc<T>, hold: T) {
        let moving = i_abc.to_array().iter().any(|i| !(Float::abs(*i) <= policy.standstill_current));
        self.quiet = if moving { T::zero() } else { self.quiet + hold };
    }

    /// Whether the rotor has stood still for the policy's delay.
    pub(crate) fn ready(&self, policy: &RestartPolicy<T>) -> bool {
        self.quiet >= policy.delay
    }
}
