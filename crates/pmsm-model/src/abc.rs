//! The phase-frame (abc) model: a star-connected winding with floating neutral and rotor-position
//! dependent self and mutual inductances (linear magnetics).
//!
//! With phase axes at `φ = (0, 2π/3, −2π/3)`:
//! `Lkk = ls + L0 − L2 cos(2θ − 2φk)`, `Ljk = −L0/2 − L2 cos(2θ − φj − φk)` (j ≠ k), and the magnet
//! flux `ψm,k = ψf cos(θ − φk)`, so that `Ld = ls + 1.5 (L0 − L2)`, `Lq = ls + 1.5 (L0 + L2)`.
//! The neutral voltage is unknown, so the model is solved on line voltages with `ia + ib + ic = 0`:
//! two phase currents are the state. This is the model the pulse tests are derived on; it is checked
//! against the dq and αβ models to round-off.

use crate::Real;
use crate::frames::Abc;
use crate::params::MotorParams;

const PHI: [f64; 3] = [0.0, 2.0 * core::f64::consts::FRAC_PI_3, -2.0 * core::f64::consts::FRAC_PI_3];

/// The 3×3 inductance matrix `L(θ)` (H), rows and columns in phase order a, b, c.
pub fn inductance<T: Real>(p: &MotorParams<T>, theta: T) -> [[T; 3]; 3] {
    let (l0, l2) = (p.l0(), p.l2());
    core::array::from_fn(|j| {
        core::array::from_fn(|k| {
            let c = (theta + theta - T::of(PHI[j] + PHI[k])).cos();
            if j == k { p.leakage() + l0 - l2 * c } else { -l0 * T::of(0.5) - l2 * c }
        })
    })
}

/// `dL/dθ` (H/rad, electrical).
pub fn inductance_derivative<T: Real>(p: &MotorParams<T>, theta: T) -> [[T; 3]; 3] {
    let l2 = p.l2();
    core::array::from_fn(|j| {
        core::array::from_fn(|k| T::of(2.0) * l2 * (theta + theta - T::of(PHI[j] + PHI[k])).sin())
    })
}

/// Magnet flux linked by each phase, `ψf cos(θ − φk)` (Wb).
pub fn magnet_flux<T: Real>(p: &MotorParams<T>, theta: T) -> Abc<T> {
    let f = |k: usize| p.psi_f() * (theta - T::of(PHI[k])).cos();
    Abc::new(f(0), f(1), f(2))
}

/// `dψm/dθ = −ψf sin(θ − φk)` (Wb/rad).
pub fn magnet_flux_derivative<T: Real>(p: &MotorParams<T>, theta: T) -> Abc<T> {
    let f = |k: usize| -p.psi_f() * (theta - T::of(PHI[k])).sin();
    Abc::new(f(0), f(1), f(2))
}

fn mat_vec<T: Real>(m: &[[T; 3]; 3], x: &[T; 3]) -> [T; 3] {
    core::array::from_fn(|j| m[j][0] * x[0] + m[j][1] * x[1] + m[j][2] * x[2])
}

/// Phase flux linkages `L(θ) i + ψm(θ)` (Wb).
pub fn flux<T: Real>(p: &MotorParams<T>, i: Abc<T>, theta: T) -> Abc<T> {
    let l = mat_vec(&inductance(p, theta), &i.to_array());
    let m = magnet_flux(p, theta);
    Abc::new(l[0] + m.a, l[1] + m.b, l[2] + m.c)
}

/// `d(ia, ib, ic)/dt` for phase currents `i` (summing to zero), speed `omega`, angle `theta` and phase
/// voltages `v` (any common-mode part is rejected, as the floating neutral does).
pub fn current_derivative<T: Real>(p: &MotorParams<T>, i: Abc<T>, omega: T, theta: T, v: Abc<T>) -> Abc<T> {
    let l = inductance(p, theta);
    let dl_i = mat_vec(&inductance_derivative(p, theta), &i.to_array());
    let dm = magnet_flux_derivative(p, theta).to_array();
    let (iv, vv) = (i.to_array(), v.to_array());
    // Equations of phase a minus phase x (x = b, c) in the unknowns dia, dib, with dic = −dia − dib.
    let row = |x: usize| {
        let d: [T; 3] = core::array::from_fn(|k| l[0][k] - l[x][k]);
        let rhs = vv[0] - vv[x] - p.rs() * (iv[0] - iv[x]) - omega * (dl_i[0] - dl_i[x] + dm[0] - dm[x]);
        (d[0] - d[2], d[1] - d[2], rhs)
    };
    let (m11, m12, r1) = row(1);
    let (m21, m22, r2) = row(2);
    let det = m11 * m22 - m12 * m21;
    let dia = (r1 * m22 - m12 * r2) / det;
    let dib = (m11 * r2 - m21 * r1) / det;
    Abc::new(dia, dib, -dia - dib)
}

/// Electromagnetic torque from the co-energy, `np (½ iᵀ dL/dθ i + iᵀ dψm/dθ)` (N m).
pub fn torque<T: Real>(p: &MotorParams<T>, i: Abc<T>, theta: T) -> T {
    let iv = i.to_array();
    let dl_i = mat_vec(&inductance_derivative(p, theta), &iv);
    let dm = magnet_flux_derivative(p, theta).to_array();
    let e: T = (0..3).fold(T::zero(), |acc, k| acc + iv[k] * (T::of(0.5) * dl_i[k] + dm[k]));
    p.np() * e
}
