//! The detection sequence: short pulses for θ modulo 180°, long pulses for the polarity, one result.

use crate::saliency::{IdentifyError, Inductances, SaliencyFit, to_f64};
use crate::{
    DetectionSequence, FieldError, Polarity, PolarityDecision, PolarityRule, Probe, Scalar, SequenceStep,
    SwitchVector, of,
};
use core::convert::Infallible;
use core::fmt;

/// How θ modulo 180° is computed from the short-pulse peaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum AngleMethod {
    /// The closed form `θ = ½·atan2(√3/2·(Ic − Ib), Ia − (Ib + Ic)/2)` (exact for a linear machine).
    #[default]
    ClosedForm,
    /// The paper's table method: the centre of the 15° sector from [`crate::table::SECTOR_TABLE`].
    Table,
}

/// Which rotor axis has the smaller inductance and so draws the larger short-pulse peak.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Saliency {
    /// `Lq > Ld`: the interior-magnet machine of the paper; the largest peak lies on the d axis.
    #[default]
    QAboveD,
    /// `Ld > Lq` (inverse saliency, some flux-concentrating rotors): the largest peak lies on the q
    /// axis, and the d axis 90° from it.
    DAboveQ,
}

/// Which vectors the short-pulse sets use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum VectorSet {
    /// (100), (010), (001) only — the paper's three test vectors.
    PhaseAxes,
    /// All six, opposite vectors averaged (cancels the magnet-bias term and sensor offsets).
    #[default]
    All,
}

impl VectorSet {
    /// The vectors of one set, in the order they are applied.
    pub const fn vectors(self) -> &'static [SwitchVector] {
        use SwitchVector::*;
        match self {
            VectorSet::PhaseAxes => &SwitchVector::PHASE_AXES,
            VectorSet::All => &[V100, V011, V010, V101, V001, V110],
        }
    }
}

/// Settings of the detection sequence. [`DetectorConfig::default`] is the paper's test (30 µs and 300 µs
/// pulses) with the robust polarity rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorConfig<T> {
    /// Short (non-saturating) pulse time `Tc` (s). Default 30 µs.
    pub short_pulse: T,
    /// Long (saturating) pulse time `TL` (s). Default 300 µs.
    pub long_pulse: T,
    /// Short-pulse sets averaged. Default 2.
    pub short_repeats: u16,
    /// Long-pulse sets, each one polarity vote. Default 3.
    pub long_repeats: u16,
    /// Longest wait for the current to decay after a pulse (s). Default 2 ms.
    pub decay_timeout: T,
    /// Vectors of the short-pulse sets. Default all six.
    pub vectors: VectorSet,
    /// Closed form or table. Default closed form.
    pub angle_method: AngleMethod,
    /// Polarity rule. Default opposite pairs.
    pub polarity_rule: PolarityRule,
    /// Which axis the largest short-pulse peak marks. Default `Lq > Ld`.
    pub saliency: Saliency,
    /// Any read-back phase current above this (A) aborts the test. Default 15 A.
    pub max_current: T,
    /// A mean short-pulse peak below this (A) means no winding responds. Default 0.1 A.
    pub min_current: T,
    /// A saliency ratio `ΔI0/I0` below this means the angle cannot be read from saliency. Default 0.02.
    pub min_saliency: T,
    /// Mean polarity margin below which the polarity is reported ambiguous. Default 0.05.
    pub ambiguity_margin: T,
}

impl<T: Scalar> Default for DetectorConfig<T> {
    fn default() -> Self {
        Self {
            short_pulse: of(30e-6),
            long_pulse: of(300e-6),
            short_repeats: 2,
            long_repeats: 3,
            decay_timeout: of(2e-3),
            vectors: VectorSet::All,
            angle_method: AngleMethod::ClosedForm,
            polarity_rule: PolarityRule::OppositePairs,
            saliency: Saliency::QAboveD,
            max_current: of(15.0),
            min_current: of(0.1),
            min_saliency: of(0.02),
            ambiguity_margin: of(0.05),
        }
    }
}

