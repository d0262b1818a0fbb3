//! The rotor's mechanical model: `J dΩ/dt = Te − TL − f Ω`, `dθ/dt = ω = np Ω`.

use crate::Real;
use crate::params::MotorParams;

/// Load torque `TL = constant + viscous · Ω` (N m), with `Ω` the mechanical speed. A positive
/// `viscous` coefficient opposes motion in both directions; `constant` acts like gravity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Load<T> {
    /// Constant torque (N m).
    pub constant: T,
    /// Torque per mechanical rad/s (N m s/rad).
    pub viscous: T,
}

impl<T: Real> Load<T> {
    /// No load.
    pub fn none() -> Self {
        Self { constant: T::zero(), viscous: T::zero() }
    }

    /// A constant load torque.
    pub fn constant(torque: T) -> Self {
        Self { constant: torque, viscous: T::zero() }
    }

    /// A load that reaches `torque` at mechanical speed `speed_rpm` and is proportional to speed.
    pub fn proportional(torque: T, speed_rpm: T) -> Self {
        Self { constant: T::zero(), viscous: torque / (speed_rpm * T::PI() / T::of(30.0)) }
    }

    /// The load torque at mechanical speed `omega_mech` (rad/s).
    #[inline]
    pub fn torque(&self, omega_mech: T) -> T {
        self.constant + self.viscous * omega_mech
    }
}

/// `dω/dt` of the electrical speed for electromagnetic torque `te` and load `load`.
#[inline]
pub fn speed_derivative<T: Real>(p: &MotorParams<T>, te: T, omega: T, load: &Load<T>) -> T {
    let np = p.np();
    let omega_mech = omega / np;
    np * (te - load.torque(omega_mech) - p.friction() * omega_mech) / p.inertia()
}

/// Electrical rad/s from mechanical rpm.
#[inline]
pub fn rpm_to_electrical<T: Real>(p: &MotorParams<T>, rpm: T) -> T {
    rpm * T::PI() / T::of(30.0) * p.np()
}

/// Mechanical rpm from electrical rad/s.
#[inline]
pub fn electrical_to_rpm<T: Real>(p: &MotorParams<T>, omega: T) -> T {
    omega / p.np() * T::of(30.0) / T::PI()
}
