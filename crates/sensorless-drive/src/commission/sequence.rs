//! The whole commissioning sequence, from what a user knows to an identified motor.
//!
//! [`Commissioning`] starts from the [`Nameplate`] (pole pairs, current limit, speed limit, the control
//! and carrier periods and the current sensor's noise) and the DC link the board measures. Like the
//! drive's pulse test it is driven one call per sampling instant with the board's [`Sample`] and answers
//! with the [`Command`] for the power stage, so it runs on hardware through the same board seam
//! (`Drive::service` applies the same commands). Its stages, in order ([`CommissionStage`]):
//!
//! 1. **Size**: pulses of the three phase axes from 10 µs, doubling until the largest peak reaches 5 %
//!    of the current limit. Their peaks give first inductances (the pulse test's fit with no
//!    resistance), from which the pulse test is fitted (`pulse_position::DetectorConfig::fitted`, with the
//!    long pulse aimed at 70 % of the limit and the resistance guessed from a resistive limit of ten
//!    current limits: the guess only bends the pulses' RL curve).
//! 2. **Detect**: the fitted pulse test, with twelve short-pulse sets averaged: the d axis with its
//!    polarity, and the short pulses' peaks that give `Ld` and `Lq`. A rotor with less than 5 % of
//!    saliency (a surface-magnet rotor) has no angle to read: it is aligned instead
//!    ([`crate::align`], half the current limit, the swing damped with a gain from the winding since
//!    `J` is not known yet), and [`CommissionReport::alignment`] says so. The alignment turns the
//!    rotor by up to 180° electrical, by design.
//! 3. **Staircase** ([`super::staircase`]): `Rs` and the inverter's voltage error at standstill along the
//!    detected axis; the short pulses' peaks then give `Ld` and `Lq` with the measured `Rs`.
//! 4. **Spin** ([`super::flux::OpenLoopStart`]): an I–f start at 30 % of the current limit to 15 % of
//!    the speed limit in 0.5 s, held 0.15 s, with the dead-time compensation set from the staircase.
//! 5. **Flux** ([`super::flux::FluxFromShorts`]): the gates opened, then ten shorts: `ψf`, the speed
//!    and the angle.
//! 6. **Mechanics** ([`super::mechanics`]): the EKF on the identified `Rs`, `Ld`, `Lq`, `ψf`, seeded
//!    from the shorts; q-current segments of 10 % of the limit (coast, accelerate to 35 % of the speed
//!    limit, coast, brake) give `J` and `B`; then it brakes to a tenth of the spin speed and opens the
//!    gates, leaving the rotor coasting slowly.
//!
//! Each stage's time is kept ([`Commissioning::stage_times`]).

use foc_controller::seams::CurrentControlError;
use foc_controller::{
    CurrentController, CurrentInput, DeadTimeCompensation, FocConfig, FocController, FocOutput, Machine,
    Tuning,
};
use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::error::check;
use pmsm_model::frames::{AlphaBeta, Dq, wrap_2pi};
use pmsm_model::params::{MotorParams, MotorSpec};
use pulse_position::{
    Detection, DetectionSequence, Detector, DetectorConfig, PhaseCurrents, ProbeErrorKind, PulseFit,
    PulseRequest, SaliencyFit, SequenceStep, SwitchVector,
};

use super::flux::{FluxEstimate, FluxFromShorts, OpenLoopStart, ShortReading};
use super::mechanics::{MechanicsEstimate, MechanicsFit};
use super::staircase::{StaircaseEstimate, StaircaseMeasurement, StaircaseSettings};
use crate::align::{Alignment, AlignmentReport, AlignmentSettings};
use crate::drive::{Command, PulseResponse, Sample};
use crate::estimator::{EkfEstimator, Estimator, EstimatorError, EstimatorErrorKind, EstimatorInput, Seed};
use crate::fault::FaultReason;
use crate::model::{EkfTuning, PmsmModel, Scalar};
use crate::protection::current_fault;

/// What the user knows before commissioning.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nameplate<T> {
    /// Pole pairs.
    pub pole_pairs: u32,
    /// Current limit (A, peak phase current).
    pub max_current: T,
    /// Speed limit (rpm, mechanical).
    pub max_speed_rpm: T,
    /// Control period `Ts` (s).
    pub sample_time: T,
    /// PWM carrier frequency (Hz).
    pub pwm_frequency: T,
    /// Noise of each phase-current reading (A rms).
    pub noise_rms: T,
    /// The current sensor's quantisation step (A).
    pub lsb: T,
}

