//! The rotor-frame (dq) model of the salient PMSM with linear magnetics, and the torque expression.
//!
//! `vd = Rs id + Ld did/dt − ω Lq iq`, `vq = Rs iq + Lq diq/dt + ω (Ld id + ψf)` in the
//! amplitude-invariant frame; it is the reference the αβ and abc formulations are checked against.

use crate::Real;
use crate::frames::Dq;
use crate::params::MotorParams;

/// `d(id, iq)/dt` for currents `i`, electrical speed `omega` and voltages `v` (linear magnetics).
#[inline]
pub fn current_derivative<T: Real>(p: &MotorParams<T>, i: Dq<T>, omega: T, v: Dq<T>) -> Dq<T> {
    Dq::new(
        (v.d - p.rs() * i.d + omega * p.lq() * i.q) / p.ld(),
        (v.q - p.rs() * i.q - omega * (p.ld() * i.d + p.psi_f())) / p.lq(),
    )
}

/// Steady-state currents at constant electrical speed `omega` under constant dq voltages `v`: the
/// phasor solution of the voltage equations with `d/dt = 0`.
pub fn steady_state_current<T: Real>(p: &MotorParams<T>, omega: T, v: Dq<T>) -> Dq<T> {
    // [Rs, −ω Lq; ω Ld, Rs] i = [vd, vq − ω ψf]
    let (r, wl_q, wl_d) = (p.rs(), omega * p.lq(), omega * p.ld());
    let rhs_q = v.q - omega * p.psi_f();
    let det = r * r + wl_q * wl_d;
    Dq::new((r * v.d + wl_q * rhs_q) / det, (r * rhs_q - wl_d * v.d) / det)
}

/// Electromagnetic torque `Te = 1.5 np (ψd iq − ψq id)` (N m) from dq flux linkages and currents; valid
/// for any magnetic model whose flux map does not depend on the rotor angle.
#[inline]
pub fn torque<T: Real>(p: &MotorParams<T>, psi: Dq<T>, i: Dq<T>) -> T {
    T::of(1.5) * p.np() * (psi.d * i.q - psi.q * i.d)
}

/// Torque of the linear machine, `1.5 np (ψf iq + (Ld − Lq) id iq)` (N m).
#[inline]
pub fn torque_linear<T: Real>(p: &MotorParams<T>, i: Dq<T>) -> T {
    T::of(1.5) * p.np() * (p.psi_f() * i.q + (p.ld() - p.lq()) * i.d * i.q)
}
