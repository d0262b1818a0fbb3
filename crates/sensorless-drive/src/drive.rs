//! The drive's state machine and its per-sample step: board measurements in, a command for the power
//! stage and a status out.
//!
//! ```text
//!          ┌── too slow to catch: brake (short or coast), then look again ──┐
//!          ▼                                                                 │
//!  ──▶ Catch ── turning: angle and speed from two shorts ──────────────┐    │
//!        │ └────────────────────────────────────────────────────────────┼────┘
//!        │ at rest                                                      ▼
//!        ▼      last pulse answered,                       measured         seed, then the
//!      Detect ─ polarity decided ─▶ Commission ─────────────▶ Seed ────── first loop step ──▶ Run
//!        │ detection failed,        [if set]  │ failed                                         │
//!        │ polarity ambiguous                 ▼                                                │
//!        └───────────────────────────▶ Fault{reason} ◀── overcurrent, divergence, overload, ──┘
//!                                             │           sensor, bad sample
//!                 back to Catch after the ────┘
//!                 restart delay (policy)
//! ```
//!
//! Every phase is one arm of [`Drive::step`]; what each phase holds lives in the private `Phase` enum
//! below, so a transition can only carry the data the next phase needs.
//!
//! - **Catch** (if configured, [`DriveSettings::catch`]) shorts the winding briefly
//!   ([`Command::Short`]): a stopped rotor drives no current and the pulse test follows; a turning one
//!   is read from two shorts ([`pulse_position::motion`]) and seeded with its angle and speed, so no
//!   pulse test ever runs on it; one too slow to read is braked and looked at again.
//! - **Detect** issues the pulse test one pulse at a time ([`Command::Pulse`]); each answer comes back
//!   in the next [`Sample::pulse`]. When the test ends the drive asks the board to
//!   [`resync`](Command::Resync) its PWM carrier, since the pulses left it anywhere in its period.
//! - **Align** replaces Detect when [`DriveSettings::alignment`] is set (a motor without saliency,
//!   which the pulse test cannot read): a current vector turned onto a fixed angle and held turns the
//!   rotor onto it ([`crate::align`]); [`Event::Aligned`] says so, and the estimator is seeded there
//!   (through Commission, if configured).
//! - **Commission** (if configured) holds ±I along the detected d axis and measures `Rs`
//!   ([`crate::commission`]), then hands it to the estimator.
//! - **Seed** starts the estimator at the detected (or caught) angle; the same call already runs the
//!   loop.
//! - **Run**, every `Ts`: sample checks and overcurrent → estimator update with the voltage applied over
//!   the period that just ended → divergence monitor → FOC on the estimated angle and speed →
//!   [`Command::Duties`] (or [`Command::Switching`] for a controller that decides switch states itself,
//!   driven by [`Drive::tick`] between samples) → overload check.
//! - **Fault** turns the gates off; after the restart policy's delay the drive goes back to the catch,
//!   whatever the rotor does. Without the catch it holds zero voltage (all legs at 50 %, the winding
//!   shorted) and restarts with the pulse test once the rotor stands still.
//!
//! The step is generic over `f32`/`f64`, allocation-free, and reads nothing a board cannot measure.

use foc_controller::seams::CurrentControlError;
use foc_controller::{
    Actuation, CurrentControl, CurrentController, FocController, FocInput, FocOutput, InputError,
};
use num_traits::Float;
use pmsm_model::frames::{Abc, AlphaBeta, Dq};
use pmsm_model::inverter::SwitchState;
use pmsm_model::params::{MotorParams, MotorSpec};
use pulse_position::motion::{Motion, MotionCheck, MotionStep};
use pulse_position::{Detection, DetectionSequence, Detector, PhaseCurrents, ProbeErrorKind, SequenceStep};

use crate::adaptive::AdaptiveEstimator;
use crate::align::{Alignment, AlignmentReport};
use crate::commission::{ResistanceEstimate, ResistanceMeasurement};
use crate::error::DriveError;
use crate::estimator::{
    EkfEstimator, EkfEstimatorError, Estimate, Estimator, EstimatorError, EstimatorInput, Seed,
};
use crate::fault::{FaultReason, PhaseKind};
use crate::injection::{InjectionSettings, SaliencyTracker};
use crate::model::{PmsmModel, Scalar};
use crate::protection::{
    Divergence, MotionMonitor, SensorMonitor, StandstillWait, Wanted, current_fault, sample_fault,
};
use crate::settings::{CatchSettings, DriveSettings};

/// The estimator [`Drive::new`](crate::Drive::new) builds, chosen at run time by
/// [`DriveSettings::adaptive`]: the 7-state EKF that learns `Rs`, `ψf` and the load torque
/// ([`AdaptiveEstimator`], the default), or the 4-state EKF on the parameters it is told. Both report
/// through the same [`EkfEstimatorError`]; the choice costs one branch per sample.
///
/// ```
/// use sensorless_drive::{DefaultEstimator, DriveSettings, Estimator};
/// let mut s = DriveSettings::<f32>::chbeb2009();
/// let adaptive = DefaultEstimator::new(&s)?;
/// assert!(matches!(adaptive, DefaultEstimator::Adaptive(_)));
/// assert_eq!(adaptive.learned_parameters(), Some((s.motor.rs(), s.motor.psi_f())));
/// s.adaptive = None;
/// assert!(DefaultEstimator::new(&s)?.learned_parameters().is_none());
/// # Ok::<(), sensorless_drive::DriveError>(())
/// ```
#[derive(Debug, Clone)]
pub enum DefaultEstimator<T: Scalar> {
    /// The 4-state EKF on [`DriveSettings::motor`] as told.
    FourState(EkfEstimator<T, PmsmModel<T>, 4>),
    /// The 7-state EKF that adapts `Rs` and `ψf` where each is observable.
    Adaptive(AdaptiveEstimator<T>),
}

