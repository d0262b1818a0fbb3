//! The sensorless drive as an explicit state machine, and its per-sample control step.
//!
//! ```text
//!            detect() ok, polarity decided          seed()               step() …
//!  Detect ──────────────────────────────────▶ Seed ───────▶ Run ──────────────────────┐
//!    ▲  └── detection failed / ambiguous ──┐                 │ overcurrent, NIS        │
//!    │                                     ▼                 ▼ divergence, bad number │
//!    └──────────── restart() ─────────── Fault{reason} ◀─────┘                         │
//!                                                      ◀─────────────────────────────┘
//! ```
//!
//! In `Seed`, before the seed, the optional standstill resistance measurement ([`crate::commission`]):
//! [`SensorlessDrive::commissioning`] gives the measurement to step once per `Ts`,
//! [`SensorlessDrive::set_model_resistance`] hands its result to the EKF, and a failed measurement is
//! the caller's [`SensorlessDrive::trip`] into `Fault`.
//!
//! [`SensorlessDrive::step`] is the control step that runs every `Ts`: overcurrent check → EKF
//! measurement update with the sampled currents → NIS divergence monitor → FOC (speed PI, current PIs,
//! SVPWM, dead-time compensation if configured) on the estimated angle and speed → EKF prediction over the
//! coming sample with the αβ voltage the modulator will actually apply (the duties are held from the
//! sampling instant for `Ts`; with dead-time compensation, the command, which the corrected duties make the
//! inverter produce). Outside
//! `Run` it returns the safe output: all three legs at 50 % (zero voltage, the winding shorted on average).
//! The step is generic over `f32`/`f64` and does not allocate.

use ekf::{Ekf, NisMonitor};
use foc_controller::{FocConfig, FocController, FocInput};
use nalgebra::{SMatrix, SVector};
use num_traits::Float;
use pmsm_model::frames::{Abc, AlphaBeta, Dq};
use pmsm_model::params::{MotorParams, MotorSpec};
use pulse_position::{Detection, Detector, Probe};

use crate::commission::{CommissionSettings, ResistanceCommissioning};
use crate::error::{ConfigError, DriveError};
use crate::model::{Discretisation, PmsmModel, Scalar};

/// Samples in the NIS divergence window (20 ms at `Ts` = 500 µs).
pub const NIS_WINDOW: usize = 40;

/// Noise and initial-uncertainty settings of the EKF (per sample; variances).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfTuning<T> {
    /// How the motor model is discretised.
    pub discretisation: Discretisation,
    /// Process noise of each current, A² per sample (covers voltage errors: dead time, PWM, Vdc).
    pub q_current: T,
    /// Process noise of the speed, (rad/s)² per sample: the random walk that stands for the unknown load.
    pub q_speed: T,
    /// Process noise of the angle, rad² per sample.
    pub q_angle: T,
    /// Measurement noise of each of iα, iβ, A².
    pub r_current: T,
    /// Initial variance of the currents, A².
    pub p0_current: T,
    /// Initial variance of the speed, (rad/s)² (the drive starts from standstill).
    pub p0_speed: T,
    /// Smallest standard deviation given to a seeded angle, rad (covers the detector's systematic error).
    pub min_seed_sigma: T,
}

impl<T: Scalar> EkfTuning<T> {
    /// The tuning used throughout the project for the built-in motor, with measurement noise for a sensor
    /// of `noise_rms` amperes rms per phase and ADC step `lsb` amperes. The Clarke transform of three
    /// independent phase errors gives iα and iβ a variance of 2/3 of the phase variance each.
    pub fn chbeb2009(noise_rms: T, lsb: T) -> Self {
        let phase_var = noise_rms * noise_rms + lsb * lsb / T::of(12.0);
        Self {
            discretisation: Discretisation::default(),
            q_current: T::of(4e-4),
            q_speed: T::of(4.0),
            q_angle: T::of(1e-6),
            r_current: Float::max(phase_var * T::of(2.0 / 3.0), T::of(1e-8)),
            p0_current: T::of(1e-2),
            p0_speed: T::of(1.0),
            min_seed_sigma: T::of(5f64.to_radians()),
        }
    }

