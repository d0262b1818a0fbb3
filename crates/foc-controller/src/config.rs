//! Controller configuration: the controller's model of the motor, gains and limits, validated when a
//! [`FocController`](crate::FocController) is built; plus the tuned preset for the built-in motor.

use crate::deadtime::{DeadTimeCompensation, DeadTimeCompensator};
use crate::error::{check, non_negative, positive};
use crate::field_weakening::FieldWeakening;
use crate::pi::PiGains;
use crate::reference::{CurrentStrategy, LowSpeedCurrent};
use crate::svpwm::FRAC_1_SQRT_3;
use crate::tuning::{current_gains, current_loop_delay, speed_gains};
use pmsm_model::params::{InverterParams, MotorParams, chbeb2009::TABLE_III};
use pmsm_model::{FieldError, Real};

/// The motor as the controller believes it to be (it may differ from the real one).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Machine<T> {
    /// Stator resistance `Rs` (Ω).
    pub rs: T,
    /// d-axis inductance `Ld` (H).
    pub ld: T,
    /// q-axis inductance `Lq` (H).
    pub lq: T,
    /// Magnet flux linkage `ψf` (Wb, amplitude-invariant).
    pub psi_f: T,
    /// Pole pairs `np`.
    pub pole_pairs: T,
    /// Inertia `J` (kg m²), for tuning the speed loop.
    pub inertia: T,
}

impl<T: Real> Machine<T> {
    /// The controller's model taken from validated motor parameters.
    pub fn from_params(p: &MotorParams<T>) -> Self {
        Self {
            rs: p.rs(),
            ld: p.ld(),
            lq: p.lq(),
            psi_f: p.psi_f(),
            pole_pairs: p.np(),
            inertia: p.inertia(),
        }
    }

    /// Electrical acceleration per ampere of q current at `id = 0`, `1.5 np² ψf / J` (rad/s² per A).
    pub fn speed_plant_gain(&self) -> T {
        T::of(1.5) * self.pole_pairs * self.pole_pairs * self.psi_f / self.inertia
    }

    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        positive("machine.rs", self.rs)?;
        positive("machine.ld", self.ld)?;
        positive("machine.lq", self.lq)?;
        positive("machine.psi_f", self.psi_f)?;
        check("machine.pole_pairs", self.pole_pairs, |v| v >= T::one(), "finite and >= 1")?;
        positive("machine.inertia", self.inertia)?;
        Ok(())
    }
}

/// Bandwidth choices from which [`FocConfig::tuned`] computes the gains (see [`crate::tuning`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tuning<T> {
    /// Closed-loop bandwidth `ωc` of both current loops (rad/s).
    pub current_bandwidth: T,
    /// Symmetric-optimum spacing factor `a > 1` of the speed loop.
    pub speed_spacing: T,
}

impl<T: Real> Tuning<T> {
    /// The choice for Table III at `Ts = 500 µs`: `ωc = 1000 rad/s` (`ωc Ts = 0.5`, a 2 % settling in
    /// 8 samples = 4 ms) and `a = 4` (62° phase margin, speed crossover ≈ 197 rad/s).
    pub fn chbeb2009() -> Self {
        Self { current_bandwidth: T::of(1000.0), speed_spacing: T::of(4.0) }
    }
}

