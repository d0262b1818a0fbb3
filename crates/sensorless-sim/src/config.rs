//! The complete, validated description of a simulated drive: the real motor and inverter (the plant),
//! the controller and filter settings, the detector, the current sensor and the plant options.
//!
//! [`SimConfig::chbeb2009`] is the built-in default: Table III motor, 316 V / 5 kHz inverter, the
//! paper's `Ts` = 500 µs, a 20 mA rms 12-bit ±20 A current sensor, the saturating plant (so that the
//! polarity test works) on the switching inverter, and dead-time compensation whenever the plant's inverter
//! has a dead time (it has none by default). The standstill resistance measurement is available but off.

use foc_controller::{
    CurrentStrategy, DeadTimeCompensation, FieldWeakening, FocConfig, FocController, HysteresisConfig,
    LowSpeedCurrent, Machine, Tuning,
};
use pmsm_model::inverter::PwmMode;
use pmsm_model::magnetics::{
    CHBEB2009_AXIS_SHIFT, CHBEB2009_B, CrossSaturating, SATURATION_EXPONENT, SaturatingD,
};
use pmsm_model::params::chbeb2009::TABLE_III;
use pmsm_model::params::{InverterParams, MotorParams};
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pulse_position::{DetectorConfig, PulseFit, Saliency};
use sensorless_drive::adaptive::AdaptiveSettings;
use sensorless_drive::load::LoadSettings;
use sensorless_drive::{
    AlignmentSettings, CatchSettings, CommissionSettings, DriveSettings, EkfTuning, InductanceUpdate,
    InjectionSettings, MonitorConfig, RestartPolicy, SensorSettings,
};

use crate::error::ConfigError;
use crate::scenario::Mismatch;

/// The default current band of the dead-time compensation (A); see [`SimConfig::dead_time_compensation`].
///
/// 50 mA is 2.5 times the 20 mA rms noise of the built-in current sensor: outside the band a measured
/// current has the sign of the true one with 99 % probability, inside it the correction fades linearly
/// to zero rather than flipping on noise. The simulated inverter takes the sign of the current itself,
/// so only noise blurs it; at speed the controller widens the band by the current's swing over the hold.
/// Measured with 1 µs of dead time under rated load (one seed each): up to 0.1 A the band hardly matters
/// (at 1000 rpm a bias of −0.11° to −0.19°, at 10 rpm +1.8° to +2.4°, against +2.8° without dead time);
/// from 0.2 A on the phase currents spend so long inside the band at a few rpm, under-compensated, that
/// the angle error at 10 rpm grows to −11° (0.2 A) and −22° (0.5 A).
pub const DEAD_TIME_BAND: f64 = 0.05;

/// The plant's flux–current map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Magnetics {
    /// Constant `Ld`, `Lq` (the EKF's own assumption).
    Linear,
    /// `pmsm_model::magnetics::SaturatingD::chbeb2009()`: d-axis saturation with magnet bias (needed for
    /// the long-pulse polarity test).
    #[default]
    Saturating,
    /// [`Saturating`](Self::Saturating) with cross-saturation (`pmsm_model::magnetics::CrossSaturating`):
    /// the saliency axis turns by 5° (`CHBEB2009_AXIS_SHIFT`) at the built-in motor's rated current, and
    /// in proportion to `iq` about it. Table III gives no cross-saturation; this plant shows what one does
    /// to the saliency tracker and its `axis_shift`.
    CrossSaturating,
}

impl Magnetics {
    /// The [`Saturating`](Self::Saturating) plant's map for `motor`: its `Ld` at the magnet flux, the
    /// built-in calibration's `B` and exponent.
    ///
    /// # Errors
    /// `motor.a` when the motor's `ψf / Ld` is too small for that `B`.
    pub fn saturating(motor: &MotorParams<f64>) -> Result<SaturatingD<f64>, ConfigError> {
        SaturatingD::with_ld_and_b(motor, CHBEB2009_B, SATURATION_EXPONENT)
            .map_err(|e| ConfigError::from(e).within("motor"))
    }