    /// The process noise `Q = diag(q_current, q_current, q_speed, q_angle)`.
    pub fn process_noise(&self) -> SMatrix<T, 4, 4> {
        let d = SVector::<T, 4>::new(self.q_current, self.q_current, self.q_speed, self.q_angle);
        SMatrix::from_diagonal(&d)
    }

    /// The measurement noise `R = r_current · I`.
    pub fn measurement_noise(&self) -> SMatrix<T, 2, 2> {
        SMatrix::from_diagonal_element(self.r_current)
    }

    /// The covariance of a seed with angle standard deviation `sigma` (rad):
    /// `diag(p0_current, p0_current, p0_speed, σ²)`.
    pub fn seed_covariance(&self, sigma: T) -> SMatrix<T, 4, 4> {
        let d = SVector::<T, 4>::new(self.p0_current, self.p0_current, self.p0_speed, sigma * sigma);
        SMatrix::from_diagonal(&d)
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let non_negative =
            [("q_current", self.q_current), ("q_speed", self.q_speed), ("q_angle", self.q_angle)];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= T::zero()) {
                return Err(ConfigError::new(field, v.to_f64(), "finite and >= 0"));
            }
        }
        let positive = [
            ("r_current", self.r_current),
            ("p0_current", self.p0_current),
            ("p0_speed", self.p0_speed),
            ("min_seed_sigma", self.min_seed_sigma),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > T::zero()) {
                return Err(ConfigError::new(field, v.to_f64(), "finite and > 0"));
            }
        }
        Ok(())
    }
}

/// Limits that move the drive to [`Phase::Fault`].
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

    fn validate(&self) -> Result<(), ConfigError> {
        for (field, v) in [("nis_limit", self.nis_limit), ("overcurrent", self.overcurrent)] {
            if !(v.is_finite() && v > T::zero()) {
                return Err(ConfigError::new(field, v.to_f64(), "finite and > 0"));
            }
        }
        Ok(())
    }
}

/// Everything the control step needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig<T> {
    /// The motor as the EKF believes it to be (may differ from the real one).
    pub model: MotorParams<T>,
    /// EKF noise settings.
    pub ekf: EkfTuning<T>,
    /// The field-oriented controller (its `sample_time` is the control period `Ts`).
    pub foc: FocConfig<T>,
    /// Fault limits.
    pub monitor: MonitorConfig<T>,
}

impl<T: Scalar> ControllerConfig<T> {
    /// The built-in motor with the project's tuning and a 20 mA rms, 12-bit ±20 A current sensor.
    pub fn chbeb2009() -> Self {
        Self {
            model: MotorParams::chbeb2009(),
            ekf: EkfTuning::chbeb2009(T::of(0.02), T::of(40.0 / 4096.0)),
            foc: FocConfig::chbeb2009(),
            monitor: MonitorConfig::chbeb2009(),
        }
    }
}

/// Checks the filter and monitor settings of `c` (the FOC settings are checked by its constructor).
pub(crate) fn validate_settings<T: Scalar>(c: &ControllerConfig<T>) -> Result<(), ConfigError> {
    c.ekf.validate().map_err(|e| e.within("ekf"))?;
    c.monitor.validate().map_err(|e| e.within("monitor"))
}

/// Why the drive stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum FaultReason {
    /// A measured phase current exceeded [`MonitorConfig::overcurrent`].
    Overcurrent {
        /// The largest absolute phase current (A).
        current: f64,
        /// The limit (A).
        limit: f64,
    },
    /// The windowed mean NIS exceeded [`MonitorConfig::nis_limit`]: the estimate no longer explains the
    /// currents.
    Divergence {
        /// Mean NIS over the window.
        mean_nis: f64,
        /// The limit.
        limit: f64,
    },
    /// The detector could not decide the magnet polarity.
    AmbiguousPolarity {
        /// Its mean polarity margin.
        margin: f64,
    },
    /// The detector failed (no response, too little saliency, overcurrent, probe failure).
    DetectionFailed {
        /// The detector's error, as text.
        message: String,
    },
    /// The filter or the controller rejected a number (NaN sample, covariance lost definiteness).
    Numerical {
        /// What was rejected, as text.
        message: String,
    },
    /// The standstill resistance measurement ([`crate::commission`]) failed: the d current did not follow
    /// the command (a broken phase, a tripped inverter) or the estimate is not a positive number.
    ResistanceMeasurement {
        /// The estimate (Ω; may be non-finite).
        rs: f64,
        /// Measured d-current difference between the two levels (A).
        current_span: f64,
        /// Commanded difference (A); at least half of it is required.
        commanded_span: f64,
    },
}