impl<T: Scalar> DefaultEstimator<T> {
    /// The estimator `settings` ask for, on `settings.motor` with `settings.ekf`.
    ///
    /// # Errors
    /// [`DriveError::Config`] naming the `ekf.*` or `adaptive.*` setting, or [`DriveError::Filter`]
    /// when the noise matrices are rejected.
    pub fn new(settings: &DriveSettings<T>) -> Result<Self, DriveError> {
        Ok(match settings.adaptive {
            Some(a) => Self::Adaptive(AdaptiveEstimator::new(&settings.motor, settings.ekf, a)?),
            None => Self::FourState(EkfEstimator::pmsm(&settings.motor, settings.ekf)?),
        })
    }
}

/// `body` with `e` bound to whichever estimator `this` holds.
macro_rules! either {
    ($this:expr, $e:ident => $body:expr) => {
        match $this {
            DefaultEstimator::FourState($e) => $body,
            DefaultEstimator::Adaptive($e) => $body,
        }
    };
}

impl<T: Scalar> Estimator<T> for DefaultEstimator<T> {
    type Error = EkfEstimatorError;

    fn seed(&mut self, seed: Seed<T>) -> Result<(), Self::Error> {
        either!(self, e => e.seed(seed))
    }

    #[inline]
    fn update(&mut self, input: &EstimatorInput<T>) -> Result<Estimate<T>, Self::Error> {
        either!(self, e => e.update(input))
    }

    #[inline]
    fn estimate(&self) -> Estimate<T> {
        either!(self, e => e.estimate())
    }

    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), Self::Error> {
        either!(self, e => e.set_motor(motor))
    }

    fn learned_parameters(&self) -> Option<(T, T)> {
        either!(self, e => e.learned_parameters())
    }

    fn load_jumps(&self) -> Option<u32> {
        either!(self, e => Estimator::load_jumps(e))
    }

    fn faulted(&mut self) {
        either!(self, e => e.faulted());
    }
}

/// What the board measured at a sampling instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample<T> {
    /// Phase currents (A).
    pub currents: Abc<T>,
    /// DC-link voltage (V).
    pub dc_voltage: T,
    /// Time since the previous call (s, `≥ 0`): `Ts` in normal operation, the pulse and its decay after
    /// a [`Command::Pulse`], what the carrier restart took after a [`Command::Resync`].
    pub dt: T,
    /// The answer to the last [`Command::Pulse`] or [`Command::Short`]; `None` otherwise.
    pub pulse: Option<PulseResponse<T>>,
    /// Whether the power stage's fault input (gate-driver trip) is active.
    pub fault_input: bool,
}

/// How the board answered a [`Command::Pulse`] or a [`Command::Short`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PulseResponse<T> {
    /// The pulse was applied: the phase currents at its end, and the time from its end to this call
    /// (s): the decay, and any wait for the next sampling instant.
    Applied {
        /// Phase currents at the end of the pulse (A).
        peak: Abc<T>,
        /// Time from the end of the pulse to this call (s).
        decay_time: T,
    },
    /// The board could not apply the pulse or bring the current back to zero.
    Failed(ProbeErrorKind),
}

/// A pulse the board is asked to apply (see [`Command::Pulse`]).
pub type PulseRequest<T> = pulse_position::PulseRequest<T>;

/// What the power stage must do until the next call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command<T> {
    /// Hold these upper-switch duties (each in `[0, 1]`) for the coming period `Ts`.
    Duties(Abc<T>),
    /// The current controller decides switch states itself: call [`Drive::tick`] at the fast rate until
    /// the next sample and apply the states it returns.
    Switching,
    /// Apply `vector` for `duration` from zero current, read the phase currents at its end, bring the
    /// current back to zero within `decay_timeout`, then call [`Drive::step`] with the
    /// [`PulseResponse`]. A call without the response repeats the request.
    Pulse(PulseRequest<T>),
    /// Short the winding (a zero vector) for `duration` from zero current, read the phase currents at
    /// its end, bring the current back to zero within `decay_timeout` (gates off), then call
    /// [`Drive::step`] with the [`PulseResponse`] — as for a pulse. The motion check before any pulse
    /// test.
    Short {
        /// How long to short the winding (s).
        duration: T,
        /// The longest the decay may take (s).
        decay_timeout: T,
    },
    /// The pulse test or the motion check is over: keep the gates off and call again at the next
    /// sampling instant of the restarted PWM carrier (the pulses left it anywhere in its period).
    Resync,
    /// Turn the gates off (the power stage's fault input is active).
    Disable,
}

impl<T: Scalar> Command<T> {
    /// All three legs at 50 %: zero voltage, the winding shorted on average.
    pub fn zero_voltage() -> Self {
        let h = T::of(0.5);
        Command::Duties(Abc::new(h, h, h))
    }

    /// All three legs at 0 %: every lower switch on, the winding shorted without switching. Unlike
    /// [`zero_voltage`](Self::zero_voltage) no dead time distorts it: at 50 % each edge's dead time
    /// opposes the current with `Vdc·td·fc` (1.6 V on the built-in drive), more than a slow rotor's
    /// back-EMF, so the short-circuit current that brakes the rotor would hardly flow.
    pub fn short_circuit() -> Self {
        Command::Duties(Abc::new(T::zero(), T::zero(), T::zero()))
    }

    /// The duties, if this command holds duties.
    pub fn duties(&self) -> Option<Abc<T>> {
        match self {
            Command::Duties(d) => Some(*d),
            _ => None,
        }
    }
}

/// Something that happened at this step (at most one per step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event<T> {
    /// The pulse test finished (whatever its verdict).
    Detected(Detection<T>),
    /// The resistance measurement finished.
    Commissioned(ResistanceEstimate<T>),
    /// The alignment start finished: the rotor was turned to a known angle, since the motor has no
    /// saliency for the pulse test to read ([`DriveSettings::alignment`]).
    Aligned(AlignmentReport<T>),
    /// The estimator was seeded.
    Seeded(Seed<T>),
    /// The motion check found what the rotor does.
    Motion(Motion<T>),
    /// The drive left the fault phase; the next step begins a new pulse test.
    Restarted,
}

