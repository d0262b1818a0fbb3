//! Magnetic models: the map between dq flux linkages and dq currents.
//!
//! The simulator integrates flux linkages (the true state of a magnetic circuit) and asks a
//! [`MagneticModel`] for the currents, so any monotone flux–current map can be plugged in: the
//! [`Linear`] model (constant `Ld`, `Lq`), the [`SaturatingD`] d-axis saturation with magnet bias that the
//! long-pulse polarity test needs, [`CrossSaturating`] (that saturation with the axes coupled, which
//! turns the saliency axis under load), or a user-supplied one. Flux linkages include the magnet's `ψf`
//! on the d axis; the frame is the amplitude-invariant dq frame.

use crate::Real;
use crate::error::{FieldError, check, positive};
use crate::frames::Dq;
use crate::params::MotorParams;
use crate::params::chbeb2009::TABLE_III;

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
    /// Mutual incremental inductance `∂ψd/∂iq` at `psi` (H), which equals `∂ψq/∂id` for a conservative
    /// map (Maxwell's reciprocity: both are second derivatives of one co-energy). Zero, the default,
    /// for a map without cross-saturation.
    fn incremental_mutual_inductance(&self, psi: Dq<T>) -> T {
        let _ = psi;
        T::zero()
    }
    /// Angle (rad, electrical, in `(−π/4, π/4]`) from the d axis to the principal axis of the incremental
    /// inductance matrix `[[Ld, M], [M, Lq]]` nearest it: the axis a high-frequency injection locks to.
    ///
    /// The principal axes lie at `½ atan2(2M, Ld − Lq)` (the larger inductance's) and 90° from it; the
    /// one nearest d is `½ atan(2M / (Ld − Lq))`. Zero without cross-saturation (`M = 0`).
    ///
    /// ```
    /// use pmsm_model::frames::Dq;
    /// use pmsm_model::magnetics::{CrossSaturating, MagneticModel, SaturatingD};
    /// assert_eq!(SaturatingD::<f64>::chbeb2009().saliency_axis_shift(Dq::new(0.07, 0.05)), 0.0);
    /// let m = CrossSaturating::<f64>::chbeb2009();
    /// let loaded = m.flux(Dq::new(0.0, 7.158));
    /// assert!((m.saliency_axis_shift(loaded).to_degrees() - 5.0).abs() < 0.1);
    /// ```
    fn saliency_axis_shift(&self, psi: Dq<T>) -> T {
        let l = self.incremental_inductance(psi);
        let (y, x) = (self.incremental_mutual_inductance(psi) * T::of(2.0), l.d - l.q);
        // `atan2` on the right half-plane gives the axis nearest d whichever inductance is larger.
        let (y, x) = if x < T::zero() { (-y, -x) } else { (y, x) };
        T::of(0.5) * y.atan2(x)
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
///
/// The built-in exponent and its derivative's (every plant the harness builds uses them) are written
/// out, in the loop's order: the simulator asks for them four times per sub-step, and the loop's
/// counting was 7 % of the plant's instructions.
#[inline]
fn powi<T: Real>(mut u: T, n: i32) -> T {
    const _: () = assert!(SATURATION_EXPONENT == 5);
    match n {
        5 => {
            let u2 = u * u;
            return u * (u2 * u2);
        }
        4 => {
            let u2 = u * u;
            return u2 * u2;
        }
        _ => {}
    }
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

/// [`SaturatingD`] with cross-saturation: the q flux saturates the d path and the d flux the q path,
/// from one field energy, so the map stays conservative.
///
/// With `u = ψd / ψf`, the base model's energy `W₀` and a dimensionless coupling `c`,
///
/// `W(ψd, ψq) = W₀(ψd, ψq) + 1.5 · c (u − 1) ψq² / (2 Lq)`, hence
/// `id = id₀(u) + c ψq² / (2 Lq ψf)`, `iq = (ψq / Lq)(1 + c (u − 1))`.
///
/// The currents are the energy's gradient (over 1.5), so `∂id/∂ψq = ∂iq/∂ψd = c ψq / (Lq ψf)` and the
/// incremental inductance matrix, the inverse of that Hessian, is symmetric. For `c > 0` the physics has
/// the usual signs: q current lowers the d flux (`∂ψd/∂iq < 0` for `iq > 0`, the magnet's flux linkage
/// drops with load), d current that adds to the magnet lowers the q axis's incremental inductance, and
/// current that opposes it raises it. `c = 0` is the base model, to the bit in [`current`], [`flux`]
/// and [`energy`].
///
/// **Magnitude.** At the flux point `ψ = (ψf, Lq I)` (about `id = 0`, `iq = I`) the principal axis of
/// the incremental inductance nearest d turns by `δ` with
/// `tan 2δ = 2 c I / (ψf (1/Ld − 1/Lq))` ([`MagneticModel::saliency_axis_shift`]; `Ld` is the base
/// model's incremental d inductance at `ψd = ψf`), so [`with_axis_shift`](Self::with_axis_shift)
/// takes `δ` at a current. Measurements on interior-PM motors put `δ` at a few electrical degrees at
/// rated current, growing with the load (Guglielmi, Pastorelli, Vagati, "Cross-saturation effects in
/// IPM motors and related impact on sensorless control", IEEE Trans. Ind. Appl., 2006); the preset
/// [`chbeb2009`](Self::chbeb2009) takes 5°.
///
/// [`current`]: MagneticModel::current
/// [`flux`]: MagneticModel::flux
/// [`energy`]: MagneticModel::energy
///
/// ```
/// use pmsm_model::frames::Dq;
/// use pmsm_model::magnetics::{CrossSaturating, MagneticModel, SaturatingD};
/// let m = CrossSaturating::new(SaturatingD::<f64>::chbeb2009(), 0.04)?;
/// let i = Dq::new(-2.0, 7.0);
/// let back = m.current(m.flux(i));
/// assert!((back.d - i.d).abs() < 1e-12 && (back.q - i.q).abs() < 1e-12);
/// assert!(m.incremental_mutual_inductance(m.flux(i)) < 0.0);
/// assert_eq!(CrossSaturating::new(SaturatingD::<f64>::chbeb2009(), 1.5).unwrap_err().field, "c");
/// # Ok::<(), pmsm_model::FieldError>(())
/// ```
///
/// The map is strictly monotone, hence invertible, where the Hessian is positive definite:
/// `c < 1` keeps `∂iq/∂ψq > 0` wherever the d flux has the magnet's sign (`u > 0`), and
/// `det > 0` needs `|ψq| < √(ψf Lq (∂id₀/∂u)(1 + c(u − 1))) / c`, far beyond the current limit for a
/// coupling of a few degrees (the preset: above 200 A). Outside, [`flux`] returns its last iterate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrossSaturating<T> {
    base: SaturatingD<T>,
    c: T,
    /// `c / (2 Lq ψf)`: the d current per ψq² (A/Wb²).
    d_per_psi_q2: T,
}

/// Saliency-axis shift of the [`CrossSaturating::chbeb2009`] preset at the rated current (rad).
pub const CHBEB2009_AXIS_SHIFT: f64 = 5.0 * core::f64::consts::PI / 180.0;

impl<T: Real> CrossSaturating<T> {
    /// `base` with the coupling `c` (dimensionless).
    ///
    /// # Errors
    /// `c` not finite or outside `[0, 1)`.
    pub fn new(base: SaturatingD<T>, c: T) -> Result<Self, FieldError> {
        check("c", c, |c| c >= T::zero() && c < T::one(), "in [0, 1)")?;
        Ok(Self::of(base, c))
    }

    /// `base` with the coupling that turns the saliency axis by `shift` (rad, electrical) at the flux
    /// point `(ψf, Lq current)` (see the type's documentation).
    ///
    /// ```
    /// use pmsm_model::magnetics::{CrossSaturating, SaturatingD};
    /// let base = SaturatingD::<f64>::chbeb2009();
    /// let m = CrossSaturating::with_axis_shift(base, 3f64.to_radians(), 7.0)?;
    /// assert!(m.coupling() > 0.0);
    /// assert_eq!(CrossSaturating::with_axis_shift(base, -0.1, 7.0).unwrap_err().field, "shift");
    /// assert_eq!(CrossSaturating::with_axis_shift(base, 0.1, 0.0).unwrap_err().field, "current");
    /// # Ok::<(), pmsm_model::FieldError>(())
    /// ```
    ///
    /// # Errors
    /// `current` not finite and positive; `shift` not finite, or one that needs a coupling outside
    /// `[0, 1)` (a shift of the sign of `Lq − Ld`, and small enough).
    pub fn with_axis_shift(base: SaturatingD<T>, shift: T, current: T) -> Result<Self, FieldError> {
        let current = positive("current", current)?;
        let c = Self::coupling_for(&base, shift, current);
        check(
            "shift",
            shift,
            |s| s.abs() < T::FRAC_PI_4() && c >= T::zero() && c < T::one(),
            "of the sign of Lq - Ld, for a coupling in [0, 1)",
        )?;
        Ok(Self::of(base, c))
    }

    /// The built-in motor's [`SaturatingD::chbeb2009`] with a shift of [`CHBEB2009_AXIS_SHIFT`] (5°) at
    /// the rated current `Tr / Kt` (7.158 A). Table III gives no cross-saturation: this is an example of
    /// a plausible one, for testing what it does to a drive.
    pub fn chbeb2009() -> Self {
        let base = SaturatingD::chbeb2009();
        let c = Self::coupling_for(&base, T::of(CHBEB2009_AXIS_SHIFT), T::of(TABLE_III.rated_current()));
        Self::of(base, c)
    }

    /// `tan 2δ ψf (1/Ld − 1/Lq) / (2 I)`, with `1/Ld = (∂id₀/∂u)(1) / ψf`.
    fn coupling_for(base: &SaturatingD<T>, shift: T, current: T) -> T {
        let gap = base.did_du(T::one()) * base.inv_psi_f - base.inv_lq;
        (shift + shift).tan() * base.psi_f * gap / (current + current)
    }

    fn of(base: SaturatingD<T>, c: T) -> Self {
        let d_per_psi_q2 = c * base.inv_lq * base.inv_psi_f * T::of(0.5);
        Self { base, c, d_per_psi_q2 }
    }

    /// The model without the coupling.
    pub fn base(&self) -> &SaturatingD<T> {
        &self.base
    }
    /// The coupling `c` (dimensionless).
    pub fn coupling(&self) -> T {
        self.c
    }

    /// `1 + c (u − 1)`: the factor on the q axis's reciprocal inductance.
    fn q_factor(&self, u: T) -> T {
        T::one() + self.c * (u - T::one())
    }
}

impl<T: Real> MagneticModel<T> for CrossSaturating<T> {
    #[inline]
    fn current(&self, psi: Dq<T>) -> Dq<T> {
        let i = self.base.current(psi);
        let u = psi.d * self.base.inv_psi_f;
        // Written as corrections to the base's currents so that `c = 0` leaves them to the bit.
        Dq::new(i.d + self.d_per_psi_q2 * psi.q * psi.q, i.q + i.q * self.c * (u - T::one()))
    }

    /// Newton's method on `u` alone (`ψq` follows from `iq` and `u` in closed form), seeded by the base
    /// model's inverse at the d current less the coupling's share at `u = 1`. The seed is off by about
    /// `c²` of that share, so two or three steps reach round-off.
    fn flux(&self, i: Dq<T>) -> Dq<T> {
        let b = &self.base;
        // The coupling's d current at `u`: `share / s(u)²`, `share = c Lq iq² / (2 ψf)`.
        let share = self.d_per_psi_q2 * b.lq * b.lq * i.q * i.q;
        let mut u = b.u_of_id(i.d - share);
        // Without q current (or coupling) the base's equation is the whole equation.
        if share != T::zero() {
            for _ in 0..8 {
                let s = self.q_factor(u);
                let f = b.id_of_u(u) + share / (s * s) - i.d;
                let slope = b.did_du(u) - (share + share) * self.c / (s * s * s);
                let step = f / slope;
                // Also stops on a NaN, outside the invertible region.
                if !(step.abs() > T::epsilon() * (T::one() + u.abs())) {
                    break;
                }
                u = u - step;
            }
        }
        Dq::new(u * b.psi_f, b.lq * i.q / self.q_factor(u))
    }

    fn energy(&self, psi: Dq<T>) -> T {
        let u = psi.d * self.base.inv_psi_f;
        self.base.energy(psi) + T::of(0.75) * self.c * (u - T::one()) * psi.q * psi.q * self.base.inv_lq
    }

    fn incremental_inductance(&self, psi: Dq<T>) -> Dq<T> {
        self.inductances(psi).0
    }

    fn incremental_mutual_inductance(&self, psi: Dq<T>) -> T {
        self.inductances(psi).1
    }

    /// The base model's magnet changed; the coupling keeps its strength and its zero at the d flux of
    /// the original magnet (the iron's, which a warmer magnet does not move).
    fn with_magnet_flux(&self, psi_f: T) -> Result<Self, FieldError> {
        Ok(Self { base: self.base.with_magnet_flux(psi_f)?, ..*self })
    }
}

impl<T: Real> CrossSaturating<T> {
    /// The inverse of the currents' Jacobian `Γ = ∂i/∂ψ`: `(Ld, Lq)` and `M`. Each diagonal term is the
    /// reciprocal of a Schur complement, written so that `Γdq = 0` gives the base model's own values.
    fn inductances(&self, psi: Dq<T>) -> (Dq<T>, T) {
        let b = &self.base;
        let u = psi.d * b.inv_psi_f;
        let did_du = b.did_du(u);
        let g_dd = did_du * b.inv_psi_f;
        let s = self.q_factor(u);
        let g_qq = s * b.inv_lq;
        let g_dq = (self.d_per_psi_q2 + self.d_per_psi_q2) * psi.q;
        let ld = b.psi_f / (did_du - b.psi_f * g_dq * g_dq / g_qq);
        let lq = b.lq / (s - b.lq * g_dq * g_dq / g_dd);
        let m = -g_dq / (g_dd * g_qq - g_dq * g_dq);
        (Dq::new(ld, lq), m)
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
