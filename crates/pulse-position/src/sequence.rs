//! The pulse test as a state machine that the caller drives, one pulse at a time.
//!
//! A drive that runs from its PWM interrupt cannot block inside a [`crate::Probe`] call for a pulse and its
//! decay. [`DetectionSequence`] holds everything a detection in progress needs (no allocation, `Copy`): it
//! says which pulse to apply next ([`PulseRequest`]) and is handed the read-back later, on whatever call the
//! caller's hardware delivers it. [`Detector::detect`] is this same machine driven through a probe, so both
//! forms apply the same pulses in the same order and return bit-identical results.

use crate::polarity::Votes;
use crate::saliency::{PeakSet, SaliencyFit};
use crate::{
    AngleMethod, Detection, Detector, DetectorConfig, Error, PhaseCurrents, Saliency, Scalar, SwitchVector,
};
use core::convert::Infallible;

/// One pulse the caller must apply: `vector` for `duration` seconds from zero current, then the phase
/// currents sampled at its end, then the current brought back to zero within `decay_timeout` seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PulseRequest<T> {
    /// The switch state to apply.
    pub vector: SwitchVector,
    /// How long to apply it (s): [`DetectorConfig::short_pulse`] or [`DetectorConfig::long_pulse`].
    pub duration: T,
    /// The longest the decay after the pulse may take (s): [`DetectorConfig::decay_timeout`].
    pub decay_timeout: T,
}

/// What [`DetectionSequence::respond`] leads to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SequenceStep<T> {
    /// The test goes on with this pulse (the same as [`DetectionSequence::pending`] now returns).
    Pulse(PulseRequest<T>),
    /// The test is complete.
    Done(Detection<T>),
}

/// The pulse test in progress, driven by the caller without blocking: ask for the [`pending`] pulse, apply
/// it, and hand back what it measured with [`respond`], which names the next pulse or returns the result.
///
/// The sequence, the checks and their order are those of [`Detector::detect`] (which runs on this type):
/// the short-pulse sets, the saliency fit ([`Error::NoResponse`], [`Error::InsufficientSaliency`]), then the
/// long-pulse sets voting the polarity; every read-back is checked for [`Error::NotFinite`] and
/// [`Error::CurrentOutOfRange`]. After [`SequenceStep::Done`] or an error nothing is pending any more, the
/// outcome stays in [`outcome`], and further responses are refused with [`Error::Finished`].
///
/// [`pending`]: DetectionSequence::pending
/// [`respond`]: DetectionSequence::respond
/// [`outcome`]: DetectionSequence::outcome
///
/// ```
/// use pulse_position::{
///     DetectionSequence, Detector, DetectorConfig, Phase, PhaseCurrents, PulseRequest, SequenceStep,
/// };
///
/// /// Stands in for the inverter: a salient rotor with its d axis at 250°, seen as a peak along the pulsed
/// /// vector that varies with 2θ, and for the long (saturating) pulses with θ as well.
/// fn sample_at_pulse_end(req: &PulseRequest<f64>) -> PhaseCurrents<f64> {
///     let e = 250f64.to_radians() - req.vector.angle::<f64>();
///     let saturation = if req.duration > 100e-6 { 0.1 * e.cos() } else { 0.0 };
///     let i = req.duration / 30e-6 * (1.0 + 0.15 * (2.0 * e).cos() + saturation);
///     // The pulsed phase carries `i` along the vector; the other two phases share its return.
///     let s = if req.vector.is_positive() { i } else { -i };
///     match req.vector.phase() {
///         Phase::A => PhaseCurrents::new(s, -s / 2.0, -s / 2.0),
///         Phase::B => PhaseCurrents::new(-s / 2.0, s, -s / 2.0),
///         Phase::C => PhaseCurrents::new(-s / 2.0, -s / 2.0, s),
///     }
/// }
///
/// let mut test = DetectionSequence::new(Detector::new(DetectorConfig::default())?);
/// // Start-up code arms the one-pulse timer with the first request and returns.
/// let mut armed = test.pending();
/// let mut result = None;
/// // Each later interrupt finds the pulse over and its current decayed, and hands both back.
/// while let Some(pulse) = armed.take() {
///     match test.respond(sample_at_pulse_end(&pulse), 60e-6)? {
///         SequenceStep::Pulse(next) => armed = Some(next),
///         SequenceStep::Done(detection) => result = Some(detection),
///     }
/// }
/// let detection = result.expect("the loop ends on Done or an error");
/// assert_eq!(detection.pulses, test.total_pulses());
/// assert!((detection.angle().expect("decided") - 250f64.to_radians()).abs() < 1e-9);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionSequence<T> {
    detector: Detector<T>,
    stage: Stage<T>,
    pulses: u16,
    elapsed: T,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage<T> {
    /// Short pulses: the peaks so far, averaged per vector.
    Short {
        peaks: PeakSet<T>,
        at: Cursor,
    },
    /// Long pulses: the angle modulo π is known; each completed set of `peaks` adds a vote.
    Long {
        fit: SaliencyFit<T>,
        angle_mod_pi: T,
        votes: Votes<T>,
        peaks: [T; 6],
        at: Cursor,
    },
    Done(Detection<T>),
    Failed(Error<T, Infallible>),
}

