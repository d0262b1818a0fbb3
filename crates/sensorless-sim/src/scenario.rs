//! What a simulated run does: the speed-reference and load profiles, the initial rotor angle, how the
//! EKF is started (pulse detection, or seeded at a chosen offset from the true angle), the EKF's
//! parameter mismatch, a drift of the motor's own parameters while it runs (its temperature), and the
//! window over which steady-state errors are measured.
//!
//! Named presets reproduce the studies of `docs/results.md`; see [`Scenario::PRESETS`].

use pmsm_model::mechanics::Load;
use pmsm_model::params::{MotorParams, MotorSpec, chbeb2009::TABLE_III};

use crate::error::ConfigError;

/// How the estimator is started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// Pulse-test the stopped machine, seed the EKF with the detected angle (the product's start-up).
    Detect,
    /// Skip the detection: seed the EKF at the true angle plus `offset` (rad electrical) with standard
    /// deviation `sigma` (rad) — the paper's Figs. 5–6 and the wrong-polarity counter-case.
    Seeded {
        /// Seed error, rad electrical.
        offset: f64,
        /// Seed standard deviation given to the filter, rad.
        sigma: f64,
    },
}

/// A fault injected into the simulated board or motor at a given time of a [`Scenario`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Injection {
    /// The current sensors' range falls to `full_scale` (A): readings beyond it clip (an ADC
    /// reference fault).
    SensorRange {
        /// The new range (A).
        full_scale: f64,
    },
    /// One current channel's gain becomes `gain` (1 = exact; −1 an inverted channel).
    SensorGain {
        /// The phase (0 = a, 1 = b, 2 = c).
        phase: u8,
        /// Its gain.
        gain: f64,
    },
    /// One current channel repeats its last reading from now on.
    SensorStuck {
        /// The phase (0 = a, 1 = b, 2 = c).
        phase: u8,
    },
    /// One phase opens (modelled as 500 Ω in series: its current vanishes).
    OpenPhase {
        /// The phase (0 = a, 1 = b, 2 = c).
        phase: u8,
    },
    /// One sample of phase a reads `current` (A), then the sensor is sound again (a glitch).
    SensorGlitch {
        /// The reading (A).
        current: f64,
    },
}

/// Multiplicative errors of the EKF's motor model (1 = exact).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mismatch {
    /// Factor on `Rs`.
    pub rs: f64,
    /// Factor on `ψf`.
    pub psi_f: f64,
    /// Factor on `Ld`.
    pub ld: f64,
    /// Factor on `Lq`.
    pub lq: f64,
}

impl Mismatch {
    /// No mismatch.
    pub const NONE: Mismatch = Mismatch { rs: 1.0, psi_f: 1.0, ld: 1.0, lq: 1.0 };

    /// `p` with the factors applied.
    ///
    /// # Errors
    /// `scenario.mismatch.<name>` for a factor that is not finite and positive.
    pub fn apply(&self, p: &MotorParams<f64>) -> Result<MotorParams<f64>, ConfigError> {
        for (field, k) in [("rs", self.rs), ("psi_f", self.psi_f), ("ld", self.ld), ("lq", self.lq)] {
            if !(k.is_finite() && k > 0.0 && k <= 10.0) {
                return Err(ConfigError::new(format!("scenario.mismatch.{field}"), k, "in (0, 10]"));
            }
        }
        let s = p.spec();
        MotorParams::new(MotorSpec {
            rs: s.rs * self.rs,
            psi_f: s.psi_f * self.psi_f,
            ld: s.ld * self.ld,
            lq: s.lq * self.lq,
            ..s
        })
        .map_err(|e| ConfigError::from(e).within("scenario.mismatch"))
    }
}

impl Default for Mismatch {
    fn default() -> Self {
        Self::NONE
    }
}

/// The simulated motor's parameters as factors of its own (1 = as built): what its temperature does
/// to them while it runs. Copper's resistance rises by 0.39 %/K; a NdFeB magnet loses about 0.1 % of
/// its flux per kelvin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantFactors {
    /// Factor on `Rs` (every phase).
    pub rs: f64,
    /// Factor on `ψf`.
    pub psi_f: f64,
}

