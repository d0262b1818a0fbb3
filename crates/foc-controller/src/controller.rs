//! The per-sample entry point: speed loop → current reference → current controller.
//!
//! Scheduling (the drive's choice, and the default here): the controller runs once per sample
//! `Ts = 500 µs`. With the default dq PI ([`CurrentController`]) the duties computed at a sample are
//! applied from that instant until the next one (2.5 periods of the free-running 5 kHz carrier); the
//! rotor turns by `ω Ts` meanwhile, which the current controller compensates (see [`crate::current`]).
//! Any other [`CurrentControl`] can take its place ([`FocController::with_current_controller`]), e.g.
//! the [`HysteresisController`](crate::HysteresisController), which switches the legs itself between
//! samples ([`FocController::tick`]).
//!
//! **Errors.** The controller's error is its current controller's, `C::Error`, which must absorb
//! the [`InputError`]s of the inputs this controller checks itself (`C::Error: From<InputError>`; for
//! both built-in current controllers `C::Error` *is* `InputError`). Every input is checked before any
//! state changes, and when the current controller fails for a reason of its own the speed loop is put
//! back as it was: an error always leaves the whole controller untouched.

use crate::config::FocConfig;
use crate::current::CurrentController;
use crate::error::{InputError, check_common, finite_input};
use crate::field_weakening::{FieldWeakeningStatus, OperatingRegion, Weakener};
use crate::reference::{CurrentReference, limit_current};
use crate::seams::{Actuation, AngleSource, CurrentCommand, CurrentControl, CurrentSample, PwmSink};
use crate::speed::SpeedController;
use crate::svpwm::voltage_circle;
use pmsm_model::frames::{Abc, AlphaBeta, Dq};
use pmsm_model::inverter::SwitchState;
use pmsm_model::{FieldError, Real};

/// Inputs of one speed-controlled sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FocInput<T> {
    /// Measured stator current, αβ frame (A).
    pub i_ab: AlphaBeta<T>,
    /// Electrical rotor angle at the sampling instant (rad).
    pub theta: T,
    /// Electrical speed (rad/s).
    pub omega: T,
    /// Speed reference (electrical rad/s; mechanical rpm × 2π np / 60).
    pub speed_ref: T,
    /// DC-link voltage measured at the sampling instant (V, > 0): the modulator and the voltage limit
    /// use it.
    pub dc_voltage: T,
    /// A voltage added to the command outside the loops (V, rotor frame of `theta`; see
    /// [`CurrentSample::v_injection`]). Zero for none.
    pub v_injection: Dq<T>,
}

/// Inputs of one current-controlled sample (speed loop bypassed): exactly what the current controller
/// is given, the reference being scaled down to `Im` first if it is larger.
pub type CurrentInput<T> = CurrentSample<T>;

/// Outputs of one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FocOutput<T> {
    /// How the inverter is driven until the next sample: duties (dead-time compensated if configured)
    /// or, for a switching current controller, states chosen at each [`FocController::tick`].
    pub actuation: Actuation<T>,
    /// The mean αβ voltage of the coming sample when it is known now (V): with duties, the limited
    /// command actually modulated — the voltage an observer should use (with dead-time compensation
    /// still the command: the voltage the inverter is expected to produce). `None` for a switching
    /// controller: the observer gets [`FocController::applied_voltage`] at the end of the sample.
    pub v_ab: Option<AlphaBeta<T>>,
    /// Mean rotor-frame voltage over the coming sample when it is known now (V).
    pub v_dq: Option<Dq<T>>,
    /// Measured current in the rotor frame (A).
    pub i_dq: Dq<T>,
    /// The current reference used (A).
    pub i_dq_ref: Dq<T>,
    /// Whether the current limit `Im` acted.
    pub current_limited: bool,
    /// Whether the DC link limited the current controller (see [`CurrentCommand::voltage_limited`]).
    pub voltage_limited: bool,
    /// What field weakening did at this sample ([`FocConfig::field_weakening`]); `None` when it is
    /// off, and for [`FocController::step_current`], whose reference is the caller's.
    pub field_weakening: Option<FieldWeakeningStatus<T>>,
}