/// Why a detection failed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Error<T, E> {
    /// The probe failed while applying `vector` (or while waiting for the decay after it).
    Probe {
        /// The vector being pulsed.
        vector: SwitchVector,
        /// The probe's error.
        error: E,
    },
    /// A read-back phase current exceeded [`DetectorConfig::max_current`].
    CurrentOutOfRange {
        /// The vector that drove it.
        vector: SwitchVector,
        /// The largest absolute phase current (A).
        current: T,
        /// The limit (A).
        limit: T,
    },
    /// The probe returned a NaN or infinite current.
    NotFinite {
        /// The vector pulsed.
        vector: SwitchVector,
    },
    /// The short pulses drew almost no current: open winding, no DC link, or a broken current sensor.
    NoResponse {
        /// Mean short-pulse peak (A).
        mean: T,
        /// [`DetectorConfig::min_current`] (A).
        min: T,
    },
    /// The peaks do not vary enough with the vector to read the angle from saliency.
    InsufficientSaliency {
        /// Measured `ΔI0 / I0`.
        ratio: T,
        /// [`DetectorConfig::min_saliency`].
        min: T,
    },
    /// [`DetectionSequence::respond`] was called with no pulse pending: the test had already finished or
    /// failed. Nothing changed; [`DetectionSequence::outcome`] still holds the result.
    Finished,
}

impl<T> Error<T, Infallible> {
    /// This error as an `Error<T, E>` for any probe error type `E`: the errors of a [`DetectionSequence`]
    /// never come from a probe, so they fit into the error of a caller that also reports its hardware's.
    pub fn widen<E>(self) -> Error<T, E> {
        match self {
            Error::Probe { error, .. } => match error {},
            Error::CurrentOutOfRange { vector, current, limit } => {
                Error::CurrentOutOfRange { vector, current, limit }
            }
            Error::NotFinite { vector } => Error::NotFinite { vector },
            Error::NoResponse { mean, min } => Error::NoResponse { mean, min },
            Error::InsufficientSaliency { ratio, min } => Error::InsufficientSaliency { ratio, min },
            Error::Finished => Error::Finished,
        }
    }
}

impl<T: fmt::Debug, E: fmt::Debug> fmt::Display for Error<T, E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Probe { vector, error } => write!(f, "probe failed on vector {vector}: {error:?}"),
            Error::CurrentOutOfRange { vector, current, limit } => {
                write!(f, "vector {vector} drove {current:?} A, above the {limit:?} A limit")
            }
            Error::NotFinite { vector } => write!(f, "vector {vector} returned a non-finite current"),
            Error::NoResponse { mean, min } => {
                write!(f, "mean short-pulse peak {mean:?} A is below {min:?} A")
            }
            Error::InsufficientSaliency { ratio, min } => {
                write!(f, "saliency ratio {ratio:?} is below {min:?}: the angle cannot be read")
            }
            Error::Finished => write!(f, "the detection has already finished: no pulse is pending"),
        }
    }
}

impl<T: fmt::Debug, E: fmt::Debug> core::error::Error for Error<T, E> {}

/// The outcome of a detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection<T> {
    /// θ modulo π in [0, π), from the short pulses.
    pub angle_mod_pi: T,
    /// The polarity decision from the long pulses.
    pub polarity: PolarityDecision<T>,
    /// The fit of the short-pulse peaks (mean, modulation, deltas).
    pub short: SaliencyFit<T>,
    /// The method that produced [`Detection::angle_mod_pi`].
    pub method: AngleMethod,
    /// The vectors used for the short pulses.
    pub vectors: VectorSet,
    /// The short-pulse time used (s), kept for [`Detection::inductances`].
    pub short_pulse: T,
    /// Which axis the largest short-pulse peak was taken to mark.
    pub saliency: Saliency,
    /// Pulses applied.
    pub pulses: u16,
    /// Total test time: pulses plus decay waits (s).
    pub test_time: T,
}

impl<T: Scalar> Detection<T> {
    /// The electrical angle of the magnet north in [0, 2π), or `None` when the polarity is ambiguous.
    pub fn angle(&self) -> Option<T> {
        match self.polarity.polarity {
            Polarity::AsEstimated => Some(self.angle_mod_pi),
            Polarity::Flipped => Some(self.angle_mod_pi + T::PI()),
            Polarity::Ambiguous => None,
        }
    }

    /// Ld and Lq from the short pulses, for DC-link voltage `dc_voltage` (V) and stator resistance
    /// `resistance` (Ω, 0 to ignore the resistive drop). See [`SaliencyFit::inductances`].
    pub fn inductances(&self, dc_voltage: T, resistance: T) -> Result<Inductances<T>, IdentifyError> {
        let l = self.short.inductances(self.short_pulse, dc_voltage, resistance)?;
        Ok(match self.saliency {
            Saliency::QAboveD => l,
            // The fit's larger admittance lies on q.
            Saliency::DAboveQ => Inductances { ld: l.lq, lq: l.ld },
        })
    }
}