    /// The [`CrossSaturating`](Self::CrossSaturating) plant's map for `motor`: [`Magnetics::saturating`]
    /// with the coupling that turns the saliency axis by `CHBEB2009_AXIS_SHIFT` at Table III's rated
    /// current (for the built-in motor, `CrossSaturating::chbeb2009()`).
    ///
    /// ```
    /// use pmsm_model::magnetics::CrossSaturating;
    /// use sensorless_sim::Magnetics;
    /// let m = Magnetics::cross_saturating(&pmsm_model::params::MotorParams::chbeb2009())?;
    /// assert_eq!(m, CrossSaturating::chbeb2009());
    /// # Ok::<(), sensorless_sim::ConfigError>(())
    /// ```
    ///
    /// # Errors
    /// As [`Magnetics::saturating`], or `motor.shift` for a motor whose `Ld` is not below its `Lq`.
    pub fn cross_saturating(motor: &MotorParams<f64>) -> Result<CrossSaturating<f64>, ConfigError> {
        CrossSaturating::with_axis_shift(
            Self::saturating(motor)?,
            CHBEB2009_AXIS_SHIFT,
            TABLE_III.rated_current(),
        )
        .map_err(|e| ConfigError::from(e).within("motor"))
    }
}

/// The drive's current controller.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum CurrentLoop {
    /// The decoupled dq PI controller with SVPWM (duties every `Ts`).
    #[default]
    DqPi,
    /// The abc hysteresis (two-level comparator) controller, deciding switch states at every plant
    /// sub-step ([`PlantOptions::max_substep`]); the EKF gets the mean voltage those states applied.
    Hysteresis(HysteresisConfig<f64>),
}

/// How the plant is simulated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantOptions {
    /// Flux–current map of the motor.
    pub magnetics: Magnetics,
    /// Exact switching instants or period-averaged voltages.
    pub pwm: PwmMode,
    /// Largest RK4 sub-step of the plant (s).
    pub max_substep: f64,
}

impl Default for PlantOptions {
    fn default() -> Self {
        Self {
            magnetics: Magnetics::Saturating,
            pwm: PwmMode::Switching,
            max_substep: pmsm_model::sim::DEFAULT_MAX_SUBSTEP,
        }
    }
}

