//! The program's configuration file: TOML sections that override the built-in motor (Table III of the
//! source paper) field by field, validated into the libraries' types.
//!
//! One path validates for every subcommand ([`Config::validate`]): each key's range ([`crate::keys`]),
//! the library constructors (their errors mapped to the user's key), a set-up of the simulation for
//! zero time (so `config` refuses whatever `run` would), the work estimate and the `[derived]` values.
//! `data/motor-chbeb2009.toml` in the repository is itself a valid configuration (the defaults).

use crate::keys::{self, KEYS, MAX_PROFILE_ENTRIES, Rule};
use crate::source::{ConfigError, Origins};
use crate::work::{self, Work};
use clap::ValueEnum;
use foc_controller::{CurrentStrategy, FieldWeakening, FocConfig, LowSpeedCurrent, Machine, Tuning};
use pmsm_model::inverter::PwmMode;
use pmsm_model::mechanics::Load;
use pmsm_model::params::{InverterParams, MotorParams, MotorSpec, chbeb2009::TABLE_III};
use pmsm_model::sensor::CurrentSensorSpec;
use pulse_position::{AngleMethod, DetectorConfig, PolarityRule, PulseFit};
use sensorless_drive::adaptive::{AdaptiveSettings, LoadJump, ParameterLinearisation};
use sensorless_drive::inductance::SHORT_SETS;
use sensorless_drive::load::LoadSettings;
use sensorless_drive::model::Discretisation;
use sensorless_drive::{
    AlignmentSettings, CommissionSettings, EkfTuning, InductanceUpdate, InjectionSettings, MonitorConfig,
};
use sensorless_sim::{Mismatch, Scenario, SimConfig as DriveConfig, SimError};
use serde::{Deserialize, Serialize};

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

/// `[derived]`: values that follow from the other keys. `config` prints them; a file may state them, and
/// each stated one must agree with what the other keys give.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct DerivedSection {
    pub(crate) magnet_flux: Option<f64>,
    pub(crate) current_d_kp: Option<f64>,
    pub(crate) current_d_ki: Option<f64>,
    pub(crate) current_q_kp: Option<f64>,
    pub(crate) current_q_ki: Option<f64>,
    pub(crate) speed_kp: Option<f64>,
    pub(crate) speed_ki: Option<f64>,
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

/// The polarity decision of the pulse test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub(crate) enum PolarityRuleName {
    /// Opposite vectors compared pairwise (robust).
    #[default]
    OppositePairs,
    /// The paper's Table 2.
    Paper,
}

/// How the pulse test reads the angle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub(crate) enum AngleMethodName {
    #[default]
    ClosedForm,
    /// The paper's 15° sectors.
    Table,
}

/// `[pulse_test]`. The durations a file leaves out are fitted to the configured motor and link
/// ([`pulse_durations`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct PulseSection {
    pub(crate) short_pulse: Option<f64>,
    pub(crate) long_pulse: Option<f64>,
    pub(crate) short_repeats: u16,
    pub(crate) long_repeats: u16,
    pub(crate) decay_timeout: Option<f64>,
    pub(crate) min_current: f64,
    pub(crate) min_saliency: f64,
    pub(crate) ambiguity_margin: f64,
    pub(crate) polarity_rule: PolarityRuleName,
    pub(crate) angle_method: AngleMethodName,
    /// Give the estimator the inductances each pulse test measures.
    pub(crate) inductances: bool,
}

impl Default for PulseSection {
    fn default() -> Self {
        let d = DetectorConfig::<f64>::default();
        Self {
            short_pulse: None,
            long_pulse: None,
            short_repeats: SHORT_SETS,
            long_repeats: d.long_repeats,
            decay_timeout: None,
            min_current: d.min_current,
            min_saliency: d.min_saliency,
            ambiguity_margin: d.ambiguity_margin,
            polarity_rule: PolarityRuleName::default(),
            angle_method: AngleMethodName::default(),
            inductances: true,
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
        let s = DriveConfig::chbeb2009();
        Self {
            noise_rms: s.sensor.noise_rms,
            adc_bits: s.sensor.adc_bits,
            full_scale: s.sensor.full_scale,
            gain: s.sensor.gain,
            offset: s.sensor.offset,
            seed: s.seed,
        }
    }
}

/// Which magnetic model the plant uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub(crate) enum Magnetics {
    Linear,
    #[default]
    Saturating,
}

impl Magnetics {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Magnetics::Linear => "linear",
            Magnetics::Saturating => "saturating",
        }
    }
}

/// How the plant's inverter is simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub(crate) enum PwmName {
    #[default]
    Switching,
    Averaged,
}

/// `[plant]`: how the simulated motor is modelled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct PlantSection {
    pub(crate) magnetics: Magnetics,
    pub(crate) pwm: PwmName,
    pub(crate) max_substep: f64,
}

impl Default for PlantSection {
    fn default() -> Self {
        let p = DriveConfig::chbeb2009().plant;
        Self { magnetics: Magnetics::default(), pwm: PwmName::default(), max_substep: p.max_substep }
    }
}

/// The current references.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub(crate) enum StrategyName {
    #[default]
    Mtpa,
    /// The paper's `id = 0`.
    Id0,
}

/// The pulse test's short pulse, long pulse and decay timeout (s): each as the file sets it, else the
/// paper's for the built-in motor on the built-in link (so that it behaves exactly as before), else
/// fitted to the configured motor and link by `DetectorConfig::fitted` (the rule in
/// `docs/initial-position.md`), held within the keys' ranges so that `config`'s output reads back.
fn pulse_durations(m: &MotorSection, inv: &InverterSection, p: &PulseSection) -> (f64, f64, f64) {
    let built = MotorSection::default();
    let paper = DetectorConfig::<f64>::default();
    let is_built_in = m.ld == built.ld
        && m.lq == built.lq
        && m.stator_resistance == built.stator_resistance
        && m.max_phase_current == built.max_phase_current
        && m.rated_torque == built.rated_torque
        && m.torque_constant == built.torque_constant
        && inv.dc_voltage == InverterSection::default().dc_voltage;
    let fitted = if is_built_in {
        DetectorConfig { short_pulse: TABLE_III.short_pulse, long_pulse: TABLE_III.long_pulse, ..paper }
    } else {
        DetectorConfig::fitted(&PulseFit {
            ld: m.ld,
            lq: m.lq,
            rs: m.stator_resistance,
            dc_voltage: inv.dc_voltage,
            max_current: m.max_phase_current,
            // K_t is per ampere of peak phase current, as the limit is.
            rated_current: m.rated_torque / m.torque_constant,
        })
    };
    let within = |key: &str, x: f64| match keys::key(key).map(|k| k.rule) {
        Some(Rule::Real { min, max, .. }) => x.clamp(min, max),
        _ => x,
    };
    (
        p.short_pulse.unwrap_or_else(|| within("pulse_test.short_pulse", fitted.short_pulse)),
        p.long_pulse.unwrap_or_else(|| within("pulse_test.long_pulse", fitted.long_pulse)),
        p.decay_timeout.unwrap_or_else(|| within("pulse_test.decay_timeout", fitted.decay_timeout)),
    )
}

/// The electrical speed (rad/s) of a key in mechanical rpm on `np` pole pairs, `built_in` when it is left
/// out or is what the built-in value prints as (so that a printed configuration reads back to the same
/// drive, whatever the rounding of the two conversions).
fn speed_key(rpm: Option<f64>, built_in: f64, np: f64) -> f64 {
    let per_rpm = std::f64::consts::PI / 30.0 * np;
    match rpm {
        Some(rpm) if rpm != built_in / per_rpm => rpm * per_rpm,
        _ => built_in,
    }
}

