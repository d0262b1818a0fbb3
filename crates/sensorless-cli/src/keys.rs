//! The configuration's vocabulary in one place: every key a file can hold with the range the program
//! accepts ([`KEYS`]), and the table that turns a setting named by the libraries (`foc.current_d.ki`,
//! `motor.psi_f`, `scenario.load_profile[2].time`, ...) into the key the user wrote ([`INTERNAL`]).
//!
//! The ranges here are checked before any library sees a value, so a library error is left only for
//! what one key cannot decide alone (the leakage against `Ld` and `Lq`, the dead time against the PWM
//! period, a gain the tuning rules overflow); those reach the user through [`INTERNAL`].

/// What a key accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Rule {
    /// A finite number in `[min, max]`, or `(min, max]` when `open` (integers are accepted).
    Real { min: f64, max: f64, open: bool },
    /// An integer in `[min, max]`.
    Int { min: i64, max: i64 },
    /// A value checked by its type (a name, a boolean, a list); the text says what it must be.
    Typed(&'static str),
    /// A value that follows from the others: a file may state it, and then it must agree.
    Derived(&'static str),
}

/// One key a file can hold.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Key {
    pub(crate) name: &'static str,
    pub(crate) rule: Rule,
    /// Unit and meaning, for `README.md`.
    pub(crate) doc: &'static str,
}

const fn real(name: &'static str, min: f64, max: f64, doc: &'static str) -> Key {
    Key { name, rule: Rule::Real { min, max, open: false }, doc }
}

/// `(min, max]`: zero is excluded where a library divides by the value or needs it positive.
const fn pos(name: &'static str, min: f64, max: f64, doc: &'static str) -> Key {
    Key { name, rule: Rule::Real { min, max, open: true }, doc }
}

const fn int(name: &'static str, min: i64, max: i64, doc: &'static str) -> Key {
    Key { name, rule: Rule::Int { min, max }, doc }
}

const fn typed(name: &'static str, what: &'static str, doc: &'static str) -> Key {
    Key { name, rule: Rule::Typed(what), doc }
}

const fn derived(name: &'static str, formula: &'static str, doc: &'static str) -> Key {
    Key { name, rule: Rule::Derived(formula), doc }
}

/// The largest modulation limit, `2/√3` (the hexagon's corners).
pub(crate) const MAX_MODULATION: f64 = 1.154_700_538_379_251_5;

/// Most breakpoints of `scenario.speed_profile` and `scenario.load_steps`.
pub(crate) const MAX_PROFILE_ENTRIES: usize = 1000;