impl std::fmt::Display for FaultReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FaultReason::Overcurrent { current, limit } => {
                write!(f, "overcurrent: {current:.2} A > {limit} A")
            }
            FaultReason::Divergence { mean_nis, limit } => {
                write!(f, "estimator divergence: mean NIS {mean_nis:.1} > {limit}")
            }
            FaultReason::AmbiguousPolarity { margin } => write!(f, "ambiguous polarity (margin {margin:.4})"),
            FaultReason::DetectionFailed { message } => write!(f, "detection failed: {message}"),
            FaultReason::Numerical { message } => write!(f, "numerical fault: {message}"),
            FaultReason::ResistanceMeasurement { rs, current_span, commanded_span } => write!(
                f,
                "resistance measurement failed: Rs = {rs} ohm from a d-current span of {current_span:.3} A \
                 (commanded {commanded_span} A)"
            ),
        }
    }
}

/// The drive's state.
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    /// Standstill, waiting for the initial-position test.
    Detect,
    /// The rotor angle is known; the filter is to be seeded.
    Seed {
        /// Detected electrical angle (rad, `[0, 2π)`).
        angle: f64,
        /// Its standard deviation used for the seed (rad).
        sigma: f64,
    },
    /// Closed-loop sensorless speed control.
    Run,
    /// Stopped (zero voltage); [`SensorlessDrive::restart`] returns to [`Phase::Detect`].
    Fault(FaultReason),
}

/// [`Phase`] without its data, for per-sample records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PhaseKind {
    /// [`Phase::Detect`].
    Detect,
    /// [`Phase::Seed`].
    Seed,
    /// [`Phase::Run`].
    Run,
    /// [`Phase::Fault`].
    Fault,
}

impl Phase {
    /// The phase without its data.
    pub fn kind(&self) -> PhaseKind {
        match self {
            Phase::Detect => PhaseKind::Detect,
            Phase::Seed { .. } => PhaseKind::Seed,
            Phase::Run => PhaseKind::Run,
            Phase::Fault(_) => PhaseKind::Fault,
        }
    }
}

/// What one control step produced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepOutput<T> {
    /// Duties of the three legs for the coming sample, in `[0, 1]`.
    pub duties: Abc<T>,
    /// The αβ voltage they produce on average (V): the EKF's input for the coming sample.
    pub v_ab: AlphaBeta<T>,
    /// The measured current in αβ (A).
    pub i_ab: AlphaBeta<T>,
    /// The measured current parked with the estimated angle (A).
    pub i_dq: Dq<T>,
    /// The current reference (A).
    pub i_dq_ref: Dq<T>,
    /// Estimated electrical angle at the sampling instant (rad, `[0, 2π)`), after the update.
    pub theta: T,
    /// Estimated electrical speed (rad/s), after the update.
    pub omega: T,
    /// NIS of this sample's innovation (0 outside `Run`).
    pub nis: T,
}

impl<T: Scalar> StepOutput<T> {
    /// All legs at 50 % (zero voltage), everything else zero.
    pub(crate) fn safe() -> Self {
        let h = T::of(0.5);
        Self { duties: Abc::new(h, h, h), ..Self::default() }
    }
}

/// The sensorless drive: EKF, FOC, monitors and the start-up state machine.
///
/// ```
/// use pmsm_model::frames::Abc;
/// use sensorless_drive::drive::{ControllerConfig, PhaseKind, SensorlessDrive};
///
/// let mut drive = SensorlessDrive::new(ControllerConfig::<f64>::chbeb2009())?;
/// assert_eq!(drive.phase().kind(), PhaseKind::Detect);
/// drive.seed(0.3, 0.05)?; // angle known from elsewhere (e.g. the pulse test)
/// let out = drive.step(Abc::new(0.0, 0.0, 0.0), 100.0);
/// assert_eq!(drive.phase().kind(), PhaseKind::Run);
/// assert!(out.v_ab.norm() > 0.0); // it accelerates
/// # Ok::<(), sensorless_drive::DriveError>(())
/// ```
#[derive(Debug, Clone)]
pub struct SensorlessDrive<T: Scalar> {
    config: ControllerConfig<T>,
    model: PmsmModel<T>,
    ekf: Ekf<T, 4, 2>,
    foc: FocController<T>,
    monitor: NisMonitor<T, NIS_WINDOW>,
    phase: Phase,
    detection: Option<Detection<T>>,
}

