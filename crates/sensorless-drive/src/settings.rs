//! Everything the drive core is told: the motor as the user believes it to be, the filter's noise
//! settings, the controller, the fault limits, the pulse test, the optional resistance measurement and
//! the restart policy. Validated once, when the drive is built; the per-sample step checks nothing
//! that construction already checked.

use foc_controller::FocConfig;
use pmsm_model::FieldError;
use pmsm_model::params::MotorParams;
use pulse_position::{Detector, DetectorConfig};

use crate::commission::CommissionSettings;
use crate::model::{EkfTuning, Scalar};
use crate::protection::{MonitorConfig, RestartPolicy, SensorSettings};

/// The drive core's settings. Fields are public: start from [`DriveSettings::chbeb2009`] and change
/// what your motor and board need; [`Drive::new`](crate::Drive::new) validates them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSettings<T> {
    /// The motor as the drive believes it to be (nameplate or commissioned): the estimator's model.
    pub motor: MotorParams<T>,
    /// EKF noise settings.
    pub ekf: EkfTuning<T>,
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
    /// When the drive leaves the fault phase by itself.
    pub restart: RestartPolicy<T>,
}

impl<T: Scalar> DriveSettings<T> {
    /// The built-in motor (Table III) with the project's tuning, a 20 mA rms, 12-bit ±20 A current
    /// sensor, the paper's pulse test with the robust polarity rule, MTPA current references, no
    /// resistance measurement, and two restarts after 0.2 s at standstill.
    ///
    /// ```
    /// let s = sensorless_drive::DriveSettings::<f32>::chbeb2009();
    /// assert!(s.validate().is_ok());
    /// assert_eq!(s.sample_time(), 500e-6);
    /// ```
    pub fn chbeb2009() -> Self {
        let noise = T::of(0.02);
        Self {
            motor: MotorParams::chbeb2009(),
            ekf: EkfTuning::chbeb2009(noise, T::of(40.0 / 4096.0)),
            foc: FocConfig::chbeb2009().with_strategy(foc_controller::CurrentStrategy::Mtpa),
            monitor: MonitorConfig::chbeb2009(),
            detector: DetectorConfig::default(),
            sensor: SensorSettings { noise_rms: noise, full_scale: T::of(20.0) },
            commission: None,
            restart: RestartPolicy::chbeb2009(),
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
        self.monitor.validate().map_err(|e| e.within("monitor"))?;
        Detector::new(self.detector).map_err(|e| e.within("detector"))?;
        self.sensor.validate(self.monitor.overcurrent).map_err(|e| e.within("sensor"))?;
        if let Some(c) = &self.commission {
            c.validate(self.foc.max_current).map_err(|e| e.within("commission"))?;
        }
        self.restart.validate().map_err(|e| e.within("restart"))
    }
}
