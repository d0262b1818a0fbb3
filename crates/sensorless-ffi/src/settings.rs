//! `sl_settings_t`: the drive's settings as a firmware engineer writes them — motor data sheet, control
//! period and bandwidths, sensor noise, limits, pulse test, restart policy — and their conversion into
//! the core's [`DriveSettings`].
//!
//! The flat struct holds what a board's designer chooses; everything else is the core's tuning for
//! [`DriveSettings::chbeb2009`] (EKF process noise and seed floor, the pulse test's vectors, rules and
//! thresholds, the sensor plausibility, overload and stall checks, no resistance measurement). The controller's gains are computed from the motor and the
//! bandwidths by [`FocConfig::tuned`], as the core's own preset does, so the defaults convert into
//! exactly [`DriveSettings::chbeb2009`] (a test holds them equal); the pulse test's saliency side
//! follows from `ld` and `lq`.

use core::ffi::CStr;

use foc_controller::{CurrentStrategy, FieldWeakening, FocConfig, LowSpeedCurrent, Machine, Tuning};
use pmsm_model::error::non_negative;
use pmsm_model::params::{MotorParams, MotorSpec};
use pmsm_model::sensor::CurrentSensorSpec;
use pmsm_model::{FieldError, FieldPath};
use pulse_position::{DetectorConfig, Saliency};
use sensorless_drive::adaptive::AdaptiveSettings;
use sensorless_drive::{
    CatchSettings, DriveError, DriveSettings, EkfTuning, InductanceUpdate, InjectionSettings, MonitorConfig,
    RestartPolicy, SensorSettings,
};

use crate::codes::{SL_STRATEGY_MTPA, SL_STRATEGY_ZERO_D};
use crate::layout::c_struct;

