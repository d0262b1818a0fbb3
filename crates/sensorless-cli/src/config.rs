//! The program's configuration file: TOML sections that override the built-in motor (Table III of the
//! source paper) field by field, validated into the libraries' types with errors that name the field.
//!
//! `data/motor-chbeb2009.toml` in the repository is itself a valid configuration (the defaults).

use foc_controller::{CurrentStrategy, FocConfig, Machine, Tuning};
use pmsm_model::FieldError;
use pmsm_model::inverter::PwmMode;
use pmsm_model::mechanics::Load;
use pmsm_model::params::{InverterParams, MotorParams, MotorSpec, chbeb2009::TABLE_III};
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pulse_position::{AngleMethod, DetectorConfig, PolarityRule};
use sensorless_drive::model::{Discretisation, MAX_SUBSTEPS};
use sensorless_drive::{CommissionSettings, EkfTuning};
use sensorless_sim::{Mismatch, Scenario, SimConfig as DriveConfig};
use serde::{Deserialize, Serialize};
use std::fmt;

/// A configuration error: the TOML key and what is wrong with its value.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ConfigError {
    pub(crate) key: String,
    pub(crate) message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "configuration: `{}` {}", self.key, self.message)
    }
}

impl std::error::Error for ConfigError {}

fn err(key: &str, message: impl Into<String>) -> ConfigError {
    ConfigError { key: key.to_string(), message: message.into() }
}

/// `[motor]`: Table III's keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct MotorSection {
    pub(crate) pole_pairs: u32,
    pub(crate) stator_resistance: f64,
    pub(crate) ld: f64,
    pub(crate) lq: f64,
    pub(crate) max_phase_current: f64,
    pub(crate) rated_torque: f64,
    pub(crate) max_speed_rpm: f64,
    pub(crate) torque_constant: f64,
    pub(crate) inertia: f64,
    pub(crate) friction: f64,
    pub(crate) leakage: f64,
    /// Accepted for compatibility with the data sheet; no model uses it.
    pub(crate) thermal_time_constant_min: f64,
}

impl Default for MotorSection {
    fn default() -> Self {
        let t = TABLE_III;
        Self {
            pole_pairs: t.pole_pairs,
            stator_resistance: t.rs,
            ld: t.ld,
            lq: t.lq,
            max_phase_current: t.max_phase_current,
            rated_torque: t.rated_torque,
            max_speed_rpm: t.max_speed_rpm,
            torque_constant: t.torque_constant,
            inertia: t.inertia,
            friction: t.friction,
            leakage: 0.0,
            thermal_time_constant_min: 27.0,
        }
    }
}

/// `[derived]`: the magnet flux, if given, must agree with `Kt / (1.5 np)`, from which it is taken.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct DerivedSection {
    pub(crate) magnet_flux: Option<f64>,
}

/// `[inverter]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct InverterSection {
    pub(crate) dc_voltage: f64,
    pub(crate) pwm_frequency: f64,
    pub(crate) dead_time: f64,
}

impl Default for InverterSection {
    fn default() -> Self {
        Self { dc_voltage: TABLE_III.dc_voltage, pwm_frequency: TABLE_III.pwm_frequency, dead_time: 0.0 }
    }
}

/// `[control]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct ControlSection {
    pub(crate) sampling_period: f64,
}

impl Default for ControlSection {
    fn default() -> Self {
        Self { sampling_period: TABLE_III.sampling_period }
    }
}

/// `[pulse_test]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct PulseSection {
    pub(crate) short_pulse: f64,
    pub(crate) long_pulse: f64,
    pub(crate) short_repeats: u16,
    pub(crate) long_repeats: u16,
    /// `opposite-pairs` (robust, default) or `paper` (Table 2).
    pub(crate) polarity_rule: String,
    /// `closed-form` (default) or `table` (the paper's 15° sectors).
    pub(crate) angle_method: String,
}