/// How the EKF's model is discretised over a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub(crate) enum DiscretisationName {
    /// The closed-form solution over the sample.
    #[default]
    Exact,
    /// RK4 with `ekf.rk4_substeps` sub-steps.
    Rk4,
    /// Forward Euler, the textbook baseline.
    Euler,
}

/// `[controller]`: tuning of the field-oriented controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct ControllerSection {
    pub(crate) current_bandwidth: f64,
    pub(crate) speed_spacing: f64,
    pub(crate) strategy: StrategyName,
    pub(crate) angle_advance: f64,
    pub(crate) modulation_limit: f64,
    pub(crate) commission_resistance: bool,
    /// Commission the motor (`sensorless commission`) before `run`, and run the drive on what it
    /// identified.
    pub(crate) commission: bool,
    pub(crate) dead_time_band: f64,
    pub(crate) low_speed_current: f64,
    /// `None`: the library's speed (300 rad/s electrical).
    pub(crate) low_speed_rpm: Option<f64>,
    pub(crate) field_weakening: bool,
    /// 0 turns the saliency tracker off; `None`: the built-in motor's share of its link, 60 V of 316 V
    /// (a square wave the link can apply on any motor).
    pub(crate) injection_voltage: Option<f64>,
    /// `None`: the library's hand-over speed (80 rad/s electrical); the hand-back is at half of it.
    pub(crate) injection_handover_rpm: Option<f64>,
}

impl Default for ControllerSection {
    fn default() -> Self {
        let t = Tuning::<f64>::chbeb2009();
        let foc = FocConfig::<f64>::chbeb2009();
        Self {
            current_bandwidth: t.current_bandwidth,
            speed_spacing: t.speed_spacing,
            strategy: StrategyName::default(),
            angle_advance: foc.angle_advance,
            modulation_limit: foc.modulation_limit,
            commission_resistance: false,
            commission: false,
            dead_time_band: sensorless_sim::DEAD_TIME_BAND,
            low_speed_current: LowSpeedCurrent::<f64>::chbeb2009().current,
            low_speed_rpm: None,
            field_weakening: true,
            injection_voltage: None,
            injection_handover_rpm: None,
        }
    }
}

/// `[ekf]`: overrides of the filter's tuning (defaults: `EkfTuning::chbeb2009` for the sensor's noise).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct EkfSection {
    pub(crate) discretisation: Option<DiscretisationName>,
    pub(crate) rk4_substeps: Option<u8>,
    pub(crate) q_current: Option<f64>,
    pub(crate) q_speed: Option<f64>,
    pub(crate) q_angle: Option<f64>,
    pub(crate) r_current: Option<f64>,
    pub(crate) p0_current: Option<f64>,
    pub(crate) p0_speed: Option<f64>,
    pub(crate) min_seed_sigma_deg: Option<f64>,
    pub(crate) adaptive: Option<bool>,
    pub(crate) load_torque: Option<bool>,
    pub(crate) d_axis_flux: Option<bool>,
    pub(crate) parameters_ahead: Option<bool>,
    pub(crate) held_settling: Option<f64>,
    pub(crate) thermal_ratio: Option<f64>,
    pub(crate) load_jump: Option<f64>,
}

/// `[protection]`: fault limits and restarts. The drive's other checks (sensor plausibility, overload,
/// stall) keep their built-in limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct ProtectionSection {
    pub(crate) max_restarts: u32,
    pub(crate) restart_delay: f64,
    /// Default: the built-in trip's multiple of the built-in current limit (18 A / 15 A = 1.2), applied to
    /// `motor.max_phase_current`.
    pub(crate) overcurrent: Option<f64>,
    pub(crate) nis_limit: f64,
    /// Default: the built-in window's fractions of the built-in link, applied to `inverter.dc_voltage`.
    pub(crate) min_dc_voltage: Option<f64>,
    pub(crate) max_dc_voltage: Option<f64>,
    /// Default: the library's 10 rad/s electrical. A speed change of this much against the torque at its
    /// limit is an overload; a large value turns the check off.
    pub(crate) overload_speed_rpm: Option<f64>,
}

impl Default for ProtectionSection {
    fn default() -> Self {
        let d = DriveConfig::chbeb2009();
        Self {
            max_restarts: d.max_restarts,
            restart_delay: d.restart_delay,
            overcurrent: None,
            nis_limit: d.monitor.nis_limit,
            min_dc_voltage: None,
            max_dc_voltage: None,
            overload_speed_rpm: None,
        }
    }
}

/// The scenario presets (the harness's, spelled in kebab-case like every name of the program).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
///
/// Each variant's first doc line is its description: `run --help` lists it, and the gallery prints it
/// under the scenario's figure.
pub(crate) enum Preset {
    /// The paper's experiment: motion check and pulse test at standstill (rotor at 40°), start to 1000 rpm, rated load step (3.3 N m) at 0.3 s
    #[default]
    Paper,
    /// The paper's Fig. 5: no pulse test, the EKF seeded at the true angle, start to 1000 rpm
    Fig5,
    /// The paper's Fig. 6: the EKF seeded 90° off (rotor at 90°): divergence fault, then a restart through the motion check to 1000 rpm
    Fig6,
    /// Start from standstill at 57° through the pulse test, against a load proportional to speed (3.3 N m at 1000 rpm)
    Standstill,
    /// The EKF seeded 180° off (the wrong magnet polarity), start to 1000 rpm: the counter-case of the polarity test
    WrongPolarity,
    /// Speed steps: 1000 rpm, 4000 rpm at 0.3 s, rated torque at 4000 rpm from 0.6 s
    Steps,
    /// Rated load step (3.3 N m) at 0.3 s while holding 1000 rpm
    LoadStep,
    /// Reversal through zero: +1000 rpm, then a 0.2 s ramp to −1000 rpm from 0.3 s, against a load proportional to speed
    Reversal,
    /// The EKF's magnet flux 10 % high: a 0.3 s ramp to 1000 rpm against a load proportional to speed
    Mismatch,
    /// 100 rpm under rated torque: start to 300 rpm, then a ramp down to 100 rpm with the rated load applied
    LowSpeed,
    /// A rotor coasting at −1000 rpm when the drive starts: caught by the motion check (no pulse test), driven to +1000 rpm
    FlyingStart,
    /// A windmilling fan: an active load holds the rotor at −1500 rpm; caught and driven to +1000 rpm against 3.9 N m
    Windmill,
    /// A 25 A current-sensor glitch at 2000 rpm trips the overcurrent protection at 0.3 s; the still-turning rotor is caught again
    TripRestart,
    /// 0 rpm held for 10 s by the saliency tracker, rated torque (an active load) on at 1 s, off at 4 s, on at 6 s; the EKF's Rs 30 % high and ψf 10 % low
    ZeroSpeed,
    /// ±30 rpm reversals under rated torque (an active load) by the saliency tracker; the EKF's Rs 30 % high and ψf 10 % low
    Creep,
    /// Field weakening: 0 → 8000 rpm (twice base speed) at rated power and back, at Ts = 100 µs and 10 kHz PWM, the EKF following the d-axis flux curve
    FieldWeakening,
    /// A DC-link sag from 316 V to 250 V at 4000 rpm under rated torque, at Ts = 100 µs and 10 kHz PWM, the EKF following the d-axis flux curve
    DcSag,
}

impl Preset {
    /// The name as files, flags and outputs spell it.
    pub(crate) fn name(self) -> String {
        self.to_possible_value().map(|v| v.get_name().to_string()).unwrap_or_default()
    }