/// What the loop did at this step, for logging and scope traces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Telemetry<T> {
    /// The estimate at the sampling instant (after this sample's update).
    pub estimate: Estimate<T>,
    /// The measured current, αβ (A).
    pub i_ab: AlphaBeta<T>,
    /// The measured current in the estimated rotor frame (A).
    pub i_dq: Dq<T>,
    /// The current reference (A).
    pub i_dq_ref: Dq<T>,
    /// The mean αβ voltage commanded for the coming period, when known now (V).
    pub v_ab: Option<AlphaBeta<T>>,
}

/// The result of one [`Drive::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output<T> {
    /// What the power stage must do until the next call.
    pub command: Command<T>,
    /// The phase after this step.
    pub phase: PhaseKind,
    /// What happened at this step.
    pub event: Option<Event<T>>,
    /// Why the drive stopped, at the step that stopped it or changed the reason it is stopped by (a
    /// hardware trip while already in the fault phase); `None` at every other step, when
    /// [`Drive::fault`] still tells.
    pub fault: Option<FaultReason<T>>,
    /// What the loop computed.
    pub telemetry: Telemetry<T>,
}

/// The state of each phase: only what that phase needs.
#[derive(Debug, Clone, Copy)]
enum Phase<T: Scalar> {
    /// The motion check: its sequence, the time since it began (`None` before its first call), and
    /// whether a short is out.
    Catch {
        check: MotionCheck<T>,
        elapsed: Option<T>,
        issued: bool,
    },
    /// A rotor too slow to catch: shorted (or coasting) for `remaining` seconds, then a new check.
    Brake {
        remaining: T,
        short: bool,
    },
    Detect {
        test: DetectionSequence<T>,
        issued: bool,
    },
    Commission(ResistanceMeasurement<T>),
    /// The alignment start, in place of the pulse test.
    Align(Alignment<T>),
    /// The seed, and the time since its angle held (s): a caught rotor has turned by ω times that.
    Seed(Seed<T>, T),
    Run,
    Fault {
        reason: FaultReason<T>,
        wait: StandstillWait<T>,
    },
}

impl<T: Scalar> Phase<T> {
    fn kind(&self) -> PhaseKind {
        match self {
            Phase::Catch { .. } | Phase::Brake { .. } => PhaseKind::Catch,
            Phase::Detect { .. } => PhaseKind::Detect,
            Phase::Commission(_) => PhaseKind::Commission,
            Phase::Align(_) => PhaseKind::Align,
            Phase::Seed(..) => PhaseKind::Seed,
            Phase::Run => PhaseKind::Run,
            Phase::Fault { .. } => PhaseKind::Fault,
        }
    }
}

/// The sensorless drive core: the start-up state machine, the estimator `E`, the field-oriented
/// controller with its current controller `C`, and the protection.
///
/// ```
/// use pmsm_model::frames::Abc;
/// use sensorless_drive::{Command, Drive, DriveSettings, PhaseKind, Sample};
///
/// let mut drive = Drive::new(DriveSettings::<f64>::chbeb2009())?;
/// assert_eq!(drive.phase(), PhaseKind::Catch);
/// drive.seed(0.3, 0.05)?; // angle known from elsewhere (the pulse test, an encoder)
/// drive.set_speed_reference(100.0);
/// let sample = Sample { currents: Abc::new(0.0, 0.0, 0.0), dc_voltage: 316.0, dt: 500e-6, ..Sample::default() };
/// let out = drive.step(&sample);
/// assert_eq!(out.phase, PhaseKind::Run);
/// assert!(matches!(out.command, Command::Duties(_)));
/// assert!(out.telemetry.v_ab.unwrap().norm() > 0.0); // it accelerates
/// # Ok::<(), sensorless_drive::DriveError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Drive<T: Scalar, E = DefaultEstimator<T>, C = CurrentController<T>> {
    settings: DriveSettings<T>,
    detector: Detector<T>,
    /// The catch's settings, and the motion check each start begins with (fitted to the motor at the
    /// sensor's noise: [`DriveSettings::motion_check`]).
    catch: Option<(CatchSettings<T>, MotionCheck<T>)>,
    estimator: E,
    foc: FocController<T, C>,
    divergence: Divergence<T>,
    sensors: SensorMonitor<T>,
    motion: MotionMonitor<T>,
    phase: Phase<T>,
    speed_ref: T,
    /// The mean voltage of the period being driven, when the command fixed it in advance.
    commanded: Option<AlphaBeta<T>>,
    /// Whether a period with a voltage has been driven since the seed (the estimator predicts over it).
    driving: bool,
    restarts: u32,
    detection: Option<Detection<T>>,
    /// The saliency tracker while it, not the estimator, gives the angle (at low speed).
    tracker: Option<SaliencyTracker<T>>,
    /// The current reference of the last sample (A): the tracker's mechanical model and axis shift
    /// follow it.
    last_i_ref: Dq<T>,
    /// That reference in the stator frame at the coming sample (A), zero while no loop runs: the open
    /// phase check asks whether a quiet phase was meant to carry current.
    wanted: Wanted<T>,
    /// How long the estimate has been below the injection's hand-back speed (s).
    slow_for: T,
}

impl<T: Scalar> Drive<T> {
    /// The drive with the estimator `settings.adaptive` chooses ([`DefaultEstimator`]: by default the
    /// EKF that learns `Rs`, `ψf` and the load) and the dq PI current controller, in the detect phase.
    ///
    /// # Errors
    /// [`DriveError::Config`] naming the setting (`ekf.*`, `adaptive.*`, `foc.*`, `monitor.*`,
    /// `detector.*`, ...), or [`DriveError::Filter`] when the noise matrices are rejected.
    pub fn new(settings: DriveSettings<T>) -> Result<Self, DriveError> {
        // The controller first: the adaptive settings follow from its current limit.
        let foc = FocController::new(settings.foc).map_err(|e| e.within("foc"))?;
        let estimator = DefaultEstimator::new(&settings)?;
        Self::with_parts(settings, estimator, foc)
    }
}