impl Default for PulseSection {
    fn default() -> Self {
        let d = DetectorConfig::<f64>::default();
        Self {
            short_pulse: TABLE_III.short_pulse,
            long_pulse: TABLE_III.long_pulse,
            short_repeats: d.short_repeats,
            long_repeats: d.long_repeats,
            polarity_rule: "opposite-pairs".into(),
            angle_method: "closed-form".into(),
        }
    }
}

/// `[sensor]`: the phase-current measurement chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct SensorSection {
    pub(crate) noise_rms: f64,
    pub(crate) adc_bits: u32,
    pub(crate) full_scale: f64,
    pub(crate) gain: f64,
    pub(crate) offset: f64,
    pub(crate) seed: u64,
}

impl Default for SensorSection {
    fn default() -> Self {
        Self { noise_rms: 0.02, adc_bits: 12, full_scale: 20.0, gain: 1.0, offset: 0.0, seed: 1 }
    }
}

/// `[plant]`: how the simulated motor is modelled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct PlantSection {
    /// `saturating` (default) or `linear`.
    pub(crate) magnetics: String,
    /// `switching` (default) or `averaged`.
    pub(crate) pwm: String,
}

impl Default for PlantSection {
    fn default() -> Self {
        Self { magnetics: "saturating".into(), pwm: "switching".into() }
    }
}

/// `[controller]`: tuning of the field-oriented controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct ControllerSection {
    /// Closed-loop bandwidth of the current loops (rad/s).
    pub(crate) current_bandwidth: f64,
    /// Symmetric-optimum spacing of the speed loop (> 1).
    pub(crate) speed_spacing: f64,
    /// `mtpa` (default) or `id0` (the paper's id = 0).
    pub(crate) strategy: String,
    /// Inverse-Park angle advance in samples of ω·Ts (0.5 without computation delay).
    pub(crate) angle_advance: f64,
    /// Measure Rs at standstill after the pulse test and give it to the EKF (`false` by default).
    pub(crate) commission_resistance: bool,
    /// Current band (A) of the dead-time compensation, used when `inverter.dead_time` > 0; 0 turns the
    /// compensation off.
    pub(crate) dead_time_band: f64,
}

impl Default for ControllerSection {
    fn default() -> Self {
        let t = Tuning::<f64>::chbeb2009();
        Self {
            current_bandwidth: t.current_bandwidth,
            speed_spacing: t.speed_spacing,
            strategy: "mtpa".into(),
            angle_advance: 0.5,
            commission_resistance: false,
            dead_time_band: sensorless_sim::DEAD_TIME_BAND,
        }
    }
}

/// `[ekf]`: overrides of the filter's tuning (defaults: `EkfTuning::chbeb2009` for the sensor's noise).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct EkfSection {
    /// RK4 sub-steps per sample (1–16), or 0 for the forward-Euler baseline.
    pub(crate) rk4_substeps: Option<u8>,
    /// Process noise of each current (A² per sample).
    pub(crate) q_current: Option<f64>,
    /// Process noise of the speed ((rad/s)² per sample).
    pub(crate) q_speed: Option<f64>,
    /// Process noise of the angle (rad² per sample).
    pub(crate) q_angle: Option<f64>,
    /// Measurement noise of iα and iβ (A²); default from `[sensor]`.
    pub(crate) r_current: Option<f64>,
}

/// `[scenario]`: which run, and overrides of the preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct ScenarioSection {
    /// A preset name (see `run --help`).
    pub(crate) preset: String,
    /// Simulated time (s).
    pub(crate) duration: Option<f64>,
    /// Rotor angle at the start (electrical degrees).
    pub(crate) initial_angle_deg: Option<f64>,
    /// Speed reference breakpoints `[[time s, rpm], ...]` from the start of the closed loop.
    pub(crate) speed_profile: Option<Vec<[f64; 2]>>,
    /// Constant load torques `[[time s, N m], ...]` from the start of the closed loop.
    pub(crate) load_steps: Option<Vec<[f64; 2]>>,
    /// Factors on the EKF's model parameters (1 = exact): `{ rs, psi_f, ld, lq }`.
    pub(crate) ekf_mismatch: Option<MismatchSection>,
}