    /// The one-line description (the variant's documentation, as `run --help` shows it).
    pub(crate) fn description(self) -> String {
        self.to_possible_value().and_then(|v| v.get_help().map(|h| h.to_string())).unwrap_or_default()
    }

    /// Sets the keys of the drive the preset is written for that the file and the flags leave out, and
    /// records them as set by the preset: above base speed the estimator and the current loop sample
    /// at the carrier's 10 kHz, and the EKF follows the d-axis flux curve.
    fn apply_drive_defaults(self, c: &mut Config, origins: &mut Origins) {
        if !matches!(self, Self::FieldWeakening | Self::DcSag) {
            return;
        }
        let mut unset = |key| {
            let free = !origins.is_set(key);
            if free {
                origins.set_by_flag(key, "scenario.preset");
            }
            free
        };
        if unset("control.sampling_period") {
            c.control.sampling_period = 100e-6;
        }
        if unset("inverter.pwm_frequency") {
            c.inverter.pwm_frequency = 10e3;
        }
        if unset("ekf.d_axis_flux") {
            c.ekf.d_axis_flux = Some(true);
        }
    }

    /// The harness's scenario of this name.
    fn scenario(self) -> Result<Scenario, SimError> {
        let mut s = Scenario::preset(&self.name().replace('-', "_"))?;
        s.name = self.name();
        Ok(s)
    }
}

/// `[scenario]`: which run, and overrides of the preset.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct ScenarioSection {
    pub(crate) preset: Preset,
    pub(crate) duration: Option<f64>,
    pub(crate) initial_angle_deg: Option<f64>,
    pub(crate) initial_speed_rpm: Option<f64>,
    /// `[time s, rpm]` entries; lists rather than pairs so that an entry of another length is reported
    /// instead of being cut to two.
    pub(crate) speed_profile: Option<Vec<Vec<f64>>>,
    /// `[time s, N m]` or `[time s, N m, N m s/rad]` entries.
    pub(crate) load_steps: Option<Vec<Vec<f64>>>,
    /// `[time s, V]` entries.
    pub(crate) dc_link: Option<Vec<Vec<f64>>>,
    pub(crate) ekf_mismatch: Option<MismatchSection>,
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
        let m = Mismatch::NONE;
        Self { rs: m.rs, psi_f: m.psi_f, ld: m.ld, lq: m.lq }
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
    pub(crate) protection: ProtectionSection,
    pub(crate) scenario: ScenarioSection,
}

/// The configuration as validated library values.
#[derive(Debug, Clone)]
pub(crate) struct Validated {
    /// The whole drive.
    pub(crate) drive: DriveConfig,
    /// The scenario of `run`, with the file's overrides applied.
    pub(crate) scenario: Scenario,
    /// Every key with the value in force, `[derived]` included: what `config` prints and
    /// `summary.json` records. Read back as a file, it validates to the same values.
    pub(crate) effective: Config,
    /// The work of `run` with this configuration.
    pub(crate) work: Work,
    /// Where each key was set, for errors found after validation.
    pub(crate) origins: Origins,
}

/// The value at the dotted `key` (with `[i]` for a list entry) of a serialised configuration.
pub(crate) fn lookup<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let mut parts = key.split('.');
    let mut v = table.get(parts.next()?)?;
    for p in parts {
        v = match p.split_once('[') {
            Some((name, index)) => {
                let i: usize = index.trim_end_matches(']').parse().ok()?;
                v.as_table()?.get(name)?.as_array()?.get(i)?
            }
            None => v.as_table()?.get(p)?,
        };
    }
    Some(v)
}

/// `value` as an error message shows it: floats in Rust's short form (`1e300`, not 301 digits), the
/// special ones as TOML spells them.
fn show(value: &toml::Value) -> String {
    match value {
        toml::Value::Float(f) if f.is_finite() => format!("{f:?}"),
        other => other.to_string(),
    }
}