/// Which pulse of which repeated set is pending.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cursor {
    set: u16,
    next: usize,
}

impl Cursor {
    const START: Cursor = Cursor { set: 0, next: 0 };

    /// Moves past the pending pulse of a set of `len`; `true` when that completed the set.
    fn step(&mut self, len: usize) -> bool {
        self.next += 1;
        if self.next < len {
            return false;
        }
        self.next = 0;
        self.set = self.set.saturating_add(1);
        true
    }
}

impl<T: Scalar> DetectionSequence<T> {
    /// A test about to start: [`DetectionSequence::pending`] is its first pulse.
    pub fn new(detector: Detector<T>) -> Self {
        let stage = Stage::Short { peaks: PeakSet::new(), at: Cursor::START };
        Self { detector, stage, pulses: 0, elapsed: T::zero() }
    }

    /// The detector whose configuration this test runs.
    pub fn detector(&self) -> &Detector<T> {
        &self.detector
    }

    /// The pulse to apply next; `None` once the test has finished or failed.
    pub fn pending(&self) -> Option<PulseRequest<T>> {
        let cfg = self.detector.config();
        let (vectors, at, duration) = match &self.stage {
            Stage::Short { at, .. } => (cfg.vectors.vectors(), at, cfg.short_pulse),
            Stage::Long { at, .. } => (cfg.polarity_rule.vectors(), at, cfg.long_pulse),
            Stage::Done(_) | Stage::Failed(_) => return None,
        };
        let vector = *vectors.get(at.next)?;
        Some(PulseRequest { vector, duration, decay_timeout: cfg.decay_timeout })
    }

    /// Hands back the result of the [`pending`](DetectionSequence::pending) pulse: the phase currents
    /// sampled at its end and the time its decay took (s, added to the test time as given).
    ///
    /// Returns the next pulse or the detection. The errors are those of [`Detector::detect`], checked in the
    /// same order: [`Error::NotFinite`] and [`Error::CurrentOutOfRange`] for this read-back, and after the
    /// last short pulse [`Error::NoResponse`] and [`Error::InsufficientSaliency`]. They end the test (kept in
    /// [`outcome`](DetectionSequence::outcome)); [`Error::Finished`] refuses a response when no pulse is
    /// pending and changes nothing. Hardware failures are the caller's to report: the test simply stops
    /// being driven.
    pub fn respond(
        &mut self,
        peak: PhaseCurrents<T>,
        decay_time: T,
    ) -> Result<SequenceStep<T>, Error<T, Infallible>> {
        let Some(request) = self.pending() else {
            return Err(Error::Finished);
        };
        let step = self.advance(request, peak, decay_time);
        if let Err(e) = &step {
            self.stage = Stage::Failed(*e);
        }
        step
    }

    /// Pulses responded to so far (saturating at `u16::MAX`).
    pub fn pulses(&self) -> u16 {
        self.pulses
    }

    /// Test time so far (s): the pulses responded to and their decays.
    pub fn elapsed(&self) -> T {
        self.elapsed
    }

    /// Pulses the whole test takes when it does not fail (saturating at `u16::MAX`): with
    /// [`DetectionSequence::pulses`], the progress of the test.
    pub fn total_pulses(&self) -> u16 {
        let cfg = self.detector.config();
        let sets = |repeats: u16, vectors: &[SwitchVector]| {
            repeats.saturating_mul(u16::try_from(vectors.len()).unwrap_or(u16::MAX))
        };
        sets(cfg.short_repeats, cfg.vectors.vectors())
            .saturating_add(sets(cfg.long_repeats, cfg.polarity_rule.vectors()))
    }