impl<T: Scalar, E: Estimator<T>, C: CurrentControl<T>> Drive<T, E, C>
where
    C::Error: From<InputError>,
{
    /// A drive from its parts: `settings`, any estimator and a controller with any current controller.
    ///
    /// # Errors
    /// [`DriveError::Config`] naming the setting.
    pub fn with_parts(
        settings: DriveSettings<T>,
        estimator: E,
        foc: FocController<T, C>,
    ) -> Result<Self, DriveError> {
        settings.validate()?;
        if settings.injection.is_some() && !foc.current_controller().injects() {
            return Err(DriveError::Config(pmsm_model::FieldError::new(
                "injection",
                f64::NAN,
                "None with a current controller that cannot inject (the hysteresis controller)",
            )));
        }
        let detector = Detector::new(settings.detector).map_err(|e| e.within("detector"))?;
        let divergence = Divergence::new(settings.monitor.nis_limit)?;
        let catch = match (settings.catch, settings.motion_check()?) {
            (Some(c), Some((motion, model))) => {
                Some((c, MotionCheck::new(motion, model).map_err(|e| e.within("catch.motion"))?))
            }
            _ => None,
        };
        let mut drive = Self {
            settings,
            detector,
            catch,
            estimator,
            foc,
            divergence,
            sensors: SensorMonitor::new(),
            motion: MotionMonitor::new(),
            phase: Phase::Detect { test: DetectionSequence::new(detector), issued: false },
            speed_ref: T::zero(),
            commanded: None,
            driving: false,
            restarts: 0,
            detection: None,
            tracker: None,
            last_i_ref: Dq::default(),
            wanted: Wanted::none(),
            slow_for: T::zero(),
        };
        drive.begin_start();
        Ok(drive)
    }

    /// The current phase.
    pub fn phase(&self) -> PhaseKind {
        self.phase.kind()
    }

    /// Why the drive is in the fault phase, if it is.
    pub fn fault(&self) -> Option<&FaultReason<T>> {
        match &self.phase {
            Phase::Fault { reason, .. } => Some(reason),
            _ => None,
        }
    }

    /// The settings the drive was built with, the motor updated by a commissioned resistance and by the
    /// inductances the pulse tests measured.
    pub fn settings(&self) -> &DriveSettings<T> {
        &self.settings
    }

    /// The estimator.
    pub fn estimator(&self) -> &E {
        &self.estimator
    }

    /// The field-oriented controller.
    pub fn controller(&self) -> &FocController<T, C> {
        &self.foc
    }

    /// The last pulse test's result, if one finished.
    pub fn detection(&self) -> Option<&Detection<T>> {
        self.detection.as_ref()
    }

    /// Restarts used so far.
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    /// The speed reference (electrical rad/s) for the following steps.
    pub fn set_speed_reference(&mut self, omega: T) {
        self.speed_ref = omega;
    }

    /// Seeds the estimator with electrical angle `angle` (rad) of standard deviation `sigma` (rad) at
    /// standstill and enters the run phase: the angle is known by other means (an encoder, a previous
    /// run), so the pulse test (or the alignment) is skipped. Allowed in the detect phase before any
    /// pulse, and in the align phase before its first period.
    ///
    /// # Errors
    /// [`DriveError::Phase`] in any other phase or once the pulse test has begun;
    /// [`DriveError::Filter`]-like refusals of the estimator are reported as
    /// [`DriveError::Config`] on `seed.angle`.
    pub fn seed(&mut self, angle: T, sigma: T) -> Result<(), DriveError> {
        self.seed_running(angle, sigma, T::zero())
    }

    /// [`seed`](Self::seed) with a known electrical speed `omega` (rad/s): a flying start from a speed
    /// measured by other means, or a replay of recorded data.
    ///
    /// # Errors
    /// As [`seed`](Self::seed).
    pub fn seed_running(&mut self, angle: T, sigma: T, omega: T) -> Result<(), DriveError> {
        match self.phase {
            Phase::Detect { issued: false, .. } | Phase::Catch { elapsed: None, .. } => {}
            Phase::Align(m) if !m.has_started() => {}
            _ => return Err(DriveError::Phase { operation: "seed", phase: self.phase.kind() }),
        }
        self.start(Seed { angle, sigma, omega, ..Seed::default() }).map_err(|_| {
            DriveError::Config(pmsm_model::FieldError::new("seed.angle", angle.to_f64(), "finite"))
        })
    }

    /// Leaves the fault phase for a new pulse test now, whatever the restart policy says (the caller
    /// knows the rotor is at standstill).
    ///
    /// # Errors
    /// [`DriveError::Phase`] outside the fault phase.
    pub fn restart(&mut self) -> Result<(), DriveError> {
        if self.phase.kind() != PhaseKind::Fault {
            return Err(DriveError::Phase { operation: "restart", phase: self.phase.kind() });
        }
        self.begin_start();
        Ok(())
    }

    /// Forces the fault phase with `reason` (an external trip).
    pub fn trip(&mut self, reason: FaultReason<T>) {
        self.phase = Phase::Fault { reason, wait: StandstillWait::new() };
    }

    /// One call per sampling instant (see the module documentation): the board's measurements in, what
    /// the power stage must do until the next call out. Never panics; a bad input is a fault.
    pub fn step(&mut self, s: &Sample<T>) -> Output<T> {
        let before = self.fault().copied();
        let mut out = self.phase_step(s);
        if self.fault().is_some_and(|now| Some(*now) != before) {
            out.fault = self.fault().copied();
        }
        out
    }

    /// The step of the current phase.
    #[inline]
    fn phase_step(&mut self, s: &Sample<T>) -> Output<T> {
        let i_ab = s.currents.to_alpha_beta();
        if s.fault_input {
            self.trip(FaultReason::HardwareTrip);
            return self.output(Command::Disable, None, self.idle_telemetry(i_ab));
        }
        match self.phase {
            Phase::Catch { .. } => self.catch_step(s),
            Phase::Brake { .. } => self.brake_step(s, i_ab),
            Phase::Detect { .. } => self.detect_step(s),
            Phase::Commission(_) => self.commission_step(s, i_ab),
            Phase::Align(_) => self.align_step(s, i_ab),
            Phase::Seed(seed, age) => {
                // A caught rotor has turned since its angle was read.
                let angle = seed.angle + seed.omega * (age + s.dt);
                let seed = Seed { angle: pmsm_model::frames::wrap_2pi(angle), ..seed };
                match self.start(seed) {
                    Ok(()) => self.run_step(s, i_ab, Some(Event::Seeded(seed))),
                    Err(kind) => self.fault_now(FaultReason::Estimator(kind), i_ab),
                }
            }
            Phase::Run => self.run_step(s, i_ab, None),
            Phase::Fault { .. } => self.fault_step(s, i_ab),
        }
    }

    /// One tick of a current controller that decides switch states itself ([`Command::Switching`]):
    /// the phase currents now and how long the returned state will be held (s). `None` when the
    /// controller sets duties, or outside the run phase.
    ///
    /// A current the controller refuses (not finite) trips the drive into the fault phase; the tick
    /// then returns the zero vector (000), which holds the winding shorted until the next step.
    #[inline]
    pub fn tick(&mut self, currents: Abc<T>, hold: T) -> Option<SwitchState> {
        if self.phase.kind() != PhaseKind::Run {
            return None;
        }
        match self.foc.tick(currents, hold) {
            Ok(state) => state,
            Err(e) => {
                self.trip(FaultReason::Controller(e.kind()));
                Some(SwitchState::S000)
            }
        }
    }

    /// A new start: the motion check when configured, the pulse test otherwise.
    fn begin_start(&mut self) {
        match self.catch {
            Some((_, check)) => self.phase = Phase::Catch { check, elapsed: None, issued: false },
            None => self.begin_detection(),
        }
    }

    fn catch_step(&mut self, s: &Sample<T>) -> Output<T> {
        let Phase::Catch { check, elapsed, issued } = &mut self.phase else { unreachable!() };
        let telemetry = Telemetry { i_ab: s.currents.to_alpha_beta(), ..Telemetry::default() };
        let now = elapsed.map_or(T::zero(), |t| t + s.dt);
        *elapsed = Some(now);
        match (s.pulse, *issued) {
            (Some(PulseResponse::Applied { peak, decay_time }), true) => {
                *issued = false;
                let peak = PhaseCurrents::new(peak.a, peak.b, peak.c);
                if let MotionStep::Done(m) = check.respond(peak, now - decay_time) {
                    return self.after_motion(m, now, s);
                }
            }
            (Some(PulseResponse::Failed(kind)), true) => {
                let reason = FaultReason::Catch(kind);
                self.phase = Phase::Fault { reason, wait: StandstillWait::new() };
                return self.output(Command::Disable, None, telemetry);
            }
            _ => {}
        }
        let Some(r) = check.pending() else { unreachable!() };
        // The short starts now and ends `duration` later; until that may be its spacing, wait.
        let command = if now + r.duration >= r.not_before {
            *issued = true;
            Command::Short { duration: r.duration, decay_timeout: r.decay_timeout }
        } else {
            Command::Disable
        };
        self.output(command, None, telemetry)
    }

    /// What follows the motion check's verdict `m`, given at `now` on its clock.
    fn after_motion(&mut self, m: Motion<T>, now: T, s: &Sample<T>) -> Output<T> {
        let event = Some(Event::Motion(m));
        match m {
            Motion::AtRest => {
                // The pulse test starts at the next call (one event per step).
                self.begin_detection();
                self.output(
                    Command::Disable,
                    event,
                    Telemetry { i_ab: s.currents.to_alpha_beta(), ..Telemetry::default() },
                )
            }
            Motion::Turning { angle, speed, at, angle_sigma, speed_sigma } => {
                let sigma = Float::max(angle_sigma, self.settings.ekf.min_seed_sigma);
                let seed =
                    Seed { angle, sigma, omega: speed, speed_sigma: Some(speed_sigma), currents: None };
                self.phase = Phase::Seed(seed, now - at);
                self.output(Command::Resync, event, Telemetry::default())
            }
            Motion::Unreadable { speed } => {
                let Some((c, _)) = self.catch else { unreachable!() };
                let short = speed < c.brake_speed;
                self.phase = Phase::Brake { remaining: c.brake_time, short };
                let command = if short { Command::short_circuit() } else { Command::Disable };
                self.output(command, event, Telemetry::default())
            }
        }
    }

    fn brake_step(&mut self, s: &Sample<T>, i_ab: AlphaBeta<T>) -> Output<T> {
        let Phase::Brake { remaining, short } = &mut self.phase else { unreachable!() };
        *remaining -= s.dt;
        let command = match (*remaining > T::zero(), *short) {
            (true, true) => Command::short_circuit(),
            (true, false) => Command::Disable,
            // Shorted until now: one period with the gates off lets the current decay before the
            // check's first short, which must start from zero.
            (false, true) => {
                *short = false;
                *remaining = self.settings.sample_time();
                Command::Disable
            }
            (false, false) => {
                self.begin_start();
                return self.catch_step(&Sample { pulse: None, ..*s });
            }
        };
        self.output(command, None, Telemetry { i_ab, ..Telemetry::default() })
    }

    /// A new pulse test, or the alignment start on a motor without saliency: the previous test's result
    /// is forgotten.
    fn begin_detection(&mut self) {
        self.detection = None;
        if let Some(a) = self.settings.alignment {
            let ts = self.settings.sample_time();
            // Settings were validated at construction; a failure here would be a bug, and the pulse
            // test (which then reports the missing saliency) is the safe fallback.
            if let Ok(m) = Alignment::new(a, &self.settings.motor, ts, self.settings.monitor.overcurrent) {
                self.phase = Phase::Align(m);
                return;
            }
        }
        self.phase = Phase::Detect { test: DetectionSequence::new(self.detector), issued: false };
    }

    fn align_step(&mut self, s: &Sample<T>, i_ab: AlphaBeta<T>) -> Output<T> {
        let Phase::Align(m) = &mut self.phase else { unreachable!() };
        if let Some(reason) = sample_fault(s.dc_voltage, s.dt, &self.settings.monitor) {
            return self.fault_now(reason, i_ab);
        }
        let angle = m.angle();
        let out = match m.step(&mut self.foc, s.currents, s.dc_voltage) {
            Ok(out) => out,
            Err(reason) => return self.fault_now(reason, i_ab),
        };
        let estimate = Estimate { theta: angle, omega: m.speed(), nis: None };
        let (command, telemetry) = current_mode_output(out, estimate, i_ab);
        let Some(report) = m.report().copied().filter(|_| m.is_complete()) else {
            return self.output(command, None, telemetry);
        };
        let sigma = Float::max(m.settings().seed_sigma, self.settings.ekf.min_seed_sigma);
        self.phase = self.seed_or_commission(Seed { angle, sigma, omega: T::zero(), ..Seed::default() });
        self.output(command, Some(Event::Aligned(report)), telemetry)
    }

    fn detect_step(&mut self, s: &Sample<T>) -> Output<T> {
        let Phase::Detect { test, issued } = &mut self.phase else { unreachable!() };
        let telemetry = Telemetry { i_ab: s.currents.to_alpha_beta(), ..Telemetry::default() };
        let answer = match (s.pulse, *issued) {
            (Some(PulseResponse::Applied { peak, decay_time }), true) => test
                .respond(PhaseCurrents::new(peak.a, peak.b, peak.c), decay_time)
                .map_err(pulse_position::Error::widen),
            (Some(PulseResponse::Failed(error)), true) => match test.pending() {
                Some(p) => Err(pulse_position::Error::Probe { vector: p.vector, error }),
                None => Err(pulse_position::Error::Finished),
            },
            _ => {
                // Nothing answered yet: (re)issue the pending pulse.
                let Some(request) = test.pending() else { unreachable!() };
                *issued = true;
                return self.output(Command::Pulse(request), None, telemetry);
            }
        };
        let (next, event) = match answer {
            Ok(SequenceStep::Pulse(request)) => return self.output(Command::Pulse(request), None, telemetry),
            Ok(SequenceStep::Done(d)) => {
                self.detection = Some(d);
                self.adopt_inductances(&d, s.dc_voltage);
                (self.after_detection(&d), Some(Event::Detected(d)))
            }
            Err(e) => (Phase::Fault { reason: FaultReason::Detection(e), wait: StandstillWait::new() }, None),
        };
        self.phase = next;
        self.output(Command::Resync, event, telemetry)
    }

    /// Hands the estimator the inductances pulse test `d` measured at link voltage `dc_voltage` (V),
    /// blended with the believed ones ([`crate::inductance`]), and believes them from then on. A
    /// measurement the blend or the estimator refuses changes nothing.
    fn adopt_inductances(&mut self, d: &Detection<T>, dc_voltage: T) {
        let Some(update) = self.settings.inductances else { return };
        let told = self.settings.motor;
        let Ok(measured) = d.inductances(dc_voltage, told.rs()) else { return };
        let sigma = crate::inductance::relative_sigma(
            d,
            self.detector.config().short_repeats,
            self.settings.sensor.noise_rms,
        );
        let Some((ld, lq)) = update.blend((told.ld(), told.lq()), (measured.ld, measured.lq), sigma) else {
            return;
        };
        if (ld, lq) == (told.ld(), told.lq()) {
            return;
        }
        let Ok(motor) = pmsm_model::params::MotorParams::new(MotorSpec { ld, lq, ..told.spec() }) else {
            return;
        };
        if self.estimator.set_motor(&motor).is_ok() {
            self.settings.motor = motor;
        }
    }

    /// The phase that follows a finished pulse test.
    fn after_detection(&self, d: &Detection<T>) -> Phase<T> {
        let Some(angle) = d.angle() else {
            let reason = FaultReason::AmbiguousPolarity { margin: d.polarity.margin };
            return Phase::Fault { reason, wait: StandstillWait::new() };
        };
        let floor = self.settings.ekf.min_seed_sigma;
        let sigma = Float::max(detection_sigma(d, &self.detector, self.settings.sensor.noise_rms), floor);
        self.seed_or_commission(Seed { angle, sigma, omega: T::zero(), ..Seed::default() })
    }

    /// The phase once the rotor's angle is known (a pulse test or an alignment): the resistance
    /// measurement along it when one is configured, else the seed.
    fn seed_or_commission(&self, seed: Seed<T>) -> Phase<T> {
        match self.settings.commission {
            None => Phase::Seed(seed, T::zero()),
            Some(c) => {
                let ts = self.settings.sample_time();
                match ResistanceMeasurement::new(seed.angle, c, ts, self.settings.monitor.overcurrent) {
                    Ok(m) => Phase::Commission(m),
                    // Settings were validated at construction; a detected or aligned angle is finite.
                    Err(_) => Phase::Seed(seed, T::zero()),
                }
            }
        }
    }

    fn commission_step(&mut self, s: &Sample<T>, i_ab: AlphaBeta<T>) -> Output<T> {
        let Phase::Commission(m) = &mut self.phase else { unreachable!() };
        if let Some(reason) = sample_fault(s.dc_voltage, s.dt, &self.settings.monitor) {
            return self.fault_now(reason, i_ab);
        }
        let angle = m.angle();
        let out = match m.step(&mut self.foc, s.currents, s.dc_voltage) {
            Ok(out) => out,
            Err(reason) => return self.fault_now(reason, i_ab),
        };
        let estimate = Estimate { theta: angle, omega: T::zero(), nis: None };
        let (command, telemetry) = current_mode_output(out, estimate, i_ab);
        let Some(done) = m.estimate().copied().filter(|_| m.is_complete()) else {
            return self.output(command, None, telemetry);
        };
        let sigma = self.detection.map_or(self.settings.ekf.min_seed_sigma, |d| {
            Float::max(
                detection_sigma(&d, &self.detector, self.settings.sensor.noise_rms),
                self.settings.ekf.min_seed_sigma,
            )
        });
        let motor =
            pmsm_model::params::MotorParams::new(MotorSpec { rs: done.rs, ..self.settings.motor.spec() });
        let accepted = motor.ok().filter(|p| self.estimator.set_motor(p).is_ok());
        let Some(motor) = accepted else {
            let reason = FaultReason::ResistanceMeasurement {
                rs: done.rs,
                current_span: done.i_d[1] - done.i_d[0],
                commanded_span: T::of(2.0) * (done.i_d[1] - done.i_d[0]),
            };
            return self.fault_now(reason, i_ab);
        };
        self.settings.motor = motor;
        self.phase = Phase::Seed(Seed { angle, sigma, omega: T::zero(), ..Seed::default() }, T::zero());
        self.output(command, Some(Event::Commissioned(done)), telemetry)
    }

    /// Seeds the estimator, clears the loops and enters the run phase.
    fn start(&mut self, seed: Seed<T>) -> Result<(), crate::estimator::EstimatorErrorKind> {
        self.estimator.seed(seed).map_err(|e| e.kind())?;
        self.tracker = self
            .settings
            .injection
            .filter(|i| Float::abs(seed.omega) < i.off_above)
            .map(|i| self.new_tracker(i, seed.angle, seed.omega));
        self.last_i_ref = Dq::default();
        self.wanted = Wanted::none();
        self.slow_for = T::zero();
        self.foc.reset();
        self.divergence.clear();
        self.sensors = SensorMonitor::new();
        self.motion = MotionMonitor::new();
        self.commanded = None;
        self.driving = false;
        self.phase = Phase::Run;
        Ok(())
    }

    #[inline]
    fn run_step(&mut self, s: &Sample<T>, i_ab: AlphaBeta<T>, event: Option<Event<T>>) -> Output<T> {
        let limits = &self.settings.monitor;
        let omega = self.estimator.estimate().omega;
        if let Some(reason) = current_fault(s.currents, limits.overcurrent)
            .or_else(|| sample_fault(s.dc_voltage, s.dt, limits))
            .or_else(|| {
                let full_scale = self.settings.sensor.full_scale;
                self.sensors.check(limits, full_scale, s.currents, self.wanted, omega, s.dt)
            })
        {
            return self.fault_now(reason, i_ab);
        }
        let (estimate, i_loop, v_injection) = match self.estimate_step(s, i_ab) {
            Ok(e) => e,
            Err(reason) => return self.fault_now(reason, i_ab),
        };
        let input = FocInput {
            i_ab: i_loop,
            theta: estimate.theta,
            omega: estimate.omega,
            speed_ref: self.speed_ref,
            dc_voltage: s.dc_voltage,
            v_injection,
        };
        let out = match self.foc.step(input) {
            Ok(out) => out,
            Err(e) => return self.fault_now(FaultReason::Controller(e.kind()), i_ab),
        };
        let limits = &self.settings.monitor;
        if let Some(reason) = self.motion.check(
            limits,
            self.speed_ref,
            estimate.omega,
            out.current_limited,
            out.i_dq_ref.q,
            s.dt,
        ) {
            return self.fault_now(reason, i_ab);
        }
        self.commanded = out.v_ab;
        self.driving = true;
        self.last_i_ref = out.i_dq_ref;
        self.wanted = Wanted { i_dq: out.i_dq_ref, angle: estimate.theta + estimate.omega * s.dt };
        if let (Some(tracker), Some(v_dq)) = (&mut self.tracker, out.v_dq) {
            tracker.applied(v_dq - v_injection);
        }
        self.output(command_of(&out), event, telemetry_of(&out, estimate, i_ab))
    }

    /// The angle and speed for this sample, the current the loops should see and the voltage to inject
    /// over the coming period: from the saliency tracker at low speed, from the estimator otherwise, with
    /// the hand-over both ways (the estimator is seeded with the tracker's angle and speed on the way up;
    /// the tracker starts at the estimator's on the way down).
    fn estimate_step(
        &mut self,
        s: &Sample<T>,
        i_ab: AlphaBeta<T>,
    ) -> Result<EstimateStep<T>, FaultReason<T>> {
        let estimator_fault = |e: E::Error| FaultReason::Estimator(e.kind());
        if let (Some(tracker), Some(i)) = (&mut self.tracker, self.settings.injection) {
            let (theta, omega) = tracker.update(i_ab, s.dt, self.last_i_ref);
            let i_loop = tracker.fundamental(i_ab);
            let estimate = Estimate { theta, omega, nis: None };
            if Float::abs(omega) < i.off_above {
                return Ok((estimate, i_loop, tracker.injection()));
            }
            // Up through the band: the estimator takes over at the tracker's angle and speed, and the
            // current of this sample.
            self.tracker = None;
            let seed = Seed {
                angle: theta,
                sigma: self.settings.ekf.min_seed_sigma,
                omega,
                speed_sigma: Some(T::of(0.05) * Float::abs(omega)),
                currents: Some(i_ab),
            };
            self.estimator.seed(seed).map_err(estimator_fault)?;
            self.divergence.clear();
            return Ok((estimate, i_loop, Dq::default()));
        }
        // The voltage of the period that just ended: the command's, or what the ticks applied.
        let v_ab = if self.driving {
            self.commanded.or_else(|| self.foc.current_controller().applied_voltage())
        } else {
            None
        };
        let estimate =
            self.estimator.update(&EstimatorInput { i_ab, v_ab, dt: s.dt }).map_err(estimator_fault)?;
        if let Some(reason) = estimate.nis.and_then(|nis| self.divergence.push(nis)) {
            // An open phase makes the estimator diverge too, before the sensor monitor has seen its
            // eighth of a period.
            let open = self.sensors.open_at_divergence(estimate.omega, s.dt);
            return Err(open.map_or(reason, |phase| FaultReason::OpenPhase { phase }));
        }
        // Down through the band, and slow for a while (a reversal at full torque crosses zero too fast
        // for the estimator to drift, and too fast for the tracker to learn the load): the tracker takes
        // over, injecting from the coming period on.
        let slow = self.settings.injection.is_some_and(|i| Float::abs(estimate.omega) < i.on_below);
        self.slow_for = if slow { self.slow_for + s.dt } else { T::zero() };
        let injection = match self.settings.injection {
            Some(i) if slow && self.slow_for >= i.dwell => {
                let tracker = self.new_tracker(i, estimate.theta, estimate.omega);
                self.tracker = Some(tracker);
                tracker.injection()
            }
            _ => Dq::default(),
        };
        Ok((estimate, i_ab, injection))
    }

    fn new_tracker(&self, settings: InjectionSettings<T>, theta: T, omega: T) -> SaliencyTracker<T> {
        SaliencyTracker::new(settings, &self.settings.motor, self.settings.foc.angle_advance, theta, omega)
    }

    fn fault_step(&mut self, s: &Sample<T>, i_ab: AlphaBeta<T>) -> Output<T> {
        let policy = self.settings.restart;
        let Phase::Fault { wait, .. } = &mut self.phase else { unreachable!() };
        let hold = self.settings.sample_time();
        let catch = self.catch.is_some();
        // With the catch the gates are off and the restart waits only for the delay: the catch takes a
        // turning rotor as it comes. Without it the winding is shorted until the rotor stands still.
        if catch {
            wait.elapse(hold);
        } else {
            wait.sample(&policy, s.currents, hold);
        }
        let mut event = None;
        if wait.ready(&policy) && self.restarts < policy.max_restarts {
            self.restarts += 1;
            self.begin_start();
            event = Some(Event::Restarted);
        }
        let command = if catch { Command::Disable } else { Command::zero_voltage() };
        self.output(command, event, self.idle_telemetry(i_ab))
    }

    /// Enters the fault phase with `reason` at this step: zero voltage, and the standstill wait starts
    /// with this step's currents.
    fn fault_now(&mut self, reason: FaultReason<T>, i_ab: AlphaBeta<T>) -> Output<T> {
        self.estimator.faulted();
        let mut wait = StandstillWait::new();
        let hold = self.settings.sample_time();
        if self.catch.is_some() {
            wait.elapse(hold);
        } else {
            wait.sample(&self.settings.restart, i_ab.to_abc(), hold);
        }
        self.phase = Phase::Fault { reason, wait };
        let command = if self.catch.is_some() { Command::Disable } else { Command::zero_voltage() };
        self.output(command, None, self.idle_telemetry(i_ab))
    }

    fn idle_telemetry(&self, i_ab: AlphaBeta<T>) -> Telemetry<T> {
        let estimate = Estimate { nis: None, ..self.estimator.estimate() };
        Telemetry { estimate, i_ab, ..Telemetry::default() }
    }

    fn output(&self, command: Command<T>, event: Option<Event<T>>, telemetry: Telemetry<T>) -> Output<T> {
        Output { command, phase: self.phase.kind(), event, fault: None, telemetry }
    }
}