c_struct! {
    /// The drive's settings (`sl_settings_t`). Start from [`SlSettings::chbeb2009`]
    /// (`sl_settings_default`) and change what your motor and board need.
    pub struct SlSettings as "sl_settings_t" {
        /// Pole pairs `np` (≥ 1).
        pub pole_pairs: u32,
        /// Stator phase resistance `Rs` (Ω).
        pub rs: f32,
        /// d-axis (magnet axis) inductance `Ld` (H).
        pub ld: f32,
        /// q-axis inductance `Lq` (H).
        pub lq: f32,
        /// Magnet flux linkage `ψf` (Wb, peak, amplitude-invariant).
        pub psi_f: f32,
        /// Rotor plus load inertia `J` (kg m²), for tuning the speed loop.
        pub inertia: f32,
        /// Viscous friction (N m s/rad on the mechanical speed), ≥ 0.
        pub friction: f32,
        /// Control period `Ts` (s): the period `sl_drive_step` is called at, which the loops are
        /// tuned for.
        pub sample_time: f32,
        /// Nominal DC-link voltage (V), for the controller's clamps; the measured one is used every
        /// sample.
        pub dc_voltage: f32,
        /// Current limit `Im` (A, peak phase current) of the speed loop's output.
        pub max_current: f32,
        /// Closed-loop bandwidth of the d and q current loops (rad/s).
        pub current_bandwidth: f32,
        /// Symmetric-optimum spacing factor `a > 1` of the speed loop (4: 62° phase margin).
        pub speed_spacing: f32,
        /// How the current is split between d and q: `SL_STRATEGY_ZERO_D` or `SL_STRATEGY_MTPA`.
        pub current_strategy: u32,
        /// Current sensor noise (A rms per phase): the EKF's measurement noise and the pulse test's
        /// angle uncertainty.
        pub current_noise_rms: f32,
        /// Current ADC step (A per count), ≥ 0: adds its quantisation noise to the EKF's.
        pub current_lsb: f32,
        /// Largest current a channel can read (A); a reading at it counts as clipped. Above
        /// `overcurrent`.
        pub current_full_scale: f32,
        /// Phase current (A) above which the drive faults.
        pub overcurrent: f32,
        /// Lowest DC-link voltage (V) the drive runs on.
        pub min_dc_voltage: f32,
        /// Highest DC-link voltage (V) the drive runs on.
        pub max_dc_voltage: f32,
        /// Largest mean NIS over the 40-sample divergence window (a consistent filter averages 2).
        pub nis_limit: f32,
        /// Short (non-saturating) test pulse (s).
        pub short_pulse: f32,
        /// Long (saturating) test pulse (s).
        pub long_pulse: f32,
        /// Short-pulse sets averaged (1 to 65535).
        pub short_repeats: u32,
        /// Long-pulse sets, each one polarity vote (1 to 65535).
        pub long_repeats: u32,
        /// Longest time the current may take to decay after a pulse (s).
        pub decay_timeout: f32,
        /// Read-back phase current (A) above which the pulse test aborts.
        pub pulse_max_current: f32,
        /// Restarts after a fault that the drive makes by itself (0: a fault is final until
        /// `sl_drive_restart`).
        pub max_restarts: u32,
        /// Time at standstill before a restart (s).
        pub restart_delay: f32,
        /// Phase current (A) below which the machine held at zero voltage is taken to be at standstill.
        pub standstill_current: f32,
        /// 1: check for a turning rotor before every start and catch it (`SL_COMMAND_SHORT`), and
        /// restart after `restart_delay` with the gates off; 0: assume a stopped rotor and wait for
        /// standstill after a fault.
        pub catch_enabled: u32,
        /// A negative d current held at low speed (A, 0: none), so that the phase currents stay out
        /// of the band where the dead-time compensation cannot tell their sign (`LowSpeedCurrent`).
        pub low_speed_current: f32,
        /// Electrical speed (rad/s) at which that current has faded to zero.
        pub low_speed_limit: f32,
        /// Saliency tracking at low speed: the square wave's amplitude on the estimated d axis (V; 0:
        /// none, the EKF at every speed).
        pub injection_voltage: f32,
        /// Electrical speed (rad/s) below which the estimate hands back to the injection.
        pub injection_on_below: f32,
        /// Electrical speed (rad/s, above `injection_on_below`) above which the injection hands over to
        /// the EKF.
        pub injection_off_above: f32,
        /// 1: field weakening and MTPV above base speed (`FieldWeakening::recommended`), on the DC link
        /// measured every sample; 0: the MTPA or `id = 0` reference at every speed.
        pub field_weakening: u32,
        /// 1: the EKF also learns `Rs`, `ψf` and the load torque, each where it is observable
        /// (`AdaptiveEstimator`, 7 states); 0: the 4-state EKF on the parameters above as told.
        pub adaptive: u32,
        /// Top speed of the motor (rpm, mechanical): the adaptive EKF learns `Rs` below 30 % of it and
        /// `ψf` above.
        pub max_speed_rpm: f32,
        /// Rated torque (N m): the scale of the adaptive EKF's load-torque state.
        pub rated_torque: f32,
    }
}

/// The top speed (rpm) and rated torque (N m) the preset's adaptive EKF is fitted to
/// ([`AdaptiveSettings::chbeb2009`]).
const PRESET_SPEED_AND_TORQUE: (f32, f32) = (4000.0, 3.3);

/// The current strategies by their codes.
const STRATEGIES: [(u32, CurrentStrategy); 2] =
    [(SL_STRATEGY_ZERO_D, CurrentStrategy::ZeroD), (SL_STRATEGY_MTPA, CurrentStrategy::Mtpa)];