impl<T: Scalar> Nameplate<T> {
    /// Checks every field; the error names it.
    ///
    /// ```
    /// use sensorless_drive::commission::Nameplate;
    /// let mut n = Nameplate { pole_pairs: 5, max_current: 15.0, max_speed_rpm: 4000.0, sample_time: 500e-6,
    ///                         pwm_frequency: 5e3, noise_rms: 0.02, lsb: 40.0 / 4096.0 };
    /// assert!(n.validate().is_ok());
    /// n.max_current = -1.0;
    /// assert_eq!(n.validate().unwrap_err().field, "max_current");
    /// ```
    ///
    /// # Errors
    /// No pole pair, or a limit, period or frequency that is not finite and positive, or a noise or step
    /// that is negative.
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.pole_pairs == 0 {
            return Err(FieldError::new("pole_pairs", 0.0, ">= 1"));
        }
        let positive = |x: T| x > T::zero();
        check("max_current", self.max_current, positive, "finite and > 0 A")?;
        check("max_speed_rpm", self.max_speed_rpm, positive, "finite and > 0 rpm")?;
        check("sample_time", self.sample_time, positive, "finite and > 0 s")?;
        check("pwm_frequency", self.pwm_frequency, positive, "finite and > 0 Hz")?;
        check("noise_rms", self.noise_rms, |x| x >= T::zero(), "finite and >= 0 A")?;
        check("lsb", self.lsb, |x| x >= T::zero(), "finite and >= 0 A")?;
        Ok(())
    }

    fn np(&self) -> T {
        T::of(f64::from(self.pole_pairs))
    }

    /// The speed limit in electrical rad/s.
    pub fn max_speed(&self) -> T {
        self.max_speed_rpm * T::of(core::f64::consts::PI / 30.0) * self.np()
    }

    /// The overcurrent trip during commissioning (A): 1.2 current limits, as the drive's.
    pub fn overcurrent(&self) -> T {
        T::of(1.2) * self.max_current
    }
}

/// The stages, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommissionStage {
    /// Pulses that find the winding's scale.
    Size,
    /// The fitted pulse test.
    Detect,
    /// Rs and the inverter's voltage error at standstill.
    Staircase,
    /// The I–f start.
    Spin,
    /// Shorts of the turning rotor: ψf.
    Flux,
    /// Torque segments with the sensorless loop: J and B.
    Mechanics,
    /// Finished: [`Commissioning::report`].
    Done,
    /// Stopped: [`Commissioning::failure`].
    Failed,
}

impl CommissionStage {
    /// The measuring stages, in order ([`Commissioning::stage_times`] follows it).
    pub const MEASURING: [CommissionStage; 6] = [
        CommissionStage::Size,
        CommissionStage::Detect,
        CommissionStage::Staircase,
        CommissionStage::Spin,
        CommissionStage::Flux,
        CommissionStage::Mechanics,
    ];

    /// The stage's name as outputs spell it.
    pub fn name(self) -> &'static str {
        match self {
            CommissionStage::Size => "size",
            CommissionStage::Detect => "detect",
            CommissionStage::Staircase => "staircase",
            CommissionStage::Spin => "spin",
            CommissionStage::Flux => "flux",
            CommissionStage::Mechanics => "mechanics",
            CommissionStage::Done => "done",
            CommissionStage::Failed => "failed",
        }
    }

    /// Whether the rotor is meant to stand still in this stage (the electrical tests).
    pub fn at_standstill(self) -> bool {
        matches!(self, CommissionStage::Size | CommissionStage::Detect | CommissionStage::Staircase)
    }
}

/// Why commissioning stopped (plain data).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommissionFailure<T> {
    /// The sizing pulses reached no readable current even at their longest: `peak` (A) at `duration`.
    Sizing {
        /// The largest peak (A).
        peak: T,
        /// The longest pulse tried (s).
        duration: T,
    },
    /// The board could not apply a pulse or short.
    Probe(ProbeErrorKind),
    /// The pulse test failed; `InsufficientSaliency` means a rotor without saliency (surface magnets):
    /// the angle cannot be read at standstill and an alignment start is needed instead.
    Detection(pulse_position::Error<T, core::convert::Infallible>),
    /// The pulse test could not decide the magnet polarity.
    AmbiguousPolarity {
        /// The polarity margin.
        margin: T,
    },
    /// A check or measurement failed (overcurrent, a bad sample, the controller, the staircase).
    Fault(FaultReason<T>),
    /// A setting derived from the measurements was refused: the field and value.
    Config(FieldError),
    /// The shorts gave no flux (the rotor did not follow the I–f start).
    Flux {
        /// Shorts read.
        shorts: usize,
    },
    /// The estimator refused a step.
    Estimator(EstimatorErrorKind),
    /// The torque segments gave no positive inertia.
    Mechanics,
}

/// Everything commissioning identified, each with its standard deviation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommissionReport<T> {
    /// The pulse test. On a rotor without saliency its angle means nothing, and
    /// [`alignment`](Self::alignment) set the angle instead; its short pulses still give `Ld` and `Lq`.
    pub detection: Detection<T>,
    /// The alignment that set the rotor's angle on a rotor without saliency (`None` on a salient one).
    pub alignment: Option<AlignmentReport<T>>,
    /// Rs and the inverter's voltage error.
    pub staircase: StaircaseEstimate<T>,
    /// The equivalent dead time handed to the compensation (s) and its standard deviation.
    pub dead_time: (T, T),
    /// d-axis inductance (H) and its standard deviation.
    pub ld: (T, T),
    /// q-axis inductance (H) and its standard deviation.
    pub lq: (T, T),
    /// The flux measurement.
    pub flux: FluxEstimate<T>,
    /// The mechanical fit.
    pub mechanics: MechanicsEstimate<T>,
    /// Pole pairs (as told).
    pub pole_pairs: u32,
}