/// Everything [`crate::run()`] needs besides the scenario: the plant (its truth), and the drive core's
/// settings as the user would write them for this plant.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// The real motor (the plant). The EKF uses it too, scaled by the scenario's [`Mismatch`].
    pub motor: MotorParams<f64>,
    /// The inverter of the plant. Its dead time is compensated by the controller when
    /// [`dead_time_compensation`](Self::dead_time_compensation) is set.
    pub inverter: InverterParams<f64>,
    /// Field-oriented controller; its `sample_time` is the control period `Ts`. The drive runs it as
    /// [`SimConfig::foc_config`] gives it.
    pub foc: FocConfig<f64>,
    /// Dead-time compensation with this current band (A): when set and the plant's inverter has a dead
    /// time, the controller corrects the duties for that dead time and carrier frequency
    /// (`foc_controller::deadtime`). `None` runs [`foc`](Self::foc) as it is. Default
    /// [`DEAD_TIME_BAND`] (A), so that a plant without dead time — the built-in one — is unchanged.
    pub dead_time_compensation: Option<f64>,
    /// The current controller.
    pub current_loop: CurrentLoop,
    /// Standstill measurement of `Rs` between the pulse test and the seed
    /// ([`sensorless_drive::commission`]); the
    /// EKF then uses the measured resistance instead of the motor's (mismatched) one. `None` (the
    /// default) seeds the EKF straight after the detection.
    ///
    /// Off by default because the built-in EKF model's `Rs` is exact, and the measurement (±0.3 % rms
    /// with 20 mA of sensor noise, 0.8 % worst over 72 angles) can only add error: 1 % of `Rs` shifts
    /// the speed held at rated torque by 2–2.5 rpm, which the low-speed and 1 % speed targets
    /// notice. It also takes 40 ms. Turn it on whenever the resistance is not known to better than
    /// about 2 % (copper changes by 0.39 %/K): with it, `Rs` ±30 % runs as if the model were exact.
    pub commission_resistance: Option<CommissionSettings<f64>>,
    /// The inductances each pulse test measures, blended with the told ones and handed to the
    /// estimator (`sensorless_drive::inductance`, the default); `None` keeps the told ones.
    pub pulse_inductances: Option<InductanceUpdate<f64>>,
    /// EKF noise settings.
    pub ekf: EkfTuning<f64>,
    /// Fault limits.
    pub monitor: MonitorConfig<f64>,
    /// The initial-position test.
    pub detector: DetectorConfig<f64>,
    /// The phase-current sensor.
    pub sensor: CurrentSensorSpec<f64>,
    /// Plant simulation options.
    pub plant: PlantOptions,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// The motion check and catch before every start (`None`: the rotor is assumed at rest, and a fault
    /// waits for standstill).
    pub catch: Option<CatchSettings<f64>>,
    /// Saliency tracking by injection at low speed (`None`: the EKF at every speed).
    pub injection: Option<InjectionSettings<f64>>,
    /// The estimator that also learns `Rs`, `ψf` and the load torque (`sensorless_drive::adaptive`, the
    /// default); `None`: the 4-state EKF (or the 5-state one of [`load_torque`](Self::load_torque)).
    pub adaptive: Option<AdaptiveSettings<f64>>,
    /// The 5-state EKF with the load torque as a state (`sensorless_drive::load`) in place of the
    /// 4-state one (`None`, the default); only without [`adaptive`](Self::adaptive), which has the load
    /// state already.
    pub load_torque: Option<LoadSettings<f64>>,
    /// How many times a fault may restart the detection (0: a fault ends the run's control).
    pub max_restarts: u32,
    /// Time spent in the fault state, at zero voltage, before a restart (s).
    pub restart_delay: f64,
    /// The motor and dead time as commissioning identified them, which the drive is told instead of
    /// the plant's [`motor`](Self::motor) and [`inverter`](Self::inverter) (those stay the truth);
    /// set by [`SimConfig::with_identified`]. `None`: the drive is told the plant's own values.
    pub identified: Option<Identified>,
    /// The alignment start in place of the pulse test, for a motor without saliency
    /// ([`sensorless_drive::align`]); `None` (the default) runs the pulse test. The injection is then
    /// left out, whatever [`injection`](Self::injection) says: there is no saliency to track.
    pub alignment: Option<AlignmentSettings<f64>>,
}

/// What commissioning identified and the drive is then told: the motor (every parameter), the
/// inverter's equivalent dead time, which its compensation is given, and how well the inductances are
/// known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Identified {
    /// The identified motor.
    pub motor: MotorParams<f64>,
    /// The identified equivalent dead time (s).
    pub dead_time: f64,
    /// The relative standard deviation of the identified `Ld` and `Lq` (the larger of the two): the
    /// weight of the told inductances against each pulse test's ([`InductanceUpdate::told_sigma`]).
    pub inductance_sigma: f64,
}