impl PlantFactors {
    /// The motor as built.
    pub const NONE: PlantFactors = PlantFactors { rs: 1.0, psi_f: 1.0 };
}

impl Default for PlantFactors {
    fn default() -> Self {
        Self::NONE
    }
}

/// A scenario. Fields are public: start from a preset and change what you need; [`crate::run()`]
/// validates it.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name used in reports.
    pub name: String,
    /// Simulated time (s), detection included.
    pub duration: f64,
    /// Rotor electrical angle at the start (rad).
    pub initial_angle: f64,
    /// Rotor speed at the start (rpm): a rotor that coasts, windmills or is still turning after a trip.
    pub initial_speed_rpm: f64,
    /// Speed reference as `(time s, speed rpm)` breakpoints, linear in between, held after the last; two
    /// breakpoints at the same time make a step. Times count from the start of the closed loop.
    pub speed_profile: Vec<(f64, f64)>,
    /// Load torque from each `(time s, load)` on (piecewise constant, none before the first); times count
    /// from the start of the closed loop.
    pub load_profile: Vec<(f64, Load<f64>)>,
    /// How the EKF is started.
    pub start: Start,
    /// Errors of the EKF's motor model.
    pub mismatch: Mismatch,
    /// `(from, to)` (s, from the start of the closed loop) over which the steady-state errors are
    /// reported.
    pub steady_window: Option<(f64, f64)>,
    /// The DC-link voltage as `(time s, V)` breakpoints, linear in between and held after the last,
    /// as the speed profile is; empty: the inverter's own voltage throughout. The drive measures it
    /// every sample. Times count from the start of the closed loop; the first value holds until then.
    pub dc_link_profile: Vec<(f64, f64)>,
    /// Faults injected at `(time s, fault)`; times count from the start of the closed loop.
    pub injections: Vec<(f64, Injection)>,
    /// The plant's `Rs` and `ψf` as `(time s, factors)` breakpoints, linear in between, the first's
    /// factors before it and the last's after it; times count from the start of the closed loop. Empty
    /// (the presets but [`Scenario::thermal`]): the motor as built throughout. The estimator is not
    /// told; [`Mismatch`] is what it believes from the start.
    pub plant_drift: Vec<(f64, PlantFactors)>,
    /// Run on the paper's drive, the EKF at every speed (no saliency tracker at low speed), whatever the
    /// drive's settings: the studies of the paper's EKF (its seeded starts).
    pub ekf_alone: bool,
    /// `(speed, torque)`: the ratios of the motor the scenario was carried over to
    /// ([`Scenario::for_motor`]) to the built-in one, `(1, 1)` for a scenario written for it; above 1
    /// they widen the limits [`Scenario::validate`] checks speeds and loads against.
    pub motor_scale: (f64, f64),
}

/// The value of breakpoints `p` at `t`: linear in between (`lerp(a, b, t − ta, tb − ta)`), the first
/// value before the first and the last after the last; `None` for no breakpoints.
fn piecewise_linear<V: Copy>(p: &[(f64, V)], t: f64, lerp: impl Fn(V, V, f64, f64) -> V) -> Option<V> {
    let &(t0, v0) = p.first()?;
    if t < t0 {
        return Some(v0);
    }
    // The last segment that starts at or before t: steps (equal times) resolve to the later value.
    for w in p.windows(2).rev() {
        let ((ta, va), (tb, vb)) = (w[0], w[1]);
        if t >= tb {
            return Some(vb);
        }
        if t >= ta {
            return Some(lerp(va, vb, t - ta, tb - ta));
        }
    }
    Some(v0)
}

/// Rated torque of the built-in motor (N m).
pub const RATED_TORQUE: f64 = TABLE_III.rated_torque;

/// A load that opposes motion in proportion to speed, `torque` N m at `rpm`.
pub fn viscous_load(torque: f64, rpm: f64) -> Load<f64> {
    Load::proportional(torque, rpm)
}

/// The constant load under which the motor develops `torque` at `rpm` (friction of Table III subtracted).
pub fn load_for_torque(torque: f64, rpm: f64) -> Load<f64> {
    Load::constant(torque - TABLE_III.friction * rpm * core::f64::consts::PI / 30.0)
}