impl<T: Scalar> SensorlessDrive<T> {
    /// Validates `config` and builds the drive in [`Phase::Detect`].
    ///
    /// # Errors
    /// [`DriveError::Config`] naming the field (`ekf.*`, `monitor.*`, `foc.*`), or
    /// [`DriveError::Filter`] when the noise matrices are rejected.
    pub fn new(config: ControllerConfig<T>) -> Result<Self, DriveError> {
        validate_settings(&config)?;
        let model = PmsmModel::new(&config.model, config.ekf.discretisation)
            .map_err(|e| ConfigError::from(e).within("ekf"))?;
        let foc = FocController::new(config.foc).map_err(|e| ConfigError::from(e).within("foc"))?;
        let e = &config.ekf;
        let p0 = e.seed_covariance(e.min_seed_sigma);
        let ekf = Ekf::new(SVector::zeros(), p0, e.process_noise(), e.measurement_noise())?;
        let monitor = NisMonitor::new(2, T::of(0.99))?;
        Ok(Self { config, model, ekf, foc, monitor, phase: Phase::Detect, detection: None })
    }

    /// The current phase.
    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig<T> {
        &self.config
    }

    /// The filter (state `[iα, iβ, ω, θ]`, covariance, last innovation).
    pub fn filter(&self) -> &Ekf<T, 4, 2> {
        &self.ekf
    }

    /// The EKF's motor model.
    pub fn model(&self) -> &PmsmModel<T> {
        &self.model
    }

    /// The field-oriented controller.
    pub fn controller(&self) -> &FocController<T> {
        &self.foc
    }

    /// The last detection, if one succeeded.
    pub fn detection(&self) -> Option<&Detection<T>> {
        self.detection.as_ref()
    }

    /// Runs the initial-position test through `probe` (the stopped machine). Moves `Detect` to `Seed`
    /// when the polarity is decided, to `Fault` otherwise. `noise_rms` is the current sensor's noise (A
    /// rms per phase), from which the angle's standard deviation is estimated.
    ///
    /// # Errors
    /// [`DriveError::Phase`] outside [`Phase::Detect`].
    pub fn detect<P: Probe<T>>(
        &mut self,
        detector: &Detector<T>,
        probe: &mut P,
        noise_rms: T,
    ) -> Result<&Phase, DriveError> {
        self.expect(PhaseKind::Detect, "detect")?;
        self.phase = match detector.detect(probe) {
            Err(e) => Phase::Fault(FaultReason::DetectionFailed { message: format!("{e:?}") }),
            Ok(d) => {
                self.detection = Some(d);
                match d.angle() {
                    None => {
                        Phase::Fault(FaultReason::AmbiguousPolarity { margin: d.polarity.margin.to_f64() })
                    }
                    Some(angle) => {
                        let sigma = Float::max(
                            detection_sigma(&d, detector, noise_rms),
                            self.config.ekf.min_seed_sigma,
                        );
                        Phase::Seed { angle: angle.to_f64(), sigma: sigma.to_f64() }
                    }
                }
            }
        };
        Ok(&self.phase)
    }

    /// Seeds the filter with electrical angle `angle` (rad) of standard deviation `sigma` (rad; raised to
    /// at least [`EkfTuning::min_seed_sigma`]), zero current and zero speed, clears the controller and
    /// enters [`Phase::Run`]. Allowed from `Detect` (an angle known by other means) and `Seed`.
    ///
    /// # Errors
    /// [`DriveError::Phase`] from `Run` or `Fault`; [`DriveError::Filter`] for a non-finite angle.
    pub fn seed(&mut self, angle: T, sigma: T) -> Result<(), DriveError> {
        self.seed_running(angle, sigma, T::zero())
    }