/// Everything a [`FocController`](crate::FocController) needs. Fields are public: build one, change
/// what you need, and let [`FocController::new`](crate::FocController::new) validate it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FocConfig<T> {
    /// Control sampling period `Ts` (s); the duties are held for one sample.
    pub sample_time: T,
    /// Nominal DC-link voltage `Vdc` (V). The dq PI's integrator clamps are sized for it and its
    /// voltage limit starts from it; from the first sample on, the modulator and the limit use the
    /// voltage measured at each sample ([`FocInput::dc_voltage`](crate::FocInput::dc_voltage)).
    pub dc_voltage: T,
    /// Radius of the voltage circle as a fraction of the linear limit `Vdc/√3`, in `(0, 2/√3]`.
    /// Up to 1 the modulator stays linear; above 1 the command may leave the inscribed circle and the
    /// modulator scales it onto the hexagon (over-modulation, with low-order harmonics).
    pub modulation_limit: T,
    /// The controller's model of the motor (decoupling, MTPA).
    pub machine: Machine<T>,
    /// d-axis current PI (V per A).
    pub current_d: PiGains<T>,
    /// q-axis current PI (V per A).
    pub current_q: PiGains<T>,
    /// Speed PI (A per electrical rad/s).
    pub speed: PiGains<T>,
    /// Current limit `Im` (A, peak phase current): bounds the speed loop output and current commands.
    pub max_current: T,
    /// How the current amplitude is split between d and q.
    pub strategy: CurrentStrategy,
    /// Angle advance `k_adv` in samples: the inverse Park uses `θ + k_adv ω Ts`. `0.5` when the
    /// duties apply from the sampling instant (the centre of the hold), `1.5` with one sample of
    /// computation delay. In `[0, 4]`.
    pub angle_advance: T,
    /// Divide the command by `sinc(ω Ts / 2)` so that the mean rotor-frame voltage over the hold
    /// equals the demand.
    pub hold_compensation: bool,
    /// Dead-time compensation of the duties ([`crate::deadtime`]); `None` (the default of every
    /// constructor here) leaves the duties as modulated.
    pub dead_time_compensation: Option<DeadTimeCompensation<T>>,
    /// Field weakening and MTPV above base speed ([`crate::field_weakening`]); `None` (the default of
    /// every constructor here) keeps the strategy's reference at every speed, and the outputs are then
    /// bit-for-bit those of a controller without it.
    pub field_weakening: Option<FieldWeakening<T>>,
    /// A negative d current held at low speed ([`LowSpeedCurrent`], for sensorless drives); `None`
    /// (the default of every constructor here) leaves the strategy's reference at every speed.
    pub low_speed_current: Option<LowSpeedCurrent<T>>,
}

impl<T: Real> FocConfig<T> {
    /// Gains by the rules of [`crate::tuning`] for `machine`, with `id = 0`, `k_adv = 0.5`, hold
    /// compensation on and the full linear range (`modulation_limit = 1`).
    pub fn tuned(
        machine: Machine<T>,
        dc_voltage: T,
        sample_time: T,
        max_current: T,
        tuning: Tuning<T>,
    ) -> Result<Self, FieldError> {
        machine.validate()?;
        let ts = positive("sample_time", sample_time)?;
        let wc = positive("current_bandwidth", tuning.current_bandwidth)?;
        let a = check("speed_spacing", tuning.speed_spacing, |v| v > T::one(), "finite and > 1")?;
        Ok(Self::from_valid_tuning(machine, dc_voltage, ts, max_current, wc, a))
    }

    fn from_valid_tuning(machine: Machine<T>, dc_voltage: T, ts: T, max_current: T, wc: T, a: T) -> Self {
        let t_sigma = current_loop_delay(ts, wc);
        Self {
            sample_time: ts,
            dc_voltage,
            modulation_limit: T::one(),
            machine,
            current_d: current_gains(machine.rs, machine.ld, ts, wc),
            current_q: current_gains(machine.rs, machine.lq, ts, wc),
            speed: speed_gains(machine.speed_plant_gain(), t_sigma, a),
            max_current,
            strategy: CurrentStrategy::ZeroD,
            angle_advance: T::of(0.5),
            hold_compensation: true,
            dead_time_compensation: None,
            field_weakening: None,
            low_speed_current: None,
        }
    }