impl SimConfig {
    /// The built-in drive (see the module documentation). The controller uses MTPA rather than the
    /// paper's `id = 0`: with `id = 0` the rated torque needs more than the available voltage at
    /// 4000 rpm (190 V of command against the 182 V circle), with MTPA 173 V.
    ///
    /// ```
    /// let cfg = sensorless_sim::SimConfig::chbeb2009();
    /// assert!(cfg.validate().is_ok());
    /// assert_eq!(cfg.sample_time(), 500e-6);
    /// ```
    pub fn chbeb2009() -> Self {
        let sensor = CurrentSensorSpec::adc12(0.02);
        Self {
            motor: MotorParams::chbeb2009(),
            inverter: InverterParams::chbeb2009(),
            foc: FocConfig::chbeb2009()
                .with_strategy(CurrentStrategy::Mtpa)
                .with_low_speed_current(Some(LowSpeedCurrent::chbeb2009()))
                .with_field_weakening(Some(FieldWeakening::recommended())),
            ekf: EkfTuning::chbeb2009(sensor.noise_rms, sensor.lsb()),
            monitor: MonitorConfig::chbeb2009(),
            // The core's pulse test: the paper's pulses, more short-pulse sets for the inductances.
            detector: DriveSettings::<f64>::chbeb2009().detector,
            sensor,
            plant: PlantOptions::default(),
            dead_time_compensation: Some(DEAD_TIME_BAND),
            current_loop: CurrentLoop::DqPi,
            commission_resistance: None,
            pulse_inductances: Some(InductanceUpdate::chbeb2009()),
            seed: 1,
            catch: Some(CatchSettings::chbeb2009()),
            injection: Some(InjectionSettings::chbeb2009()),
            adaptive: Some(AdaptiveSettings::chbeb2009()),
            load_torque: None,
            max_restarts: 2,
            restart_delay: RestartPolicy::<f64>::chbeb2009().delay,
            identified: None,
            alignment: None,
        }
    }

    /// [`chbeb2009`](Self::chbeb2009) without the saliency tracker, with the paper's 4-state EKF (no
    /// adaptation) and the paper's pulse test (two short-pulse sets, the told inductances kept): the
    /// paper's drive, the EKF at every speed. The studies of the paper's figures and of
    /// the EKF's own limits run on it.
    ///
    /// ```
    /// use sensorless_sim::SimConfig;
    /// assert!(SimConfig::chbeb2009().injection.is_some());
    /// assert!(SimConfig::ekf_alone().injection.is_none());
    /// ```
    pub fn ekf_alone() -> Self {
        Self {
            injection: None,
            adaptive: None,
            pulse_inductances: None,
            detector: DetectorConfig::default(),
            ..Self::chbeb2009()
        }
    }

    /// The control period `Ts` (s).
    pub fn sample_time(&self) -> f64 {
        self.foc.sample_time
    }

    /// The controller configuration the drive runs: [`foc`](Self::foc), with the dead-time compensation
    /// for the plant's inverter when [`dead_time_compensation`](Self::dead_time_compensation) is set and
    /// the inverter has a dead time.
    ///
    /// ```
    /// let cfg = sensorless_sim::SimConfig::chbeb2009();
    /// assert_eq!(cfg.foc_config().dead_time_compensation, None); // no dead time in the plant
    /// let dt = cfg.clone().with_dead_time(1e-6)?.foc_config().dead_time_compensation.unwrap();
    /// assert_eq!((dt.dead_time, dt.pwm_frequency), (1e-6, 5e3));
    /// let mut bad = cfg.clone();
    /// bad.dead_time_compensation = Some(-0.1);
    /// assert_eq!(bad.validate().unwrap_err().field, "dead_time_compensation");
    /// # Ok::<(), sensorless_sim::ConfigError>(())
    /// ```
    pub fn foc_config(&self) -> FocConfig<f64> {
        let i = &self.inverter;
        let dead_time = self.identified.map_or(i.dead_time(), |id| id.dead_time);
        match self.dead_time_compensation {
            Some(band) if dead_time > 0.0 => {
                self.foc.with_dead_time_compensation(Some(DeadTimeCompensation {
                    dead_time,
                    pwm_frequency: i.pwm_frequency(),
                    current_band: band,
                }))
            }
            _ => self.foc,
        }
    }

