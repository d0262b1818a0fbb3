//! Everything the drive core is told: the motor as the user believes it to be, the filter's noise
//! settings, the controller, the fault limits, the pulse test, the optional resistance measurement and
//! the restart policy. Validated once, when the drive is built; the per-sample step checks nothing
//! that construction already checked.

use foc_controller::FocConfig;
use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::error::check;
use pmsm_model::params::MotorParams;
use pulse_position::motion::{MotionConfig, ShortCircuit};
use pulse_position::{Detector, DetectorConfig, Saliency};

use crate::adaptive::AdaptiveSettings;
use crate::align::AlignmentSettings;
use crate::commission::CommissionSettings;
use crate::inductance::InductanceUpdate;
use crate::injection::InjectionSettings;
use crate::model::{EkfTuning, Scalar};
use crate::protection::{MonitorConfig, RestartPolicy, SensorSettings};

/// The motion check as the drive runs it: its settings fitted to the motor and the sensor, and the
/// short-circuit model of the motor they were fitted on (see [`DriveSettings::motion_check`]).
pub type MotionCheck<T> = (MotionConfig<T>, ShortCircuit<T>);

/// The drive core's settings. Fields are public: start from [`DriveSettings::chbeb2009`] and change
/// what your motor and board need; [`Drive::new`](crate::Drive::new) validates them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSettings<T> {
    /// The motor as the drive believes it to be (nameplate or commissioned): the estimator's model.
    pub motor: MotorParams<T>,
    /// EKF noise settings.
    pub ekf: EkfTuning<T>,
    /// How the estimator learns `Rs`, `ψf` and the load torque ([`crate::adaptive`]); `None` runs the
    /// 4-state EKF on [`motor`](Self::motor) as told. Fit it to your motor with
    /// [`AdaptiveSettings::fitted`]: its variances scale with the nameplate's `Rs` and `ψf`, its split
    /// with the maximum speed.
    pub adaptive: Option<AdaptiveSettings<T>>,
    /// The field-oriented controller; its `sample_time` is the control period `Ts` the loops are tuned
    /// for, and its `dc_voltage` the nominal link (the measured one is used every sample).
    pub foc: FocConfig<T>,
    /// Fault limits.
    pub monitor: MonitorConfig<T>,
    /// The initial-position test.
    pub detector: DetectorConfig<T>,
    /// The current sensors: their noise (for the seed's uncertainty) and range (for clipping).
    pub sensor: SensorSettings<T>,
    /// Standstill measurement of `Rs` between the pulse test and the seed; `None` skips it.
    pub commission: Option<CommissionSettings<T>>,
    /// The inductances each pulse test measures, blended with [`motor`](Self::motor)'s and handed to
    /// the estimator ([`crate::inductance`]); `None` keeps the told ones.
    pub inductances: Option<InductanceUpdate<T>>,
    /// When the drive leaves the fault phase by itself.
    pub restart: RestartPolicy<T>,
    /// The check for a turning rotor before any pulse test, and its catch; `None` assumes the rotor
    /// stands still at every start and waits for standstill after a fault.
    pub catch: Option<CatchSettings<T>>,
    /// Saliency tracking by high-frequency injection at zero and low speed ([`crate::injection`]);
    /// `None` leaves the EKF alone at every speed. Needs a current controller that injects (the dq PI),
    /// and a wave of at most half the voltage circle of the nominal link
    /// ([`InjectionSettings::for_link`] takes a third, as the built-in motor does).
    pub injection: Option<InjectionSettings<T>>,
    /// The alignment start in place of the pulse test, for a motor without saliency (a surface-magnet
    /// rotor, `Ld ≈ Lq`): the rotor is turned onto a known angle by a d current ([`crate::align`]).
    /// `None` runs the pulse test, which needs the saliency. Incompatible with `injection` (there is no
    /// saliency to track either).
    pub alignment: Option<AlignmentSettings<T>>,
}

/// How the drive finds out whether the rotor turns, and what it does about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CatchSettings<T> {
    /// The short-circuit motion check ([`pulse_position::motion`]); its `noise_rms` is replaced by the
    /// drive's [`SensorSettings::noise_rms`].
    pub motion: MotionConfig<T>,
    /// A rotor whose speed the check cannot read is braked (or left to coast) this long before the next
    /// check (s).
    pub brake_time: T,
    /// Electrical speed (rad/s) below which such a rotor is braked by shorting the winding (its
    /// short-circuit current then stays small); above it the gates stay off and it coasts.
    pub brake_speed: T,
}

