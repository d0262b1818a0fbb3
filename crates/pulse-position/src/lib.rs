//! Initial rotor position of a stopped salient-pole PMSM from voltage pulse tests.
//!
//! The method of Chbeb et al. (2009), checked and corrected:
//!
//! 1. **Short pulses** (default 30 µs, below saturation) on the phase axes: the peak current varies as
//!    `I0 + ΔI0·cos(2θ − 2φ)` because `Ld < Lq`, which gives θ modulo 180° in closed form
//!    ([`SaliencyFit`]) or, as in the paper, from a 15° detection table ([`table`]). The same peaks
//!    identify `Ld` and `Lq` ([`SaliencyFit::inductances`]).
//! 2. **Long pulses** (default 300 µs, saturating) decide the magnet polarity, θ̂ or θ̂ + 180°
//!    ([`PolarityRule`]), with a margin and an ambiguity verdict instead of a guess.
//!
//! Before either, [`motion`] tells from short-circuit currents whether the rotor turns at all, and if it
//! does, its angle and speed (to catch it instead of testing it).
//!
//! The [`Detector`] runs the sequence through a [`Probe`], the hardware seam: anything that can apply a
//! switch state (C1 C2 C3) for a given time and read back the phase currents. With the `sim` feature,
//! [`sim::SimProbe`] puts the `pmsm-model` simulator behind it. Code that cannot block for the test (a PWM
//! interrupt) drives the same sequence itself, one [`PulseRequest`] at a time, with [`DetectionSequence`].
//!
//! Conventions: θ is the electrical angle of the d axis (magnet north) from the phase-a axis; the phase axes
//! are a 0°, b +120°, c −120°; (100) lies on +a, (010) on +b, (001) on +c. Scalars are `f32` or `f64`; the
//! crate is `no_std` without its default `std` feature (enable `libm` then).
//!
//! ```
//! use pulse_position::{SaliencyFit, SwitchVector};
//! // Phase-axis peaks of a machine with its d axis at 35° (mod 180°).
//! let th = 35f64.to_radians();
//! let p = SwitchVector::PHASE_AXES.map(|v| 1.0 + 0.15 * (2.0 * (th - v.angle::<f64>())).cos());
//! let fit = SaliencyFit::from_axis_peaks(p);
//! assert!((fit.angle_mod_pi - th).abs() < 1e-12);
//! ```
#![cfg_attr(not(feature = "std"), no_std)]

mod detector;
pub mod fit;
pub mod motion;
pub mod polarity;
mod probe;
pub mod saliency;
mod sequence;
#[cfg(feature = "sim")]
pub mod sim;
pub mod table;
mod vector;

pub use detector::{AngleMethod, Detection, Detector, DetectorConfig, Error, Saliency, VectorSet};
pub use fit::PulseFit;
pub use pmsm_model::FieldError;
pub use polarity::{Polarity, PolarityDecision, PolarityRule};
pub use probe::{Probe, ProbeError, ProbeErrorKind};
pub use saliency::{IdentifyError, Inductances, PeakSet, SaliencyFit};
pub use sequence::{DetectionSequence, PulseRequest, SequenceStep};
pub use vector::{Phase, PhaseCurrents, SwitchVector};

use num_traits::{Float, FloatConst};

/// The scalar the crate is generic over: `f32` or `f64` (any [`Float`] + [`FloatConst`]).
pub trait Scalar: Float + FloatConst + core::fmt::Debug {}

impl<T: Float + FloatConst + core::fmt::Debug> Scalar for T {}

/// `√3/2`, the sine of 120°.
pub(crate) const HALF_SQRT_3: f64 = 0.866_025_403_784_438_6;

/// An `f64` constant in `T` (exact for `f64`, rounded for `f32`; never fails for either).
pub(crate) fn of<T: Scalar>(x: f64) -> T {
    <T as num_traits::NumCast>::from(x).unwrap_or_else(T::nan)
}

// The README's examples run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