    /// The same drive sampled every `sample_time` seconds on a carrier of `pwm_frequency` hertz: the
    /// loops retuned by the rules of `foc_controller::tuning` for the new period (current bandwidth and
    /// symmetric-optimum spacing kept, so the speed loop gets faster with the sample), the EKF's
    /// per-sample process noise scaled with the period (white noise in continuous time); every setting
    /// given in seconds (pulses, restart delay, ramps) unchanged. At high speed the electrical frequency
    /// wants a short period: at 8000 rpm and 500 µs the rotor turns 2.1 rad per sample.
    ///
    /// ```
    /// let fast = sensorless_sim::SimConfig::chbeb2009().with_sample_time(100e-6, 10e3)?;
    /// assert_eq!((fast.sample_time(), fast.inverter.pwm_frequency()), (100e-6, 10e3));
    /// assert!((fast.ekf.q_speed - sensorless_sim::SimConfig::chbeb2009().ekf.q_speed / 5.0).abs() < 1e-12);
    /// assert!(fast.validate().is_ok());
    /// # Ok::<(), sensorless_sim::ConfigError>(())
    /// ```
    ///
    /// # Errors
    /// A period or frequency the controller or the inverter refuses (`foc.sample_time`,
    /// `inverter.pwm_frequency`).
    pub fn with_sample_time(mut self, sample_time: f64, pwm_frequency: f64) -> Result<Self, ConfigError> {
        let i = self.inverter;
        self.inverter = InverterParams::new(i.dc_voltage(), pwm_frequency, i.dead_time())
            .map_err(|e| ConfigError::from(e).within("inverter"))?;
        let old = self.foc;
        self.foc = retuned(&old, &self.drive_motor(), i.dc_voltage(), sample_time)?;
        self.ekf = self.ekf.resampled(old.sample_time, sample_time);
        self.adaptive = self.adaptive.map(|a| a.resampled(old.sample_time, sample_time));
        self.load_torque = self.load_torque.map(|l| l.resampled(old.sample_time, sample_time));
        Ok(self)
    }

    /// The plant's d-axis flux curve: `None` on linear magnetics, else [`Magnetics::saturating`] (the
    /// cross-saturating plant's curve at no q current).
    ///
    /// # Errors
    /// `motor.*` when the motor's `Ld` and `ψf` leave no positive linear coefficient.
    pub fn plant_d_axis_flux(&self) -> Result<Option<SaturatingD<f64>>, ConfigError> {
        match self.plant.magnetics {
            Magnetics::Linear => Ok(None),
            Magnetics::Saturating | Magnetics::CrossSaturating => {
                Magnetics::saturating(&self.motor).map(Some)
            }
        }
    }

    /// The same drive with the EKF following the plant's d-axis flux curve
    /// ([`SimConfig::plant_d_axis_flux`]; `EkfTuning::d_axis_flux`), which field weakening at high
    /// speed needs: with the constant `Ld`, the incremental inductance's rise under demagnetising
    /// current reads as a speed error. On a real motor the curve would be measured; here it is the
    /// plant's own. Linear magnetics leave the EKF on its constant `Ld`.
    ///
    /// ```
    /// let cfg = sensorless_sim::SimConfig::chbeb2009().with_d_axis_flux().unwrap();
    /// assert!(cfg.ekf.d_axis_flux.is_some());
    /// ```
    ///
    /// # Errors
    /// As [`SimConfig::plant_d_axis_flux`].
    pub fn with_d_axis_flux(mut self) -> Result<Self, ConfigError> {
        self.ekf.d_axis_flux = self.plant_d_axis_flux()?;
        Ok(self)
    }

    /// The motor the drive is told: the [identified](Self::identified) one, else the plant's.
    pub fn drive_motor(&self) -> MotorParams<f64> {
        self.identified.map_or(self.motor, |id| id.motor)
    }