/// Checks a profile's breakpoints: times finite, from 0 and in order, and each value by `value`, which
/// returns the rejected part's name (`rpm`, `constant`, ...), its value and what it expects. The error
/// names `scenario.<name>[k].time` or `scenario.<name>[k].<part>`.
fn check_profile<V>(
    name: &str,
    profile: &[(f64, V)],
    value: impl Fn(&V) -> Result<(), (&'static str, f64, String)>,
) -> Result<(), ConfigError> {
    let mut last = 0.0;
    for (k, (t, v)) in profile.iter().enumerate() {
        if !(t.is_finite() && *t >= last) {
            return Err(ConfigError::new(
                format!("scenario.{name}[{k}].time"),
                *t,
                format!("finite, >= 0 and >= the previous time ({last} s)"),
            ));
        }
        value(v).map_err(|(part, x, expected)| {
            ConfigError::new(format!("scenario.{name}[{k}].{part}"), x, expected)
        })?;
        last = *t;
    }
    Ok(())
}

impl Scenario {
    /// The preset names accepted by [`Scenario::preset`].
    pub const PRESETS: &'static [&'static str] = &[
        "paper",
        "fig5",
        "fig6",
        "standstill",
        "wrong_polarity",
        "steps",
        "load_step",
        "reversal",
        "mismatch",
        "low_speed",
        "flying_start",
        "windmill",
        "trip_restart",
        "zero_speed",
        "creep",
        "field_weakening",
        "dc_sag",
    ];

    fn base(name: &str, duration: f64, rpm: f64) -> Self {
        Self {
            name: name.to_string(),
            duration,
            initial_angle: 0.0,
            initial_speed_rpm: 0.0,
            speed_profile: vec![(0.0, rpm)],
            load_profile: Vec::new(),
            start: Start::Detect,
            mismatch: Mismatch::NONE,
            steady_window: None,
            dc_link_profile: Vec::new(),
            injections: Vec::new(),
            plant_drift: Vec::new(),
            ekf_alone: false,
            motor_scale: (1.0, 1.0),
        }
    }

    /// The paper's experiment on the built-in motor: pulse detection at standstill (rotor at 40°), start to
    /// 1000 rpm, rated load step (3.3 N m) at 0.3 s; steady errors over the last 0.15 s.
    pub fn paper() -> Self {
        let mut s = Self::base("paper", 0.6, 1000.0);
        s.initial_angle = 40f64.to_radians();
        s.load_profile = vec![(0.3, Load::constant(RATED_TORQUE))];
        s.steady_window = Some((0.45, 0.6));
        s
    }

    /// Fig. 5: EKF seeded at the true angle (θ0 = 0), start to 1000 rpm.
    pub fn fig5() -> Self {
        let mut s = Self::base("fig5", 0.3, 1000.0);
        s.start = Start::Seeded { offset: 0.0, sigma: 2f64.to_radians() };
        s.steady_window = Some((0.2, 0.3));
        s.ekf_alone = true;
        s
    }

    /// Fig. 6: rotor at θ0 = 90°, EKF seeded at 0 (90° off, with a 90° standard deviation), start to
    /// 1000 rpm. Long enough (0.8 s) for the divergence fault, the standstill wait, the pulse test and
    /// the restart.
    pub fn fig6() -> Self {
        let mut s = Self::fig5();
        s.name = "fig6".into();
        s.duration = 0.8;
        s.steady_window = Some((0.7, 0.8));
        s.initial_angle = 90f64.to_radians();
        s.start = Start::Seeded { offset: -90f64.to_radians(), sigma: 90f64.to_radians() };
        s
    }

    /// Start from standstill at `angle` (rad electrical) through the detector, against a load proportional
    /// to speed (rated 3.3 N m at 1000 rpm) when `loaded`, to 1000 rpm.
    pub fn standstill(angle: f64, loaded: bool) -> Self {
        let mut s = Self::base("standstill", 0.25, 1000.0);
        s.initial_angle = angle;
        if loaded {
            s.load_profile = vec![(0.0, viscous_load(RATED_TORQUE, 1000.0))];
        }
        s.steady_window = Some((0.2, 0.25));
        s
    }

    /// The counter-case: the EKF seeded with the wrong polarity (180° off), start to 1000 rpm; 0.8 s
    /// as for [`Scenario::fig6`].
    pub fn wrong_polarity() -> Self {
        let mut s = Self::base("wrong_polarity", 0.8, 1000.0);
        s.steady_window = Some((0.7, 0.8));
        s.initial_angle = 30f64.to_radians();
        s.start = Start::Seeded { offset: core::f64::consts::PI, sigma: 2f64.to_radians() };
        s.ekf_alone = true;
        s
    }

    /// Speed steps: 1000 rpm, 4000 rpm at 0.3 s, rated torque at 4000 rpm from 0.6 s.
    pub fn steps() -> Self {
        let mut s = Self::base("steps", 1.0, 1000.0);
        s.speed_profile = vec![(0.0, 1000.0), (0.3, 1000.0), (0.3, 4000.0)];
        s.load_profile = vec![(0.6, load_for_torque(RATED_TORQUE, 4000.0))];
        s.steady_window = Some((0.8, 1.0));
        s
    }

    /// Rated load step at 1000 rpm.
    pub fn load_step() -> Self {
        let mut s = Self::base("load_step", 0.6, 1000.0);
        s.load_profile = vec![(0.3, Load::constant(RATED_TORQUE))];
        s.steady_window = Some((0.45, 0.6));
        s
    }

    /// Reversal through zero: +1000 rpm, a ramp to −1000 rpm over 0.2 s from 0.3 s.
    pub fn reversal() -> Self {
        let mut s = Self::base("reversal", 0.9, 1000.0);
        s.speed_profile = vec![(0.0, 1000.0), (0.3, 1000.0), (0.5, -1000.0)];
        s.load_profile = vec![(0.0, viscous_load(RATED_TORQUE, 1000.0))];
        s.steady_window = Some((0.75, 0.9));
        s
    }

    /// Parameter mismatch `m` of the EKF: a 0.3 s ramp to 1000 rpm against a load proportional to speed,
    /// rated torque at 1000 rpm.
    pub fn mismatch(m: Mismatch) -> Self {
        let mut s = Self::base("mismatch", 0.6, 1000.0);
        s.speed_profile = vec![(0.0, 0.0), (0.3, 1000.0)];
        s.load_profile = vec![(0.0, viscous_load(RATED_TORQUE, 1000.0))];
        s.mismatch = m;
        s.steady_window = Some((0.45, 0.6));
        s
    }

    /// Hold `rpm` under rated torque: start to 300 rpm unloaded, then a ramp down to `rpm` with the
    /// rated load applied.
    pub fn low_speed(rpm: f64) -> Self {
        let mut s = Self::base("low_speed", 1.2, 300.0);
        s.speed_profile = vec![(0.0, 300.0), (0.2, 300.0), (0.5, rpm)];
        s.load_profile = vec![(0.2, load_for_torque(RATED_TORQUE, rpm))];
        s.steady_window = Some((0.9, 1.2));
        s
    }

    /// A flying start: the rotor coasts at `coast_rpm` (either way) when the drive starts; the
    /// reference is 1000 rpm. The motion check catches it (no pulse test on a turning rotor), and a
    /// rotor coasting backwards is brought through zero.
    pub fn flying_start(coast_rpm: f64, angle: f64) -> Self {
        let mut s = Self::base("flying_start", 0.3, 1000.0);
        s.initial_angle = angle;
        s.initial_speed_rpm = coast_rpm;
        s.steady_window = Some((0.2, 0.28));
        s
    }

    /// A windmilling fan: an active load holds the rotor at −1500 rpm (zero torque there, 3.9 N m
    /// against the drive at +1000 rpm), the reference is +1000 rpm.
    pub fn windmill() -> Self {
        let mut s = Self::base("windmill", 1.0, 1000.0);
        s.initial_speed_rpm = -1500.0;
        s.initial_angle = 0.7;
        // T = b (Ω − Ωw) with Ωw = −1500 rpm: a constant part b·|Ωw| and a viscous b.
        let b = 0.015;
        let wind = 1500.0 * core::f64::consts::PI / 30.0;
        s.load_profile = vec![(0.0, Load { constant: b * wind, viscous: b })];
        s.steady_window = Some((0.8, 0.95));
        s
    }

    /// A trip while running: 2000 rpm against a load proportional to speed, a current-sensor glitch
    /// reads 25 A at 0.3 s (an overcurrent); the drive must catch the still-turning rotor.
    pub fn trip_restart() -> Self {
        let mut s = Self::base("trip_restart", 0.7, 2000.0);
        s.load_profile = vec![(0.0, viscous_load(RATED_TORQUE * 0.5, 2000.0))];
        s.injections = vec![(0.3, Injection::SensorGlitch { current: 25.0 })];
        s.steady_window = Some((0.55, 0.65));
        s
    }

    /// Zero speed under load, with the estimator's `Rs` 30 % high and `ψf` 10 % low: 0 rpm held for
    /// 10 s while the rated torque (an active load, as on a hoist) comes on at 1 s, goes at 4 s and comes
    /// back at 6 s. At standstill the back-EMF is gone: the angle comes from the saliency tracker.
    pub fn zero_speed() -> Self {
        let mut s = Self::base("zero_speed", 10.0, 0.0);
        let rated = Load::constant(RATED_TORQUE);
        s.load_profile = vec![(1.0, rated), (4.0, Load::none()), (6.0, rated)];
        s.mismatch = Mismatch { rs: 1.3, psi_f: 0.9, ..Mismatch::NONE };
        s.steady_window = Some((7.0, 10.0));
        s
    }

    /// Creeping under rated load (an active load), the estimator's `Rs` 30 % high and `ψf` 10 % low:
    /// +30 rpm, −30 rpm and +30 rpm for a second each, through zero under the load.
    pub fn creep() -> Self {
        let mut s = Self::base("creep", 4.0, 30.0);
        s.speed_profile = vec![(0.0, 0.0), (0.5, 30.0), (1.5, 30.0), (1.6, -30.0), (2.6, -30.0), (2.7, 30.0)];
        s.load_profile = vec![(0.2, Load::constant(RATED_TORQUE))];
        s.mismatch = Mismatch { rs: 1.3, psi_f: 0.9, ..Mismatch::NONE };
        s.steady_window = Some((0.7, 3.9));
        s
    }

    /// A DC-link sag at speed: 4000 rpm at rated torque (a 0.6 s ramp, rated load from 0.65 s), the
    /// link steps from 316 V to 250 V at 0.9 s of closed loop. Above base speed at 250 V, the drive must weaken the field to keep the current.
    /// Written for `Ts` = 100 µs with a 10 kHz carrier (`SimConfig::with_sample_time`), the EKF following
    /// the d-axis flux curve (`SimConfig::with_d_axis_flux`), as `sensorless run --scenario dc-sag`
    /// sets up.
    pub fn dc_sag() -> Self {
        let mut s = Self::base("dc_sag", 1.2, 4000.0);
        s.speed_profile = vec![(0.0, 0.0), (0.6, 4000.0)];
        s.load_profile = vec![(0.65, load_for_torque(RATED_TORQUE, 4000.0))];
        let link = TABLE_III.dc_voltage;
        s.dc_link_profile = vec![(0.0, link), (0.9, link), (0.9, 250.0)];
        s.steady_window = Some((1.0, 1.18));
        s
    }

    /// Field weakening to twice base speed and back: 0 → 8000 rpm over 1.2 s, held, back to 0 by 3 s,
    /// against a load proportional to speed that takes the rated power (3.3 N m × 4000 rpm) at
    /// 8000 rpm; steady errors over the hold. Written for the sampling of [`Scenario::dc_sag`].
    pub fn field_weakening() -> Self {
        let mut s = Self::base("field_weakening", 3.2, 8000.0);
        s.speed_profile = vec![(0.0, 0.0), (0.1, 0.0), (1.3, 8000.0), (2.0, 8000.0), (3.0, 0.0)];
        let rated_power = RATED_TORQUE * TABLE_III.max_speed_rpm;
        s.load_profile = vec![(0.0, viscous_load(rated_power / 8000.0, 8000.0))];
        s.steady_window = Some((1.6, 1.95));
        s
    }

    /// A thermal run at rated torque: over 60 s the motor's `Rs` rises by 50 % and its `ψf` falls by 10 %
    /// (linearly, from the start of the closed loop), while the drive works a duty cycle that lets an
    /// estimator see each in turn: six cycles of 800 rpm for 4.5 s and 3000 rpm for 4.5 s, with 0.5 s
    /// ramps between them (800 rpm to start, reached at 0.3 s; the rated load, an active one, from
    /// 0.35 s). The resistance shows at low speed under current, the magnet's flux at speed
    /// (`sensorless_drive::adaptive`). The run ends at 800 rpm, 0.2 s after the drift has ended.
    ///
    /// ```
    /// use sensorless_sim::scenario::{PlantFactors, Scenario};
    /// let s = Scenario::thermal();
    /// assert!(s.validate().is_ok());
    /// assert_eq!(s.plant_factors(0.0), Some(PlantFactors::NONE));
    /// let end = s.plant_factors(60.0).unwrap();
    /// assert!((end.rs - 1.5).abs() < 1e-12 && (end.psi_f - 0.9).abs() < 1e-12);
    /// assert_eq!((s.speed_ref_rpm(4.0), s.speed_ref_rpm(7.0)), (800.0, 3000.0));
    /// ```
    pub fn thermal() -> Self {
        let mut s = Self::base("thermal", 60.25, 800.0);
        let (low, high) = (800.0, 3000.0);
        s.speed_profile = vec![(0.0, 0.0), (0.3, low)];
        for cycle in 0..6 {
            let t = 10.0 * f64::from(cycle);
            s.speed_profile.extend([(t + 4.5, low), (t + 5.0, high), (t + 9.5, high), (t + 10.0, low)]);
        }
        s.load_profile = vec![(0.35, Load::constant(RATED_TORQUE))];
        s.plant_drift = vec![(0.0, PlantFactors::NONE), (60.0, PlantFactors { rs: 1.5, psi_f: 0.9 })];
        s.steady_window = Some((1.0, 60.0));
        s
    }

    /// The scenario written for the built-in motor, carried over to a motor of `rated_torque` (N m),
    /// `max_speed_rpm` and `max_phase_current` (A): every speed (profile, initial speed) scaled by the
    /// ratio of the maximum speeds, every load torque by the ratio of the rated torques (a viscous
    /// coefficient by both), a sensor glitch by the ratio of the current limits, so that "rated load at
    /// 1000 rpm" means a quarter of that motor's speed at its rated torque. The built-in motor's own
    /// values leave the scenario as it is, to the bit; DC-link voltages are not scaled.
    ///
    /// ```
    /// use sensorless_sim::Scenario;
    /// let paper = Scenario::paper();
    /// assert_eq!(paper.clone().for_motor(3.3, 4000.0, 15.0), paper);
    /// let small = paper.for_motor(1.3, 3000.0, 10.0);
    /// assert_eq!(small.speed_profile.last().unwrap().1, 750.0);
    /// assert!((small.load_profile[0].1.constant - 1.3).abs() < 1e-12);
    /// ```
    #[must_use]
    pub fn for_motor(mut self, rated_torque: f64, max_speed_rpm: f64, max_phase_current: f64) -> Self {
        let speed = max_speed_rpm / TABLE_III.max_speed_rpm;
        let torque = rated_torque / RATED_TORQUE;
        let current = max_phase_current / TABLE_III.max_phase_current;
        // Multiplying by exactly 1 changes nothing: the built-in motor's scenario stays bit for bit.
        self.initial_speed_rpm *= speed;
        for p in &mut self.speed_profile {
            p.1 *= speed;
        }
        for (_, l) in &mut self.load_profile {
            l.constant *= torque;
            l.viscous *= torque / speed;
        }
        for (_, i) in &mut self.injections {
            if let Injection::SensorGlitch { current: c } = i {
                *c *= current;
            }
        }
        self.motor_scale = (self.motor_scale.0 * speed, self.motor_scale.1 * torque);
        self
    }

    /// The scenario written for the built-in 316 V link, carried over to a link of `dc_voltage` (V): the
    /// DC-link profile's voltages scaled by the ratio, so that a sag keeps its depth as a share of the
    /// link. The built-in link leaves the scenario as it is, to the bit.
    ///
    /// ```
    /// use sensorless_sim::Scenario;
    /// let sag = Scenario::dc_sag().for_link(540.0);
    /// assert_eq!(sag.dc_link_profile[0].1, 540.0);
    /// assert!((sag.dc_link_profile[2].1 - 250.0 * 540.0 / 316.0).abs() < 1e-9);
    /// ```
    #[must_use]
    pub fn for_link(mut self, dc_voltage: f64) -> Self {
        let ratio = dc_voltage / TABLE_III.dc_voltage;
        for p in &mut self.dc_link_profile {
            p.1 *= ratio;
        }
        self
    }

    /// A preset by name (see [`Scenario::PRESETS`]).
    ///
    /// ```
    /// use sensorless_sim::Scenario;
    /// assert_eq!(Scenario::preset("fig6").unwrap().name, "fig6");
    /// let e = Scenario::preset("fig7").unwrap_err();
    /// assert_eq!(e.field, "scenario.preset");
    /// ```
    ///
    /// # Errors
    /// `scenario.preset` for an unknown name (the message lists the known ones).
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        Ok(match name {
            "paper" => Self::paper(),
            "fig5" => Self::fig5(),
            "fig6" => Self::fig6(),
            "standstill" => Self::standstill(1.0, true),
            "wrong_polarity" => Self::wrong_polarity(),
            "steps" => Self::steps(),
            "load_step" => Self::load_step(),
            "reversal" => Self::reversal(),
            "mismatch" => Self::mismatch(Mismatch { psi_f: 1.1, ..Mismatch::NONE }),
            "low_speed" => Self::low_speed(100.0),
            "flying_start" => Self::flying_start(-1000.0, 1.0),
            "windmill" => Self::windmill(),
            "trip_restart" => Self::trip_restart(),
            "zero_speed" => Self::zero_speed(),
            "creep" => Self::creep(),
            "field_weakening" => Self::field_weakening(),
            "dc_sag" => Self::dc_sag(),
            _ => {
                return Err(ConfigError::new(
                    "scenario.preset",
                    f64::NAN,
                    format!("one of {}", Self::PRESETS.join(", ")),
                ));
            }
        })
    }

    /// The speed reference (rpm) at `t` seconds after the start of the closed loop.
    pub fn speed_ref_rpm(&self, t: f64) -> f64 {
        let lerp = |a: f64, b: f64, dt: f64, span: f64| a + (b - a) * dt / span;
        piecewise_linear(&self.speed_profile, t, lerp).unwrap_or(0.0)
    }

    /// The DC-link voltage (V) at `t` seconds after the start of the closed loop; `None` when the
    /// scenario leaves the link at the inverter's voltage.
    pub fn dc_link(&self, t: f64) -> Option<f64> {
        piecewise_linear(&self.dc_link_profile, t, |a, b, dt, span| a + (b - a) * dt / span)
    }

    /// The plant's factors at `t` seconds after the start of the closed loop; `None` without a drift.
    pub fn plant_factors(&self, t: f64) -> Option<PlantFactors> {
        let lerp = |a: f64, b: f64, dt: f64, span: f64| a + (b - a) * (dt / span);
        piecewise_linear(&self.plant_drift, t, |a: PlantFactors, b: PlantFactors, dt, span| PlantFactors {
            rs: lerp(a.rs, b.rs, dt, span),
            psi_f: lerp(a.psi_f, b.psi_f, dt, span),
        })
    }

    /// The load at `t` seconds after the start of the closed loop.
    pub fn load(&self, t: f64) -> Load<f64> {
        self.load_profile.iter().rev().find(|(ts, _)| t >= *ts).map_or(Load::none(), |&(_, l)| l)
    }

    /// Checks the scenario; the error names the field and the allowed range.
    ///
    /// # Errors
    /// `scenario.<field>` out of range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let (speed, torque) = self.motor_scale;
        if !(speed.is_finite() && speed > 0.0 && torque.is_finite() && torque > 0.0) {
            return Err(ConfigError::new("scenario.motor_scale", speed.min(torque), "finite and > 0"));
        }
        // Twice the motor's maximum speed and thirty times its rated torque, and never less than the
        // built-in motor's (a small motor may still be given a scenario written for that one).
        let max_rpm = 2.0 * TABLE_III.max_speed_rpm * speed.max(1.0);
        let max_torque = 100.0 * torque.max(1.0);
        let d = self.duration;
        if !(d.is_finite() && d > 0.0 && d <= 600.0) {
            return Err(ConfigError::new("scenario.duration", d, "in (0, 600] s"));
        }
        if !(self.initial_speed_rpm.is_finite() && self.initial_speed_rpm.abs() <= max_rpm) {
            return Err(ConfigError::new(
                "scenario.initial_speed_rpm",
                self.initial_speed_rpm,
                format!("within ±{max_rpm} rpm"),
            ));
        }
        if !self.initial_angle.is_finite() {
            return Err(ConfigError::new("scenario.initial_angle", self.initial_angle, "finite (rad)"));
        }
        if self.speed_profile.is_empty() {
            return Err(ConfigError::new("scenario.speed_profile", 0.0, "at least one breakpoint"));
        }
        check_profile("speed_profile", &self.speed_profile, |&n| {
            if n.is_finite() && n.abs() <= max_rpm {
                Ok(())
            } else {
                Err(("rpm", n, format!("within ±{max_rpm} rpm")))
            }
        })?;
        check_profile("dc_link_profile", &self.dc_link_profile, |&v| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { Err(("voltage", v, "finite and > 0 V".into())) }
        })?;
        check_profile("load_profile", &self.load_profile, |l| {
            if !(l.constant.is_finite() && l.constant.abs() <= max_torque) {
                return Err(("constant", l.constant, format!("within ±{max_torque} N m")));
            }
            if !(l.viscous.is_finite() && l.viscous >= 0.0) {
                return Err(("viscous", l.viscous, "finite and >= 0 N m s".into()));
            }
            Ok(())
        })?;
        check_profile("plant_drift", &self.plant_drift, |f| {
            // Ten times Rs is a winding far past any insulation class; twice the magnet's flux, a magnet
            // far colder than any motor runs.
            if !(f.rs.is_finite() && f.rs > 0.0 && f.rs <= 10.0) {
                return Err(("rs", f.rs, "in (0, 10]".into()));
            }
            if !(f.psi_f.is_finite() && f.psi_f > 0.0 && f.psi_f <= 2.0) {
                return Err(("psi_f", f.psi_f, "in (0, 2]".into()));
            }
            Ok(())
        })?;
        if let Start::Seeded { offset, sigma } = self.start {
            if !offset.is_finite() {
                return Err(ConfigError::new("scenario.start.offset", offset, "finite (rad)"));
            }
            if !(sigma.is_finite() && sigma > 0.0) {
                return Err(ConfigError::new("scenario.start.sigma", sigma, "finite and > 0 (rad)"));
            }
        }
        for (k, (t, injection)) in self.injections.iter().enumerate() {
            if !(t.is_finite() && *t >= 0.0) {
                return Err(ConfigError::new(
                    format!("scenario.injections[{k}].time"),
                    *t,
                    "finite and >= 0 s",
                ));
            }
            let phase = match *injection {
                Injection::SensorGain { phase, gain } => {
                    if !gain.is_finite() {
                        return Err(ConfigError::new(
                            format!("scenario.injections[{k}].gain"),
                            gain,
                            "finite",
                        ));
                    }
                    Some(phase)
                }
                Injection::SensorStuck { phase } | Injection::OpenPhase { phase } => Some(phase),
                Injection::SensorGlitch { current } => {
                    if !current.is_finite() {
                        return Err(ConfigError::new(
                            format!("scenario.injections[{k}].current"),
                            current,
                            "finite",
                        ));
                    }
                    None
                }
                Injection::SensorRange { full_scale: v } => {
                    if !(v.is_finite() && v > 0.0) {
                        return Err(ConfigError::new(
                            format!("scenario.injections[{k}].value"),
                            v,
                            "finite and > 0",
                        ));
                    }
                    None
                }
            };
            if let Some(p) = phase.filter(|p| *p > 2) {
                return Err(ConfigError::new(
                    format!("scenario.injections[{k}].phase"),
                    f64::from(p),
                    "0, 1 or 2",
                ));
            }
        }
        if let Some((a, b)) = self.steady_window
            && !(a.is_finite() && b.is_finite() && 0.0 <= a && a < b)
        {
            return Err(ConfigError::new("scenario.steady_window", a, "0 <= from < to, finite"));
        }
        Ok(())
    }
}