impl Default for ScenarioSection {
    fn default() -> Self {
        Self {
            preset: "paper".into(),
            duration: None,
            initial_angle_deg: None,
            speed_profile: None,
            load_steps: None,
            ekf_mismatch: None,
        }
    }
}

/// Parameter factors of the EKF's model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct MismatchSection {
    pub(crate) rs: f64,
    pub(crate) psi_f: f64,
    pub(crate) ld: f64,
    pub(crate) lq: f64,
}

impl Default for MismatchSection {
    fn default() -> Self {
        Self { rs: 1.0, psi_f: 1.0, ld: 1.0, lq: 1.0 }
    }
}

/// The whole file. Every section and key is optional; missing ones take the built-in values.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Config {
    pub(crate) motor: MotorSection,
    pub(crate) derived: DerivedSection,
    pub(crate) inverter: InverterSection,
    pub(crate) control: ControlSection,
    pub(crate) pulse_test: PulseSection,
    pub(crate) sensor: SensorSection,
    pub(crate) plant: PlantSection,
    pub(crate) controller: ControllerSection,
    pub(crate) ekf: EkfSection,
    pub(crate) scenario: ScenarioSection,
}

/// Which magnetic model the plant uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Magnetics {
    Linear,
    Saturating,
}

/// The configuration as validated library values.
#[derive(Debug, Clone)]
pub(crate) struct Validated {
    pub(crate) motor: MotorParams<f64>,
    pub(crate) inverter: InverterParams<f64>,
    pub(crate) detector: DetectorConfig<f64>,
    pub(crate) sensor: CurrentSensorSpec<f64>,
    pub(crate) seed: u64,
    /// The whole drive, for `run`.
    pub(crate) drive: DriveConfig,
    /// The scenario of `run`, with the file's overrides applied.
    pub(crate) scenario: Scenario,
}

/// TOML key of a [`MotorSpec`] or [`InverterParams`] field named in a [`FieldError`].
fn motor_key(field: &str) -> &'static str {
    match field {
        "pole_pairs" => "motor.pole_pairs",
        "rs" => "motor.stator_resistance",
        "ld" => "motor.ld",
        "lq" => "motor.lq",
        "psi_f" => "motor.torque_constant",
        "inertia" => "motor.inertia",
        "friction" => "motor.friction",
        "leakage" => "motor.leakage",
        "dc_voltage" => "inverter.dc_voltage",
        "pwm_frequency" => "inverter.pwm_frequency",
        "dead_time" => "inverter.dead_time",
        "noise_rms" => "sensor.noise_rms",
        "full_scale" => "sensor.full_scale",
        "adc_bits" => "sensor.adc_bits",
        "gain" => "sensor.gain",
        "offset" => "sensor.offset",
        _ => "(unknown)",
    }
}

/// TOML key of a controller field named by the controller's configuration error.
fn controller_key(field: &str) -> String {
    match field {
        "sample_time" => "control.sampling_period".into(),
        "max_current" => "motor.max_phase_current".into(),
        "dc_voltage" => "inverter.dc_voltage".into(),
        other => format!("controller.{other}"),
    }
}

fn from_param(e: FieldError) -> ConfigError {
    err(motor_key(e.field.name()), format!("= {}: must be {}", e.value, e.expected))
}

fn positive(key: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v > 0.0 { Ok(v) } else { Err(err(key, format!("= {v}: must be finite and > 0"))) }
}

fn within(key: &str, v: f64, lo: f64, hi: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(v)
    } else {
        Err(err(key, format!("= {v}: must be in [{lo}, {hi}]")))
    }
}