impl<T: Scalar, E: Estimator<T>, C: CurrentControl<T>> Drive<T, E, C> {
    /// Replaces the motor the estimator believes in, before it runs (a commissioning result obtained
    /// elsewhere). Allowed in the detect phase.
    ///
    /// # Errors
    /// [`DriveError::Phase`] outside the detect phase; [`DriveError::Config`] (`motor.*`) for parameters
    /// the estimator refuses.
    pub fn set_motor(&mut self, motor: pmsm_model::params::MotorParams<T>) -> Result<(), DriveError> {
        if self.phase.kind() != PhaseKind::Detect {
            return Err(DriveError::Phase { operation: "set the motor", phase: self.phase.kind() });
        }
        self.estimator.set_motor(&motor).map_err(|_| {
            DriveError::Config(pmsm_model::FieldError::new(
                "motor",
                f64::NAN,
                "parameters the estimator accepts",
            ))
        })?;
        self.settings.motor = motor;
        Ok(())
    }
}

/// The command and telemetry of a phase driven in current mode (the alignment, the resistance
/// measurement): the controller's output, or zero voltage once the phase is complete.
fn current_mode_output<T: Scalar>(
    out: Option<FocOutput<T>>,
    estimate: Estimate<T>,
    i_ab: AlphaBeta<T>,
) -> (Command<T>, Telemetry<T>) {
    match out {
        Some(o) => (command_of(&o), telemetry_of(&o, estimate, i_ab)),
        None => (Command::zero_voltage(), Telemetry { estimate, i_ab, ..Telemetry::default() }),
    }
}

