//! Motor and inverter parameters, validated at construction, and the built-in motor preset.
//!
//! Every model of the crate takes a [`MotorParams`], which can only exist with finite, physically
//! meaningful values: validation happens once here so the integration hot path stays lean.

use crate::Real;
use crate::error::{FieldError, non_negative, positive};

/// Electrical and mechanical parameters of a salient-pole PMSM in the amplitude-invariant dq frame.
///
/// Fields are read-only after [`MotorParams::new`] validated them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorParams<T> {
    pole_pairs: u32,
    rs: T,
    ld: T,
    lq: T,
    psi_f: T,
    inertia: T,
    friction: T,
    leakage: T,
}

/// Unvalidated inputs of [`MotorParams::new`], named so that call sites read like a data sheet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorSpec<T> {
    /// Pole pairs `np` (≥ 1).
    pub pole_pairs: u32,
    /// Stator phase resistance `Rs` (Ω).
    pub rs: T,
    /// d-axis (magnet axis) synchronous inductance `Ld` (H).
    pub ld: T,
    /// q-axis synchronous inductance `Lq` (H).
    pub lq: T,
    /// Magnet flux linkage `ψf` (Wb, peak, amplitude-invariant frame).
    pub psi_f: T,
    /// Rotor plus load inertia `J` (kg m²).
    pub inertia: T,
    /// Viscous friction `f` on the mechanical speed (N m s/rad), `≥ 0`.
    pub friction: T,
    /// Phase leakage inductance `ls` (H), `0 ≤ ls < min(Ld, Lq)`. It only splits `Ld`, `Lq` into the
    /// abc self/mutual terms; with a floating neutral it does not change any current.
    pub leakage: T,
}

impl<T: Real> MotorParams<T> {
    /// Validates a specification.
    ///
    /// ```
    /// use pmsm_model::params::{MotorParams, MotorSpec};
    /// let mut spec = MotorParams::<f64>::chbeb2009().spec();
    /// spec.rs = -1.0;
    /// let err = MotorParams::new(spec).unwrap_err();
    /// assert_eq!(err.field, "rs");
    /// assert_eq!(err.value, -1.0);
    /// ```
    pub fn new(spec: MotorSpec<T>) -> Result<Self, FieldError> {
        if spec.pole_pairs == 0 {
            return Err(FieldError::new("pole_pairs", 0.0, ">= 1"));
        }
        let ld = positive("ld", spec.ld)?;
        let lq = positive("lq", spec.lq)?;
        let leakage = non_negative("leakage", spec.leakage)?;
        if leakage >= ld.min(lq) {
            return Err(FieldError::new("leakage", leakage.to_f64(), "smaller than min(ld, lq)"));
        }
        Ok(Self {
            pole_pairs: spec.pole_pairs,
            rs: positive("rs", spec.rs)?,
            ld,
            lq,
            psi_f: positive("psi_f", spec.psi_f)?,
            inertia: positive("inertia", spec.inertia)?,
            friction: non_negative("friction", spec.friction)?,
            leakage,
        })
    }

    /// The motor of the source paper (Chbeb et al. 2009, Table III), with `ψf = Kt / (1.5 np)`.
    pub fn chbeb2009() -> Self {
        let t = chbeb2009::TABLE_III;
        Self {
            pole_pairs: t.pole_pairs,
            rs: T::of(t.rs),
            ld: T::of(t.ld),
            lq: T::of(t.lq),
            psi_f: T::of(t.psi_f()),
            inertia: T::of(t.inertia),
            friction: T::of(t.friction),
            leakage: T::zero(),
        }
    }

    /// The specification these parameters were built from (to modify and re-validate).
    pub fn spec(&self) -> MotorSpec<T> {
        MotorSpec {
            pole_pairs: self.pole_pairs,
            rs: self.rs,
            ld: self.ld,
            lq: self.lq,
            psi_f: self.psi_f,
            inertia: self.inertia,
            friction: self.friction,
            leakage: self.leakage,
        }
    }

    /// The same motor in another scalar type.
    pub fn cast<U: Real>(&self) -> MotorParams<U> {
        MotorParams {
            pole_pairs: self.pole_pairs,
            rs: U::of(self.rs.to_f64()),
            ld: U::of(self.ld.to_f64()),
            lq: U::of(self.lq.to_f64()),
            psi_f: U::of(self.psi_f.to_f64()),
            inertia: U::of(self.inertia.to_f64()),
            friction: U::of(self.friction.to_f64()),
            leakage: U::of(self.leakage.to_f64()),
        }
    }