impl Config {
    /// Parses a TOML document (unknown keys are errors, so typos do not pass silently).
    pub(crate) fn from_toml(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| {
            let msg = e.message().to_string();
            err("file", format!("does not parse: {msg}"))
        })
    }

    /// Validates every value and builds the library types.
    pub(crate) fn validate(&self) -> Result<Validated, ConfigError> {
        let m = &self.motor;
        if m.pole_pairs == 0 || m.pole_pairs > 100 {
            return Err(err("motor.pole_pairs", format!("= {}: must be in [1, 100]", m.pole_pairs)));
        }
        let kt = positive("motor.torque_constant", m.torque_constant)?;
        let psi_from_kt = kt / (1.5 * f64::from(m.pole_pairs));
        // ψf follows from Kt (SPEC: amplitude-invariant frame); a stated magnet flux is only checked.
        if let Some(psi) = self.derived.magnet_flux {
            {
                positive("derived.magnet_flux", psi)?;
                if (psi - psi_from_kt).abs() > 1e-3 * psi_from_kt {
                    return Err(err(
                        "derived.magnet_flux",
                        format!(
                            "= {psi}: must equal motor.torque_constant / (1.5 motor.pole_pairs) = {psi_from_kt:.6} \
                             (within 0.1 %), or be left out"
                        ),
                    ));
                }
            }
        }
        let psi_f = psi_from_kt;
        let motor = MotorParams::new(MotorSpec {
            pole_pairs: m.pole_pairs,
            rs: m.stator_resistance,
            ld: m.ld,
            lq: m.lq,
            psi_f,
            inertia: m.inertia,
            friction: m.friction,
            leakage: m.leakage,
        })
        .map_err(from_param)?;
        let max_current = positive("motor.max_phase_current", m.max_phase_current)?;
        positive("motor.rated_torque", m.rated_torque)?;
        positive("motor.max_speed_rpm", m.max_speed_rpm)?;
        let inv = &self.inverter;
        let inverter =
            InverterParams::new(inv.dc_voltage, inv.pwm_frequency, inv.dead_time).map_err(from_param)?;
        let sampling_period = within("control.sampling_period", self.control.sampling_period, 1e-6, 0.1)?;

        let p = &self.pulse_test;
        let polarity_rule = match p.polarity_rule.as_str() {
            "opposite-pairs" => PolarityRule::OppositePairs,
            "paper" => PolarityRule::PaperTable2,
            other => {
                return Err(err(
                    "pulse_test.polarity_rule",
                    format!("= {other:?}: must be \"opposite-pairs\" or \"paper\""),
                ));
            }
        };
        let angle_method = match p.angle_method.as_str() {
            "closed-form" => AngleMethod::ClosedForm,
            "table" => AngleMethod::Table,
            other => {
                return Err(err(
                    "pulse_test.angle_method",
                    format!("= {other:?}: must be \"closed-form\" or \"table\""),
                ));
            }
        };
        let detector = DetectorConfig {
            short_pulse: within("pulse_test.short_pulse", p.short_pulse, 1e-6, 1e-3)?,
            long_pulse: within("pulse_test.long_pulse", p.long_pulse, 1e-6, 5e-3)?,
            short_repeats: p.short_repeats,
            long_repeats: p.long_repeats,
            polarity_rule,
            angle_method,
            max_current,
            ..DetectorConfig::default()
        };
        pulse_position::Detector::new(detector).map_err(|e| {
            err(&format!("pulse_test.{}", e.field), format!("= {}: expected {}", e.value, e.expected))
        })?;

        let s = &self.sensor;
        let sensor = CurrentSensorSpec {
            gain: s.gain,
            offset: s.offset,
            noise_rms: s.noise_rms,
            adc_bits: s.adc_bits,
            full_scale: s.full_scale,
        };
        CurrentSensor::new(sensor, s.seed).map_err(from_param)?;
        let magnetics = match self.plant.magnetics.as_str() {
            "saturating" => Magnetics::Saturating,
            "linear" => Magnetics::Linear,
            other => {
                return Err(err(
                    "plant.magnetics",
                    format!("= {other:?}: must be \"saturating\" or \"linear\""),
                ));
            }
        };
        let pwm = match self.plant.pwm.as_str() {
            "switching" => PwmMode::Switching,
            "averaged" => PwmMode::Averaged,
            other => {
                return Err(err("plant.pwm", format!("= {other:?}: must be \"switching\" or \"averaged\"")));
            }
        };

        let c = &self.controller;
        let strategy = match c.strategy.as_str() {
            "mtpa" => CurrentStrategy::Mtpa,
            "id0" => CurrentStrategy::ZeroD,
            other => {
                return Err(err("controller.strategy", format!("= {other:?}: must be \"mtpa\" or \"id0\"")));
            }
        };
        let tuning = Tuning { current_bandwidth: c.current_bandwidth, speed_spacing: c.speed_spacing };
        let machine = Machine::from_params(&motor);
        let mut foc = FocConfig::tuned(machine, inverter.dc_voltage(), sampling_period, max_current, tuning)
            .map_err(|e| {
                err(&controller_key(&e.field.to_string()), format!("= {}: must be {}", e.value, e.expected))
            })?
            .with_strategy(strategy);
        foc.angle_advance = within("controller.angle_advance", c.angle_advance, 0.0, 4.0)?;

        let mut drive = DriveConfig::chbeb2009();
        drive.motor = motor;
        drive.inverter = inverter;
        drive.foc = foc;
        drive.ekf = self.ekf_tuning(&sensor)?;
        drive.detector = detector;
        drive.sensor = sensor;
        drive.seed = s.seed;
        drive.plant.magnetics = match magnetics {
            Magnetics::Linear => sensorless_sim::Magnetics::Linear,
            Magnetics::Saturating => sensorless_sim::Magnetics::Saturating,
        };
        drive.plant.pwm = pwm;
        drive.commission_resistance = c.commission_resistance.then(CommissionSettings::chbeb2009);
        drive.dead_time_compensation = match within("controller.dead_time_band", c.dead_time_band, 0.0, 15.0)?
        {
            0.0 => None,
            band => Some(band),
        };
        drive.validate().map_err(|e| err(&e.field, format!("= {}: must be {}", e.value, e.expected)))?;
        let scenario = self.scenario()?;
        // The EKF's model with the scenario's mismatch must itself be a valid motor.
        drive
            .drive_settings(&scenario.mismatch)
            .map_err(|e| err(&e.field, format!("= {}: must be {}", e.value, e.expected)))?;
        Ok(Validated { motor, inverter, detector, sensor, seed: s.seed, drive, scenario })
    }

    /// The filter tuning: the built-in one for the sensor, with the file's overrides.
    fn ekf_tuning(&self, sensor: &CurrentSensorSpec<f64>) -> Result<EkfTuning<f64>, ConfigError> {
        let e = &self.ekf;
        let mut t = EkfTuning::chbeb2009(sensor.noise_rms, sensor.lsb());
        match e.rk4_substeps {
            None => {}
            Some(0) => t.discretisation = Discretisation::ForwardEuler,
            Some(n) if n <= MAX_SUBSTEPS => t.discretisation = Discretisation::Rk4 { substeps: n },
            Some(n) => return Err(err("ekf.rk4_substeps", format!("= {n}: must be in [0, {MAX_SUBSTEPS}]"))),
        }
        for (key, value, slot) in [
            ("ekf.q_current", e.q_current, &mut t.q_current),
            ("ekf.q_speed", e.q_speed, &mut t.q_speed),
            ("ekf.q_angle", e.q_angle, &mut t.q_angle),
            ("ekf.r_current", e.r_current, &mut t.r_current),
        ] {
            if let Some(v) = value {
                *slot = positive(key, v)?;
            }
        }
        Ok(t)
    }

    /// The scenario: the preset with the file's overrides.
    fn scenario(&self) -> Result<Scenario, ConfigError> {
        let sc = &self.scenario;
        let mut s = Scenario::preset(&sc.preset)
            .map_err(|e| err("scenario.preset", format!("= {:?}: must be {}", sc.preset, e.expected)))?;
        if let Some(d) = sc.duration {
            s.duration = within("scenario.duration", d, 1e-3, 60.0)?;
        }
        if let Some(a) = sc.initial_angle_deg {
            s.initial_angle = within("scenario.initial_angle_deg", a, -3600.0, 3600.0)?.to_radians();
        }
        if let Some(p) = &sc.speed_profile {
            if p.is_empty() {
                return Err(err("scenario.speed_profile", "= []: needs at least one [time, rpm] breakpoint"));
            }
            s.speed_profile = p.iter().map(|[t, rpm]| (*t, *rpm)).collect();
        }
        if let Some(l) = &sc.load_steps {
            s.load_profile = l.iter().map(|[t, torque]| (*t, Load::constant(*torque))).collect();
        }
        if let Some(m) = sc.ekf_mismatch {
            s.mismatch = Mismatch { rs: m.rs, psi_f: m.psi_f, ld: m.ld, lq: m.lq };
        }
        s.validate().map_err(|e| err(&e.field, format!("= {}: must be {}", e.value, e.expected)))?;
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_motor_file_is_the_default() {
        let text = include_str!("../../../data/motor-chbeb2009.toml");
        let c = Config::from_toml(text).unwrap();
        let v = c.validate().unwrap();
        assert_eq!(v.motor, MotorParams::chbeb2009());
        assert_eq!(c.motor, MotorSection::default());
        assert!(Config::default().validate().is_ok());
    }

    #[test]
    fn bad_values_name_the_key_and_the_range() {
        let cases = [
            ("[motor]\nstator_resistance = -1.0", "motor.stator_resistance", "> 0"),
            ("[motor]\nld = 0.0", "motor.ld", "> 0"),
            ("[inverter]\ndead_time = 1.0", "inverter.dead_time", "half a PWM period"),
            ("[control]\nsampling_period = 5.0", "control.sampling_period", "[0.000001, 0.1]"),
            ("[pulse_test]\npolarity_rule = \"coin\"", "pulse_test.polarity_rule", "opposite-pairs"),
            ("[pulse_test]\nshort_repeats = 0", "pulse_test.short_repeats", "at least 1"),
            ("[sensor]\nnoise_rms = -0.1", "sensor.noise_rms", ">= 0"),
            ("[derived]\nmagnet_flux = 0.1", "derived.magnet_flux", "0.061467"),
            ("[plant]\nmagnetics = \"wet\"", "plant.magnetics", "saturating"),
            ("[controller]\nstrategy = \"fw\"", "controller.strategy", "mtpa"),
            ("[ekf]\nq_speed = 0.0", "ekf.q_speed", "> 0"),
            ("[controller]\ndead_time_band = -1.0", "controller.dead_time_band", "[0, 15]"),
            ("[ekf]\nrk4_substeps = 40", "ekf.rk4_substeps", "[0, 16]"),
            ("[controller]\ncurrent_bandwidth = -5.0", "controller.current_bandwidth", "> 0"),
            ("[scenario]\npreset = \"fig7\"", "scenario.preset", "paper"),
            ("[scenario]\nduration = 1e9", "scenario.duration", "[0.001, 60]"),
            ("[scenario]\nekf_mismatch = { rs = -1.0 }", "scenario.mismatch.rs", "(0, 10]"),
        ];
        for (text, key, hint) in cases {
            let e = Config::from_toml(text).unwrap().validate().unwrap_err();
            assert_eq!(e.key, key, "{text}");
            assert!(e.to_string().contains(hint), "{e}");
        }
        let e = Config::from_toml("[motor]\nresistance = 1.0").unwrap_err();
        assert!(e.to_string().contains("resistance"), "{e}");
    }
}
