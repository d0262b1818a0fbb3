//! Magnetic models: the map between dq flux linkages and dq currents.
//!
//! The simulator integrates flux linkages (the true state of a magnetic circuit) and asks a
//! [`MagneticModel`] for the currents, so any monotone flux–current map can be plugged in: the
//! [`Linear`] model (constant `Ld`, `Lq`), the [`SaturatingD`] d-axis saturation with magnet bias that the
//! long-pulse polarity test needs, or a user-supplied one. Flux linkages include the magnet's `ψf`
//! on the d axis; the frame is the amplitude-invariant dq frame.

use crate::Real;
use crate::error::{FieldError, positive};
use crate::frames::Dq;
use crate::params::MotorParams;

/// A flux–current map in the rotor frame. Implementations must be invertible (`current` and `flux`
/// inverse of each other) and conservative (`id` a function of `ψd` only and `iq` of `ψq` only, or more
/// generally the gradient of [`MagneticModel::energy`]).
pub trait MagneticModel<T: Real> {
    /// dq currents for the total dq flux linkages `psi` (magnet included).
    fn current(&self, psi: Dq<T>) -> Dq<T>;
    /// dq flux linkages for the dq currents `i` (the inverse of [`MagneticModel::current`]).
    fn flux(&self, i: Dq<T>) -> Dq<T>;
    /// Field energy `1.5 ∫ (id dψd + iq dψq)` from the no-current state to `psi` (J), so that
    /// `dW/dt = 1.5 (id dψd/dt + iq dψq/dt)` in the power balance.
    fn energy(&self, psi: Dq<T>) -> T;
    /// Incremental inductances `(∂ψd/∂id, ∂ψq/∂iq)` at `psi` (H).
    fn incremental_inductance(&self, psi: Dq<T>) -> Dq<T>;
    /// The same iron with a magnet of flux `psi_f` (Wb, the d flux at zero current): a magnet that has
    /// warmed or cooled. The default refuses, for a model that has no magnet flux to change.
    ///
    /// # Errors
    /// `psi_f` not finite and positive, or a model that cannot change its magnet.
    fn with_magnet_flux(&self, psi_f: T) -> Result<Self, FieldError>
    where
        Self: Sized,
    {
        Err(FieldError::new("psi_f", psi_f.to_f64(), "a magnetic model whose magnet flux can change"))
    }
}

/// Constant inductances: `ψd = Ld id + ψf`, `ψq = Lq iq`.
///
/// The currents are the fluxes times reciprocal inductances kept from construction (within an ulp of
/// the quotients): a division's latency is that of three multiplications, and the simulator's stages
/// wait for this one in turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linear<T> {
    ld: T,
    lq: T,
    psi_f: T,
    inv_ld: T,
    inv_lq: T,
}

impl<T: Real> Linear<T> {
    /// The linear magnetics of a motor.
    pub fn new(params: &MotorParams<T>) -> Self {
        let (ld, lq) = (params.ld(), params.lq());
        Self { ld, lq, psi_f: params.psi_f(), inv_ld: T::one() / ld, inv_lq: T::one() / lq }
    }
}

impl<T: Real> MagneticModel<T> for Linear<T> {
    #[inline]
    fn current(&self, psi: Dq<T>) -> Dq<T> {
        Dq::new((psi.d - self.psi_f) * self.inv_ld, psi.q * self.inv_lq)
    }
    #[inline]
    fn flux(&self, i: Dq<T>) -> Dq<T> {
        Dq::new(self.ld * i.d + self.psi_f, self.lq * i.q)
    }
    fn energy(&self, psi: Dq<T>) -> T {
        let i = self.current(psi);
        T::of(0.75) * (self.ld * i.d * i.d + self.lq * i.q * i.q)
    }
    fn incremental_inductance(&self, _psi: Dq<T>) -> Dq<T> {
        Dq::new(self.ld, self.lq)
    }
    fn with_magnet_flux(&self, psi_f: T) -> Result<Self, FieldError> {
        Ok(Self { psi_f: positive("psi_f", psi_f)?, ..*self })
    }
}