    /// The built-in motor (Table III): `Ts = 500 µs`, `Vdc = 316 V`, `Im = 15 A`, tuned with
    /// [`Tuning::chbeb2009`], `id = 0` as in the paper.
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController};
    /// let cfg = FocConfig::<f32>::chbeb2009();
    /// assert_eq!(cfg.max_current, 15.0);
    /// assert!(FocController::new(cfg).is_ok());
    /// ```
    pub fn chbeb2009() -> Self {
        let t = Tuning::chbeb2009();
        Self::from_valid_tuning(
            Machine::from_params(&MotorParams::chbeb2009()),
            InverterParams::<T>::chbeb2009().dc_voltage(),
            T::of(TABLE_III.sampling_period),
            T::of(TABLE_III.max_phase_current),
            t.current_bandwidth,
            t.speed_spacing,
        )
    }

    /// The same configuration with another current strategy.
    pub fn with_strategy(mut self, strategy: CurrentStrategy) -> Self {
        self.strategy = strategy;
        self
    }

    /// The same configuration with dead-time compensation (`None` turns it off).
    ///
    /// ```
    /// use foc_controller::{DeadTimeCompensation, FocConfig, FocController};
    /// let dt = DeadTimeCompensation { dead_time: 1e-6, pwm_frequency: 5e3, current_band: 0.2 };
    /// let cfg = FocConfig::<f64>::chbeb2009().with_dead_time_compensation(Some(dt));
    /// assert!(FocController::new(cfg).is_ok());
    /// ```
    pub fn with_dead_time_compensation(mut self, settings: Option<DeadTimeCompensation<T>>) -> Self {
        self.dead_time_compensation = settings;
        self
    }

    /// The same configuration with field weakening (`None` turns it off).
    ///
    /// ```
    /// use foc_controller::{CurrentStrategy, FieldWeakening, FocConfig, FocController};
    /// let cfg = FocConfig::<f64>::chbeb2009()
    ///     .with_strategy(CurrentStrategy::Mtpa)
    ///     .with_field_weakening(Some(FieldWeakening::recommended()));
    /// assert!(FocController::new(cfg).is_ok());
    /// assert_eq!(cfg.with_field_weakening(None).field_weakening, None);
    /// ```
    pub fn with_field_weakening(mut self, settings: Option<FieldWeakening<T>>) -> Self {
        self.field_weakening = settings;
        self
    }

    /// The same configuration with a low-speed d current (`None` turns it off).
    ///
    /// ```
    /// use foc_controller::{FocConfig, FocController, LowSpeedCurrent};
    /// let cfg = FocConfig::<f64>::chbeb2009().with_low_speed_current(Some(LowSpeedCurrent::chbeb2009()));
    /// assert!(FocController::new(cfg).is_ok());
    /// let bad = cfg.with_low_speed_current(Some(LowSpeedCurrent { current: 20.0, speed: 300.0, ramp: 0.02 }));
    /// assert_eq!(FocController::new(bad).unwrap_err().field, "low_speed_current.current");
    /// ```
    pub fn with_low_speed_current(mut self, settings: Option<LowSpeedCurrent<T>>) -> Self {
        self.low_speed_current = settings;
        self
    }

    /// Checks every field (the gains are checked again by the PI constructors).
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        positive("sample_time", self.sample_time)?;
        positive("dc_voltage", self.dc_voltage)?;
        check(
            "modulation_limit",
            self.modulation_limit,
            |v| v > T::zero() && v <= T::of(2.0 * FRAC_1_SQRT_3),
            "in (0, 2/sqrt(3)]",
        )?;
        self.machine.validate()?;
        positive("max_current", self.max_current)?;
        check("angle_advance", self.angle_advance, |v| v >= T::zero() && v <= T::of(4.0), "in [0, 4]")?;
        let gains = [
            ("current_d.kp", self.current_d.kp),
            ("current_d.ki", self.current_d.ki),
            ("current_q.kp", self.current_q.kp),
            ("current_q.ki", self.current_q.ki),
            ("speed.kp", self.speed.kp),
            ("speed.ki", self.speed.ki),
        ];
        for (field, g) in gains {
            non_negative(field, g)?;
        }
        if let Some(dt) = self.dead_time_compensation {
            DeadTimeCompensator::new(dt)?;
        }
        if let Some(fw) = self.field_weakening {
            fw.validate(self.sample_time)?;
        }
        if let Some(l) = self.low_speed_current {
            l.validate(self.max_current).map_err(|e| e.within("low_speed_current"))?;
        }
        Ok(())
    }
}