/// Runs the pulse test through a [`Probe`].
///
/// ```
/// use pulse_position::{Detector, DetectorConfig, PhaseCurrents, Polarity, Probe, SwitchVector};
///
/// /// Closed-form standstill response of a linear salient machine, plus a magnet-bias term for long pulses.
/// struct Analytic { theta: f64 }
/// impl Probe<f64> for Analytic {
///     type Error = core::convert::Infallible;
///     fn pulse(&mut self, v: SwitchVector, t: f64) -> Result<PhaseCurrents<f64>, Self::Error> {
///         let (ld, lq, vp) = (5.47e-3, 7.58e-3, 2.0 / 3.0 * 316.0);
///         let e = self.theta - v.angle::<f64>();
///         let sat = if t > 100e-6 { 0.15 * e.cos() } else { 0.0 };
///         let along = vp * t * ((1.0 + sat) * e.cos().powi(2) / ld + e.sin().powi(2) / lq);
///         let across = vp * t * (1.0 / ld - 1.0 / lq) * e.sin() * e.cos();
///         // Current vector at angle(v) + atan(across/along): back to phase currents.
///         let (s, c) = v.angle::<f64>().sin_cos();
///         let (al, be) = (along * c + across * s, along * s - across * c);
///         let k = 0.5 * 3f64.sqrt();
///         Ok(PhaseCurrents::new(al, -0.5 * al + k * be, -0.5 * al - k * be))
///     }
///     fn decay(&mut self, _timeout: f64) -> Result<f64, Self::Error> { Ok(50e-6) }
///     fn short(&mut self, _t: f64) -> Result<PhaseCurrents<f64>, Self::Error> {
///         Ok(PhaseCurrents::new(0.0, 0.0, 0.0))
///     }
/// }
/// let det = Detector::new(DetectorConfig::default()).unwrap();
/// let r = det.detect(&mut Analytic { theta: 4.0 }).unwrap();
/// assert_eq!(r.polarity.polarity, Polarity::Flipped);
/// assert!((r.angle().unwrap() - 4.0).abs() < 1e-9);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detector<T> {
    config: DetectorConfig<T>,
}

impl<T: Scalar> Detector<T> {
    /// Validates the configuration.
    pub fn new(config: DetectorConfig<T>) -> Result<Self, FieldError> {
        positive("short_pulse", config.short_pulse)?;
        positive("long_pulse", config.long_pulse)?;
        positive("decay_timeout", config.decay_timeout)?;
        positive("max_current", config.max_current)?;
        non_negative("min_current", config.min_current)?;
        non_negative("min_saliency", config.min_saliency)?;
        non_negative("ambiguity_margin", config.ambiguity_margin)?;
        for (field, n) in [("short_repeats", config.short_repeats), ("long_repeats", config.long_repeats)] {
            if n == 0 {
                return Err(FieldError::new(field, 0.0, "at least 1"));
            }
        }
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &DetectorConfig<T> {
        &self.config
    }

    /// Runs the whole test: short-pulse sets, the angle modulo 180°, long-pulse sets, the polarity.
    ///
    /// Blocks for the whole test (about 12 ms with the defaults). [`DetectionSequence`] is the same test for
    /// a caller that cannot block; this drives it through `probe`, one pulse and one decay per request.
    pub fn detect<P: Probe<T>>(&self, probe: &mut P) -> Result<Detection<T>, Error<T, P::Error>> {
        let mut test = DetectionSequence::new(*self);
        let mut request = test.pending().ok_or(Error::Finished)?;
        loop {
            let vector = request.vector;
            let i = probe.pulse(vector, request.duration).map_err(|error| Error::Probe { vector, error })?;
            let waited =
                probe.decay(request.decay_timeout).map_err(|error| Error::Probe { vector, error })?;
            match test.respond(i, waited).map_err(Error::widen)? {
                SequenceStep::Pulse(next) => request = next,
                SequenceStep::Done(detection) => return Ok(detection),
            }
        }
    }
}

fn positive<T: Scalar>(field: &'static str, x: T) -> Result<(), FieldError> {
    if x > T::zero() && x.is_finite() {
        Ok(())
    } else {
        Err(FieldError::new(field, to_f64(x), "positive and finite"))
    }
}

fn non_negative<T: Scalar>(field: &'static str, x: T) -> Result<(), FieldError> {
    if x >= T::zero() && x.is_finite() {
        Ok(())
    } else {
        Err(FieldError::new(field, to_f64(x), "non-negative and finite"))
    }
}