/// d-axis saturation with magnet bias; the q axis stays linear.
///
/// `id(ψd) = A u + B u^N − (A + B)` with `u = ψd / ψf`, so `id = 0` at `ψd = ψf` and the incremental
/// inductance there is `ψf / (A + N B)`. Current that adds to the magnet flux (`u > 1`) drives the
/// `u^N` term up and saturates the iron; current that opposes it (`u < 1`) sees an almost linear
/// characteristic. `A, B > 0` make the map strictly increasing, hence invertible.
///
/// As in [`Linear`], `u` and `iq` are the fluxes times reciprocals kept from construction.
///
/// A magnet of another flux ([`MagneticModel::with_magnet_flux`]) keeps the iron's curve and shifts
/// the magnet's share of the MMF: `id(ψd) = A u + B u^N − (A k + B k^N)` with `k = ψf' / ψf`, so that
/// `id = 0` at `ψd = ψf'`. A weaker (hotter) magnet saturates the iron less, and the incremental `Ld`
/// at no current rises a little (+2 % for `ψf` −10 % on the built-in motor) rather than falling with
/// `ψf`, as scaling `u` by the new flux would make it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SaturatingD<T> {
    a: T,
    b: T,
    n: i32,
    /// The flux the iron's curve is written in (the motor's `ψf`).
    psi_f: T,
    lq: T,
    inv_psi_f: T,
    inv_lq: T,
    /// `k`: the magnet's flux over `ψf`.
    magnet: T,
    /// `A k + B k^N`: the magnet's MMF as a d current (A).
    offset: T,
}

/// Exponent `N` of the saturation term used by the built-in calibration.
pub const SATURATION_EXPONENT: i32 = 5;

impl<T: Real> SaturatingD<T> {
    /// Builds the model from its coefficients `A`, `B` (A), exponent `N ≥ 2`, and the motor's `ψf`, `Lq`.
    pub fn new(a: T, b: T, n: i32, params: &MotorParams<T>) -> Result<Self, FieldError> {
        if n < 2 {
            return Err(FieldError::new("n", f64::from(n), ">= 2"));
        }
        Ok(Self::of(positive("a", a)?, positive("b", b)?, n, params))
    }

    /// The model with `A + N B = ψf / Ld`, i.e. the incremental d inductance at `ψd = ψf` equals the
    /// motor's `Ld`, and the given `B`.
    pub fn with_ld_and_b(params: &MotorParams<T>, b: T, n: i32) -> Result<Self, FieldError> {
        let a = params.psi_f() / params.ld() - T::of(f64::from(n)) * b;
        Self::new(a, b, n, params)
    }

    /// The calibration of the built-in Table III motor (see [`calibrate_b`] and `docs/models.md`):
    /// incremental `Ld` at `ψd = ψf` equals 5.47 mH, and a 300 µs (100) pulse from 316 V at θ = 0 peaks at
    /// `2 Tr / Kt` = 14.317 A.
    pub fn chbeb2009() -> Self {
        let params = MotorParams::<T>::chbeb2009();
        let b = T::of(CHBEB2009_B);
        let a = params.psi_f() / params.ld() - T::of(f64::from(SATURATION_EXPONENT)) * b;
        Self::of(a, b, SATURATION_EXPONENT, &params)
    }

    /// The model with checked coefficients.
    fn of(a: T, b: T, n: i32, params: &MotorParams<T>) -> Self {
        let (psi_f, lq) = (params.psi_f(), params.lq());
        let (inv_psi_f, inv_lq) = (T::one() / psi_f, T::one() / lq);
        Self { a, b, n, psi_f, lq, inv_psi_f, inv_lq, magnet: T::one(), offset: a + b }
    }

    /// Coefficient `A` (A).
    pub fn a(&self) -> T {
        self.a
    }
    /// Coefficient `B` (A).
    pub fn b(&self) -> T {
        self.b
    }
    /// Exponent `N`.
    pub fn exponent(&self) -> i32 {
        self.n
    }

    fn id_of_u(&self, u: T) -> T {
        self.a * u + self.b * powi(u, self.n) - self.offset
    }

    fn did_du(&self, u: T) -> T {
        self.a + T::of(f64::from(self.n)) * self.b * powi(u, self.n - 1)
    }

    /// `u = ψd/ψf` with `id(u) = id`, by Newton's method safeguarded by bisection (the map is strictly
    /// increasing, so a bracket always exists).
    fn u_of_id(&self, id: T) -> T {
        let f = |u: T| self.id_of_u(u) - id;
        let mut lo = -T::one();
        let mut hi = T::one() + T::one();
        while f(lo) > T::zero() {
            lo = lo + lo;
        }
        while f(hi) < T::zero() {
            hi = hi + hi;
        }
        let mut u = self.magnet + id / self.did_du(self.magnet);
        if !(u > lo && u < hi) {
            u = (lo + hi) * T::of(0.5);
        }
        for _ in 0..100 {
            let fu = f(u);
            if fu > T::zero() {
                hi = u;
            } else {
                lo = u;
            }
            let mut next = u - fu / self.did_du(u);
            if !(next > lo && next < hi) {
                next = (lo + hi) * T::of(0.5);
            }
            if (next - u).abs() <= T::epsilon() * (T::one() + u.abs()) {
                return next;
            }
            u = next;
        }
        u
    }
}

