//! The hardware seam: how the detector talks to a stopped machine.
//!
//! A [`Probe`] applies one active voltage vector for a given time starting from zero current, reports the
//! phase currents at the end of the pulse (the peak: during a pulse from rest the current rises
//! monotonically), and then brings the current back to zero before the next pulse. It can also short
//! the winding (a zero vector) for a given time, which tells whether the rotor turns. Real inverters and the
//! `pmsm-model` simulator (feature `sim`, [`crate::sim`]) implement it. Errors follow the embedded-hal
//! pattern: each implementation has its own error type, which exposes a generic [`ProbeErrorKind`].

use crate::{PhaseCurrents, SwitchVector};
use core::fmt::Debug;

/// The generic category of a probe failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ProbeErrorKind {
    /// The hardware tripped its own overcurrent protection.
    Overcurrent,
    /// The current did not decay to zero within the allowed time.
    DecayTimeout,
    /// A gate driver, ADC or other hardware fault.
    Hardware,
    /// The probe rejected the request (for instance a pulse time it cannot produce).
    InvalidRequest,
    /// Anything else.
    Other,
}

/// An error of a [`Probe`] implementation.
pub trait ProbeError: Debug {
    /// The generic category of this error.
    fn kind(&self) -> ProbeErrorKind;
}

impl ProbeError for core::convert::Infallible {
    fn kind(&self) -> ProbeErrorKind {
        match *self {}
    }
}

/// A stopped machine that can be pulsed.
///
/// ```
/// use pulse_position::{PhaseCurrents, Probe, SwitchVector};
///
/// /// An ideal, non-salient winding: 1 A per 30 µs along the pulsed vector.
/// struct Round;
/// impl Probe<f64> for Round {
///     type Error = core::convert::Infallible;
///     fn pulse(&mut self, v: SwitchVector, t: f64) -> Result<PhaseCurrents<f64>, Self::Error> {
///         let i = t / 30e-6;
///         let a = v.angle::<f64>();
///         let (s, c) = a.sin_cos();
///         // Inverse amplitude-invariant Clarke transform of i·(cos a, sin a).
///         let k = 0.5 * 3f64.sqrt();
///         Ok(PhaseCurrents::new(i * c, i * (-0.5 * c + k * s), i * (-0.5 * c - k * s)))
///     }
///     fn decay(&mut self, _timeout: f64) -> Result<f64, Self::Error> { Ok(30e-6) }
///     // A stopped rotor: no back-EMF, no current.
///     fn short(&mut self, _t: f64) -> Result<PhaseCurrents<f64>, Self::Error> {
///         Ok(PhaseCurrents::new(0.0, 0.0, 0.0))
///     }
/// }
/// let i = Round.pulse(SwitchVector::V011, 30e-6).unwrap();
/// assert!((SwitchVector::V011.along(i) - 1.0).abs() < 1e-12);
/// ```
pub trait Probe<T> {
    /// The probe's own error type.
    type Error: ProbeError;

    /// Applies `vector` for `duration` seconds, starting from zero current, and returns the phase currents
    /// at the end of the pulse.
    fn pulse(&mut self, vector: SwitchVector, duration: T) -> Result<PhaseCurrents<T>, Self::Error>;

    /// Brings the currents back to zero after a pulse or a short, taking at most `timeout` seconds, and
    /// returns the time it took (s).
    fn decay(&mut self, timeout: T) -> Result<T, Self::Error>;

    /// Applies a zero vector (all three legs on the same rail: the winding shorted) for `duration` seconds,
    /// starting from zero current, and returns the phase currents at its end. A turning rotor's back-EMF
    /// drives the current; a stopped one drives none. This is how [`crate::motion`] tells whether the rotor
    /// turns before any pulse is applied.
    fn short(&mut self, duration: T) -> Result<PhaseCurrents<T>, Self::Error>;
}

impl<T, P: Probe<T> + ?Sized> Probe<T> for &mut P {
    type Error = P::Error;
    fn pulse(&mut self, vector: SwitchVector, duration: T) -> Result<PhaseCurrents<T>, Self::Error> {
        (**self).pulse(vector, duration)
    }
    fn decay(&mut self, timeout: T) -> Result<T, Self::Error> {
        (**self).decay(timeout)
    }
    fn short(&mut self, duration: T) -> Result<PhaseCurrents<T>, Self::Error> {
        (**self).short(duration)
    }
}