    /// The result once the test has finished or failed, `None` while it runs.
    pub fn outcome(&self) -> Option<Result<Detection<T>, Error<T, Infallible>>> {
        match self.stage {
            Stage::Done(detection) => Some(Ok(detection)),
            Stage::Failed(error) => Some(Err(error)),
            Stage::Short { .. } | Stage::Long { .. } => None,
        }
    }

    fn advance(
        &mut self,
        request: PulseRequest<T>,
        peak: PhaseCurrents<T>,
        decay_time: T,
    ) -> Result<SequenceStep<T>, Error<T, Infallible>> {
        // The pulse was applied whatever its read-back says, so it counts before it is judged; the two
        // additions stay separate so that the test time rounds as it always has.
        self.elapsed = self.elapsed + request.duration;
        self.pulses = self.pulses.saturating_add(1);
        self.elapsed = self.elapsed + decay_time;
        let along = self.checked(request.vector, peak)?;
        let cfg = *self.detector.config();
        match &mut self.stage {
            Stage::Short { peaks, at } => {
                peaks.add(request.vector, along);
                if at.step(cfg.vectors.vectors().len()) && at.set == cfg.short_repeats {
                    self.stage = long_stage(&cfg, peaks)?;
                }
            }
            Stage::Long { fit, angle_mod_pi, votes, peaks, at } => {
                peaks[request.vector.index()] = along;
                let rule = cfg.polarity_rule;
                if at.step(rule.vectors().len()) {
                    votes.add(rule.margin(peaks, *angle_mod_pi));
                    *peaks = [T::zero(); 6];
                    if at.set == cfg.long_repeats {
                        self.stage = Stage::Done(Detection {
                            angle_mod_pi: *angle_mod_pi,
                            polarity: votes.decide(rule, cfg.ambiguity_margin),
                            short: *fit,
                            method: cfg.angle_method,
                            vectors: cfg.vectors,
                            short_pulse: cfg.short_pulse,
                            saliency: cfg.saliency,
                            pulses: self.pulses,
                            test_time: self.elapsed,
                        });
                    }
                }
            }
            // `respond` only advances while a pulse is pending.
            Stage::Done(_) | Stage::Failed(_) => return Err(Error::Finished),
        }
        if let Stage::Done(detection) = self.stage {
            return Ok(SequenceStep::Done(detection));
        }
        // Both stages that run have a pulse pending: the vector lists are never empty.
        self.pending().map(SequenceStep::Pulse).ok_or(Error::Finished)
    }

    /// The current along `vector` from its read-back, once the read-back is known to be sane.
    fn checked(&self, vector: SwitchVector, i: PhaseCurrents<T>) -> Result<T, Error<T, Infallible>> {
        if !i.is_finite() {
            return Err(Error::NotFinite { vector });
        }
        let current = i.max_abs();
        let limit = self.detector.config().max_current;
        if current > limit {
            return Err(Error::CurrentOutOfRange { vector, current, limit });
        }
        Ok(vector.along(i))
    }
}

/// The angle modulo π from the completed short-pulse sets, and the long-pulse stage that follows it.
fn long_stage<T: Scalar>(
    cfg: &DetectorConfig<T>,
    peaks: &PeakSet<T>,
) -> Result<Stage<T>, Error<T, Infallible>> {
    // Both vector sets hold the three positive axes, so the fallback never applies; it keeps this total.
    let fit = peaks.axis_peaks().map(SaliencyFit::from_axis_peaks).unwrap_or(SaliencyFit {
        mean: T::zero(),
        modulation: T::zero(),
        angle_mod_pi: T::zero(),
        deltas: [T::zero(); 3],
    });
    if fit.mean.is_nan() || fit.mean < cfg.min_current {
        return Err(Error::NoResponse { mean: fit.mean, min: cfg.min_current });
    }
    if fit.saliency_ratio().is_nan() || fit.saliency_ratio() < cfg.min_saliency {
        return Err(Error::InsufficientSaliency { ratio: fit.saliency_ratio(), min: cfg.min_saliency });
    }
    let peak_axis = match cfg.angle_method {
        AngleMethod::ClosedForm => fit.angle_mod_pi,
        AngleMethod::Table => fit.table_angle(),
    };
    let angle_mod_pi = match cfg.saliency {
        Saliency::QAboveD => peak_axis,
        Saliency::DAboveQ => {
            let d = peak_axis + T::FRAC_PI_2();
            if d >= T::PI() { d - T::PI() } else { d }
        }
    };
    Ok(Stage::Long { fit, angle_mod_pi, votes: Votes::new(), peaks: [T::zero(); 6], at: Cursor::START })
}