impl<T: Scalar> CatchSettings<T> {
    /// The motion check's defaults; 50 ms of braking, by shorting below 300 rad/s electrical (570 rpm on
    /// the built-in motor, where the short-circuit current is 5 A at most).
    pub fn chbeb2009() -> Self {
        Self { motion: MotionConfig::default(), brake_time: T::of(0.05), brake_speed: T::of(300.0) }
    }

    /// Checks the settings; the error names the field.
    ///
    /// # Errors
    /// A [`FieldError`] of the motion check, or a brake time or speed that is not finite and positive.
    pub fn validate(&self) -> Result<(), FieldError> {
        use pmsm_model::error::positive;
        self.motion.validate().map_err(|e| e.within("motion"))?;
        positive("brake_time", self.brake_time)?;
        positive("brake_speed", self.brake_speed)?;
        Ok(())
    }
}

impl<T: Scalar> DriveSettings<T> {
    /// Whether the adaptive settings were fitted to a motor like [`motor`](Self::motor): their initial
    /// uncertainties are absolute (Ω, Wb), so settings fitted to another motor would allow far too much
    /// or too little. The bounds are wide, so that a study of a badly told motor (`Rs` down to a
    /// seventh, `ψf` to a sixth of the motor's, with settings fitted to the motor) still runs; they
    /// catch the settings of a motor some ten times off. (Even within them the fit matters: the
    /// built-in motor's settings on a 48 V, 0.25 Ω motor read its `ψf` 4 % low and the angle 1.28°,
    /// |mean| + 2σ at 2250 rpm, where settings fitted to it gave 1.1 % and 0.72°.)
    ///
    /// ```
    /// use pmsm_model::params::{MotorParams, MotorSpec};
    /// use sensorless_drive::adaptive::AdaptiveSettings;
    /// let mut s = sensorless_drive::DriveSettings::<f64>::chbeb2009();
    /// s.motor = MotorParams::new(MotorSpec { rs: 0.1, ..s.motor.spec() }).unwrap();
    /// assert_eq!(s.validate().unwrap_err().field, "adaptive.p0_rs");
    /// s.adaptive = Some(AdaptiveSettings::fitted(&s.motor, 4000.0, 15.0, 3.3));
    /// assert!(s.validate().is_ok());
    /// ```
    fn adaptive_fits_motor(&self, a: &AdaptiveSettings<T>) -> Result<(), FieldError> {
        use num_traits::Float;
        let relative = |variance: T, value: T| Float::sqrt(variance) / value;
        let rs = relative(a.p0_rs, self.motor.rs());
        if !(rs >= T::of(0.05) && rs <= T::of(2.5)) {
            return Err(FieldError::new(
                "p0_rs",
                a.p0_rs.to_f64(),
                "a standard deviation of 5 % to 250 % of motor.rs: settings fitted to this motor \
                 (AdaptiveSettings::fitted)",
            ));
        }
        let psi = relative(a.p0_psi_f, self.motor.psi_f());
        if !(psi >= T::of(0.03) && psi <= T::one()) {
            return Err(FieldError::new(
                "p0_psi_f",
                a.p0_psi_f.to_f64(),
                "a standard deviation of 3 % to 100 % of motor.psi_f: settings fitted to this motor \
                 (AdaptiveSettings::fitted)",
            ));
        }
        Ok(())
    }