impl<T: Copy> FocOutput<T> {
    /// The duties, when the inverter is driven by duties.
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController, FocInput};
    /// let mut foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    /// let out = foc.step(FocInput { speed_ref: 10.0, dc_voltage: 316.0, ..Default::default() }).unwrap();
    /// let d = out.duties().unwrap();
    /// assert!(d.b > d.c); // θ = 0: the q axis (torque) is +β, between phase b and −c
    /// assert_eq!(out.duties(), out.actuation.duties());
    /// ```
    #[inline]
    pub fn duties(&self) -> Option<Abc<T>> {
        self.actuation.duties()
    }

    /// Whether the voltage, not the current, cut the torque the speed loop asked for: field weakening
    /// is on, the torque was limited, and the reference is on the voltage limit. At this load the
    /// speed reference cannot be reached (or held): the drive should say so, or lower the reference
    /// to where [`FieldWeakeningStatus::max_torque`] meets the load. Below base speed a torque cut is
    /// the current limit, which ends when the speed is reached; this one does not.
    ///
    /// ```
    /// use foc_controller::{CurrentStrategy, FieldWeakening, FocConfig, FocController, FocInput};
    /// let cfg = FocConfig::<f64>::chbeb2009()
    ///     .with_strategy(CurrentStrategy::Mtpa)
    ///     .with_field_weakening(Some(FieldWeakening::recommended()));
    /// let mut foc = FocController::new(cfg).unwrap();
    /// let w = 8000.0 / 60.0 * std::f64::consts::TAU * 5.0; // at 8000 rpm, asked for 10000
    /// let input = FocInput { omega: w, speed_ref: 1.25 * w, dc_voltage: 316.0, ..Default::default() };
    /// let out = foc.step(input).unwrap();
    /// assert!(out.speed_limited());
    /// let fw = out.field_weakening.unwrap();
    /// assert!(fw.torque_limited && fw.torque == fw.max_torque && fw.max_torque < 3.4);
    /// ```
    pub fn speed_limited(&self) -> bool
    where
        T: Real,
    {
        self.field_weakening.is_some_and(|f| f.torque_limited && f.region != OperatingRegion::Base)
    }
}

/// Field-oriented controller: speed PI, current reference (`id = 0` or MTPA) and a current
/// controller `C` — by default the decoupled dq PIs with the DC-link voltage limit, sample-and-hold
/// compensation and SVPWM ([`CurrentController`]).
///
/// ```
/// use foc_controller::{FocConfig, FocController, FocInput};
/// use pmsm_model::frames::AlphaBeta;
/// let mut foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
/// let out = foc
///     .step(FocInput {
///         i_ab: AlphaBeta::new(0.0, 0.0),
///         theta: 0.0,
///         omega: 0.0,
///         speed_ref: 100.0,
///         dc_voltage: 316.0,
///         ..Default::default()
///     })
///     .unwrap();
/// assert!(out.i_dq_ref.q > 0.0 && out.i_dq_ref.d == 0.0); // accelerate with id = 0
/// assert!(out.duties().unwrap().to_array().iter().all(|d| (0.0..=1.0).contains(d)));
/// assert!(out.v_ab.is_some()); // known now: duties
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FocController<T, C = CurrentController<T>> {
    config: FocConfig<T>,
    speed: SpeedController<T>,
    current: C,
}

impl<T: Real> FocController<T> {
    /// Validates `config` and builds the controller with the dq PI current controller it describes
    /// (integrators at zero).
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController};
    /// let mut cfg = FocConfig::<f64>::chbeb2009();
    /// cfg.modulation_limit = 1.5;
    /// let err = FocController::new(cfg).unwrap_err();
    /// assert_eq!(err.field, "modulation_limit");
    /// assert_eq!(err.value, 1.5);
    /// ```
    pub fn new(config: FocConfig<T>) -> Result<Self, FieldError> {
        config.validate()?;
        let current = CurrentController::from_valid_config(&config)?;
        Self::from_valid(config, current)
    }
}

