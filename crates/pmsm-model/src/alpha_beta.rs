//! The stationary-frame (αβ) model of the salient PMSM with linear magnetics: the EKF's state model.
//!
//! With `Σ = (Ld + Lq)/2` and `Δ = (Ld − Lq)/2` the flux is `ψ = L(θ) i + ψf (cos θ, sin θ)` with
//! `L(θ) = Σ I + Δ [[cos 2θ, sin 2θ], [sin 2θ, −cos 2θ]]`, and `v = Rs i + dψ/dt` gives
//! `L(θ) di/dt = v − Rs i − ω L'(θ) i − ω ψf (−sin θ, cos θ)` with `L' = dL/dθ`.
//! The inverse `L⁻¹ = (Σ I − Δ [[cos 2θ, sin 2θ], [sin 2θ, −cos 2θ]]) / (Ld Lq)` is explicit, so the
//! derivative needs no rotation into dq — which makes it an independent check of the dq model.

use crate::Real;
use crate::frames::AlphaBeta;
use crate::params::MotorParams;

/// `d(iα, iβ)/dt` for currents `i`, speed `omega`, angle `theta` and voltages `v` (linear magnetics).
#[inline]
pub fn current_derivative<T: Real>(
    p: &MotorParams<T>,
    i: AlphaBeta<T>,
    omega: T,
    theta: T,
    v: AlphaBeta<T>,
) -> AlphaBeta<T> {
    let sigma = (p.ld() + p.lq()) * T::of(0.5);
    let delta = (p.ld() - p.lq()) * T::of(0.5);
    let (s2, c2) = (theta + theta).sin_cos();
    let (s1, c1) = theta.sin_cos();
    let two_delta = delta + delta;
    // L'(θ) i = 2Δ [[−sin 2θ, cos 2θ], [cos 2θ, sin 2θ]] i
    let dl_i_a = two_delta * (-s2 * i.alpha + c2 * i.beta);
    let dl_i_b = two_delta * (c2 * i.alpha + s2 * i.beta);
    let ra = v.alpha - p.rs() * i.alpha - omega * (dl_i_a - p.psi_f() * s1);
    let rb = v.beta - p.rs() * i.beta - omega * (dl_i_b + p.psi_f() * c1);
    let inv_det = T::one() / (p.ld() * p.lq());
    AlphaBeta::new(
        ((sigma - delta * c2) * ra - delta * s2 * rb) * inv_det,
        (-delta * s2 * ra + (sigma + delta * c2) * rb) * inv_det,
    )
}

/// Stator flux linkage `L(θ) i + ψf (cos θ, sin θ)` (Wb).
#[inline]
pub fn flux<T: Real>(p: &MotorParams<T>, i: AlphaBeta<T>, theta: T) -> AlphaBeta<T> {
    let sigma = (p.ld() + p.lq()) * T::of(0.5);
    let delta = (p.ld() - p.lq()) * T::of(0.5);
    let (s2, c2) = (theta + theta).sin_cos();
    let (s1, c1) = theta.sin_cos();
    AlphaBeta::new(
        (sigma + delta * c2) * i.alpha + delta * s2 * i.beta + p.psi_f() * c1,
        delta * s2 * i.alpha + (sigma - delta * c2) * i.beta + p.psi_f() * s1,
    )
}

/// Torque from αβ quantities, `1.5 np (ψα iβ − ψβ iα)` (N m).
#[inline]
pub fn torque<T: Real>(p: &MotorParams<T>, i: AlphaBeta<T>, theta: T) -> T {
    let psi = flux(p, i, theta);
    T::of(1.5) * p.np() * (psi.alpha * i.beta - psi.beta * i.alpha)
}