    /// Whether the pulse test can work on this motor and link, in closed form on the linear model
    /// (a pulse of `t` along an axis of inductance `L` from rest reaches about `(2/3) Vdc t / L`):
    /// - the saliency must be there, and on the side the detector is told;
    /// - the short pulses must draw a measurable current below saturation;
    /// - the long pulses must reach about half the current limit, where the magnet's saturation shows.
    ///
    /// ```
    /// use pulse_position::Saliency;
    /// let mut s = sensorless_drive::DriveSettings::<f64>::chbeb2009();
    /// s.motor = pmsm_model::params::MotorParams::new(pmsm_model::params::MotorSpec {
    ///     ld: 7.58e-3,
    ///     lq: 5.47e-3,
    ///     ..s.motor.spec()
    /// })
    /// .unwrap();
    /// assert_eq!(s.validate().unwrap_err().field, "detector.saliency");
    /// s.detector.saliency = Saliency::DAboveQ;
    /// assert!(s.validate().is_ok());
    /// ```
    fn pulse_test_fits_motor(&self) -> Result<(), FieldError> {
        use num_traits::Float;
        let (ld, lq) = (self.motor.ld(), self.motor.lq());
        let d = &self.detector;
        let ratio = Float::abs(lq - ld) / (lq + ld);
        if !(ratio >= T::of(1.5) * d.min_saliency) {
            return Err(FieldError::new(
                "motor.lq",
                lq.to_f64(),
                "to differ from motor.ld by enough for the pulse test to read the angle: \
                 |lq - ld| / (lq + ld) >= 1.5 x detector.min_saliency",
            ));
        }
        let inverse = ld > lq;
        if inverse != (d.saliency == Saliency::DAboveQ) {
            let expected = if inverse {
                "d-above-q for a motor with ld > lq"
            } else {
                "q-above-d for a motor with lq > ld"
            };
            return Err(FieldError::new("detector.saliency", (ld / lq).to_f64(), expected));
        }
        let v = T::of(2.0 / 3.0) * self.foc.dc_voltage;
        let im = self.foc.max_current;
        let short = v * d.short_pulse / Float::max(ld, lq);
        if !(short >= T::of(2.0) * d.min_current && short <= T::of(0.25) * im) {
            return Err(FieldError::new(
                "detector.short_pulse",
                d.short_pulse.to_f64(),
                "to draw between 2 x detector.min_current and a quarter of the current limit: \
                 (2/3) Vdc short_pulse / L in that range",
            ));
        }
        let long = v * d.long_pulse / ld;
        if !(long >= T::of(0.5) * im) {
            return Err(FieldError::new(
                "detector.long_pulse",
                d.long_pulse.to_f64(),
                "long enough to drive half the current limit along d, where saturation shows: \
                 at least 0.75 ld max_current / Vdc",
            ));
        }
        Ok(())
    }

    /// The built-in motor (Table III) with the project's tuning and the adaptive estimator
    /// ([`AdaptiveSettings::chbeb2009`]), a 20 mA rms, 12-bit ±20 A current sensor, the motion check
    /// and catch before any pulse test, the paper's pulse test with the robust polarity rule and 32
    /// short-pulse sets, whose inductances the estimator is given, saliency tracking by injection
    /// below 153 rpm, MTPA current references with the low-speed d current, no resistance
    /// measurement, and two restarts 20 ms after a fault, through the catch.
    ///
    /// ```
    /// let s = sensorless_drive::DriveSettings::<f32>::chbeb2009();
    /// assert!(s.validate().is_ok());
    /// assert_eq!(s.sample_time(), 500e-6);
    /// ```
    pub fn chbeb2009() -> Self {
        let sensor = SensorSettings::<T>::chbeb2009();
        // A 12-bit ADC across the sensor's ±full scale.
        let lsb = T::of(2.0) * sensor.full_scale / T::of(4096.0);
        Self {
            motor: MotorParams::chbeb2009(),
            ekf: EkfTuning::chbeb2009(sensor.noise_rms, lsb),
            adaptive: Some(AdaptiveSettings::chbeb2009()),
            foc: FocConfig::chbeb2009()
                .with_strategy(foc_controller::CurrentStrategy::Mtpa)
                .with_low_speed_current(Some(foc_controller::LowSpeedCurrent::chbeb2009()))
                .with_field_weakening(Some(foc_controller::FieldWeakening::recommended())),
            monitor: MonitorConfig::chbeb2009(),
            detector: DetectorConfig {
                short_repeats: crate::inductance::SHORT_SETS,
                ..DetectorConfig::default()
            },
            sensor,
            commission: None,
            inductances: Some(InductanceUpdate::chbeb2009()),
            restart: RestartPolicy::chbeb2009(),
            catch: Some(CatchSettings::chbeb2009()),
            injection: Some(InjectionSettings::chbeb2009()),
            alignment: None,
        }
    }