impl<T: Real, C: CurrentControl<T>> FocController<T, C> {
    /// Validates `config` and builds the controller around the current controller `current`.
    /// `config` supplies the speed loop, the current reference and the current limit; its current-loop
    /// settings (gains, `modulation_limit`, `angle_advance`, hold and dead-time compensation) are
    /// validated but are `current`'s business, not this controller's.
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController, HysteresisConfig, HysteresisController};
    /// let cfg = FocConfig::<f64>::chbeb2009();
    /// let band = HysteresisController::new(HysteresisConfig { band: 0.5, max_current: cfg.max_current });
    /// let foc = FocController::with_current_controller(cfg, band.unwrap()).unwrap();
    /// assert_eq!(foc.current_controller().band(), 0.5);
    /// ```
    pub fn with_current_controller(config: FocConfig<T>, current: C) -> Result<Self, FieldError> {
        config.validate()?;
        Self::from_valid(config, current)
    }

    fn from_valid(config: FocConfig<T>, current: C) -> Result<Self, FieldError> {
        let c = &config;
        let m = c.machine;
        let reference = CurrentReference::new(c.strategy, m.ld, m.lq, m.psi_f);
        let weakening = c.field_weakening.map(|fw| Weakener::from_valid(c, fw));
        Ok(Self {
            speed: SpeedController::new(
                c.speed,
                c.sample_time,
                c.max_current,
                reference,
                weakening,
                c.low_speed_current,
            )?,
            current,
            config,
        })
    }

    /// The validated configuration.
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController};
    /// let foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    /// assert_eq!(foc.config().max_current, 15.0);
    /// ```
    pub fn config(&self) -> &FocConfig<T> {
        &self.config
    }

    /// The speed loop (for inspection).
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController};
    /// let foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    /// assert_eq!(foc.speed_controller().max_current(), 15.0);
    /// ```
    pub fn speed_controller(&self) -> &SpeedController<T> {
        &self.speed
    }

    /// The current controller (for inspection).
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController};
    /// let foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    /// assert!(foc.current_controller().voltage_limit() > 182.0);
    /// ```
    pub fn current_controller(&self) -> &C {
        &self.current
    }

    /// The current controller, mutably (to tick it or reconfigure it directly).
    ///
    /// ```
    /// use foc_controller::{CurrentControl, FocConfig, FocController};
    /// let mut foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    /// foc.current_controller_mut().reset();
    /// ```
    pub fn current_controller_mut(&mut self) -> &mut C {
        &mut self.current
    }

    /// The mean αβ voltage the current controller's ticks applied since the last sample (V), for an
    /// observer's prediction over that period; `None` for a duty controller, whose command carried
    /// its voltage ([`FocOutput::v_ab`]). Read it *before* the next [`step`](Self::step), which
    /// restarts the mean.
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController};
    /// let foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    /// assert_eq!(foc.applied_voltage(), None);
    /// ```
    pub fn applied_voltage(&self) -> Option<AlphaBeta<T>> {
        self.current.applied_voltage()
    }

    /// Clears all integrators (and whatever state the current controller keeps).
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController, FocInput};
    /// let mut foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    /// foc.step(FocInput { speed_ref: 100.0, dc_voltage: 316.0, ..Default::default() }).unwrap();
    /// foc.reset();
    /// assert_eq!(foc.speed_controller().pi().integral(), 0.0);
    /// ```
    pub fn reset(&mut self) {
        self.speed.reset();
        self.current.reset();
    }
}