    /// The same plant with the drive told the identified motor and dead time instead of the truth, and
    /// everything the drive derives from the motor scaled from the identified one (the rules of
    /// `docs/commissioning.md`): the current and speed loops retuned by `foc_controller::tuning` on the
    /// identified `Rs`, `Ld`, `Lq`, `ψf` and `J` (the built-in bandwidth and spacing, the strategy,
    /// low-speed current, field weakening, advance and modulation limit kept); the pulse test refitted
    /// (`DetectorConfig::fitted`: its pulses and decay timeout) to the identified winding with the
    /// rated current `rated_torque / (1.5·np·ψf)`; the dead-time compensation given the identified dead
    /// time; the adaptive estimator's variances refitted to the identified `Rs` and `ψf`
    /// (`AdaptiveSettings::refitted`); the told inductances weighed against each pulse test's with
    /// their identified standard deviation (`InductanceUpdate::told_sigma`). The current limit, the overcurrent trip and the filter's noise settings do not depend on
    /// the motor's parameters (the limit and the trip are the user's, the noises the sensor's and the
    /// sample's) and are kept.
    ///
    /// # Errors
    /// `identified.dead_time` outside `[0, 1/(2 fc))`, `identified.inductance_sigma` not finite and
    /// positive, `rated_torque` not finite and positive, or a
    /// setting the tuning or the pulse-test fit refuses (`foc.*`).
    pub fn with_identified(mut self, identified: Identified, rated_torque: f64) -> Result<Self, ConfigError> {
        let td = identified.dead_time;
        if !(td.is_finite() && td >= 0.0 && td * self.inverter.pwm_frequency() < 0.5) {
            return Err(ConfigError::new("identified.dead_time", td, "in [0, 1/(2 fc)) s"));
        }
        if !(rated_torque.is_finite() && rated_torque > 0.0) {
            return Err(ConfigError::new("rated_torque", rated_torque, "finite and > 0 N m"));
        }
        let m = identified.motor;
        let old = self.foc;
        let vdc = self.inverter.dc_voltage();
        self.foc = retuned(&old, &m, vdc, old.sample_time)?;
        let fitted = DetectorConfig::fitted(&PulseFit {
            ld: m.ld(),
            lq: m.lq(),
            rs: m.rs(),
            dc_voltage: vdc,
            max_current: old.max_current,
            rated_current: rated_torque / (1.5 * m.np() * m.psi_f()),
        });
        self.detector = DetectorConfig {
            short_pulse: fitted.short_pulse,
            long_pulse: fitted.long_pulse,
            decay_timeout: fitted.decay_timeout,
            ..self.detector
        };
        self.adaptive = self.adaptive.map(|a| a.refitted(&self.motor, &m));
        // The identified inductances are known about as well as a start's pulse test measures them,
        // not to a nameplate's 5 %: told so, a start whose measurement fell beyond two of its standard
        // deviations (one in twenty) replaced a right `Lq` by one 2 % off (1° of angle at rated load).
        let sigma = identified.inductance_sigma;
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(ConfigError::new("identified.inductance_sigma", sigma, "finite and > 0"));
        }
        self.pulse_inductances = self.pulse_inductances.map(|u| InductanceUpdate { told_sigma: sigma, ..u });
        self.identified = Some(identified);
        Ok(self)
    }

    /// The same drive with a plant dead time of `dead_time` seconds.
    ///
    /// # Errors
    /// `inverter.dead_time` out of range (negative, or not shorter than half a PWM period).
    pub fn with_dead_time(mut self, dead_time: f64) -> Result<Self, ConfigError> {
        let i = &self.inverter;
        self.inverter = InverterParams::new(i.dc_voltage(), i.pwm_frequency(), dead_time)
            .map_err(|e| ConfigError::from(e).within("inverter"))?;
        Ok(self)
    }

    /// Checks every setting; the error names the field and the allowed range.
    ///
    /// ```
    /// let mut cfg = sensorless_sim::SimConfig::chbeb2009();
    /// cfg.ekf.q_speed = -1.0;
    /// let e = cfg.validate().unwrap_err();
    /// assert_eq!(e.field, "ekf.q_speed");
    /// ```
    ///
    /// # Errors
    /// The first setting out of range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let settings = self.drive_settings(&Mismatch::NONE)?;
        FocController::new(settings.foc).map_err(|e| ConfigError::from(e).within("foc"))?;
        CurrentSensor::new(self.sensor, self.seed).map_err(|e| ConfigError::from(e).within("sensor"))?;
        let h = self.plant.max_substep;
        if !(h.is_finite() && h > 0.0 && h <= 1e-4) {
            return Err(ConfigError::new("plant.max_substep", h, "in (0, 1e-4] s"));
        }
        if let Some(band) = self.dead_time_compensation
            && !(band.is_finite() && band > 0.0)
        {
            return Err(ConfigError::new("dead_time_compensation", band, "finite and > 0 A"));
        }
        if let Some(load) = self.load_torque {
            if self.adaptive.is_some() {
                return Err(ConfigError::new(
                    "load_torque",
                    1.0,
                    "not together with adaptive (its own load state: adaptive.load)",
                ));
            }
            load.validate().map_err(|e| ConfigError::from(e).within("load_torque"))?;
        }
        Ok(())
    }

    /// The drive core's settings: the motor as the drive believes it (the plant's, scaled by `mismatch`),
    /// the controller as [`foc_config`](Self::foc_config) gives it, the filter, limits, detector,
    /// resistance measurement and restart policy, checked.
    ///
    /// # Errors
    /// `scenario.mismatch.*` when a scaled parameter is invalid, or the setting the core rejects.
    pub fn drive_settings(&self, mismatch: &Mismatch) -> Result<DriveSettings<f64>, ConfigError> {
        let motor = mismatch.apply(&self.drive_motor())?;
        let settings = DriveSettings {
            motor,
            ekf: self.ekf,
            adaptive: self.adaptive,
            foc: self.foc_config(),
            monitor: self.monitor,
            // The simulated user tells the detector the side of the saliency they believe in.
            detector: DetectorConfig {
                saliency: if motor.ld() > motor.lq() { Saliency::DAboveQ } else { Saliency::QAboveD },
                ..self.detector
            },
            sensor: SensorSettings { noise_rms: self.sensor.noise_rms, full_scale: self.sensor.full_scale },
            commission: self.commission_resistance,
            inductances: self.pulse_inductances,
            restart: RestartPolicy {
                max_restarts: self.max_restarts,
                delay: self.restart_delay,
                ..RestartPolicy::chbeb2009()
            },
            catch: self.catch,
            // The hysteresis controller cannot inject.
            injection: self
                .injection
                .filter(|_| matches!(self.current_loop, CurrentLoop::DqPi) && self.alignment.is_none()),
            alignment: self.alignment,
        };
        settings.validate().map_err(|e| {
            let e = ConfigError::from(e);
            // The harness names the resistance measurement and the restart policy by its own fields.
            match e.field.split_once('.') {
                Some(("commission", rest)) => {
                    ConfigError { field: format!("commission_resistance.{rest}"), ..e }
                }
                Some(("restart", "delay")) => ConfigError { field: "restart_delay".into(), ..e },
                _ => e,
            }
        })?;
        Ok(settings)
    }
}

/// `old` retuned by the rules of `foc_controller::tuning` on `motor` at `dc_voltage` (V) and
/// `sample_time` (s): the built-in bandwidth and spacing, `old`'s limit, strategy, low-speed current,
/// field weakening, advance and modulation limit kept.
fn retuned(
    old: &FocConfig<f64>,
    motor: &MotorParams<f64>,
    dc_voltage: f64,
    sample_time: f64,
) -> Result<FocConfig<f64>, ConfigError> {
    let machine = Machine::from_params(motor);
    let mut foc = FocConfig::tuned(machine, dc_voltage, sample_time, old.max_current, Tuning::chbeb2009())
        .map_err(|e| ConfigError::from(e).within("foc"))?
        .with_strategy(old.strategy)
        .with_low_speed_current(old.low_speed_current)
        .with_field_weakening(old.field_weakening);
    foc.angle_advance = old.angle_advance;
    foc.modulation_limit = old.modulation_limit;
    Ok(foc)
}