impl<T: Scalar> CommissionReport<T> {
    /// The identified motor.
    ///
    /// # Errors
    /// A value the motor model refuses, named (`rs`, `ld`, ...).
    pub fn motor(&self) -> Result<MotorParams<T>, FieldError> {
        MotorParams::new(MotorSpec {
            pole_pairs: self.pole_pairs,
            rs: self.staircase.rs,
            ld: self.ld.0,
            lq: self.lq.0,
            psi_f: self.flux.psi_f,
            inertia: self.mechanics.inertia,
            friction: self.mechanics.friction,
            leakage: T::zero(),
        })
    }
}

/// Fraction of the current limit the sizing pulses must reach.
const SIZE_PEAK: f64 = 0.05;
/// The first sizing pulse (s) and the longest (s).
const SIZE_PULSES: (f64, f64) = (10e-6, 2e-3);
/// Long-pulse sets of the pulse test. Each set of opposite pulses leaves the rotor turned by the same
/// amount in the same direction (a pulse's torque impulse coasts until its opposite arrives), so the
/// movement grows with their number: with the drive's three sets the 2.2 kW motor turned 1.15°
/// mechanical in the pulse test alone, with one 0.40°. At 60 to 75 % of the limit against 20 mA of
/// noise, one set decides the polarity with a wide margin.
const LONG_SETS: u16 = 1;
/// Below this ratio of the short pulses' modulation to their mean the rotor is aligned instead of read:
/// two and a half times the pulse test's floor (2 %), because a surface-magnet rotor's few per cent of
/// saliency, with the sensor's noise and the magnet's saturation on top, read 1.4 to 2.2 % over eight
/// angles of the surface-PM preset (1.7 % from its inductances), while the salient presets have 16 % and
/// more.
const MIN_SALIENCY: f64 = 0.05;
/// Short-pulse sets of the pulse test, averaged. `Ld` and `Lq` come from their peaks, `ψf` through
/// `Lq` from the shorts, and `J` through `ψf` from the torque: with the paper's two sets the sensor's
/// noise left `Lq` 3.7 % off at some angles on the 2.2 kW motor, and `ψf` and `J` followed (3.9 %,
/// 5.8 %). Twelve sets take a few milliseconds more and hardly turn the rotor (opposite pulses, 10 %
/// of the rated current); the drive's start averages more ([`crate::inductance::SHORT_SETS`]), since
/// its estimator has nothing else to learn `Lq` from.
const SHORT_SETS: u16 = 12;
/// The I–f current (of the limit), speed (of the speed limit), ramp and hold (s).
const SPIN: (f64, f64, f64, f64) = (0.3, 0.15, 0.5, 0.15);
/// Shorts of the flux stage, and the current each aims at (of the limit).
const SHORTS: (usize, f64) = (10, 0.15);
/// Periods with the gates open before the shorts.
const RELEASE_PERIODS: usize = 2;
/// The q current of the torque segments (of the limit), the speed they accelerate to (of the speed
/// limit), coast time, longest torque segment, and the time skipped at each segment's start (s).
const MECHANICS: (f64, f64, f64, f64, f64) = (0.1, 0.35, 0.15, 0.5, 0.02);

#[derive(Debug, Clone, Copy)]
struct Identified<T: Scalar> {
    detection: Detection<T>,
    /// The alignment that set the rotor's angle, on a rotor without saliency.
    aligned: Option<AlignmentReport<T>>,
    staircase: Option<StaircaseEstimate<T>>,
    dead_time: (T, T),
    ld: (T, T),
    lq: (T, T),
    flux: Option<FluxEstimate<T>>,
}

impl<T: Scalar> Identified<T> {
    /// The rotor's electrical angle at standstill: the alignment's, else the pulse test's.
    fn rotor_angle(&self) -> T {
        self.aligned
            .map(|a| a.angle)
            .or_else(|| self.detection.angle())
            .unwrap_or(self.detection.angle_mod_pi)
    }
}

#[derive(Debug, Clone, Copy)]
enum Stage<T: Scalar> {
    Size {
        duration: T,
        axis: usize,
        peaks: [T; 3],
        issued: bool,
    },
    Detect {
        test: DetectionSequence<T>,
        issued: bool,
    },
    /// The carrier restart after a test, then `next`.
    Resync {
        next: Next,
    },
    /// A rotor without saliency turned onto a known angle.
    Align(Alignment<T>),
    Staircase(StaircaseMeasurement<T>),
    Spin {
        t: T,
        theta: T,
    },
    Release {
        left: usize,
    },
    /// The first short sizes the others (`flux` is `None` until then).
    Flux {
        flux: Option<FluxFromShorts<T>>,
        issued: bool,
        next_at: T,
    },
    Mechanics {
        segment: usize,
        t_segment: T,
        seeded: bool,
    },
    Done,
    Failed,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Next {
    Align,
    Staircase,
    Mechanics,
}

/// The commissioning sequence in progress (see the module documentation).
#[derive(Debug, Clone)]
pub struct Commissioning<T: Scalar> {
    nameplate: Nameplate<T>,
    stage: Stage<T>,
    clock: T,
    /// The stage that issued the last command: the next sample's `dt` is its time.
    last: CommissionStage,
    times: [T; 6],
    detector: Option<DetectorConfig<T>>,
    identified: Option<Identified<T>>,
    foc: Option<FocController<T, CurrentController<T>>>,
    ekf: Option<EkfEstimator<T, PmsmModel<T>, 4>>,
    /// The mean αβ voltage commanded for the period being driven.
    commanded: Option<AlphaBeta<T>>,
    mechanics: MechanicsFit<T>,
    report: Option<CommissionReport<T>>,
    failure: Option<CommissionFailure<T>>,
}

impl<T: Scalar> Commissioning<T> {
    /// A sequence about to start with its first sizing pulse.
    ///
    /// # Errors
    /// A [`Nameplate`] field out of range, named.
    pub fn new(nameplate: Nameplate<T>) -> Result<Self, FieldError> {
        nameplate.validate()?;
        Ok(Self {
            nameplate,
            stage: Stage::Size {
                duration: T::of(SIZE_PULSES.0),
                axis: 0,
                peaks: [T::zero(); 3],
                issued: false,
            },
            clock: T::zero(),
            last: CommissionStage::Size,
            times: [T::zero(); 6],
            detector: None,
            identified: None,
            foc: None,
            ekf: None,
            commanded: None,
            mechanics: MechanicsFit::new(),
            report: None,
            failure: None,
        })
    }