/// Every key a configuration file can hold, section by section.
pub(crate) const KEYS: &[Key] = &[
    int("motor.pole_pairs", 1, 100, "pole pairs n_p"),
    real("motor.stator_resistance", 1e-4, 1e3, "R_s, ohm"),
    real("motor.ld", 1e-6, 1.0, "d-axis inductance, H"),
    real("motor.lq", 1e-6, 1.0, "q-axis inductance, H"),
    real(
        "motor.max_phase_current",
        0.01,
        1e3,
        "I_m, A peak: the current limit of the controller and of the pulse test",
    ),
    real("motor.rated_torque", 1e-4, 1e4, "T_r, N m (data sheet): the presets' loads scale with it"),
    pos("motor.max_speed_rpm", 0.0, 1e5, "mechanical rpm (data sheet): the presets' speeds scale with it"),
    real("motor.torque_constant", 1e-4, 100.0, "K_t, N m per A peak; the magnet flux is K_t / (1.5 n_p)"),
    real("motor.inertia", 1e-7, 100.0, "J, kg m²"),
    real("motor.friction", 0.0, 100.0, "N m s/rad on the mechanical speed"),
    real("motor.leakage", 0.0, 1.0, "H, below min(ld, lq)"),
    real("motor.thermal_time_constant_min", 0.0, 1e4, "minutes (data sheet; no model uses it)"),
    derived("derived.magnet_flux", "motor.torque_constant / (1.5 motor.pole_pairs)", "ψf, Wb"),
    derived("derived.current_d_kp", "the current-loop rule of foc_controller::tuning", "d-current PI, V/A"),
    derived(
        "derived.current_d_ki",
        "the current-loop rule of foc_controller::tuning",
        "d-current PI, V/(A s)",
    ),
    derived("derived.current_q_kp", "the current-loop rule of foc_controller::tuning", "q-current PI, V/A"),
    derived(
        "derived.current_q_ki",
        "the current-loop rule of foc_controller::tuning",
        "q-current PI, V/(A s)",
    ),
    derived(
        "derived.speed_kp",
        "the symmetric optimum of foc_controller::tuning",
        "speed PI, A per electrical rad/s",
    ),
    derived(
        "derived.speed_ki",
        "the symmetric optimum of foc_controller::tuning",
        "speed PI, A per electrical rad",
    ),
    real("inverter.dc_voltage", 1.0, 1e4, "V_dc, V"),
    real("inverter.pwm_frequency", 100.0, 1e6, "carrier frequency, Hz"),
    real("inverter.dead_time", 0.0, 1e-4, "s, shorter than half a PWM period"),
    real("control.sampling_period", 1e-6, 0.1, "T_s, s"),
    real(
        "pulse_test.short_pulse",
        1e-6,
        1e-3,
        "T_C, s; default 30 µs on the built-in motor, else fitted: the largest peak at 10 % of motor.max_phase_current",
    ),
    real(
        "pulse_test.long_pulse",
        1e-6,
        5e-3,
        "T_L, s; default 300 µs on the built-in motor, else fitted: the d-axis peak at 2 × rated current within 60–75 % of motor.max_phase_current",
    ),
    int("pulse_test.short_repeats", 1, 50, "short-pulse sets averaged"),
    int("pulse_test.long_repeats", 1, 50, "long-pulse sets (polarity votes)"),
    real(
        "pulse_test.decay_timeout",
        1e-5,
        0.02,
        "longest wait for a pulse's current to decay, s; default 2 ms on the built-in motor, else fitted: 4 long pulses, at least 0.4 max(ld, lq) / stator_resistance",
    ),
    real(
        "pulse_test.min_current",
        0.0,
        100.0,
        "A: a smaller mean short-pulse peak means no winding responds",
    ),
    real("pulse_test.min_saliency", 0.0, 1.0, "smallest saliency ratio ΔI0/I0"),
    real("pulse_test.ambiguity_margin", 0.0, 1.0, "polarity margin below which the polarity is ambiguous"),
    typed("pulse_test.polarity_rule", "\"opposite-pairs\" or \"paper\"", "polarity decision"),
    typed("pulse_test.angle_method", "\"closed-form\" or \"table\"", "angle from the short pulses"),
    typed(
        "pulse_test.inductances",
        "true or false",
        "give the estimator the L_d, L_q each pulse test measures, blended with motor.ld, motor.lq",
    ),
    real("sensor.noise_rms", 0.0, 10.0, "A rms per phase"),
    int("sensor.adc_bits", 0, 24, "ADC resolution (0: no quantisation)"),
    pos("sensor.full_scale", 0.0, 1e4, "± A"),
    real("sensor.gain", -100.0, 100.0, "measured per true ampere, not 0"),
    real("sensor.offset", -1e3, 1e3, "A"),
    int("sensor.seed", 0, i64::MAX, "seed of the sensor noise"),
    typed("plant.magnetics", "\"saturating\" or \"linear\"", "flux–current map of the simulated motor"),
    typed("plant.pwm", "\"switching\" or \"averaged\"", "inverter model"),
    real("plant.max_substep", 1e-7, 1e-4, "largest integration step of the plant, s"),
    real("controller.current_bandwidth", 1.0, 1e5, "ωc of the current loops, rad/s"),
    pos("controller.speed_spacing", 1.0, 100.0, "symmetric-optimum spacing a (> 1)"),
    typed("controller.strategy", "\"mtpa\" or \"id0\"", "current references"),
    real("controller.angle_advance", 0.0, 4.0, "inverse-Park advance in samples of ω·T_s"),
    pos(
        "controller.modulation_limit",
        0.0,
        MAX_MODULATION,
        "voltage circle / linear limit (> 1 over-modulates)",
    ),
    typed("controller.commission_resistance", "true or false", "measure R_s at standstill before the start"),
    typed(
        "controller.commission",
        "true or false",
        "commission the motor from its nameplate before `run`, and before each seed of `montecarlo` with that seed's noise (as `sensorless commission`) and run the drive on the identified values; the plant stays [motor], and the scenario's ekf_mismatch, a nameplate's error, is what commissioning replaces",
    ),
    real("controller.dead_time_band", 0.0, 15.0, "A; 0 turns the dead-time compensation off"),
    real(
        "controller.low_speed_current",
        0.0,
        1000.0,
        "A, below motor.max_phase_current: a negative d current at low speed, against the dead time's voltage error; 0 turns it off",
    ),
    pos(
        "controller.low_speed_rpm",
        0.0,
        1e5,
        "rpm at which that current has faded to zero; default 300 rad/s electrical",
    ),
    typed(
        "controller.field_weakening",
        "true or false",
        "field weakening and MTPV above base speed, on the DC link of each sample",
    ),
    real(
        "controller.injection_voltage",
        0.0,
        10000.0,
        "V: the saliency tracker's square wave at low speed; 0 turns it off (the EKF at every speed); at most half the voltage circle, controller.modulation_limit × inverter.dc_voltage / (2√3); default 60 V × inverter.dc_voltage / 316 V (a third of the circle)",
    ),
    pos(
        "controller.injection_handover_rpm",
        0.0,
        1e5,
        "rpm above which the EKF takes over from the tracker (back below half of it); default 80 rad/s electrical",
    ),
    typed(
        "ekf.discretisation",
        "\"exact\", \"rk4\" or \"euler\"",
        "the model over a sample: closed form, RK4 with ekf.rk4_substeps, or forward Euler",
    ),
    int("ekf.rk4_substeps", 0, 16, "RK4 sub-steps per sample; alone, it chooses RK4 (0: forward Euler)"),
    typed(
        "ekf.adaptive",
        "true or false",
        "the 7-state EKF that also learns Rs (at low speed), ψf (at speed) and the load torque (the speed on the equation of motion, motor.inertia); default true, or false with ekf.load_torque = true; false: the 4-state EKF",
    ),
    typed(
        "ekf.load_torque",
        "true or false",
        "the 5-state EKF with the load torque as a state (the speed follows the equation of motion on motor.inertia) instead of the 4-state one; sets ekf.adaptive to false unless it is given (true: refused)",
    ),
    typed(
        "ekf.parameters_ahead",
        "true or false",
        "the adaptive EKF takes the Jacobian's columns of Rs and ψf at the state predicted two samples before, which removes the drift the sensor's noise gives the learnt parameters, with a held ψf walking with Rs in ekf.thermal_ratio where that walk can be told from an angle error and a held parameter's variance settling over 2 s (ekf.held_settling): the learnt parameters then hold for 5 min on the built-in motor and on the 2.2 kW preset; false takes them at the estimate, with neither the walk nor the settling (thermal_ratio and held_settling 0 unless given), whose learnt parameters drift for minutes (docs/results.md, \"The parameters' Jacobian taken ahead\"); default true",
    ),
    real(
        "ekf.held_settling",
        0.0,
        60.0,
        "while one learnt parameter adapts and the other is held, the held one's variance falls by e in this time (s) and its correlations by √e, down to 0.02 % of its nameplate value (a held ψf that walks with Rs: its spread about the walk's line; nothing settles while both are held); 0 keeps it; default 2, and 0 with parameters_ahead = false",
    ),
    real(
        "ekf.thermal_ratio",
        -1.0,
        0.0,
        "the relative change of ψf that heating brings with a relative change of Rs: below the split, where Rs adapts and ψf is held, ψf walks with Rs in this ratio; an NdFeB magnet's −0.1 %/K against copper's +0.39 %/K is −0.25 with the magnet as warm as the winding; on the thermal ramp (docs/results.md, \"Thermal drift\") −0.3 costs 1.9 % of Rs at 800 rpm on average and −0.2 0.3 %; 0 holds ψf; default −0.25, and 0 with parameters_ahead = false",
    ),
    real(
        "ekf.load_jump",
        0.0,
        1e4,
        "the standard deviation (N m) of a jump of the load the adaptive EKF tests each sample for below the speed where the back-EMF equals the resistance's drop at the current limit (motor.stator_resistance · motor.max_phase_current / ψf) and below 80 % of motor.max_phase_current: where a jump explains the currents by more than 1 nat, and asks for at most 3 times this, the sample is taken again with the load's and the speed's uncertainty widened along it, so that the speed, not Rs, follows a step of the load (docs/results.md, \"A load that jumps\"); 0 tests for none; default the magnet's torque at the current limit, 1.5 · pole_pairs · ψf · max_phase_current, and 0 with parameters_ahead = false",
    ),
    typed(
        "ekf.d_axis_flux",
        "true or false",
        "the EKF follows the d-axis flux curve of [plant] (saturating) instead of the constant L_d: needed in deep field weakening",
    ),
    pos("ekf.q_current", 0.0, 1e6, "process noise of each current, A² per sample"),
    pos("ekf.q_speed", 0.0, 1e6, "process noise of the speed, (rad/s)² per sample"),
    pos("ekf.q_angle", 0.0, 1e6, "process noise of the angle, rad² per sample"),
    pos("ekf.r_current", 0.0, 1e3, "measurement noise of iα, iβ, A² (default from [sensor])"),
    pos("ekf.p0_current", 0.0, 1e6, "initial variance of the currents, A²"),
    pos("ekf.p0_speed", 0.0, 1e8, "initial variance of the speed, (rad/s)²"),
    pos("ekf.min_seed_sigma_deg", 0.0, 180.0, "smallest standard deviation of a seeded angle, degrees"),
    int("protection.max_restarts", 0, 10, "restarts after a fault (0: a fault is final)"),
    real("protection.restart_delay", 0.0, 10.0, "time at standstill before a restart, s"),
    pos(
        "protection.overcurrent",
        0.0,
        1e4,
        "phase-current trip, A; default 1.2 × motor.max_phase_current (18 A built in)",
    ),
    pos("protection.nis_limit", 0.0, 1e9, "mean NIS over 40 samples that counts as divergence"),
    pos(
        "protection.overload_speed_rpm",
        0.0,
        1e9,
        "a speed change against the torque at its limit that is an overload (mechanical); default 10 rad/s electrical",
    ),
    pos("protection.min_dc_voltage", 0.0, 1e5, "V; default 60 % of inverter.dc_voltage"),
    pos(
        "protection.max_dc_voltage",
        0.0,
        1e5,
        "V, above min_dc_voltage; default 130 % of inverter.dc_voltage",
    ),
    typed("scenario.preset", "one of the presets of `sensorless run --help`", "which run"),
    real("scenario.duration", 1e-3, 300.0, "simulated time, s, the pulse test included"),
    real("scenario.initial_angle_deg", -3600.0, 3600.0, "rotor angle at the start, electrical degrees"),
    real(
        "scenario.initial_speed_rpm",
        -8000.0,
        8000.0,
        "rotor speed when the drive starts (a coasting rotor), rpm; the speed profile takes over from its first entry",
    ),
    typed(
        "scenario.speed_profile",
        "1 to 1000 entries [time s, rpm]",
        "speed reference from the start of the closed loop, linear between breakpoints",
    ),
    typed(
        "scenario.load_steps",
        "0 to 1000 entries [time s, N m] or [time s, N m, N m s/rad]",
        "load from each time on: constant torque, and optionally a torque per mechanical rad/s",
    ),
    typed(
        "scenario.dc_link",
        "0 to 1000 entries [time s, V]",
        "DC-link voltage from the start of the closed loop, linear between breakpoints (two at one time: a step); default inverter.dc_voltage",
    ),
    pos("scenario.ekf_mismatch.rs", 0.0, 10.0, "factor on the EKF's R_s"),
    pos("scenario.ekf_mismatch.psi_f", 0.0, 10.0, "factor on the EKF's ψf"),
    pos("scenario.ekf_mismatch.ld", 0.0, 10.0, "factor on the EKF's L_d"),
    pos("scenario.ekf_mismatch.lq", 0.0, 10.0, "factor on the EKF's L_q"),
];

