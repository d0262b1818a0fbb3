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
    Rotor::of(p).speed_derivative(te, omega, load)
}

/// The rotor's mechanical constants as [`speed_derivative`] uses them, kept as reciprocals: a
/// simulator that evaluates the derivative four times per sub-step, each waiting for the torque, then
/// multiplies where it would divide twice.
///
/// ```
/// use pmsm_model::mechanics::{Load, Rotor, speed_derivative};
/// use pmsm_model::params::MotorParams;
/// let p = MotorParams::<f64>::chbeb2009();
/// let load = Load::proportional(3.3, 1000.0);
/// assert_eq!(Rotor::of(&p).speed_derivative(2.0, 300.0, &load), speed_derivative(&p, 2.0, 300.0, &load));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotor<T> {
    /// `1 / np`.
    inv_np: T,
    /// `np / J` (1/(kg m²)).
    np_over_inertia: T,
    /// Viscous friction `f` (N m s/rad).
    friction: T,
}

impl<T: Real> Rotor<T> {
    /// The constants of motor `p`.
    #[inline]
    pub fn of(p: &MotorParams<T>) -> Self {
        Self { inv_np: T::one() / p.np(), np_over_inertia: p.np() / p.inertia(), friction: p.friction() }
    }

    /// `dω/dt` (electrical rad/s²) for electromagnetic torque `te` (N m) at electrical speed `omega`
    /// under `load`: `np (Te − TL(Ω) − f Ω) / J` with `Ω = ω / np`.
    #[inline]
    pub fn speed_derivative(&self, te: T, omega: T, load: &Load<T>) -> T {
        let omega_mech = omega * self.inv_np;
        (te - load.torque(omega_mech) - self.friction * omega_mech) * self.np_over_inertia
    }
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