    /// The stage now.
    pub fn stage(&self) -> CommissionStage {
        match self.stage {
            Stage::Size { .. } => CommissionStage::Size,
            Stage::Detect { .. }
            | Stage::Align(_)
            | Stage::Resync { next: Next::Align | Next::Staircase } => CommissionStage::Detect,
            Stage::Staircase(_) => CommissionStage::Staircase,
            Stage::Spin { .. } => CommissionStage::Spin,
            Stage::Release { .. } | Stage::Flux { .. } | Stage::Resync { next: Next::Mechanics } => {
                CommissionStage::Flux
            }
            Stage::Mechanics { .. } => CommissionStage::Mechanics,
            Stage::Done => CommissionStage::Done,
            Stage::Failed => CommissionStage::Failed,
        }
    }

    /// Time spent in each of [`CommissionStage::MEASURING`] so far (s).
    pub fn stage_times(&self) -> [T; 6] {
        self.times
    }

    /// The pulse test as fitted by the sizing stage.
    pub fn detector(&self) -> Option<&DetectorConfig<T>> {
        self.detector.as_ref()
    }

    /// The result, once [`CommissionStage::Done`].
    pub fn report(&self) -> Option<&CommissionReport<T>> {
        self.report.as_ref()
    }

    /// Why it stopped, once [`CommissionStage::Failed`].
    pub fn failure(&self) -> Option<&CommissionFailure<T>> {
        self.failure.as_ref()
    }

    /// One call per sampling instant: the board's sample in, the command for the power stage out. Once
    /// done or failed, the gates stay off. Never panics; a bad input is a failure.
    pub fn step(&mut self, s: &Sample<T>) -> Command<T> {
        if let Some(k) = CommissionStage::MEASURING.iter().position(|st| *st == self.last) {
            self.times[k] += s.dt;
        }
        self.clock += s.dt;
        let command = match self.stage_step(s) {
            Ok(c) => c,
            Err(f) => {
                self.failure = Some(f);
                self.stage = Stage::Failed;
                Command::Disable
            }
        };
        self.last = self.stage();
        command
    }

    fn fail_on_current(&self, s: &Sample<T>) -> Result<(), CommissionFailure<T>> {
        match current_fault(s.currents, self.nameplate.overcurrent()) {
            Some(reason) => Err(CommissionFailure::Fault(reason)),
            None => Ok(()),
        }
    }