/// The key named `name`, if a file can hold it.
pub(crate) fn key(name: &str) -> Option<&'static Key> {
    KEYS.iter().find(|k| k.name == name)
}

/// Whether a file can hold `name`: a key of [`KEYS`], an entry `key[i]` of a list key, or a section.
pub(crate) fn is_file_key(name: &str) -> bool {
    let base = name.split_once('[').map_or(name, |(b, _)| b);
    KEYS.iter().any(|k| k.name == base || k.name.strip_prefix(base).is_some_and(|r| r.starts_with('.')))
}

impl Rule {
    /// What a value must be, as the error messages say it.
    pub(crate) fn expected(&self) -> String {
        match *self {
            Rule::Real { min, max, open: false } => format!("a number in [{min:?}, {max:?}]"),
            Rule::Real { min, max, open: true } => format!("a number in ({min:?}, {max:?}]"),
            Rule::Int { min, max } => format!("an integer in [{min}, {max}]"),
            Rule::Typed(what) => what.to_string(),
            Rule::Derived(formula) => format!("equal to {formula} (within 0.1 %), or left out"),
        }
    }

    /// Whether the number `v` is accepted (integers arrive as exact `f64` only below 2⁵³, and every
    /// integer range here is either small or the full `i64` of TOML).
    pub(crate) fn accepts(&self, v: f64) -> bool {
        match *self {
            Rule::Real { min, max, open } => v.is_finite() && (v > min || (!open && v == min)) && v <= max,
            Rule::Int { min, max } => v >= min as f64 && v <= max as f64,
            Rule::Typed(_) | Rule::Derived(_) => true,
        }
    }
}