impl<T: Real, C: CurrentControl<T>> FocController<T, C>
where
    C::Error: From<InputError>,
{
    /// One speed-controlled sample. Invalid inputs are rejected and leave the state untouched.
    #[inline]
    pub fn step(&mut self, input: FocInput<T>) -> Result<FocOutput<T>, C::Error> {
        check_common(input.i_ab, input.theta, input.omega, input.dc_voltage)?;
        finite_input("speed_ref", input.speed_ref)?;
        let before = self.speed.undo_point();
        // Without field weakening, exactly the controller that never had it.
        let (s, circle) = if self.speed.weakens() {
            let circle = voltage_circle(self.config.modulation_limit, input.dc_voltage);
            let used = self.speed.voltage_used(self.current.applied_voltage());
            (self.speed.step_weakened(input.speed_ref, input.omega, circle, used), circle)
        } else {
            (self.speed.step(input.speed_ref, input.omega), T::zero())
        };
        let sample = CurrentSample {
            i_ab: input.i_ab,
            theta: input.theta,
            omega: input.omega,
            i_dq_ref: s.i_dq_ref,
            dc_voltage: input.dc_voltage,
            v_injection: input.v_injection,
        };
        match self.current.sample(&sample) {
            Ok(c) => {
                self.speed.observe(c.v_ab, circle);
                Ok(output(c, s.i_dq_ref, s.current_limited, s.field_weakening))
            }
            Err(e) => {
                self.speed.undo(before);
                Err(e)
            }
        }
    }

    /// One current-controlled sample (the speed loop is bypassed but kept bumpless: its integrator
    /// follows the commanded amplitude, so [`FocController::step`] can take over at any sample).
    /// Invalid inputs are rejected and leave the state untouched.
    ///
    /// ```
    /// use foc_controller::{CurrentInput, FocConfig, FocController};
    /// use pmsm_model::frames::Dq;
    /// let mut foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    /// let input = CurrentInput { i_dq_ref: Dq::new(0.0, 40.0), dc_voltage: 316.0, ..Default::default() };
    /// let out = foc.step_current(input).unwrap();
    /// assert!(out.current_limited && out.i_dq_ref == Dq::new(0.0, 15.0));
    /// ```
    #[inline]
    pub fn step_current(&mut self, input: CurrentInput<T>) -> Result<FocOutput<T>, C::Error> {
        input.check()?;
        let r = limit_current(input.i_dq_ref, self.config.max_current);
        let c = self.current.sample(&CurrentSample { i_dq_ref: r.dq, ..input })?;
        self.speed.preset(r.amplitude);
        self.speed.observe(c.v_ab, voltage_circle(self.config.modulation_limit, input.dc_voltage));
        Ok(output(c, r.dq, r.limited, None))
    }

    /// One speed-controlled sample through the seams: reads the rotor state from `angle`, writes
    /// the duties to `pwm` when the current controller drives by duties (a switching one is driven by
    /// [`FocController::tick`] instead, and `pwm` is left alone). On an error nothing is written.
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController, RotorState};
    /// use pmsm_model::frames::{Abc, AlphaBeta};
    /// let mut foc = FocController::new(FocConfig::<f32>::chbeb2009()).unwrap();
    /// let mut encoder = RotorState { theta: 1.0, omega: 0.0 };
    /// let mut duties = Abc::new(0.0, 0.0, 0.0);
    /// foc.run(AlphaBeta::new(0.0, 0.0), 50.0, 316.0, &mut encoder, &mut duties).unwrap();
    /// assert!(duties.a > 0.0);
    /// ```
    pub fn run<A: AngleSource<T>, P: PwmSink<T>>(
        &mut self,
        i_ab: AlphaBeta<T>,
        speed_ref: T,
        dc_voltage: T,
        angle: &mut A,
        pwm: &mut P,
    ) -> Result<FocOutput<T>, C::Error> {
        let r = angle.rotor();
        let input =
            FocInput { i_ab, theta: r.theta, omega: r.omega, speed_ref, dc_voltage, ..FocInput::default() };
        let out = self.step(input)?;
        if let Some(d) = out.duties() {
            pwm.set_duties(d);
        }
        Ok(out)
    }

    /// Between samples, at the fast rate: forwards to the current controller's
    /// [`CurrentControl::tick`] — the phase currents now (A) and how long the returned state will be
    /// held (s). `Ok(None)` for a duty controller.
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController};
    /// use pmsm_model::frames::Abc;
    /// let mut foc = FocController::new(FocConfig::<f64>::chbeb2009()).unwrap();
    /// assert_eq!(foc.tick(Abc::new(0.0, 0.0, 0.0), 1e-6), Ok(None));
    /// ```
    #[inline]
    pub fn tick(&mut self, i_abc: Abc<T>, hold: T) -> Result<Option<SwitchState>, C::Error> {
        self.current.tick(i_abc, hold)
    }
}

#[inline]
fn output<T: Real>(
    c: CurrentCommand<T>,
    i_dq_ref: Dq<T>,
    current_limited: bool,
    field_weakening: Option<FieldWeakeningStatus<T>>,
) -> FocOutput<T> {
    FocOutput {
        actuation: c.actuation,
        v_ab: c.v_ab,
        v_dq: c.v_dq,
        i_dq: c.i_dq,
        i_dq_ref,
        current_limited,
        voltage_limited: c.voltage_limited,
        field_weakening,
    }
}