    /// Pole pairs `np`.
    pub fn pole_pairs(&self) -> u32 {
        self.pole_pairs
    }
    /// Pole pairs as a scalar.
    pub fn np(&self) -> T {
        T::of(f64::from(self.pole_pairs))
    }
    /// Stator resistance `Rs` (Ω).
    pub fn rs(&self) -> T {
        self.rs
    }
    /// d-axis inductance `Ld` (H).
    pub fn ld(&self) -> T {
        self.ld
    }
    /// q-axis inductance `Lq` (H).
    pub fn lq(&self) -> T {
        self.lq
    }
    /// Magnet flux linkage `ψf` (Wb).
    pub fn psi_f(&self) -> T {
        self.psi_f
    }
    /// Inertia `J` (kg m²).
    pub fn inertia(&self) -> T {
        self.inertia
    }
    /// Viscous friction `f` (N m s/rad on Ω).
    pub fn friction(&self) -> T {
        self.friction
    }
    /// Leakage inductance `ls` (H).
    pub fn leakage(&self) -> T {
        self.leakage
    }
    /// Torque constant `Kt = 1.5 np ψf` (N m per A of peak q current).
    pub fn torque_constant(&self) -> T {
        T::of(1.5) * self.np() * self.psi_f
    }
    /// Mean phase inductance term `L0` of the abc model: `Ld + Lq = 2 ls + 3 L0`.
    pub fn l0(&self) -> T {
        ((self.ld + self.lq) * T::of(0.5) - self.leakage) * T::of(2.0 / 3.0)
    }
    /// Saliency term `L2` of the abc model: `Lq − Ld = 3 L2` (positive when `Lq > Ld`).
    pub fn l2(&self) -> T {
        (self.lq - self.ld) * T::of(1.0 / 3.0)
    }
}

/// Two-level inverter parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InverterParams<T> {
    dc_voltage: T,
    pwm_frequency: T,
    dead_time: T,
}

impl<T: Real> InverterParams<T> {
    /// Validates DC-link voltage (V), PWM frequency (Hz) and dead time (s, `0 ≤ td < half period`).
    ///
    /// ```
    /// use pmsm_model::params::InverterParams;
    /// assert!(InverterParams::new(316.0, 5e3, 2e-6).is_ok());
    /// assert_eq!(InverterParams::new(316.0, 5e3, 1e-3).unwrap_err().field, "dead_time");
    /// ```
    pub fn new(dc_voltage: T, pwm_frequency: T, dead_time: T) -> Result<Self, FieldError> {
        let dc_voltage = positive("dc_voltage", dc_voltage)?;
        let pwm_frequency = positive("pwm_frequency", pwm_frequency)?;
        let dead_time = non_negative("dead_time", dead_time)?;
        if dead_time * pwm_frequency * T::of(2.0) >= T::one() {
            return Err(FieldError::new("dead_time", dead_time.to_f64(), "shorter than half a PWM period"));
        }
        Ok(Self { dc_voltage, pwm_frequency, dead_time })
    }

    /// The paper's inverter: 316 V DC link, 5 kHz PWM, no dead time.
    pub fn chbeb2009() -> Self {
        let t = chbeb2009::TABLE_III;
        Self { dc_voltage: T::of(t.dc_voltage), pwm_frequency: T::of(t.pwm_frequency), dead_time: T::zero() }
    }

    /// DC-link voltage `Vdc` (V).
    pub fn dc_voltage(&self) -> T {
        self.dc_voltage
    }
    /// PWM carrier frequency `fc` (Hz).
    pub fn pwm_frequency(&self) -> T {
        self.pwm_frequency
    }
    /// PWM period `1 / fc` (s).
    pub fn pwm_period(&self) -> T {
        T::one() / self.pwm_frequency
    }
    /// Dead time per switching edge (s).
    pub fn dead_time(&self) -> T {
        self.dead_time
    }
}

/// The source paper's data (Chbeb et al. 2009, Table III), as printed, plus the derived magnet flux.
pub mod chbeb2009 {
    /// Table III of the paper plus the drive settings used throughout it.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct TableIii {
        /// Pole pairs `np`.
        pub pole_pairs: u32,
        /// Stator resistance (Ω).
        pub rs: f64,
        /// d-axis inductance (H).
        pub ld: f64,
        /// q-axis inductance (H).
        pub lq: f64,
        /// Maximum (peak) phase current `Im` (A).
        pub max_phase_current: f64,
        /// Rated torque `Tr` (N m).
        pub rated_torque: f64,
        /// Maximum speed (mechanical rpm).
        pub max_speed_rpm: f64,
        /// Torque constant `Kt` (N m per A of peak phase current).
        pub torque_constant: f64,
        /// Inertia `J` (kg m²).
        pub inertia: f64,
        /// Viscous friction `f` (N m s/rad).
        pub friction: f64,
        /// DC-link voltage (V).
        pub dc_voltage: f64,
        /// PWM frequency `fc` (Hz).
        pub pwm_frequency: f64,
        /// Control sampling period `Ts` (s).
        pub sampling_period: f64,
        /// Short (non-saturating) pulse `Tc` (s).
        pub short_pulse: f64,
        /// Long (saturating) pulse `TL` (s).
        pub long_pulse: f64,
    }

    impl TableIii {
        /// `ψf = Kt / (1.5 np)` in the amplitude-invariant frame (Wb).
        pub fn psi_f(&self) -> f64 {
            self.torque_constant / (1.5 * f64::from(self.pole_pairs))
        }
        /// Rated q current `Tr / Kt` (A).
        pub fn rated_current(&self) -> f64 {
            self.rated_torque / self.torque_constant
        }
    }

    /// The values as printed in the paper.
    pub const TABLE_III: TableIii = TableIii {
        pole_pairs: 5,
        rs: 1.4,
        ld: 0.00547,
        lq: 0.00758,
        max_phase_current: 15.0,
        rated_torque: 3.3,
        max_speed_rpm: 4000.0,
        torque_constant: 0.461,
        inertia: 2.9e-3,
        friction: 8.6e-4,
        dc_voltage: 316.0,
        pwm_frequency: 5000.0,
        sampling_period: 500e-6,
        short_pulse: 30e-6,
        long_pulse: 300e-6,
    };
}