/// A setting named by a library, and the key of the file that decides it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Internal {
    /// The library's dotted name; `[]` stands for an index, which the user's key keeps.
    pub(crate) field: &'static str,
    /// The key of the file.
    pub(crate) key: &'static str,
    /// Other keys that enter the value the library rejected.
    pub(crate) also: &'static [&'static str],
}

const fn to(field: &'static str, key: &'static str) -> Internal {
    Internal { field, key, also: &[] }
}

const fn via(field: &'static str, key: &'static str, also: &'static [&'static str]) -> Internal {
    Internal { field, key, also }
}

/// The keys `derived.magnet_flux` follows from.
pub(crate) const FLUX: &[&str] = &["motor.torque_constant", "motor.pole_pairs"];
/// The keys the current-loop gains follow from.
pub(crate) const CURRENT_GAINS: &[&str] = &[
    "controller.current_bandwidth",
    "control.sampling_period",
    "motor.stator_resistance",
    "motor.ld",
    "motor.lq",
];
/// The keys the speed-loop gains follow from.
pub(crate) const SPEED_GAINS: &[&str] = &[
    "controller.speed_spacing",
    "controller.current_bandwidth",
    "control.sampling_period",
    "motor.inertia",
    "motor.torque_constant",
    "motor.pole_pairs",
];
const MACHINE: &[&str] =
    &["motor.stator_resistance", "motor.ld", "motor.lq", "motor.torque_constant", "motor.pole_pairs"];