/// `value` as a number, if it is one.
fn number(value: &toml::Value) -> Option<f64> {
    match value {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

impl Config {
    /// Parses a TOML document: unknown keys, duplicate keys and wrong types are errors naming the key
    /// and its line.
    pub(crate) fn from_toml(text: &str) -> Result<(Self, Origins), ConfigError> {
        crate::source::parse(text, keys::is_file_key)
    }

    fn table(&self) -> Result<toml::Table, ConfigError> {
        toml::Table::try_from(self).map_err(|e| ConfigError::new("", format!("cannot be represented: {e}")))
    }

    /// How the value of `key` reads in this configuration (`built-in` when the file leaves it to the
    /// drive's default).
    pub(crate) fn shown(&self, key: &str) -> String {
        match self.table().ok().as_ref().and_then(|t| lookup(t, key)) {
            Some(v) => show(v),
            None => "(built-in)".into(),
        }
    }

    /// A library's rejection of `field`, told with the user's key and value.
    pub(crate) fn rejected(&self, e: sensorless_sim::ConfigError) -> ConfigError {
        let internal = if e.value.is_nan() {
            format!("`{}`", e.field)
        } else {
            format!("`{}` = {:?}", e.field, e.value)
        };
        match keys::user_key(&e.field) {
            Some((key, also)) if key == e.field => {
                ConfigError::of(&key, self.shown(&key), format!("expected {}", e.expected)).also(also)
            }
            Some((key, also)) => {
                ConfigError::of(&key, self.shown(&key), format!("gives {internal}, expected {}", e.expected))
                    .also(also)
            }
            None => ConfigError::new(
                "",
                format!(
                    "the drive rejects {internal}, expected {} (no configuration key is known for it)",
                    e.expected
                ),
            ),
        }
    }

    fn rejected_sim(&self, e: SimError) -> ConfigError {
        match e {
            SimError::Config(c) => self.rejected(c),
            SimError::Drive(sensorless_drive::DriveError::Config(f)) => self.rejected(f.into()),
            SimError::Drive(sensorless_drive::DriveError::Filter(f)) => self.rejected(
                sensorless_sim::ConfigError::new("ekf", f64::NAN, format!("noise the filter accepts ({f})")),
            ),
            SimError::Drive(other) => ConfigError::new("", format!("the drive refuses the set-up: {other}")),
        }
    }

    /// Validates every value and builds the library types (see the module documentation).
    pub(crate) fn validate(&self) -> Result<Validated, ConfigError> {
        self.check_ranges()?;
        let drive = self.drive()?;
        let scenario = self.scenario()?;
        // The set-up of `run` for no simulated time: every check the harness, the drive core and the
        // plant make before the first period, and nothing `run` would reject is left unchecked here.
        scenario.validate().map_err(|e| self.rejected(e))?;
        let set_up = Scenario { duration: 1e-12, ..scenario.clone() };
        sensorless_sim::run(&drive, &set_up).map_err(|e| Self::without_saliency(self.rejected_sim(e)))?;
        let work = work::run(&drive, &scenario)?;
        let effective = self.effective(&drive, &scenario);
        self.check_derived(&effective.derived)?;
        Ok(Validated { drive, scenario, effective, work, origins: Origins::default() })
    }

    /// The saliency check's refusal, told for what it means on a real motor: a surface-magnet rotor
    /// gives the pulse test nothing to read. Such a motor is started by alignment instead
    /// ([`has_saliency`]), so this is left for set-ups that still reach the check. Other errors pass
    /// unchanged.
    fn without_saliency(mut e: ConfigError) -> ConfigError {
        if e.key == "motor.lq" && e.message.contains("pulse test") {
            e.message.push_str(
                ". With ld and lq this close (a surface-magnet rotor) there is no saliency for the pulse \
                 test to read the rotor angle from, and the drive cannot start this motor from standstill \
                 by the pulse test",
            );
        }
        e
    }

    /// Each key's own range ([`KEYS`]) and the shape of the lists.
    fn check_ranges(&self) -> Result<(), ConfigError> {
        let table = self.table()?;
        for k in KEYS {
            let Some(v) = lookup(&table, k.name) else { continue };
            if let (Rule::Real { .. } | Rule::Int { .. }, Some(x)) = (k.rule, number(v))
                && !k.rule.accepts(x)
            {
                return Err(ConfigError::of(
                    k.name,
                    show(v),
                    format!("must be {} ({})", k.rule.expected(), k.doc),
                ));
            }
        }
        let lists = [
            ("scenario.speed_profile", &self.scenario.speed_profile, 1, [2, 2], "[time s, rpm]"),
            ("scenario.dc_link", &self.scenario.dc_link, 0, [2, 2], "[time s, V]"),
            (
                "scenario.load_steps",
                &self.scenario.load_steps,
                0,
                [2, 3],
                "[time s, N m] or [time s, N m, N m s/rad]",
            ),
        ];
        for (key, list, min_len, widths, shape) in lists {
            let Some(list) = list else { continue };
            if list.len() < min_len || list.len() > MAX_PROFILE_ENTRIES {
                return Err(ConfigError::new(
                    key,
                    format!("has {} entries: must have {min_len} to {MAX_PROFILE_ENTRIES}", list.len()),
                ));
            }
            if let Some((i, e)) =
                list.iter().enumerate().find(|(_, e)| !(widths[0]..=widths[1]).contains(&e.len()))
            {
                return Err(ConfigError::of(
                    format!("{key}[{i}]"),
                    format!("{e:?}"),
                    format!("has {} values, must be {shape}", e.len()),
                ));
            }
        }
        Ok(())
    }

    /// The drive: the library types built from the sections (ranges already checked).
    fn drive(&self) -> Result<DriveConfig, ConfigError> {
        let m = &self.motor;
        let motor = MotorParams::new(MotorSpec {
            pole_pairs: m.pole_pairs,
            rs: m.stator_resistance,
            ld: m.ld,
            lq: m.lq,
            // ψf follows from Kt (SPEC: amplitude-invariant frame).
            psi_f: m.torque_constant / (1.5 * f64::from(m.pole_pairs)),
            inertia: m.inertia,
            friction: m.friction,
            leakage: m.leakage,
        })
        .map_err(|e| self.rejected(e.within("motor").into()))?;
        let inv = &self.inverter;
        let inverter = InverterParams::new(inv.dc_voltage, inv.pwm_frequency, inv.dead_time)
            .map_err(|e| self.rejected(e.within("inverter").into()))?;
        let c = &self.controller;
        let tuning = Tuning { current_bandwidth: c.current_bandwidth, speed_spacing: c.speed_spacing };
        let mut foc = FocConfig::tuned(
            Machine::from_params(&motor),
            inverter.dc_voltage(),
            self.control.sampling_period,
            m.max_phase_current,
            tuning,
        )
        .map_err(|e| self.rejected(e.within("foc").into()))?
        .with_strategy(match c.strategy {
            StrategyName::Mtpa => CurrentStrategy::Mtpa,
            StrategyName::Id0 => CurrentStrategy::ZeroD,
        });
        foc.angle_advance = c.angle_advance;
        foc.modulation_limit = c.modulation_limit;
        let np = f64::from(m.pole_pairs);
        foc.low_speed_current = (c.low_speed_current > 0.0).then(|| {
            let built_in = LowSpeedCurrent::chbeb2009();
            LowSpeedCurrent {
                current: c.low_speed_current,
                speed: speed_key(c.low_speed_rpm, built_in.speed, np),
                ..built_in
            }
        });
        foc.field_weakening = c.field_weakening.then(FieldWeakening::recommended);
        let built_in = InjectionSettings::for_link(inverter.dc_voltage());
        let injection_voltage = c.injection_voltage.unwrap_or(built_in.voltage);
        let injection = (injection_voltage > 0.0).then(|| {
            let off_above = speed_key(c.injection_handover_rpm, built_in.off_above, np);
            InjectionSettings { voltage: injection_voltage, off_above, on_below: 0.5 * off_above, ..built_in }
        });
        let p = &self.pulse_test;
        let (short_pulse, long_pulse, decay_timeout) = pulse_durations(m, inv, p);
        let detector = DetectorConfig {
            short_pulse,
            long_pulse,
            short_repeats: p.short_repeats,
            long_repeats: p.long_repeats,
            decay_timeout,
            min_current: p.min_current,
            min_saliency: p.min_saliency,
            ambiguity_margin: p.ambiguity_margin,
            polarity_rule: match p.polarity_rule {
                PolarityRuleName::OppositePairs => PolarityRule::OppositePairs,
                PolarityRuleName::Paper => PolarityRule::PaperTable2,
            },
            angle_method: match p.angle_method {
                AngleMethodName::ClosedForm => AngleMethod::ClosedForm,
                AngleMethodName::Table => AngleMethod::Table,
            },
            max_current: m.max_phase_current,
            ..DetectorConfig::default()
        };
        let s = &self.sensor;
        let sensor = CurrentSensorSpec {
            gain: s.gain,
            offset: s.offset,
            noise_rms: s.noise_rms,
            adc_bits: s.adc_bits,
            full_scale: s.full_scale,
        };
        let pr = &self.protection;
        let mut drive = DriveConfig::chbeb2009();
        drive.motor = motor;
        drive.inverter = inverter;
        drive.foc = foc;
        drive.ekf = self.ekf_tuning(&sensor);
        drive.detector = detector;
        drive.sensor = sensor;
        drive.seed = s.seed;
        drive.plant.magnetics = match self.plant.magnetics {
            Magnetics::Linear => sensorless_sim::Magnetics::Linear,
            Magnetics::Saturating => sensorless_sim::Magnetics::Saturating,
        };
        drive.plant.pwm = match self.plant.pwm {
            PwmName::Switching => PwmMode::Switching,
            PwmName::Averaged => PwmMode::Averaged,
        };
        drive.plant.max_substep = self.plant.max_substep;
        drive.commission_resistance = c.commission_resistance.then(CommissionSettings::chbeb2009);
        drive.pulse_inductances = p.inductances.then(InductanceUpdate::chbeb2009);
        drive.dead_time_compensation = (c.dead_time_band > 0.0).then_some(c.dead_time_band);
        drive.injection = injection;
        drive.adaptive = self.ekf.adaptive.unwrap_or(self.ekf.load_torque != Some(true)).then(|| {
            AdaptiveSettings::fitted(
                &drive.motor,
                self.motor.max_speed_rpm,
                self.motor.max_phase_current,
                self.motor.rated_torque,
            )
            .resampled(TABLE_III.sampling_period, self.control.sampling_period)
        });
        if !self.ekf.parameters_ahead.unwrap_or(true) {
            drive.adaptive = drive.adaptive.map(AdaptiveSettings::at_estimate);
        }
        if let Some(held_settling) = self.ekf.held_settling {
            drive.adaptive = drive.adaptive.map(|a| AdaptiveSettings { held_settling, ..a });
        }
        if let Some(thermal_ratio) = self.ekf.thermal_ratio {
            drive.adaptive = drive.adaptive.map(|a| AdaptiveSettings { thermal_ratio, ..a });
        }
        if let Some(torque) = self.ekf.load_jump {
            let fitted = LoadJump::fitted(&drive.motor, self.motor.max_phase_current);
            drive.adaptive = drive.adaptive.map(|a| AdaptiveSettings {
                load_jump: (torque > 0.0).then(|| LoadJump { torque, ..a.load_jump.unwrap_or(fitted) }),
                ..a
            });
        }
        drive.load_torque = self.ekf.load_torque.unwrap_or(false).then(|| {
            LoadSettings::for_rated_torque(self.motor.rated_torque)
                .resampled(TABLE_III.sampling_period, self.control.sampling_period)
        });
        if self.ekf.d_axis_flux.unwrap_or(false) {
            drive = drive.with_d_axis_flux().map_err(|e| self.rejected(e))?;
        }
        let built_in = MonitorConfig::<f64>::chbeb2009();
        let link =
            |stated: Option<f64>, built: f64| stated.unwrap_or(built / TABLE_III.dc_voltage * inv.dc_voltage);
        drive.monitor = MonitorConfig {
            nis_limit: pr.nis_limit,
            overcurrent: pr
                .overcurrent
                .unwrap_or(built_in.overcurrent / TABLE_III.max_phase_current * m.max_phase_current),
            min_dc_voltage: link(pr.min_dc_voltage, built_in.min_dc_voltage),
            max_dc_voltage: link(pr.max_dc_voltage, built_in.max_dc_voltage),
            overload_speed: pr
                .overload_speed_rpm
                .map_or(built_in.overload_speed, |r| r * std::f64::consts::PI / 30.0 * np),
            ..drive.monitor
        };
        drive.max_restarts = pr.max_restarts;
        drive.restart_delay = pr.restart_delay;
        // A rotor without saliency (surface magnets): the pulse test cannot read its angle, so the drive
        // turns it onto a known one instead, and the injection (nothing to track either) is left out.
        if !has_saliency(&drive.motor, &drive.detector) {
            drive.alignment = Some(AlignmentSettings::for_current_limit(m.max_phase_current));
            drive.injection = None;
        }
        Ok(drive)
    }

    /// The filter tuning: the built-in one for the sensor and the sampling period, with the file's
    /// overrides.
    fn ekf_tuning(&self, sensor: &CurrentSensorSpec<f64>) -> EkfTuning<f64> {
        let e = &self.ekf;
        // The built-in noises are per 500 µs sample; the file's own values are per sample as it samples.
        let mut t = EkfTuning::chbeb2009(sensor.noise_rms, sensor.lsb())
            .resampled(TABLE_III.sampling_period, self.control.sampling_period);
        // `rk4_substeps` alone chooses RK4 (0: forward Euler), as before there was a choice.
        t.discretisation = match (e.discretisation, e.rk4_substeps) {
            (None, None) => t.discretisation,
            (Some(DiscretisationName::Exact), _) => Discretisation::Exact,
            (Some(DiscretisationName::Euler), _) | (None, Some(0)) => Discretisation::ForwardEuler,
            (Some(DiscretisationName::Rk4), n) => Discretisation::Rk4 { substeps: n.unwrap_or(2) },
            (None, Some(n)) => Discretisation::Rk4 { substeps: n },
        };
        for (value, slot) in [
            (e.q_current, &mut t.q_current),
            (e.q_speed, &mut t.q_speed),
            (e.q_angle, &mut t.q_angle),
            (e.r_current, &mut t.r_current),
            (e.p0_current, &mut t.p0_current),
            (e.p0_speed, &mut t.p0_speed),
            (e.min_seed_sigma_deg.map(f64::to_radians), &mut t.min_seed_sigma),
        ] {
            if let Some(v) = value {
                *slot = v;
            }
        }
        t
    }

    /// The scenario: the preset with the file's overrides.
    fn scenario(&self) -> Result<Scenario, ConfigError> {
        let sc = &self.scenario;
        let m = &self.motor;
        let mut s = sc
            .preset
            .scenario()
            .map_err(|e| self.rejected_sim(e))?
            .for_motor(m.rated_torque, m.max_speed_rpm, m.max_phase_current)
            .for_link(self.inverter.dc_voltage);
        if let Some(d) = sc.duration {
            s.duration = d;
        }
        if let Some(a) = sc.initial_angle_deg {
            s.initial_angle = a.to_radians();
        }
        if let Some(n) = sc.initial_speed_rpm {
            s.initial_speed_rpm = n;
        }
        if let Some(p) = &sc.speed_profile {
            s.speed_profile = p.iter().map(|e| (e[0], e[1])).collect();
        }
        if let Some(l) = &sc.load_steps {
            let load = |e: &Vec<f64>| Load { constant: e[1], viscous: e.get(2).copied().unwrap_or(0.0) };
            s.load_profile = l.iter().map(|e| (e[0], load(e))).collect();
        }
        if let Some(p) = &sc.dc_link {
            s.dc_link_profile = p.iter().map(|e| (e[0], e[1])).collect();
        }
        if let Some(m) = sc.ekf_mismatch {
            s.mismatch = Mismatch { rs: m.rs, psi_f: m.psi_f, ld: m.ld, lq: m.lq };
        }
        Ok(s)
    }

    /// Every key with its value in force.
    fn effective(&self, drive: &DriveConfig, scenario: &Scenario) -> Config {
        let foc = &drive.foc;
        let t = &drive.ekf;
        let m = scenario.mismatch;
        let e = &self.ekf;
        Config {
            derived: DerivedSection {
                magnet_flux: Some(drive.motor.psi_f()),
                current_d_kp: Some(foc.current_d.kp),
                current_d_ki: Some(foc.current_d.ki),
                current_q_kp: Some(foc.current_q.kp),
                current_q_ki: Some(foc.current_q.ki),
                speed_kp: Some(foc.speed.kp),
                speed_ki: Some(foc.speed.ki),
            },
            pulse_test: PulseSection {
                short_pulse: Some(drive.detector.short_pulse),
                long_pulse: Some(drive.detector.long_pulse),
                decay_timeout: Some(drive.detector.decay_timeout),
                ..self.pulse_test.clone()
            },
            protection: ProtectionSection {
                overcurrent: Some(drive.monitor.overcurrent),
                min_dc_voltage: Some(drive.monitor.min_dc_voltage),
                max_dc_voltage: Some(drive.monitor.max_dc_voltage),
                // The file's rpm as written, so that reading the output back gives the same rad/s.
                overload_speed_rpm: self.protection.overload_speed_rpm.or(Some(
                    drive.monitor.overload_speed / (std::f64::consts::PI / 30.0 * drive.motor.np()),
                )),
                ..self.protection.clone()
            },
            ekf: EkfSection {
                discretisation: Some(match t.discretisation {
                    Discretisation::Exact => DiscretisationName::Exact,
                    Discretisation::Rk4 { .. } => DiscretisationName::Rk4,
                    Discretisation::ForwardEuler => DiscretisationName::Euler,
                }),
                // Printed whatever the discretisation: the number RK4 would use.
                rk4_substeps: Some(match t.discretisation {
                    Discretisation::Rk4 { substeps } => substeps,
                    _ => e.rk4_substeps.unwrap_or(2),
                }),
                q_current: Some(t.q_current),
                q_speed: Some(t.q_speed),
                q_angle: Some(t.q_angle),
                r_current: Some(t.r_current),
                p0_current: Some(t.p0_current),
                p0_speed: Some(t.p0_speed),
                // The file's degrees as written, so that reading the output back gives the same radians.
                min_seed_sigma_deg: Some(e.min_seed_sigma_deg.unwrap_or(t.min_seed_sigma.to_degrees())),
                adaptive: Some(drive.adaptive.is_some()),
                load_torque: Some(drive.load_torque.is_some()),
                d_axis_flux: Some(drive.ekf.d_axis_flux.is_some()),
                parameters_ahead: Some(
                    drive
                        .adaptive
                        .is_some_and(|a| a.linearisation == ParameterLinearisation::TwoSamplesAhead),
                ),
                held_settling: Some(drive.adaptive.map_or(0.0, |a| a.held_settling)),
                thermal_ratio: Some(drive.adaptive.map_or(0.0, |a| a.thermal_ratio)),
                load_jump: Some(drive.adaptive.and_then(|a| a.load_jump).map_or(0.0, |j| j.torque)),
            },
            scenario: ScenarioSection {
                preset: self.scenario.preset,
                duration: Some(scenario.duration),
                initial_angle_deg: Some(
                    self.scenario.initial_angle_deg.unwrap_or(scenario.initial_angle.to_degrees()),
                ),
                initial_speed_rpm: Some(scenario.initial_speed_rpm),
                speed_profile: Some(scenario.speed_profile.iter().map(|&(t, n)| vec![t, n]).collect()),
                load_steps: Some(
                    scenario
                        .load_profile
                        .iter()
                        .map(|(t, l)| {
                            if l.viscous == 0.0 {
                                vec![*t, l.constant]
                            } else {
                                vec![*t, l.constant, l.viscous]
                            }
                        })
                        .collect(),
                ),
                dc_link: Some(scenario.dc_link_profile.iter().map(|&(t, v)| vec![t, v]).collect()),
                ekf_mismatch: Some(MismatchSection { rs: m.rs, psi_f: m.psi_f, ld: m.ld, lq: m.lq }),
            },
            controller: ControllerSection {
                // The file's rpm as written, so that reading the output back gives the same rad/s.
                low_speed_rpm: self.controller.low_speed_rpm.or(foc
                    .low_speed_current
                    .map(|l| l.speed / (std::f64::consts::PI / 30.0 * drive.motor.np()))),
                injection_voltage: self
                    .controller
                    .injection_voltage
                    .or(Some(drive.injection.map_or(0.0, |i| i.voltage))),
                injection_handover_rpm: self.controller.injection_handover_rpm.or(drive
                    .injection
                    .map(|i| i.off_above / (std::f64::consts::PI / 30.0 * drive.motor.np()))),
                ..self.controller.clone()
            },
            ..self.clone()
        }
    }

    /// Each stated `[derived]` value against the one the other keys give.
    fn check_derived(&self, computed: &DerivedSection) -> Result<(), ConfigError> {
        let (s, c) = (&self.derived, computed);
        for (name, stated, value, from) in [
            ("derived.magnet_flux", s.magnet_flux, c.magnet_flux, keys::FLUX),
            ("derived.current_d_kp", s.current_d_kp, c.current_d_kp, keys::CURRENT_GAINS),
            ("derived.current_d_ki", s.current_d_ki, c.current_d_ki, keys::CURRENT_GAINS),
            ("derived.current_q_kp", s.current_q_kp, c.current_q_kp, keys::CURRENT_GAINS),
            ("derived.current_q_ki", s.current_q_ki, c.current_q_ki, keys::CURRENT_GAINS),
            ("derived.speed_kp", s.speed_kp, c.speed_kp, keys::SPEED_GAINS),
            ("derived.speed_ki", s.speed_ki, c.speed_ki, keys::SPEED_GAINS),
        ] {
            if let (Some(stated), Some(value)) = (stated, value)
                && !((stated - value).abs() <= 1e-3 * value.abs())
            {
                let rule = keys::key(name).map(|k| k.rule.expected()).unwrap_or_default();
                return Err(ConfigError::of(
                    name,
                    format!("{stated:?}"),
                    format!("must be {rule}; it is {value:.6e}"),
                )
                .also(from));
            }
        }
        Ok(())
    }
}

/// Reads, overrides and validates: `text` (none: the built-in configuration), then `set` applies the
/// command line's overrides and records them in the origins. Every error is located.
pub(crate) fn load(
    text: Option<&str>,
    set: impl FnOnce(&mut Config, &mut Origins),
) -> Result<Validated, ConfigError> {
    let (mut config, mut origins) = match text {
        Some(t) => Config::from_toml(t)?,
        None => (Config::default(), Origins::default()),
    };
    set(&mut config, &mut origins);
    config.scenario.preset.apply_drive_defaults(&mut config, &mut origins);
    let v = config.validate().map_err(|e| origins.locate(e, |k| config.shown(k)))?;
    Ok(Validated { origins, ..v })
}

/// Whether the pulse test can read the angle of `motor`: its saliency `|lq − ld| / (lq + ld)` reaches
/// the margin the drive core asks for (1.5 × the detector's `min_saliency`). Without it the drive starts
/// by alignment ([`sensorless_drive::align`]).
pub(crate) fn has_saliency(motor: &MotorParams<f64>, detector: &DetectorConfig<f64>) -> bool {
    let (ld, lq) = (motor.ld(), motor.lq());
    (lq - ld).abs() / (lq + ld) >= 1.5 * detector.min_saliency
}

#[cfg(test)]
mod tests {
    use super::*;

    fn validate(text: &str) -> Result<Validated, ConfigError> {
        load(Some(text), |_, _| {})
    }

    #[test]
    fn the_shipped_motor_file_is_the_default() {
        let text = include_str!("../../../data/motor-chbeb2009.toml");
        let (c, _) = Config::from_toml(text).unwrap();
        let v = c.validate().unwrap();
        assert_eq!(v.drive.motor, MotorParams::chbeb2009());
        assert_eq!(c.motor, MotorSection::default());
        let d = Config::default().validate().unwrap();
        assert_eq!(d.drive, DriveConfig::chbeb2009());
    }

    #[test]
    fn bad_values_name_the_key_the_line_and_the_range() {
        let cases = [
            ("[motor]\nstator_resistance = -1.0", "motor.stator_resistance", 2, "[0.0001, 1000.0]"),
            ("[motor]\nld = 0.0", "motor.ld", 2, "[1e-6, 1.0]"),
            (
                "[inverter]\ndead_time = 1e-4\npwm_frequency = 1e4",
                "inverter.dead_time",
                2,
                "half a PWM period",
            ),
            ("[control]\nsampling_period = 5.0", "control.sampling_period", 2, "[1e-6, 0.1]"),
            ("[pulse_test]\npolarity_rule = \"coin\"", "pulse_test.polarity_rule", 2, "opposite-pairs"),
            ("[pulse_test]\nshort_repeats = 0", "pulse_test.short_repeats", 2, "[1, 50]"),
            ("[sensor]\nnoise_rms = -0.1", "sensor.noise_rms", 2, "[0.0, 10.0]"),
            ("[derived]\nmagnet_flux = 0.1", "derived.magnet_flux", 2, "6.146667e-2"),
            ("[plant]\nmagnetics = \"wet\"", "plant.magnetics", 2, "saturating"),
            ("[controller]\nstrategy = \"fw\"", "controller.strategy", 2, "mtpa"),
            ("[ekf]\nq_speed = 0.0", "ekf.q_speed", 2, "(0.0, 1000000.0]"),
            ("[controller]\ndead_time_band = -1.0", "controller.dead_time_band", 2, "[0.0, 15.0]"),
            ("[ekf]\nrk4_substeps = 40", "ekf.rk4_substeps", 2, "[0, 16]"),
            ("[controller]\ncurrent_bandwidth = -5.0", "controller.current_bandwidth", 2, "[1.0, 100000.0]"),
            ("[scenario]\npreset = \"fig7\"", "scenario.preset", 2, "wrong-polarity"),
            ("[scenario]\nduration = 1e9", "scenario.duration", 2, "[0.001, 300.0]"),
            ("[scenario]\nekf_mismatch = { rs = -1.0 }", "scenario.ekf_mismatch.rs", 2, "(0.0, 10.0]"),
            ("[motor]\nld = \"big\"", "motor.ld", 2, "wrong type: string \"big\", expected a number"),
            ("[motor]\nresistance = 1.0", "motor.resistance", 2, "unknown field"),
            ("\n[motor]\nld = 0.01\nld = 0.02", "motor.ld", 4, "duplicate key"),
            ("[scenario]\nspeed_profile = [[0.0, 500.0, 99.0]]", "scenario.speed_profile[0]", 2, "3 values"),
            ("[scenario]\ndc_link = [[0.0, 300.0], [0.1, -5.0]]", "scenario.dc_link[1]", 2, "> 0 V"),
            ("[scenario]\ndc_link = [[0.2, 300.0], [0.1, 250.0]]", "scenario.dc_link[1]", 2, "previous time"),
            ("[ekf]\nd_axis_flux = 1", "ekf.d_axis_flux", 2, "wrong type"),
            (
                "[scenario]\nspeed_profile = [\n [0.0, 9.0],\n [0.1, \"x\"],\n]",
                "scenario.speed_profile[1]",
                4,
                "wrong type",
            ),
            (
                "[scenario]\nload_steps = [[0.1, 1.0], [0.0, 1.0]]",
                "scenario.load_steps[1]",
                2,
                "previous time",
            ),
            (
                "[motor]\nld = 0.1\nlq = 0.2\n[pulse_test]\nshort_pulse = 6e-4\nlong_pulse = 4e-3",
                "motor.ld",
                2,
                "`motor.a`",
            ),
            ("[motor]\nleakage = 0.006", "motor.leakage", 2, "smaller than min(ld, lq)"),
            (
                "[motor]\nmax_phase_current = 1.5\n[pulse_test]\nshort_pulse = 1.2e-5\n[controller]\ncommission_resistance = true",
                "controller.commission_resistance",
                6,
                "max_current",
            ),
        ];
        for (text, key, line, hint) in cases {
            let e = validate(text).unwrap_err();
            assert_eq!(e.key, key, "{text}: {e}");
            assert!(e.to_string().contains(&format!("(line {line})")), "{text}: {e}");
            assert!(e.to_string().contains(hint), "{text}: {e}");
        }
        let e = validate("[motor]\ntorque_constant = 0.5\n[derived]\nmagnet_flux = 0.0666").unwrap();
        assert_eq!(e.effective.derived.magnet_flux, Some(0.5 / 7.5));
    }

    #[test]
    fn the_effective_configuration_reads_back_to_itself() {
        for preset in Preset::value_variants() {
            let text =
                format!("[scenario]\npreset = \"{}\"\n[ekf]\nmin_seed_sigma_deg = 3.3\n", preset.name());
            let v = validate(&text).unwrap();
            let out = toml::to_string(&v.effective).unwrap();
            let again = validate(&out).unwrap();
            assert_eq!(again.effective, v.effective, "{out}");
            assert_eq!(again.drive, v.drive);
            assert_eq!(again.scenario, v.scenario);
        }
    }

    #[test]
    fn the_pulse_test_and_the_trip_follow_a_configured_motor() {
        // The built-in motor keeps the paper's pulses and the 18 A trip exactly; the drive averages more
        // short-pulse sets than the paper, for the inductances.
        let d = Config::default().validate().unwrap().drive;
        assert_eq!(d.detector, DetectorConfig { short_repeats: SHORT_SETS, ..DetectorConfig::default() });
        assert_eq!(d.monitor.overcurrent, 18.0);
        // Another motor gets the fitted test and a trip at 1.2 times its limit ...
        let v = validate("[motor]\nld = 0.02\nlq = 0.04\nmax_phase_current = 10.0").unwrap();
        let m = &v.effective.motor;
        let fitted = DetectorConfig::fitted(&PulseFit {
            ld: 0.02,
            lq: 0.04,
            rs: m.stator_resistance,
            dc_voltage: v.effective.inverter.dc_voltage,
            max_current: 10.0,
            rated_current: m.rated_torque / m.torque_constant,
        });
        assert_eq!(v.drive.detector.short_pulse, fitted.short_pulse);
        assert_eq!(v.drive.detector.long_pulse, fitted.long_pulse);
        assert_eq!(v.drive.detector.decay_timeout, fitted.decay_timeout);
        assert_eq!(v.effective.pulse_test.long_pulse, Some(fitted.long_pulse));
        assert!((v.drive.monitor.overcurrent - 12.0).abs() < 1e-12);
        // ... and what the file states wins.
        let v = validate(
            "[motor]\nld = 0.02\nlq = 0.04\n[pulse_test]\nlong_pulse = 2e-3\n[protection]\novercurrent = 17.0",
        )
        .unwrap();
        assert_eq!(v.drive.detector.long_pulse, 2e-3);
        assert_eq!(v.drive.monitor.overcurrent, 17.0);
        // A fitted value beyond a key's range is held to it, so that `config`'s output reads back.
        let v =
            validate("[motor]\nld = 0.1\nlq = 0.2\nstator_resistance = 0.5\n[plant]\nmagnetics = \"linear\"")
                .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(v.drive.detector.decay_timeout, 0.02);
    }

    #[test]
    fn the_presets_above_base_speed_set_the_sampling_they_need_unless_told_otherwise() {
        let v = validate("[scenario]\npreset = \"dc-sag\"").unwrap();
        assert_eq!(v.drive.sample_time(), 100e-6);
        assert_eq!(v.drive.inverter.pwm_frequency(), 10e3);
        assert!(v.drive.ekf.d_axis_flux.is_some());
        assert_eq!(v.origins.origin("control.sampling_period"), "from scenario.preset");
        // The built-in process noises are per 500 µs sample: a fifth of them per 100 µs.
        let built_in = Config::default().validate().unwrap().drive.ekf;
        assert!((v.drive.ekf.q_speed - 0.2 * built_in.q_speed).abs() < 1e-12 * built_in.q_speed);
        // The sag keeps its depth as a share of another link.
        assert_eq!(v.scenario.dc_link_profile[2].1, 250.0);
        let v = validate("[scenario]\npreset = \"dc-sag\"\n[inverter]\ndc_voltage = 540.0").unwrap();
        assert!((v.scenario.dc_link_profile[2].1 - 250.0 * 540.0 / 316.0).abs() < 1e-9);
        // What the file states wins, and other presets are left alone.
        let v = validate(
            "[scenario]\npreset = \"field-weakening\"\n[control]\nsampling_period = 2e-4\n[ekf]\nd_axis_flux = false",
        )
        .unwrap();
        assert_eq!(v.drive.sample_time(), 2e-4);
        assert_eq!(v.drive.inverter.pwm_frequency(), 10e3);
        assert!(v.drive.ekf.d_axis_flux.is_none());
        let v = validate("[scenario]\npreset = \"steps\"\ndc_link = [[0.0, 316.0], [0.5, 300.0]]").unwrap();
        assert_eq!(v.drive.sample_time(), 500e-6);
        assert!(v.drive.ekf.d_axis_flux.is_none());
        assert_eq!(v.scenario.dc_link(0.25), Some(308.0));
    }

    #[test]
    fn every_preset_of_the_harness_has_a_name() {
        let names: Vec<String> =
            Preset::value_variants().iter().map(|p| p.name().replace('-', "_")).collect();
        assert_eq!(names, Scenario::PRESETS);
    }

    /// The libraries' own names: each setting the program hands them, made invalid, comes back under a
    /// name the table of `keys` turns into a key a file can hold.
    #[test]
    fn every_field_the_libraries_report_maps_to_a_key() {
        let base = Config::default().validate().unwrap();
        type Edit = fn(&mut DriveConfig, &mut Scenario);
        let edits: &[Edit] = &[
            |d, _| d.foc.sample_time = f64::NAN,
            |d, _| d.foc.dc_voltage = f64::NAN,
            |d, _| d.foc.modulation_limit = f64::NAN,
            |d, _| d.foc.machine.rs = f64::NAN,
            |d, _| d.foc.machine.ld = f64::NAN,
            |d, _| d.foc.machine.lq = f64::NAN,
            |d, _| d.foc.machine.psi_f = f64::NAN,
            |d, _| d.foc.machine.pole_pairs = f64::NAN,
            |d, _| d.foc.machine.inertia = f64::NAN,
            |d, _| d.foc.max_current = f64::NAN,
            |d, _| d.foc.angle_advance = f64::NAN,
            |d, _| d.foc.current_d.kp = f64::NAN,
            |d, _| d.foc.current_d.ki = f64::NAN,
            |d, _| d.foc.current_q.kp = f64::NAN,
            |d, _| d.foc.current_q.ki = f64::NAN,
            |d, _| d.foc.speed.kp = f64::NAN,
            |d, _| d.foc.speed.ki = f64::NAN,
            |d, _| d.dead_time_compensation = Some(f64::NAN),
            |d, _| {
                *d = d.clone().with_dead_time(1e-6).unwrap();
                d.dead_time_compensation = Some(0.0);
            },
            |d, _| d.ekf.q_current = f64::NAN,
            |d, _| d.ekf.q_speed = f64::NAN,
            |d, _| d.ekf.q_angle = f64::NAN,
            |d, _| d.ekf.r_current = f64::NAN,
            |d, _| d.ekf.p0_current = f64::NAN,
            |d, _| d.ekf.p0_speed = f64::NAN,
            |d, _| d.ekf.min_seed_sigma = f64::NAN,
            |d, _| d.ekf.discretisation = Discretisation::Rk4 { substeps: 0 },
            |d, _| d.monitor.nis_limit = f64::NAN,
            |d, _| d.monitor.overcurrent = f64::NAN,
            |d, _| d.detector.short_pulse = f64::NAN,
            |d, _| d.detector.long_pulse = f64::NAN,
            |d, _| d.detector.short_repeats = 0,
            |d, _| d.detector.long_repeats = 0,
            |d, _| d.detector.decay_timeout = f64::NAN,
            |d, _| d.detector.max_current = f64::NAN,
            |d, _| d.detector.min_current = f64::NAN,
            |d, _| d.detector.min_saliency = f64::NAN,
            |d, _| d.detector.ambiguity_margin = f64::NAN,
            |d, _| d.sensor.gain = f64::NAN,
            |d, _| d.sensor.offset = f64::NAN,
            |d, _| d.sensor.noise_rms = f64::NAN,
            |d, _| d.sensor.full_scale = f64::NAN,
            |d, _| d.sensor.adc_bits = 99,
            |d, _| d.plant.max_substep = f64::NAN,
            |d, _| d.restart_delay = f64::NAN,
            |d, _| {
                d.commission_resistance =
                    Some(CommissionSettings { current: f64::NAN, ..CommissionSettings::chbeb2009() })
            },
            |d, _| {
                d.commission_resistance =
                    Some(CommissionSettings { settle: f64::NAN, ..CommissionSettings::chbeb2009() })
            },
            |d, _| {
                d.commission_resistance =
                    Some(CommissionSettings { average: f64::NAN, ..CommissionSettings::chbeb2009() })
            },
            |d, _| {
                let s = d.motor.spec();
                d.motor = MotorParams::new(MotorSpec { ld: 0.2, lq: 0.3, ..s }).unwrap();
            },
            |_, s| s.duration = f64::NAN,
            |_, s| s.initial_angle = f64::NAN,
            |_, s| s.speed_profile.clear(),
            |_, s| s.speed_profile = vec![(f64::NAN, 0.0)],
            |_, s| s.speed_profile = vec![(0.0, f64::NAN)],
            |_, s| s.load_profile = vec![(f64::NAN, Load::none())],
            |_, s| s.load_profile = vec![(0.0, Load::constant(f64::NAN))],
            |_, s| s.load_profile = vec![(0.0, Load { constant: 0.0, viscous: f64::NAN })],
            |_, s| s.start = sensorless_sim::Start::Seeded { offset: f64::NAN, sigma: 1.0 },
            |_, s| s.start = sensorless_sim::Start::Seeded { offset: 0.0, sigma: f64::NAN },
            |_, s| s.steady_window = Some((f64::NAN, 1.0)),
            |_, s| s.mismatch.rs = f64::NAN,
            |_, s| s.mismatch.psi_f = f64::NAN,
            |_, s| s.mismatch.ld = f64::NAN,
            |_, s| s.mismatch.lq = f64::NAN,
            |d, s| {
                let spec = d.motor.spec();
                d.motor = MotorParams::new(MotorSpec { leakage: 0.005, ..spec }).unwrap();
                s.mismatch.ld = 0.5;
            },
        ];
        let mut seen = Vec::new();
        for (i, edit) in edits.iter().enumerate() {
            let (mut d, mut s) = (base.drive.clone(), base.scenario.clone());
            edit(&mut d, &mut s);
            if !s.duration.is_nan() {
                s.duration = 1e-12;
            }
            let e = sensorless_sim::run(&d, &s).expect_err(&format!("edit {i} is rejected"));
            let field = match e {
                SimError::Config(c) => c.field,
                SimError::Drive(sensorless_drive::DriveError::Config(f)) => f.field.to_string(),
                other => panic!("edit {i}: {other}"),
            };
            let (key, _) = keys::user_key(&field).unwrap_or_else(|| panic!("edit {i}: `{field}` has no key"));
            assert!(keys::is_file_key(&key), "{field} → {key}");
            seen.push(field);
        }
        // The library-side constructors the program calls itself.
        let spec = MotorParams::<f64>::chbeb2009().spec();
        for bad in [
            MotorSpec { pole_pairs: 0, ..spec },
            MotorSpec { rs: f64::NAN, ..spec },
            MotorSpec { ld: f64::NAN, ..spec },
            MotorSpec { lq: f64::NAN, ..spec },
            MotorSpec { psi_f: f64::NAN, ..spec },
            MotorSpec { inertia: f64::NAN, ..spec },
            MotorSpec { friction: f64::NAN, ..spec },
            MotorSpec { leakage: f64::NAN, ..spec },
        ] {
            seen.push(MotorParams::new(bad).unwrap_err().within("motor").field.to_string());
        }
        for (v, f, t) in [(f64::NAN, 5e3, 0.0), (316.0, f64::NAN, 0.0), (316.0, 5e3, f64::NAN)] {
            seen.push(InverterParams::new(v, f, t).unwrap_err().within("inverter").field.to_string());
        }
        let machine = Machine::from_params(&MotorParams::<f64>::chbeb2009());
        let tuning = Tuning::<f64>::chbeb2009();
        for e in [
            FocConfig::tuned(machine, 316.0, f64::NAN, 15.0, tuning),
            FocConfig::tuned(machine, 316.0, 5e-4, 15.0, Tuning { current_bandwidth: f64::NAN, ..tuning }),
            FocConfig::tuned(machine, 316.0, 5e-4, 15.0, Tuning { speed_spacing: f64::NAN, ..tuning }),
        ] {
            seen.push(e.unwrap_err().within("foc").field.to_string());
        }
        for field in &seen {
            let (key, _) = keys::user_key(field).unwrap_or_else(|| panic!("`{field}` has no key"));
            assert!(keys::is_file_key(&key), "{field} → {key}");
        }
        assert!(seen.len() > 70, "{seen:?}");
    }
}