    fn stage_step(&mut self, s: &Sample<T>) -> Result<Command<T>, CommissionFailure<T>> {
        let n = self.nameplate;
        match self.stage {
            Stage::Size { duration, axis, mut peaks, issued } => {
                let vector = SwitchVector::PHASE_AXES[axis];
                let request =
                    |duration| Command::Pulse(PulseRequest { vector, duration, decay_timeout: T::of(20e-3) });
                let Some(peak) = answered(s, issued)? else {
                    self.stage = Stage::Size { duration, axis, peaks, issued: true };
                    return Ok(request(duration));
                };
                let along = [peak.a, peak.b, peak.c][axis];
                if !Float::is_finite(along) || Float::abs(along) > T::of(0.5) * n.max_current {
                    return Err(CommissionFailure::Sizing { peak: along, duration });
                }
                peaks[axis] = along;
                if axis < 2 {
                    let vector = SwitchVector::PHASE_AXES[axis + 1];
                    self.stage = Stage::Size { duration, axis: axis + 1, peaks, issued: true };
                    return Ok(Command::Pulse(PulseRequest {
                        vector,
                        duration,
                        decay_timeout: T::of(20e-3),
                    }));
                }
                let largest = peaks.iter().fold(T::zero(), |m, p| Float::max(m, *p));
                if largest < T::of(SIZE_PEAK) * n.max_current {
                    let longer = duration + duration;
                    if longer > T::of(SIZE_PULSES.1) {
                        return Err(CommissionFailure::Sizing { peak: largest, duration });
                    }
                    let first = SwitchVector::PHASE_AXES[0];
                    self.stage = Stage::Size { duration: longer, axis: 0, peaks, issued: true };
                    return Ok(Command::Pulse(PulseRequest {
                        vector: first,
                        duration: longer,
                        decay_timeout: T::of(20e-3),
                    }));
                }
                let cfg = self.fit_pulse_test(peaks, duration, s.dc_voltage)?;
                self.detector = Some(cfg);
                let detector =
                    Detector::new(cfg).map_err(|e| CommissionFailure::Config(e.within("detector")))?;
                let test = DetectionSequence::new(detector);
                let Some(request) = test.pending() else { return Err(CommissionFailure::Mechanics) };
                self.stage = Stage::Detect { test, issued: true };
                Ok(Command::Pulse(request))
            }
            Stage::Detect { mut test, issued } => {
                let Some(peak) = answered(s, issued)? else {
                    let Some(request) = test.pending() else { return Err(CommissionFailure::Mechanics) };
                    self.stage = Stage::Detect { test, issued: true };
                    return Ok(Command::Pulse(request));
                };
                let decay = match s.pulse {
                    Some(PulseResponse::Applied { decay_time, .. }) => decay_time,
                    _ => T::zero(),
                };
                match test.respond(peak, decay).map_err(CommissionFailure::Detection)? {
                    SequenceStep::Pulse(request) => {
                        self.stage = Stage::Detect { test, issued: true };
                        Ok(Command::Pulse(request))
                    }
                    SequenceStep::Done(d) => {
                        // Without saliency the pulse test's angle means nothing: the rotor is aligned.
                        let salient = d.short.saliency_ratio() >= T::of(MIN_SALIENCY);
                        if salient && d.angle().is_none() {
                            return Err(CommissionFailure::AmbiguousPolarity { margin: d.polarity.margin });
                        }
                        self.identified = Some(Identified {
                            detection: d,
                            aligned: None,
                            staircase: None,
                            dead_time: (T::zero(), T::zero()),
                            ld: (T::nan(), T::nan()),
                            lq: (T::nan(), T::nan()),
                            flux: None,
                        });
                        self.stage =
                            Stage::Resync { next: if salient { Next::Staircase } else { Next::Align } };
                        Ok(Command::Resync)
                    }
                }
            }
            Stage::Resync { next: Next::Align } => {
                let id = self.identified.ok_or(CommissionFailure::Mechanics)?;
                let guess = self.resistance_guess(s.dc_voltage);
                let (ld, lq) = self.first_inductances(&id.detection, s.dc_voltage, guess)?;
                let psi_f = self.flux_guess(s.dc_voltage);
                self.foc = Some(self.controller(guess, ld, lq, psi_f, None, s.dc_voltage)?);
                let settings = AlignmentSettings::for_current_limit(n.max_current);
                let motor = MotorParams::new(MotorSpec {
                    pole_pairs: n.pole_pairs,
                    rs: guess,
                    ld,
                    lq,
                    psi_f,
                    inertia: T::one(),
                    friction: T::zero(),
                    leakage: T::zero(),
                })
                .map_err(|e| CommissionFailure::Config(e.within("alignment")))?;
                // The inertia is not known yet: the damping gain follows from the winding, half the
                // gain at which the q loop would see its own inductive voltage through the alignment's
                // 5 ms speed filter at full strength (as the staircase's damping).
                let kd = T::of(0.5 * 5e-3) / lq * psi_f;
                let a = Alignment::new(settings, &motor, n.sample_time, n.overcurrent())
                    .map_err(|e| CommissionFailure::Config(e.within("alignment")))?
                    .with_damping(kd);
                self.stage = Stage::Align(a);
                self.stage_step(s)
            }
            Stage::Align(mut a) => {
                let foc = self.foc.as_mut().ok_or(CommissionFailure::Mechanics)?;
                let out = a.step(foc, s.currents, s.dc_voltage).map_err(CommissionFailure::Fault)?;
                self.stage = Stage::Align(a);
                if let Some(out) = out {
                    return Ok(command_of(&out));
                }
                let mut id = self.identified.ok_or(CommissionFailure::Mechanics)?;
                id.aligned = a.report().copied();
                self.identified = Some(id);
                self.stage = Stage::Resync { next: Next::Staircase };
                Ok(Command::Resync)
            }
            Stage::Resync { next: Next::Staircase } => {
                let id = self.identified.ok_or(CommissionFailure::Mechanics)?;
                let angle = id.rotor_angle();
                let guess = self.resistance_guess(s.dc_voltage);
                let (ld, lq) = self.first_inductances(&id.detection, s.dc_voltage, guess)?;
                self.foc = Some(self.controller(guess, ld, lq, T::of(1e-6), None, s.dc_voltage)?);
                let m = StaircaseMeasurement::new(
                    angle,
                    StaircaseSettings::fitted(n.max_current, ld, lq, guess),
                    n.sample_time,
                    n.overcurrent(),
                )
                .map_err(|e| CommissionFailure::Config(e.within("staircase")))?;
                self.stage = Stage::Staircase(m);
                self.stage_step(s)
            }
            Stage::Staircase(mut m) => {
                let foc = self.foc.as_mut().ok_or(CommissionFailure::Mechanics)?;
                let out = m.step(foc, s.currents, s.dc_voltage).map_err(CommissionFailure::Fault)?;
                self.stage = Stage::Staircase(m);
                if let Some(out) = out {
                    return Ok(command_of(&out));
                }
                let est = *m.estimate().ok_or(CommissionFailure::Mechanics)?;
                let mut id = self.identified.ok_or(CommissionFailure::Mechanics)?;
                id.staircase = Some(est);
                id.dead_time = est.dead_time(s.dc_voltage, n.pwm_frequency);
                let l = id.detection.inductances(s.dc_voltage, est.rs).map_err(|_| {
                    CommissionFailure::Fault(FaultReason::ResistanceMeasurement {
                        rs: est.rs,
                        current_span: T::nan(),
                        commanded_span: T::nan(),
                    })
                })?;
                let repeats = self.detector.map_or(1, |c| c.short_repeats);
                let rel = crate::inductance::relative_sigma(&id.detection, repeats, n.noise_rms);
                id.ld = (l.ld, l.ld * rel.0);
                id.lq = (l.lq, l.lq * rel.1);
                self.identified = Some(id);
                self.foc = Some(self.controller(
                    est.rs,
                    l.ld,
                    l.lq,
                    T::of(1e-6),
                    Some(id.dead_time.0),
                    s.dc_voltage,
                )?);
                self.stage = Stage::Spin { t: T::zero(), theta: id.rotor_angle() };
                self.stage_step(&Sample { dt: T::zero(), ..*s })
            }
            Stage::Spin { t, theta } => {
                self.fail_on_current(s)?;
                let spin = self.spin();
                let t = t + s.dt;
                let omega = spin.speed_at(t);
                let theta = wrap_2pi(theta + omega * s.dt);
                if spin.is_over(t) {
                    self.stage = Stage::Release { left: RELEASE_PERIODS };
                    return Ok(Command::Disable);
                }
                let foc = self.foc.as_mut().ok_or(CommissionFailure::Mechanics)?;
                let out = foc
                    .step_current(CurrentInput {
                        i_ab: s.currents.to_alpha_beta(),
                        theta,
                        omega,
                        i_dq_ref: Dq::new(spin.current, T::zero()),
                        dc_voltage: s.dc_voltage,
                        v_injection: Dq::default(),
                    })
                    .map_err(|e| CommissionFailure::Fault(FaultReason::Controller(e.kind())))?;
                self.stage = Stage::Spin { t, theta };
                Ok(command_of(&out))
            }
            Stage::Release { left } => {
                if left > 1 {
                    self.stage = Stage::Release { left: left - 1 };
                    return Ok(Command::Disable);
                }
                let first = self.first_short(s.dc_voltage);
                self.stage = Stage::Flux { flux: None, issued: true, next_at: T::zero() };
                Ok(Command::Short { duration: first, decay_timeout: T::of(20e-3) })
            }
            Stage::Flux { flux, issued, next_at } => self.flux_step(s, flux, issued, next_at),
            Stage::Resync { next: Next::Mechanics } => {
                self.stage = Stage::Mechanics { segment: 0, t_segment: T::zero(), seeded: false };
                self.stage_step(&Sample { dt: T::zero(), ..*s })
            }
            Stage::Mechanics { segment, t_segment, seeded } => {
                self.mechanics_step(s, segment, t_segment, seeded)
            }
            Stage::Done | Stage::Failed => Ok(Command::Disable),
        }
    }