impl SlSettings {
    /// The built-in motor (Table III) with the project's tuning: the settings that convert into
    /// [`DriveSettings::<f32>::chbeb2009`].
    ///
    /// ```
    /// use sensorless_drive::DriveSettings;
    /// use sensorless_ffi::SlSettings;
    /// assert_eq!(SlSettings::chbeb2009().to_drive_settings(), Ok(DriveSettings::<f32>::chbeb2009()));
    /// ```
    pub fn chbeb2009() -> Self {
        let d = DriveSettings::<f32>::chbeb2009();
        let tuning = Tuning::<f32>::chbeb2009();
        let (m, foc) = (d.motor, d.foc);
        Self {
            pole_pairs: m.pole_pairs(),
            rs: m.rs(),
            ld: m.ld(),
            lq: m.lq(),
            psi_f: m.psi_f(),
            inertia: m.inertia(),
            friction: m.friction(),
            sample_time: foc.sample_time,
            dc_voltage: foc.dc_voltage,
            max_current: foc.max_current,
            current_bandwidth: tuning.current_bandwidth,
            speed_spacing: tuning.speed_spacing,
            current_strategy: STRATEGIES.iter().find(|(_, s)| *s == foc.strategy).map_or(0, |(c, _)| *c),
            current_noise_rms: d.sensor.noise_rms,
            // The preset's EKF is tuned for the 12-bit, ±20 A sensor.
            current_lsb: CurrentSensorSpec::adc12(d.sensor.noise_rms).lsb(),
            current_full_scale: d.sensor.full_scale,
            overcurrent: d.monitor.overcurrent,
            min_dc_voltage: d.monitor.min_dc_voltage,
            max_dc_voltage: d.monitor.max_dc_voltage,
            nis_limit: d.monitor.nis_limit,
            short_pulse: d.detector.short_pulse,
            long_pulse: d.detector.long_pulse,
            short_repeats: u32::from(d.detector.short_repeats),
            long_repeats: u32::from(d.detector.long_repeats),
            decay_timeout: d.detector.decay_timeout,
            pulse_max_current: d.detector.max_current,
            max_restarts: d.restart.max_restarts,
            restart_delay: d.restart.delay,
            standstill_current: d.restart.standstill_current,
            catch_enabled: u32::from(d.catch.is_some()),
            low_speed_current: foc.low_speed_current.map_or(0.0, |l| l.current),
            low_speed_limit: foc.low_speed_current.map_or(1.0, |l| l.speed),
            injection_voltage: d.injection.map_or(0.0, |i| i.voltage),
            injection_on_below: d.injection.map_or(0.0, |i| i.on_below),
            injection_off_above: d.injection.map_or(1.0, |i| i.off_above),
            field_weakening: u32::from(foc.field_weakening.is_some()),
            adaptive: u32::from(d.adaptive.is_some()),
            max_speed_rpm: PRESET_SPEED_AND_TORQUE.0,
            rated_torque: PRESET_SPEED_AND_TORQUE.1,
        }
    }