/// The pulse test's fit is checked on the motor the drive believes in: the plant's with the EKF's
/// mismatch.
const PULSE_FIT: &[&str] = &[
    "inverter.dc_voltage",
    "motor.ld",
    "motor.lq",
    "motor.max_phase_current",
    "pulse_test.min_current",
    "scenario.ekf_mismatch.ld",
    "scenario.ekf_mismatch.lq",
];
const EKF: &[&str] = &[
    "ekf.q_current",
    "ekf.q_speed",
    "ekf.q_angle",
    "ekf.r_current",
    "ekf.p0_current",
    "ekf.p0_speed",
    "ekf.min_seed_sigma_deg",
    "sensor.noise_rms",
];

/// Every setting the libraries can name when they reject what the program built from a file: the
/// motor (`pmsm_model::params`), the saturating plant (`motor.a`, `motor.b`, `motor.n`), the inverter,
/// the sensor, the controller (`foc.*`, from `FocConfig::tuned` and `FocController::new`), the drive
/// core (`ekf.*`, `monitor.*`, `detector.*`, `commission_resistance.*`, `restart*`), the harness
/// (`plant.*`, `dead_time_compensation`) and the scenario (`scenario.*`, `seed.angle`).
pub(crate) const INTERNAL: &[Internal] = &[
    to("motor.pole_pairs", "motor.pole_pairs"),
    to("motor.rs", "motor.stator_resistance"),
    to("motor.ld", "motor.ld"),
    // Also the pulse test's saliency check on the drive's motor (the EKF's, mismatch applied).
    via(
        "motor.lq",
        "motor.lq",
        &["motor.ld", "pulse_test.min_saliency", "scenario.ekf_mismatch.ld", "scenario.ekf_mismatch.lq"],
    ),
    via("motor.psi_f", "motor.torque_constant", FLUX),
    to("motor.inertia", "motor.inertia"),
    to("motor.friction", "motor.friction"),
    via("motor.leakage", "motor.leakage", &["motor.ld", "motor.lq"]),
    // The saturating plant puts its incremental Ld at the motor's: A = ψf/Ld − N·B must stay > 0.
    via("motor.a", "motor.ld", &["motor.torque_constant", "motor.pole_pairs", "plant.magnetics"]),
    to("motor.b", "plant.magnetics"),
    to("motor.n", "plant.magnetics"),
    to("motor", "motor"),
    to("inverter.dc_voltage", "inverter.dc_voltage"),
    to("inverter.pwm_frequency", "inverter.pwm_frequency"),
    via("inverter.dead_time", "inverter.dead_time", &["inverter.pwm_frequency"]),
    to("sensor.gain", "sensor.gain"),
    to("sensor.offset", "sensor.offset"),
    to("sensor.noise_rms", "sensor.noise_rms"),
    via("sensor.full_scale", "sensor.full_scale", &["protection.overcurrent"]),
    to("sensor.adc_bits", "sensor.adc_bits"),
    to("sensor_noise", "sensor.noise_rms"),
    to("plant.max_substep", "plant.max_substep"),
    via("dead_time_compensation", "controller.dead_time_band", &["inverter.dead_time"]),
    to("foc.sample_time", "control.sampling_period"),
    to("foc.ts", "control.sampling_period"),
    to("foc.dc_voltage", "inverter.dc_voltage"),
    to("foc.modulation_limit", "controller.modulation_limit"),
    to("foc.machine.rs", "motor.stator_resistance"),
    to("foc.machine.ld", "motor.ld"),
    to("foc.machine.lq", "motor.lq"),
    via("foc.machine.psi_f", "motor.torque_constant", FLUX),
    to("foc.machine.pole_pairs", "motor.pole_pairs"),
    to("foc.machine.inertia", "motor.inertia"),
    to("foc.max_current", "motor.max_phase_current"),
    to("foc.angle_advance", "controller.angle_advance"),
    to("foc.current_bandwidth", "controller.current_bandwidth"),
    to("foc.speed_spacing", "controller.speed_spacing"),
    via("foc.current_d.kp", "controller.current_bandwidth", CURRENT_GAINS),
    via("foc.current_d.ki", "controller.current_bandwidth", CURRENT_GAINS),
    via("foc.current_q.kp", "controller.current_bandwidth", CURRENT_GAINS),
    via("foc.current_q.ki", "controller.current_bandwidth", CURRENT_GAINS),
    via("foc.speed.kp", "controller.speed_spacing", SPEED_GAINS),
    via("foc.speed.ki", "controller.speed_spacing", SPEED_GAINS),
    // A PI's own checks (gains, step, clamps), reached only when the controller's checks above pass.
    via("foc.kp", "controller.current_bandwidth", MACHINE),
    via("foc.ki", "controller.current_bandwidth", MACHINE),
    via("foc.min", "inverter.dc_voltage", &["controller.modulation_limit", "motor.max_phase_current"]),
    via("foc.max", "inverter.dc_voltage", &["controller.modulation_limit", "motor.max_phase_current"]),
    to("foc.dead_time_compensation.pwm_frequency", "inverter.pwm_frequency"),
    via("foc.dead_time_compensation.dead_time", "inverter.dead_time", &["inverter.pwm_frequency"]),
    to("foc.dead_time_compensation.current_band", "controller.dead_time_band"),
    via("foc.low_speed_current.current", "controller.low_speed_current", &["motor.max_phase_current"]),
    to("foc.low_speed_current.speed", "controller.low_speed_rpm"),
    to("foc.low_speed_current.ramp", "controller.low_speed_current"),
    to("foc.field_weakening", "controller.field_weakening"),
    to("foc.field_weakening.voltage_fraction", "controller.field_weakening"),
    via("foc.field_weakening.feedback_gain", "controller.field_weakening", &["control.sampling_period"]),
    // At most half the voltage circle of the nominal link.
    via(
        "injection.voltage",
        "controller.injection_voltage",
        &["inverter.dc_voltage", "controller.modulation_limit"],
    ),
    to("injection.off_above", "controller.injection_handover_rpm"),
    to("injection.on_below", "controller.injection_handover_rpm"),
    via("injection.bandwidth", "controller.injection_voltage", &["control.sampling_period"]),
    to("injection.quiet_bandwidth", "controller.injection_voltage"),
    to("injection.settle_error", "controller.injection_voltage"),
    to("injection.dwell", "controller.injection_voltage"),
    to("injection.axis_shift", "controller.injection_voltage"),
    to("injection", "controller.injection_voltage"),
    // The motion check runs at the sensor's noise on the short-circuit response of the motor.
    via(
        "catch.motion.noise_rms",
        "sensor.noise_rms",
        &[
            "motor.torque_constant",
            "motor.pole_pairs",
            "motor.stator_resistance",
            "motor.ld",
            "motor.lq",
            "scenario.ekf_mismatch.psi_f",
            "scenario.ekf_mismatch.rs",
            "scenario.ekf_mismatch.ld",
            "scenario.ekf_mismatch.lq",
        ],
    ),
    to("ekf.q_current", "ekf.q_current"),
    to("ekf.q_speed", "ekf.q_speed"),
    to("ekf.q_angle", "ekf.q_angle"),
    via("ekf.r_current", "ekf.r_current", &["sensor.noise_rms", "sensor.adc_bits", "sensor.full_scale"]),
    to("ekf.p0_current", "ekf.p0_current"),
    to("ekf.p0_speed", "ekf.p0_speed"),
    to("ekf.min_seed_sigma", "ekf.min_seed_sigma_deg"),
    to("ekf.discretisation.substeps", "ekf.rk4_substeps"),
    // The load-torque model's settings follow from motor.rated_torque; both estimators at once is the
    // one mistake a file can make.
    via("load_torque", "ekf.load_torque", &["ekf.adaptive", "motor.rated_torque"]),
    via("load_torque.q_load", "ekf.load_torque", &["motor.rated_torque"]),
    via("load_torque.p0_load", "ekf.load_torque", &["motor.rated_torque"]),
    // So do the adaptive estimator's load state's (the default estimator's).
    // The estimator's settings are fitted to the motor, the told one is the mismatched one.
    via("adaptive.p0_rs", "scenario.ekf_mismatch.rs", &["motor.stator_resistance", "ekf.adaptive"]),
    via("adaptive.p0_psi_f", "scenario.ekf_mismatch.psi_f", &["motor.torque_constant", "ekf.adaptive"]),
    via("adaptive.load.q_load", "motor.rated_torque", &["ekf.adaptive"]),
    via("adaptive.load.p0_load", "motor.rated_torque", &["ekf.adaptive"]),
    // The filter refusing its noise matrices names no field.
    via("ekf", "ekf", EKF),
    to("monitor.nis_limit", "protection.nis_limit"),
    to("monitor.overcurrent", "protection.overcurrent"),
    via("monitor.min_dc_voltage", "protection.min_dc_voltage", &["inverter.dc_voltage"]),
    via(
        "monitor.max_dc_voltage",
        "protection.max_dc_voltage",
        &["protection.min_dc_voltage", "inverter.dc_voltage"],
    ),
    // The plausibility, overload and stall limits are the drive's built-in ones; no file sets them.
    to("monitor.phase_sum", "protection"),
    to("monitor.phase_sum_samples", "protection"),
    to("monitor.stuck_samples", "protection"),
    to("monitor.offset", "protection"),
    to("monitor.offset_time", "protection"),
    to("monitor.check_speed", "protection"),
    to("monitor.overload_speed", "protection.overload_speed_rpm"),
    to("monitor.overload_time", "protection"),
    to("monitor.stall_time", "protection"),
    // Also the pulse test's fit to the motor and the link: a measurable short-pulse current below
    // saturation, a long pulse reaching half the current limit.
    via("detector.short_pulse", "pulse_test.short_pulse", PULSE_FIT),
    via("detector.long_pulse", "pulse_test.long_pulse", PULSE_FIT),
    // The harness sets the saliency's side from the motor.
    via(
        "detector.saliency",
        "motor.ld",
        &["motor.lq", "scenario.ekf_mismatch.ld", "scenario.ekf_mismatch.lq"],
    ),
    to("detector.short_repeats", "pulse_test.short_repeats"),
    to("detector.long_repeats", "pulse_test.long_repeats"),
    to("detector.decay_timeout", "pulse_test.decay_timeout"),
    to("detector.max_current", "motor.max_phase_current"),
    to("detector.min_current", "pulse_test.min_current"),
    to("detector.min_saliency", "pulse_test.min_saliency"),
    to("detector.ambiguity_margin", "pulse_test.ambiguity_margin"),
    via("commission_resistance.current", "controller.commission_resistance", &["motor.max_phase_current"]),
    to("commission_resistance.settle", "controller.commission_resistance"),
    to("commission_resistance.average", "controller.commission_resistance"),
    to("restart_delay", "protection.restart_delay"),
    to("restart.delay", "protection.restart_delay"),
    // The harness fixes the standstill current of the restart policy; no file sets it.
    to("restart.standstill_current", "protection"),
    to("scenario.preset", "scenario.preset"),
    to("scenario.duration", "scenario.duration"),
    to("scenario.initial_angle", "scenario.initial_angle_deg"),
    to("scenario.initial_speed_rpm", "scenario.initial_speed_rpm"),
    to("scenario.speed_profile", "scenario.speed_profile"),
    to("scenario.speed_profile[].time", "scenario.speed_profile[]"),
    to("scenario.speed_profile[].rpm", "scenario.speed_profile[]"),
    to("scenario.dc_link_profile[].time", "scenario.dc_link[]"),
    to("scenario.dc_link_profile[].voltage", "scenario.dc_link[]"),
    to("scenario.load_profile[].time", "scenario.load_steps[]"),
    to("scenario.load_profile[].constant", "scenario.load_steps[]"),
    to("scenario.load_profile[].viscous", "scenario.load_steps[]"),
    // The seeded start and the steady window come with the preset.
    to("scenario.start.offset", "scenario.preset"),
    to("scenario.start.sigma", "scenario.preset"),
    to("scenario.steady_window", "scenario.preset"),
    to("scenario.injections[].time", "scenario.preset"),
    to("scenario.injections[].gain", "scenario.preset"),
    to("scenario.injections[].value", "scenario.preset"),
    to("scenario.injections[].phase", "scenario.preset"),
    to("seed.angle", "scenario.initial_angle_deg"),
    to("scenario.mismatch.rs", "scenario.ekf_mismatch.rs"),
    to("scenario.mismatch.psi_f", "scenario.ekf_mismatch.psi_f"),
    to("scenario.mismatch.ld", "scenario.ekf_mismatch.ld"),
    to("scenario.mismatch.lq", "scenario.ekf_mismatch.lq"),
    via(
        "scenario.mismatch.leakage",
        "motor.leakage",
        &["scenario.ekf_mismatch.ld", "scenario.ekf_mismatch.lq"],
    ),
    to("scenario.mismatch.pole_pairs", "motor.pole_pairs"),
    to("scenario.mismatch.inertia", "motor.inertia"),
    to("scenario.mismatch.friction", "motor.friction"),
];