    fn flux_step(
        &mut self,
        s: &Sample<T>,
        flux: Option<FluxFromShorts<T>>,
        issued: bool,
        next_at: T,
    ) -> Result<Command<T>, CommissionFailure<T>> {
        let n = self.nameplate;
        let id = self.identified.ok_or(CommissionFailure::Mechanics)?;
        let speed = Float::abs(self.spin().speed);
        let spacing = T::one() / speed;
        let timeout = T::of(20e-3);
        if !issued {
            if self.clock < next_at {
                self.stage = Stage::Flux { flux, issued: false, next_at };
                return Ok(Command::Disable);
            }
            let duration = flux.map_or(T::zero(), |f| f.duration());
            self.stage = Stage::Flux { flux, issued: true, next_at };
            return Ok(Command::Short { duration, decay_timeout: timeout });
        }
        let Some(peak) = answered(s, issued)? else {
            // Not answered: the request stands.
            let duration = flux.map_or_else(|| self.first_short(s.dc_voltage), |f| f.duration());
            return Ok(Command::Short { duration, decay_timeout: timeout });
        };
        let decay = match s.pulse {
            Some(PulseResponse::Applied { decay_time, .. }) => decay_time,
            _ => T::zero(),
        };
        let ended = self.clock - decay;
        let current = pmsm_model::frames::Abc::new(peak.a, peak.b, peak.c).to_alpha_beta();
        let mut flux = match flux {
            Some(f) => f,
            None => {
                // The first short scales the rest to the target current (its size grows with the length).
                let first = self.first_short(s.dc_voltage);
                let size = Float::max(current.norm(), T::of(1e-3));
                let duration = Float::max(
                    first,
                    Float::min(first * T::of(SHORTS.1) * n.max_current / size, T::of(0.5) * spacing),
                );
                let staircase = id.staircase.ok_or(CommissionFailure::Mechanics)?;
                let f = FluxFromShorts::new(staircase.rs, id.ld.0, id.lq.0, duration)
                    .map_err(|e| CommissionFailure::Config(e.within("flux")))?;
                self.stage = Stage::Flux { flux: Some(f), issued: false, next_at: self.clock };
                return self.stage_step(&Sample { dt: T::zero(), pulse: None, ..*s });
            }
        };
        flux.push(ShortReading { current, at: ended });
        if flux.len() < SHORTS.0 {
            self.stage =
                Stage::Flux { flux: Some(flux), issued: false, next_at: ended + spacing - flux.duration() };
            return self.stage_step(&Sample { dt: T::zero(), pulse: None, ..*s });
        }
        let estimate = flux.estimate().ok_or(CommissionFailure::Flux { shorts: flux.len() })?;
        let mut id = id;
        id.flux = Some(estimate);
        self.identified = Some(id);
        self.stage = Stage::Resync { next: Next::Mechanics };
        Ok(Command::Resync)
    }