/// `u^n` by binary powering: the multiplications, in their order, of the library routine that
/// `powi` calls for an exponent known only at run time (`__powidf2`), so the values are the same.
/// Inlined, it saves the simulator's stages that call and the spills of every vector register around
/// it; starting from the lowest power used rather than from 1 saves a multiplication (`1 · x` is `x`).
#[inline]
fn powi<T: Real>(mut u: T, n: i32) -> T {
    let mut e = n.unsigned_abs();
    if e == 0 {
        return T::one();
    }
    while e & 1 == 0 {
        u = u * u;
        e >>= 1;
    }
    let mut r = u;
    e >>= 1;
    while e != 0 {
        u = u * u;
        if e & 1 == 1 {
            r = r * u;
        }
        e >>= 1;
    }
    if n < 0 { T::one() / r } else { r }
}

/// `B` of the built-in calibration (A), reproduced by [`calibrate_b`] in the tests.
pub const CHBEB2009_B: f64 = 0.131_633_837_52;

impl<T: Real> MagneticModel<T> for SaturatingD<T> {
    #[inline]
    fn current(&self, psi: Dq<T>) -> Dq<T> {
        Dq::new(self.id_of_u(psi.d * self.inv_psi_f), psi.q * self.inv_lq)
    }
    fn flux(&self, i: Dq<T>) -> Dq<T> {
        Dq::new(self.u_of_id(i.d) * self.psi_f, self.lq * i.q)
    }
    fn energy(&self, psi: Dq<T>) -> T {
        let u = psi.d * self.inv_psi_f;
        let k = self.magnet;
        let n1 = T::of(f64::from(self.n + 1));
        let wd = self.psi_f
            * (self.a * (u * u - k * k) * T::of(0.5)
                + self.b * (powi(u, self.n + 1) - powi(k, self.n + 1)) / n1
                - self.offset * (u - k));
        let iq = psi.q * self.inv_lq;
        T::of(1.5) * wd + T::of(0.75) * self.lq * iq * iq
    }
    fn incremental_inductance(&self, psi: Dq<T>) -> Dq<T> {
        Dq::new(self.psi_f / self.did_du(psi.d * self.inv_psi_f), self.lq)
    }
    fn with_magnet_flux(&self, psi_f: T) -> Result<Self, FieldError> {
        let k = positive("psi_f", psi_f)? * self.inv_psi_f;
        Ok(Self { magnet: k, offset: self.a * k + self.b * powi(k, self.n), ..*self })
    }
}

/// Finds `B` such that a d-axis voltage pulse `vd` of length `duration` on the stopped motor (starting
/// from zero current) ends at `target_peak` amperes of `id`, with `A + N B = ψf / Ld`.
///
/// The pulse is integrated on `dψd/dt = vd − Rs id(ψd)` with RK4 (`steps` steps), and `B` is found by
/// bisection in `(0, ψf / (N Ld))`. Returns `None` when the target lies outside what that range can give.
pub fn calibrate_b<T: Real>(
    params: &MotorParams<T>,
    vd: T,
    duration: T,
    target_peak: T,
    n: i32,
    steps: usize,
) -> Option<T> {
    let peak = |b: T| -> Option<T> {
        let model = SaturatingD::with_ld_and_b(params, b, n).ok()?;
        let h = duration / T::of(steps as f64);
        let f = |psi: T| vd - params.rs() * model.id_of_u(psi / params.psi_f());
        let mut psi = params.psi_f();
        for _ in 0..steps {
            let k1 = f(psi);
            let k2 = f(psi + k1 * h * T::of(0.5));
            let k3 = f(psi + k2 * h * T::of(0.5));
            let k4 = f(psi + k3 * h);
            psi = psi + (k1 + (k2 + k3) * T::of(2.0) + k4) * h * T::of(1.0 / 6.0);
        }
        Some(model.id_of_u(psi / params.psi_f()))
    };
    let b_max = params.psi_f() / (params.ld() * T::of(f64::from(n)));
    let (mut lo, mut hi) = (b_max * T::of(1e-9), b_max * (T::one() - T::of(1e-9)));
    if peak(lo)? > target_peak || peak(hi)? < target_peak {
        return None;
    }
    for _ in 0..200 {
        let mid = (lo + hi) * T::of(0.5);
        if peak(mid)? < target_peak {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= T::epsilon() * hi {
            break;
        }
    }
    Some((lo + hi) * T::of(0.5))
}

#[cfg(test)]
mod tests {
    use super::powi;

    /// The inlined powering is bit for bit the `powi` it replaces, in both precisions.
    #[test]
    fn powi_is_the_library_powi() {
        for k in 0..2000 {
            let u = -3.0 + 6.0 * f64::from(k) / 1999.0 + 1e-3 * f64::from(k % 7);
            for n in -3..12 {
                assert_eq!(powi(u, n).to_bits(), num_traits::Float::powi(u, n).to_bits(), "{u}^{n}");
                let u32 = u as f32;
                assert_eq!(powi(u32, n).to_bits(), num_traits::Float::powi(u32, n).to_bits(), "{u32}^{n}");
            }
        }
    }
}