/// The user's key for the library's `field`, with the other keys involved; `None` for a name the
/// table does not know (a library added a check: add its row).
pub(crate) fn user_key(field: &str) -> Option<(String, &'static [&'static str])> {
    // `name[3].time` → pattern `name[].time`, index "3".
    let (pattern, index) = match (field.find('['), field.find(']')) {
        (Some(a), Some(b)) if a < b => {
            (format!("{}[]{}", &field[..a], &field[b + 1..]), Some(&field[a + 1..b]))
        }
        _ => (field.to_string(), None),
    };
    let row = INTERNAL.iter().find(|r| r.field == pattern)?;
    let key = match index {
        Some(i) => row.key.replace("[]", &format!("[{i}]")),
        None => row.key.to_string(),
    };
    Some((key, row.also))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_maps_to_a_key_a_file_can_hold() {
        for r in INTERNAL {
            assert!(is_file_key(r.key), "{} → {}", r.field, r.key);
            for k in r.also {
                assert!(is_file_key(k), "{} also {k}", r.field);
            }
        }
        assert_eq!(
            user_key("scenario.load_profile[12].constant"),
            Some(("scenario.load_steps[12]".to_string(), &[][..]))
        );
        assert_eq!(user_key("foc.nonsense"), None);
    }

    /// The table of keys in `README.md`, as [`KEYS`] gives it.
    fn readme_table() -> String {
        let mut t = String::from("| key | accepts | meaning |\n|---|---|---|\n");
        for k in KEYS {
            t.push_str(&format!(
                "| `{}` | {} | {} |\n",
                k.name,
                k.rule.expected().replace('|', "\\|"),
                k.doc
            ));
        }
        t
    }

    #[test]
    fn the_readme_lists_every_key_as_the_program_checks_it() {
        let readme = include_str!("../README.md");
        let table = readme.split("<!-- keys -->\n").nth(1).and_then(|r| r.split("<!-- /keys -->").next());
        assert_eq!(
            table,
            Some(readme_table().as_str()),
            "README.md's table of keys should read:\n{}",
            readme_table()
        );
    }

    #[test]
    fn keys_are_unique_and_ranges_are_sane() {
        for (i, k) in KEYS.iter().enumerate() {
            assert!(KEYS[..i].iter().all(|o| o.name != k.name), "{} twice", k.name);
            if let Rule::Real { min, max, .. } = k.rule {
                assert!(min < max, "{}", k.name);
            }
        }
    }
}