    fn mechanics_step(
        &mut self,
        s: &Sample<T>,
        segment: usize,
        t_segment: T,
        seeded: bool,
    ) -> Result<Command<T>, CommissionFailure<T>> {
        self.fail_on_current(s)?;
        let n = self.nameplate;
        let id = self.identified.ok_or(CommissionFailure::Mechanics)?;
        let flux = id.flux.ok_or(CommissionFailure::Mechanics)?;
        let staircase = id.staircase.ok_or(CommissionFailure::Mechanics)?;
        let np = n.np();
        if !seeded {
            let motor = MotorParams::new(MotorSpec {
                pole_pairs: n.pole_pairs,
                rs: staircase.rs,
                ld: id.ld.0,
                lq: id.lq.0,
                psi_f: flux.psi_f,
                inertia: T::one(),
                friction: T::zero(),
                leakage: T::zero(),
            })
            .map_err(CommissionFailure::Config)?;
            let mut tuning = EkfTuning::chbeb2009(n.noise_rms, n.lsb);
            // The built-in process noises are per 500 µs sample.
            let r = n.sample_time / T::of(500e-6);
            tuning.q_current *= r;
            tuning.q_speed *= r;
            tuning.q_angle *= r;
            let mut ekf = EkfEstimator::pmsm(&motor, tuning).map_err(|_| {
                CommissionFailure::Config(FieldError::new(
                    "ekf",
                    f64::NAN,
                    "a filter on the identified motor",
                ))
            })?;
            let angle = wrap_2pi(flux.angle + flux.speed * (self.clock - flux.at));
            ekf.seed(Seed {
                angle,
                sigma: T::of(5f64.to_radians()),
                omega: flux.speed,
                speed_sigma: Some(T::of(0.05) * Float::abs(flux.speed)),
                currents: None,
            })
            .map_err(|e| CommissionFailure::Estimator(e.kind()))?;
            self.ekf = Some(ekf);
            self.foc = Some(self.controller(
                staircase.rs,
                id.ld.0,
                id.lq.0,
                flux.psi_f,
                Some(id.dead_time.0),
                s.dc_voltage,
            )?);
            self.commanded = None;
        }
        let ekf = self.ekf.as_mut().ok_or(CommissionFailure::Mechanics)?;
        let estimate = ekf
            .update(&EstimatorInput { i_ab: s.currents.to_alpha_beta(), v_ab: self.commanded, dt: s.dt })
            .map_err(|e| CommissionFailure::Estimator(e.kind()))?;
        let t_segment = if seeded { t_segment + s.dt } else { T::zero() };
        let (coast, longest, skip) = (T::of(MECHANICS.2), T::of(MECHANICS.3), T::of(MECHANICS.4));
        let i_m = T::of(MECHANICS.0) * n.max_current;
        let spin = Float::abs(self.spin().speed);
        let high = T::of(MECHANICS.1) * n.max_speed();
        let w = Float::abs(estimate.omega);
        // Segments: settle, coast, accelerate, coast, brake (fitted), stop (not fitted).
        let (iq, over) = match segment {
            0 => (T::zero(), t_segment >= T::of(0.05)),
            1 | 3 => (T::zero(), t_segment >= coast),
            2 => (i_m, w >= high || t_segment >= longest),
            4 => (-i_m, w <= T::of(0.5) * spin || t_segment >= longest),
            _ => (-i_m, w <= T::of(0.1) * spin || t_segment >= longest),
        };
        let sign = if flux.speed >= T::zero() { T::one() } else { -T::one() };
        let iq = iq * sign;
        if over {
            if (1..=4).contains(&segment) {
                self.mechanics.next_segment();
            }
            if segment >= 5 {
                let mechanics = self.mechanics.estimate().ok_or(CommissionFailure::Mechanics)?;
                self.report = Some(CommissionReport {
                    detection: id.detection,
                    alignment: id.aligned,
                    staircase,
                    dead_time: id.dead_time,
                    ld: id.ld,
                    lq: id.lq,
                    flux,
                    mechanics,
                    pole_pairs: n.pole_pairs,
                });
                self.stage = Stage::Done;
                return Ok(Command::Disable);
            }
            self.stage = Stage::Mechanics { segment: segment + 1, t_segment: T::zero(), seeded: true };
        } else {
            self.stage = Stage::Mechanics { segment, t_segment, seeded: true };
        }
        let foc = self.foc.as_mut().ok_or(CommissionFailure::Mechanics)?;
        let out = foc
            .step_current(CurrentInput {
                i_ab: s.currents.to_alpha_beta(),
                theta: estimate.theta,
                omega: estimate.omega,
                i_dq_ref: Dq::new(T::zero(), iq),
                dc_voltage: s.dc_voltage,
                v_injection: Dq::default(),
            })
            .map_err(|e| CommissionFailure::Fault(FaultReason::Controller(e.kind())))?;
        self.commanded = out.v_ab;
        if (1..=4).contains(&segment) && t_segment >= skip && !over {
            let i = out.i_dq;
            let torque = T::of(1.5) * np * (flux.psi_f * i.q + (id.ld.0 - id.lq.0) * i.d * i.q);
            self.mechanics.push(self.clock, estimate.omega / np, torque);
        }
        Ok(command_of(&out))
    }