fn command_of<T: Scalar>(out: &FocOutput<T>) -> Command<T> {
    match out.actuation {
        Actuation::Duties(d) => Command::Duties(d),
        Actuation::Switching => Command::Switching,
    }
}

fn telemetry_of<T: Scalar>(out: &FocOutput<T>, estimate: Estimate<T>, i_ab: AlphaBeta<T>) -> Telemetry<T> {
    Telemetry { estimate, i_ab, i_dq: out.i_dq, i_dq_ref: out.i_dq_ref, v_ab: out.v_ab }
}

/// Standard deviation (rad) of the detected angle due to sensor noise `noise_rms` (A rms per phase).
///
/// The closed form reads 2θ from the first harmonic of the three axis peaks, whose amplitude is the
/// modulation `ΔI0`; each axis peak is the mean of `n` pulse read-backs along the axis, so its noise is
/// `σ/√n` (read-back along an axis combines the phase currents with unit gain for the pulsed phase). The
/// fit's components then have variance `(2/3)·σ²/n`, and θ (half the angle) `σ²/(6 n ΔI0²)`.
pub fn detection_sigma<T: Scalar>(d: &Detection<T>, detector: &Detector<T>, noise_rms: T) -> T {
    let cfg = detector.config();
    let per_axis = d.vectors.vectors().len() / 3 * usize::from(cfg.short_repeats);
    let n = T::of(per_axis.max(1) as f64);
    let m = Float::max(Float::abs(d.short.modulation), T::of(1e-9));
    noise_rms / (m * Float::sqrt(T::of(6.0) * n))
}

/// What [`Drive::estimate_step`] gives one sample: the angle and speed, the current the loops see, and
/// the voltage to inject over the coming period.
type EstimateStep<T> = (Estimate<T>, AlphaBeta<T>, Dq<T>);