    /// The core's settings. What the flat struct does not hold is [`DriveSettings::chbeb2009`]'s.
    ///
    /// # Errors
    /// The first rejected setting, named by the core's dotted path (`motor.rs`, `foc.sample_time`,
    /// `detector.short_repeats`, ...); [`rejected_field`] turns it into the C field's name. Settings
    /// that only [`Drive::new`](sensorless_drive::Drive::new) checks (the monitor, the sensor, the
    /// pulse test, the restart policy, the EKF's noise) are not checked here.
    pub fn to_drive_settings(&self) -> Result<DriveSettings<f32>, FieldError> {
        let motor = MotorParams::new(MotorSpec {
            pole_pairs: self.pole_pairs,
            rs: self.rs,
            ld: self.ld,
            lq: self.lq,
            psi_f: self.psi_f,
            inertia: self.inertia,
            friction: self.friction,
            leakage: 0.0,
        })
        .map_err(|e| e.within("motor"))?;
        let strategy = STRATEGIES.iter().find(|(c, _)| *c == self.current_strategy).map(|(_, s)| *s).ok_or(
            FieldError::new(
                "current_strategy",
                f64::from(self.current_strategy),
                "SL_STRATEGY_ZERO_D or SL_STRATEGY_MTPA",
            ),
        )?;
        let tuning = Tuning { current_bandwidth: self.current_bandwidth, speed_spacing: self.speed_spacing };
        let machine = Machine::from_params(&motor);
        let foc = FocConfig::tuned(machine, self.dc_voltage, self.sample_time, self.max_current, tuning)
            .map_err(|e| e.within("foc"))?
            .with_strategy(strategy)
            .with_field_weakening(match self.field_weakening {
                0 => None,
                1 => Some(FieldWeakening::recommended()),
                n => return Err(FieldError::new("field_weakening", f64::from(n), "0 or 1")),
            })
            .with_low_speed_current((self.low_speed_current != 0.0).then_some(LowSpeedCurrent {
                current: self.low_speed_current,
                speed: self.low_speed_limit,
                ..LowSpeedCurrent::chbeb2009()
            }));
        // The EKF folds the ADC step into its measurement noise with a `max`, which would let a NaN
        // through; nothing downstream checks it again.
        let lsb = non_negative("current_lsb", self.current_lsb)?;
        // The preset's noises are random walks per sample of its period; another period rescales them.
        let preset_period = FocConfig::<f32>::chbeb2009().sample_time;
        let adaptive = match self.adaptive {
            0 => None,
            1 => Some(
                AdaptiveSettings::fitted(&motor, self.max_speed_rpm, self.max_current, self.rated_torque)
                    .resampled(preset_period, self.sample_time),
            ),
            n => return Err(FieldError::new("adaptive", f64::from(n), "0 or 1")),
        };
        let repeats = |field: &'static str, n: u32| {
            u16::try_from(n)
                .map_err(|_| FieldError::new(field, f64::from(n), "at most 65535").within("detector"))
        };
        Ok(DriveSettings {
            motor,
            ekf: EkfTuning::chbeb2009(self.current_noise_rms, lsb).resampled(preset_period, self.sample_time),
            adaptive,
            foc,
            monitor: MonitorConfig {
                nis_limit: self.nis_limit,
                overcurrent: self.overcurrent,
                min_dc_voltage: self.min_dc_voltage,
                max_dc_voltage: self.max_dc_voltage,
                ..MonitorConfig::chbeb2009()
            },
            detector: DetectorConfig {
                short_pulse: self.short_pulse,
                long_pulse: self.long_pulse,
                short_repeats: repeats("short_repeats", self.short_repeats)?,
                long_repeats: repeats("long_repeats", self.long_repeats)?,
                decay_timeout: self.decay_timeout,
                max_current: self.pulse_max_current,
                // The core requires the side of the saliency that the inductances give.
                saliency: if self.ld > self.lq { Saliency::DAboveQ } else { Saliency::QAboveD },
                ..DetectorConfig::default()
            },
            sensor: SensorSettings { noise_rms: self.current_noise_rms, full_scale: self.current_full_scale },
            commission: None,
            inductances: Some(InductanceUpdate::chbeb2009()),
            restart: RestartPolicy {
                max_restarts: self.max_restarts,
                delay: self.restart_delay,
                standstill_current: self.standstill_current,
            },
            catch: match self.catch_enabled {
                0 => None,
                1 => Some(CatchSettings::chbeb2009()),
                n => return Err(FieldError::new("catch_enabled", f64::from(n), "0 or 1")),
            },
            injection: (self.injection_voltage != 0.0).then_some(InjectionSettings {
                voltage: self.injection_voltage,
                on_below: self.injection_on_below,
                off_above: self.injection_off_above,
                ..InjectionSettings::chbeb2009()
            }),
            // Not configured through this ABI: the pulse test finds the angle.
            alignment: None,
        })
    }
}

/// Which `sl_settings_t` field a core setting comes from: the core's dotted path (or a section of it)
/// and the C field's name. The EKF's measurement noise comes from the sensor noise (the ADC step is
/// checked before it is used); the controller's gains come from several fields and have no entry.
const C_FIELDS: &[(&str, &CStr)] = &[
    ("motor.pole_pairs", c"pole_pairs"),
    ("motor.rs", c"rs"),
    ("motor.ld", c"ld"),
    ("motor.lq", c"lq"),
    ("motor.psi_f", c"psi_f"),
    ("motor.inertia", c"inertia"),
    ("motor.friction", c"friction"),
    ("foc.sample_time", c"sample_time"),
    ("foc.dc_voltage", c"dc_voltage"),
    ("foc.max_current", c"max_current"),
    ("foc.current_bandwidth", c"current_bandwidth"),
    ("foc.speed_spacing", c"speed_spacing"),
    ("current_strategy", c"current_strategy"),
    ("ekf", c"current_noise_rms"),
    ("sensor.noise_rms", c"current_noise_rms"),
    ("current_lsb", c"current_lsb"),
    ("sensor.full_scale", c"current_full_scale"),
    ("monitor.overcurrent", c"overcurrent"),
    ("monitor.min_dc_voltage", c"min_dc_voltage"),
    ("monitor.max_dc_voltage", c"max_dc_voltage"),
    ("monitor.nis_limit", c"nis_limit"),
    ("detector.short_pulse", c"short_pulse"),
    ("detector.long_pulse", c"long_pulse"),
    ("detector.short_repeats", c"short_repeats"),
    ("detector.long_repeats", c"long_repeats"),
    ("detector.decay_timeout", c"decay_timeout"),
    ("detector.max_current", c"pulse_max_current"),
    ("restart.delay", c"restart_delay"),
    ("restart.standstill_current", c"standstill_current"),
    ("catch_enabled", c"catch_enabled"),
    ("catch", c"catch_enabled"),
    ("foc.low_speed_current.current", c"low_speed_current"),
    ("foc.low_speed_current.speed", c"low_speed_limit"),
    ("injection.voltage", c"injection_voltage"),
    ("injection.on_below", c"injection_on_below"),
    ("injection.off_above", c"injection_off_above"),
    ("injection", c"injection_voltage"),
    ("field_weakening", c"field_weakening"),
    ("foc.field_weakening", c"field_weakening"),
    ("adaptive.split_speed", c"max_speed_rpm"),
    ("adaptive.load", c"rated_torque"),
    ("adaptive.min_current", c"max_current"),
    ("adaptive", c"adaptive"),
];