    /// The first short of the flux stage (s): a fiftieth of a radian at the spin speed, and short
    /// enough that a back-EMF as large as the link (the most the I–f loop could have driven against)
    /// drives no more than a tenth of the current limit through `Lq`.
    fn first_short(&self, dc_voltage: T) -> T {
        let lq = self.identified.map_or(T::zero(), |id| id.lq.0);
        let speed = Float::abs(self.spin().speed);
        Float::min(T::of(0.02) / speed, T::of(0.1) * self.nameplate.max_current * lq / dc_voltage)
    }

    fn spin(&self) -> OpenLoopStart<T> {
        let n = self.nameplate;
        OpenLoopStart {
            current: T::of(SPIN.0) * n.max_current,
            speed: T::of(SPIN.1) * n.max_speed(),
            ramp: T::of(SPIN.2),
            hold: T::of(SPIN.3),
        }
    }

    /// The magnet flux assumed before it is measured (Wb): a back-EMF at the speed limit as large as
    /// the largest voltage the link gives, `Vdc/√3`. It only scales the alignment's speed estimate.
    fn flux_guess(&self, dc_voltage: T) -> T {
        dc_voltage / (T::of(3f64.sqrt()) * self.nameplate.max_speed())
    }

    /// The resistance assumed before it is measured (Ω): a resistive limit of ten current limits.
    fn resistance_guess(&self, dc_voltage: T) -> T {
        T::of(2.0 / 3.0) * dc_voltage / (T::of(10.0) * self.nameplate.max_current)
    }

    /// The pulse test fitted to the sizing pulses' inductances.
    fn fit_pulse_test(
        &self,
        peaks: [T; 3],
        duration: T,
        dc_voltage: T,
    ) -> Result<DetectorConfig<T>, CommissionFailure<T>> {
        let n = self.nameplate;
        let fit = SaliencyFit::from_axis_peaks(peaks);
        let l = fit
            .inductances(duration, dc_voltage, T::zero())
            .map_err(|_| CommissionFailure::Sizing { peak: fit.mean, duration })?;
        let config = DetectorConfig::fitted(&PulseFit {
            ld: l.ld,
            lq: l.lq,
            rs: self.resistance_guess(dc_voltage),
            dc_voltage,
            max_current: n.max_current,
            rated_current: T::of(0.35) * n.max_current,
        });
        // The sequence decides on the saliency itself (`MIN_SALIENCY`): a rotor without it is aligned.
        Ok(DetectorConfig {
            long_repeats: LONG_SETS,
            short_repeats: SHORT_SETS,
            min_saliency: T::zero(),
            ..config
        })
    }

    fn first_inductances(
        &self,
        d: &Detection<T>,
        dc_voltage: T,
        rs: T,
    ) -> Result<(T, T), CommissionFailure<T>> {
        let l = d
            .inductances(dc_voltage, rs)
            .or_else(|_| d.inductances(dc_voltage, T::zero()))
            .map_err(|_| CommissionFailure::Sizing { peak: d.short.mean, duration: d.short_pulse })?;
        Ok((l.ld, l.lq))
    }

    fn controller(
        &self,
        rs: T,
        ld: T,
        lq: T,
        psi_f: T,
        dead_time: Option<T>,
        dc_voltage: T,
    ) -> Result<FocController<T, CurrentController<T>>, CommissionFailure<T>> {
        let n = self.nameplate;
        let machine = Machine { rs, ld, lq, psi_f, pole_pairs: n.np(), inertia: T::one() };
        let config = FocConfig::tuned(machine, dc_voltage, n.sample_time, n.max_current, Tuning::chbeb2009())
            .map_err(|e| CommissionFailure::Config(e.within("foc")))?
            .with_dead_time_compensation(dead_time.filter(|t| *t > T::zero()).map(|dead_time| {
                DeadTimeCompensation {
                    dead_time,
                    pwm_frequency: n.pwm_frequency,
                    // 2.5 noise deviations, as the harness's default band.
                    current_band: Float::max(T::of(2.5) * n.noise_rms, T::of(1e-3)),
                }
            }));
        FocController::new(config).map_err(|e| CommissionFailure::Config(e.within("foc")))
    }
}

/// The pulse read-back of this sample if a pulse or short was issued: `None` when nothing was
/// answered yet.
fn answered<T: Scalar>(
    s: &Sample<T>,
    issued: bool,
) -> Result<Option<PhaseCurrents<T>>, CommissionFailure<T>> {
    match (s.pulse, issued) {
        (Some(PulseResponse::Applied { peak, .. }), true) => {
            Ok(Some(PhaseCurrents::new(peak.a, peak.b, peak.c)))
        }
        (Some(PulseResponse::Failed(kind)), true) => Err(CommissionFailure::Probe(kind)),
        _ => Ok(None),
    }
}

fn command_of<T: Scalar>(out: &FocOutput<T>) -> Command<T> {
    match out.actuation {
        foc_controller::Actuation::Duties(d) => Command::Duties(d),
        foc_controller::Actuation::Switching => Command::Switching,
    }
}