    /// [`seed`](Self::seed) with a known electrical speed `omega` (rad/s): a flying start, e.g. after a
    /// speed measurement by other means, or to replay recorded data.
    ///
    /// # Errors
    /// As [`seed`](Self::seed); a non-finite `omega` is rejected by the filter.
    pub fn seed_running(&mut self, angle: T, sigma: T, omega: T) -> Result<(), DriveError> {
        if !matches!(self.phase.kind(), PhaseKind::Detect | PhaseKind::Seed) {
            return Err(DriveError::Phase { operation: "seed", phase: self.phase.kind() });
        }
        let e = &self.config.ekf;
        let sigma =
            if Float::is_finite(sigma) { Float::max(sigma, e.min_seed_sigma) } else { e.min_seed_sigma };
        let x0 = SVector::<T, 4>::new(T::zero(), T::zero(), omega, pmsm_model::frames::wrap_2pi(angle));
        self.ekf.reset(x0, e.seed_covariance(sigma))?;
        self.foc.reset();
        self.monitor.clear();
        self.phase = Phase::Run;
        Ok(())
    }

    /// Seeds the filter from [`Phase::Seed`] with the detected angle and its standard deviation.
    ///
    /// # Errors
    /// [`DriveError::Phase`] outside [`Phase::Seed`].
    pub fn seed_detected(&mut self) -> Result<(), DriveError> {
        match self.phase {
            Phase::Seed { angle, sigma } => self.seed(T::of(angle), T::of(sigma)),
            _ => Err(DriveError::Phase { operation: "seed from the detection", phase: self.phase.kind() }),
        }
    }

    /// The standstill resistance measurement along the detected d axis, with this drive's controller
    /// and overcurrent limit: run it (one [`ResistanceCommissioning::step`] per `Ts`) before
    /// [`seed_detected`](Self::seed_detected), then give its estimate to
    /// [`set_model_resistance`](Self::set_model_resistance). See [`crate::commission`].
    ///
    /// # Errors
    /// [`DriveError::Phase`] outside [`Phase::Seed`]; [`DriveError::Config`] (`commission.settings.*`) for
    /// invalid settings.
    pub fn commissioning(
        &self,
        settings: CommissionSettings<T>,
    ) -> Result<ResistanceCommissioning<T>, DriveError> {
        let Phase::Seed { angle, .. } = self.phase else {
            return Err(DriveError::Phase { operation: "commission", phase: self.phase.kind() });
        };
        let c = &self.config;
        ResistanceCommissioning::new(c.foc, T::of(angle), settings, c.monitor.overcurrent)
            .map_err(|e| e.within("commission").into())
    }

    /// Replaces the stator resistance of the EKF's motor model (and of [`config`](Self::config)`.model`)
    /// by `rs` ohms, e.g. the result of [`commissioning`](Self::commissioning). Allowed before the
    /// filter runs, in `Detect` and `Seed`.
    ///
    /// ```
    /// use sensorless_drive::{ControllerConfig, SensorlessDrive};
    /// let mut drive = SensorlessDrive::new(ControllerConfig::<f64>::chbeb2009())?;
    /// drive.set_model_resistance(1.82)?;
    /// assert_eq!(drive.config().model.rs(), 1.82);
    /// let e = drive.set_model_resistance(-1.0).unwrap_err().to_string();
    /// assert_eq!(e, "invalid setting `model.rs` = -1: expected finite and > 0");
    /// # Ok::<(), sensorless_drive::DriveError>(())
    /// ```
    ///
    /// # Errors
    /// [`DriveError::Phase`] in `Run` or `Fault`; [`DriveError::Config`] (`model.rs`) for a value the
    /// motor parameters reject.
    pub fn set_model_resistance(&mut self, rs: T) -> Result<(), DriveError> {
        if !matches!(self.phase.kind(), PhaseKind::Detect | PhaseKind::Seed) {
            return Err(DriveError::Phase {
                operation: "set the model resistance",
                phase: self.phase.kind(),
            });
        }
        let err = |e: pmsm_model::FieldError| ConfigError::from(e).within("model");
        let model = MotorParams::new(MotorSpec { rs, ..self.config.model.spec() }).map_err(err)?;
        self.model = PmsmModel::new(&model, self.config.ekf.discretisation)
            .map_err(|e| ConfigError::from(e).within("ekf"))?;
        self.config.model = model;
        Ok(())
    }