/// The name of the `sl_settings_t` field whose value the core rejected, or `"settings"` for a
/// rejection that no single field explains (a controller gain computed from the motor, the period and
/// the bandwidths).
///
/// ```
/// use sensorless_drive::{Drive, DriveError};
/// use sensorless_ffi::{SlSettings, rejected_field};
/// let mut s = SlSettings::chbeb2009();
/// s.overcurrent = -1.0;
/// let e = Drive::new(s.to_drive_settings()?).unwrap_err();
/// assert!(matches!(e, DriveError::Config(f) if f.field == "monitor.overcurrent"));
/// assert_eq!(rejected_field(&e), c"overcurrent");
/// # Ok::<(), pmsm_model::FieldError>(())
/// ```
pub fn rejected_field(e: &DriveError) -> &'static CStr {
    match e {
        DriveError::Config(f) => c_field(&f.field),
        // Only the EKF's noise matrices can be refused, and they follow from the sensor noise.
        DriveError::Filter(_) => c"current_noise_rms",
        DriveError::Phase { .. } => c"settings",
    }
}

/// The C field of a core setting's path.
fn c_field(path: &FieldPath) -> &'static CStr {
    let mut buf = [0u8; 96];
    let dotted = join(path, &mut buf);
    let within = |prefix: &str| {
        dotted.strip_prefix(prefix).is_some_and(|rest| rest.is_empty() || rest.starts_with('.'))
    };
    C_FIELDS.iter().find(|(prefix, _)| within(prefix)).map_or(c"settings", |(_, c)| c)
}