    /// The control period `Ts` (s).
    pub fn sample_time(&self) -> T {
        self.foc.sample_time
    }

    /// Checks every setting; the error names the field (`ekf.q_speed`, `monitor.overcurrent`, ...).
    /// The controller's own settings (`foc.*`) are checked by its constructor, which
    /// [`Drive::new`](crate::Drive::new) runs.
    ///
    /// ```
    /// let mut s = sensorless_drive::DriveSettings::<f64>::chbeb2009();
    /// s.ekf.q_speed = -1.0;
    /// assert_eq!(s.validate().unwrap_err().field, "ekf.q_speed");
    /// ```
    ///
    /// # Errors
    /// The first [`FieldError`] found.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.ekf.validate().map_err(|e| e.within("ekf"))?;
        if let Some(a) = &self.adaptive {
            a.validate().map_err(|e| e.within("adaptive"))?;
            self.adaptive_fits_motor(a).map_err(|e| e.within("adaptive"))?;
        }
        self.monitor.validate().map_err(|e| e.within("monitor"))?;
        Detector::new(self.detector).map_err(|e| e.within("detector"))?;
        match &self.alignment {
            None => self.pulse_test_fits_motor()?,
            Some(a) => {
                a.validate(self.foc.max_current).map_err(|e| e.within("alignment"))?;
                if self.injection.is_some() {
                    return Err(FieldError::new(
                        "injection",
                        f64::NAN,
                        "None with an alignment start (a rotor without saliency gives the injection \
                         nothing to track)",
                    ));
                }
            }
        }
        self.sensor.validate(self.monitor.overcurrent).map_err(|e| e.within("sensor"))?;
        if let Some(c) = &self.commission {
            c.validate(self.foc.max_current).map_err(|e| e.within("commission"))?;
        }
        if let Some(u) = &self.inductances {
            u.validate().map_err(|e| e.within("inductances"))?;
        }
        if let Some(c) = &self.catch {
            c.validate().map_err(|e| e.within("catch"))?;
            self.motion_check()?;
        }
        if let Some(i) = &self.injection {
            i.validate(self.sample_time()).map_err(|e| e.within("injection"))?;
            // The loops' command and the wave share the circle; past it the modulator scales the two
            // together, and a start at the current limit leaves the rotor to the wave.
            let half_circle =
                self.foc.modulation_limit * self.foc.dc_voltage / (T::of(2.0) * Float::sqrt(T::of(3.0)));
            check(
                "voltage",
                i.voltage,
                |v| v <= half_circle,
                "at most half the voltage circle of the nominal link, modulation_limit · Vdc / (2√3)",
            )
            .map_err(|e| e.within("injection"))?;
        }
        self.restart.validate().map_err(|e| e.within("restart"))
    }

    /// The motion check as the drive runs it: the catch's settings at the sensor's noise, fitted to the
    /// motor ([`MotionConfig::fitted`]), and the motor's short-circuit model; `None` without the catch.
    ///
    /// ```
    /// use sensorless_drive::DriveSettings;
    /// let mut s = DriveSettings::<f64>::chbeb2009();
    /// assert_eq!(s.motion_check()?.unwrap().0.max_short, 4e-3);
    /// s.sensor.noise_rms = 0.05; // a noisier sensor needs longer shorts, and tolerates a faster "rest"
    /// let (fitted, _) = s.motion_check()?.unwrap();
    /// assert_eq!((fitted.max_short, fitted.rest_speed), (16e-3, 10.0));
    /// # Ok::<(), pmsm_model::FieldError>(())
    /// ```
    ///
    /// # Errors
    /// The catch's settings, or a sensor too noisy for the check on this motor
    /// (`catch.motion.noise_rms`: the check's noise is the sensor's).
    pub fn motion_check(&self) -> Result<Option<MotionCheck<T>>, FieldError> {
        let Some(c) = &self.catch else { return Ok(None) };
        let model = ShortCircuit::new(&self.motor);
        let motion = MotionConfig { noise_rms: self.sensor.noise_rms, ..c.motion };
        let fitted = motion.fitted(&model).map_err(|e| e.within("motion").within("catch"))?;
        Ok(Some((fitted, model)))
    }
}