    /// Leaves [`Phase::Fault`] for [`Phase::Detect`] (the machine must be at standstill again).
    ///
    /// # Errors
    /// [`DriveError::Phase`] outside [`Phase::Fault`].
    pub fn restart(&mut self) -> Result<(), DriveError> {
        self.expect(PhaseKind::Fault, "restart")?;
        self.phase = Phase::Detect;
        self.detection = None;
        Ok(())
    }

    /// Forces [`Phase::Fault`] with `reason` (an external trip).
    pub fn trip(&mut self, reason: FaultReason) {
        self.phase = Phase::Fault(reason);
    }

    fn expect(&self, kind: PhaseKind, operation: &'static str) -> Result<(), DriveError> {
        if self.phase.kind() == kind {
            Ok(())
        } else {
            Err(DriveError::Phase { operation, phase: self.phase.kind() })
        }
    }

    /// The output that holds the machine at zero voltage.
    fn safe_output(&self, i_ab: AlphaBeta<T>) -> StepOutput<T> {
        let x = self.ekf.state();
        StepOutput { i_ab, theta: x[3], omega: x[2], ..StepOutput::safe() }
    }

    /// One control period: measured phase currents `i_abc` (A) at the sampling instant and the speed
    /// reference `speed_ref` (electrical rad/s). Returns the duties to hold until the next sample. A
    /// fault detected here moves the drive to [`Phase::Fault`] and returns the safe output.
    pub fn step(&mut self, i_abc: Abc<T>, speed_ref: T) -> StepOutput<T> {
        let i_ab = i_abc.to_alpha_beta();
        if self.phase != Phase::Run {
            return self.safe_output(i_ab);
        }
        if let Some(reason) = current_fault(i_abc, self.config.monitor.overcurrent) {
            self.phase = Phase::Fault(reason);
            return self.safe_output(i_ab);
        }
        let z = SVector::<T, 2>::new(i_ab.alpha, i_ab.beta);
        let innovation = match self.ekf.update(&self.model, &z) {
            Ok(inn) => inn,
            Err(e) => return self.numerical_fault(e.to_string(), i_ab),
        };
        self.monitor.push(innovation.nis);
        if let Some(mean) = self.monitor.mean()
            && mean > self.config.monitor.nis_limit
        {
            let limit = self.config.monitor.nis_limit.to_f64();
            self.phase = Phase::Fault(FaultReason::Divergence { mean_nis: mean.to_f64(), limit });
            return self.safe_output(i_ab);
        }
        let x = *self.ekf.state();
        let (theta, omega) = (x[3], x[2]);
        let foc = match self.foc.step(FocInput { i_ab, theta, omega, speed_ref }) {
            Ok(out) => out,
            Err(e) => return self.numerical_fault(e.to_string(), i_ab),
        };
        let u = SVector::<T, 2>::new(foc.v_ab.alpha, foc.v_ab.beta);
        if let Err(e) = self.ekf.predict(&self.model, &u, self.config.foc.sample_time) {
            return self.numerical_fault(e.to_string(), i_ab);
        }
        StepOutput {
            duties: foc.duties,
            v_ab: foc.v_ab,
            i_ab,
            i_dq: foc.i_dq,
            i_dq_ref: foc.i_dq_ref,
            theta,
            omega,
            nis: innovation.nis,
        }
    }

    fn numerical_fault(&mut self, message: String, i_ab: AlphaBeta<T>) -> StepOutput<T> {
        self.phase = Phase::Fault(FaultReason::Numerical { message });
        self.safe_output(i_ab)
    }
}

/// The fault, if any, in measured phase currents `i_abc` (A): a non-finite sample, or a phase above
/// `limit` (A).
#[inline]
pub(crate) fn current_fault<T: Scalar>(i_abc: Abc<T>, limit: T) -> Option<FaultReason> {
    if !i_abc.to_array().iter().all(|i| Float::is_finite(*i)) {
        return Some(FaultReason::Numerical { message: format!("measured phase currents {i_abc:?}") });
    }
    let peak = Float::max(Float::max(Float::abs(i_abc.a), Float::abs(i_abc.b)), Float::abs(i_abc.c));
    (peak > limit).then(|| FaultReason::Overcurrent { current: peak.to_f64(), limit: limit.to_f64() })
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