/// The dotted text of `path` in `buf` (cut short if it does not fit: the paths are ASCII and short).
fn join<'b>(path: &FieldPath, buf: &'b mut [u8]) -> &'b str {
    let mut n = 0;
    for (k, segment) in path.segments().iter().enumerate() {
        let dot: &[u8] = if k > 0 { b"." } else { b"" };
        for &byte in dot.iter().chain(segment.as_bytes()) {
            if let Some(slot) = buf.get_mut(n) {
                *slot = byte;
                n += 1;
            }
        }
    }
    let text = buf.get(..n).unwrap_or_default();
    core::str::from_utf8(text).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use sensorless_drive::Drive;

    #[test]
    fn the_defaults_convert_into_the_core_preset() {
        assert_eq!(SlSettings::chbeb2009().to_drive_settings(), Ok(DriveSettings::<f32>::chbeb2009()));
    }

    /// The board of `docs/c-api.md`'s example: another motor on a 48 V link.
    #[test]
    fn a_small_motor_on_a_48_v_link_is_accepted() {
        let s = SlSettings {
            rs: 0.35,
            ld: 0.9e-3,
            lq: 1.1e-3,
            psi_f: 0.011,
            pole_pairs: 4,
            dc_voltage: 48.0,
            min_dc_voltage: 36.0,
            max_dc_voltage: 60.0,
            injection_voltage: 9.1,
            ..SlSettings::chbeb2009()
        };
        assert!(s.to_drive_settings().map_err(DriveError::Config).and_then(Drive::new).is_ok());
        // The built-in 60 V wave is more than the 48 V link's whole voltage circle (27.7 V).
        let built = SlSettings { injection_voltage: 60.0, ..s }.to_drive_settings();
        let Err(DriveError::Config(e)) = built.map_err(DriveError::Config).and_then(Drive::new) else {
            panic!("the 60 V wave accepted on a 48 V link")
        };
        assert_eq!(c_field(&e.field), c"injection_voltage");
    }

    /// `Ld > Lq`: the pulse test is told so, from the inductances alone.
    #[test]
    fn an_inverse_saliency_motor_is_accepted() {
        let s = SlSettings { ld: 7.58e-3, lq: 5.47e-3, ..SlSettings::chbeb2009() };
        let d = s.to_drive_settings().unwrap();
        assert_eq!(d.detector.saliency, Saliency::DAboveQ);
        assert!(Drive::new(d).is_ok());
    }

    #[test]
    fn a_path_maps_to_its_field_or_the_section_it_lies_in() {
        assert_eq!(c_field(&FieldPath::new("r_current").within("ekf")), c"current_noise_rms");
        assert_eq!(c_field(&FieldPath::new("ekf")), c"current_noise_rms");
        // A section matches whole segments only: `motor.rs` is not a prefix of `motor.rs_hot`.
        assert_eq!(c_field(&FieldPath::new("rs_hot").within("motor")), c"settings");
        assert_eq!(c_field(&FieldPath::new("current_d.ki").within("foc")), c"settings");
    }

    /// Every field, made invalid on its own, is the one named.
    #[test]
    fn each_rejected_field_is_named() {
        type Spoil = fn(&mut SlSettings);
        let cases: [(Spoil, &CStr); 35] = [
            (|s| s.pole_pairs = 0, c"pole_pairs"),
            (|s| s.rs = 0.0, c"rs"),
            (|s| s.ld = f32::NAN, c"ld"),
            (|s| s.lq = -1.0, c"lq"),
            // Too little saliency for the pulse test.
            (|s| s.lq = s.ld * 1.01, c"lq"),
            (|s| s.psi_f = f32::INFINITY, c"psi_f"),
            (|s| s.inertia = 0.0, c"inertia"),
            (|s| s.friction = -1e-3, c"friction"),
            (|s| s.sample_time = 0.0, c"sample_time"),
            (|s| s.dc_voltage = f32::NAN, c"dc_voltage"),
            (|s| s.max_current = 0.0, c"max_current"),
            (|s| s.current_bandwidth = -1.0, c"current_bandwidth"),
            (|s| s.speed_spacing = 1.0, c"speed_spacing"),
            (|s| s.current_strategy = 2, c"current_strategy"),
            (|s| s.current_noise_rms = f32::NAN, c"current_noise_rms"),
            (|s| s.current_lsb = f32::NAN, c"current_lsb"),
            (|s| s.current_full_scale = 18.0, c"current_full_scale"),
            (|s| s.overcurrent = -1.0, c"overcurrent"),
            (|s| s.min_dc_voltage = 0.0, c"min_dc_voltage"),
            (|s| s.max_dc_voltage = 100.0, c"max_dc_voltage"),
            (|s| s.nis_limit = 0.0, c"nis_limit"),
            (|s| s.short_pulse = 0.0, c"short_pulse"),
            // Pulses that draw too much, or too little to saturate.
            (|s| s.short_pulse = 1e-3, c"short_pulse"),
            (|s| s.long_pulse = 50e-6, c"long_pulse"),
            (|s| s.long_pulse = f32::NAN, c"long_pulse"),
            (|s| s.short_repeats = 0, c"short_repeats"),
            (|s| s.long_repeats = 70_000, c"long_repeats"),
            (|s| s.decay_timeout = -1.0, c"decay_timeout"),
            (|s| s.pulse_max_current = 0.0, c"pulse_max_current"),
            (|s| s.restart_delay = f32::NAN, c"restart_delay"),
            (|s| s.standstill_current = 0.0, c"standstill_current"),
            (|s| s.adaptive = 2, c"adaptive"),
            (|s| s.max_speed_rpm = 0.0, c"max_speed_rpm"),
            (|s| s.rated_torque = f32::NAN, c"rated_torque"),
            // Valid on its own, but the current gains computed from it are not finite.
            (|s| s.rs = 1e-38, c"settings"),
        ];
        for (spoil, name) in cases {
            let mut s = SlSettings::chbeb2009();
            spoil(&mut s);
            let e = s.to_drive_settings().map_err(DriveError::Config).and_then(Drive::new).err();
            assert_eq!(e.as_ref().map(rejected_field), Some(name), "{e:?}");
        }
    }
}
