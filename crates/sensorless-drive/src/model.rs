//! The PMSM as the EKF sees it: states `[iα, iβ, ω, θ]`, inputs `[vα, vβ]`, measurements `[iα, iβ]`.
//!
//! The continuous model is the salient αβ model of `pmsm_model::alpha_beta` (linear magnetics):
//! `L(θ) di/dt = v − Rs i − ω L'(θ) i − ω ψf (−sin θ, cos θ)`, `dω/dt = 0` (the load torque is unknown:
//! ω is a random walk driven by the process noise) and `dθ/dt = ω`. The voltage is the αβ command held
//! over the sample (zero-order hold), which is what the inverter produces on average.
//!
//! **Discretisation.** At `Ts = 500 µs` and 4000 rpm the rotor turns 60° electrical per sample, so forward
//! Euler (`x + Ts f(x)`) mispredicts the rotating back-EMF badly. The default,
//! [`Discretisation::Exact`], has no discretisation error: with `ω` constant over the sample the current
//! equations are linear and time-invariant in the rotor frame,
//! `di/dt = A(ω) i + L⁻¹ v_dq(t) + c(ω)`, `A = [[−Rs/Ld, ω Lq/Ld], [−ω Ld/Lq, −Rs/Lq]]`,
//! `c = (0, −ω ψf/Lq)`, and the held αβ voltage is a vector turning backwards at `ω` there,
//! `v_dq(t) = P(ωt) v_dq(0)`. The solution is the steady state under that voltage plus a decaying
//! transient, `i(t) = M v_dq(t) + k + e^{At} (i(0) − M v_dq(0) − k)`: `M = [Re m, Im m]` with
//! `m = −(A − jω I)⁻¹ (1/Ld, j/Lq)` (the particular solution of `A M − ω M G = −L⁻¹`, `G` the rotation
//! generator), `k = −A⁻¹ c` the short-circuit current, and `e^{At} = e^{μt} (cos νt I + sin νt/ν (A − μI))`
//! since `(A − μI)² = −ν² I` with `μ = −Rs (1/Ld + 1/Lq)/2` and `ν² = ω² − (Rs (1/Lq − 1/Ld)/2)²`. The
//! sines and cosines of `θ`, `ω Ts` and `ν Ts`, and `e^{μ Ts}`, are Taylor series summed to full
//! precision, so a prediction over the drive's range calls no library function (they take over far
//! outside it). [`Discretisation::Rk4`]
//! integrates the model with classical RK4 sub-steps instead (the angle exact at every stage, its sines
//! rotated from the first ones), and [`Discretisation::ForwardEuler`] is the textbook baseline.
//!
//! **Jacobian.** [`ProcessModel::process_jacobian`] is the exact derivative of the discrete map actually
//! used, not of the continuous model: in closed form for the exact map (`θ` turns both frames, `ω` the
//! end frame, `M`, `k` and `e^{At}`), by forward-mode differentiation through the stages for RK4. The
//! exact map also gives the currents' derivatives with respect to `Rs` and `ψf` in closed form, for the
//! adaptive estimator that holds them as states (`Rs` moves `M`, `k` and `e^{At}`, `ψf` only `k`). The
//! tests check them against central differences. The filter gets the prediction and the
//! Jacobian from one call, [`ProcessModel::predict_with_jacobian`], and reads them through the declared
//! structure: the speed row `[0 0 1 0]`, the angle row `[0 0 dt 1]`, and `H = [I 0]`.
//!
//! [`MotorModel`] is what the drive's EKF needs of a model whatever its state dimension; [`PmsmModel`]
//! is its 4-state instance, and [`EkfTuning`] the noise settings that give its `Q`, `R` and seed
//! covariance.

use ekf::Entry::{Any, One, Zero};
use ekf::{MeasurementModel, Pattern, ProcessModel};
use nalgebra::{RealField, SMatrix, SVector};
use pmsm_model::frames::{Dq, wrap_2pi};
use pmsm_model::magnetics::{MagneticModel, SaturatingD};
use pmsm_model::params::MotorParams;
use pmsm_model::series::{SERIES, SERIES_LIMIT, Series, sin_cos};
use pmsm_model::{FieldError, Real};

/// The scalar of the drive's filter and controller: `f32` or `f64` (both [`Real`] and nalgebra's
/// [`RealField`]).
pub trait Scalar: Real + RealField + Copy {}

impl<T: Real + RealField + Copy> Scalar for T {}

/// How the continuous model is turned into the one-sample map `x_{k+1} = f(x_k, u_k)`.
///
/// ```
/// use ekf::ProcessModel;
/// use nalgebra::{SVector, Vector2};
/// use pmsm_model::params::MotorParams;
/// use sensorless_drive::model::{Discretisation, PmsmModel};
///
/// let p = MotorParams::<f64>::chbeb2009();
/// let model = |d| PmsmModel::new(&p, d).unwrap();
/// // Rated current at 4000 rpm (60° electrical per 500 µs sample), 200 V applied.
/// let (x, u) = (SVector::<f64, 4>::new(-7.0, 1.0, 2094.4, 0.3), Vector2::new(-50.0, 190.0));
/// let exact = model(Discretisation::Exact).predict(&x, &u, 500e-6);
/// let rk4 = model(Discretisation::Rk4 { substeps: 2 }).predict(&x, &u, 500e-6);
/// let euler = model(Discretisation::ForwardEuler).predict(&x, &u, 500e-6);
/// // RK4 with two sub-steps is within a few mA of the exact map, forward Euler amperes away.
/// assert!((exact - rk4).amax() < 5e-3 && (exact - euler).amax() > 0.5);
/// assert_eq!(Discretisation::default(), Discretisation::Exact);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Discretisation {
    /// `x + Ts·ẋ(x)`: the textbook EKF for PMSMs, biased at high speed (kept as the baseline).
    ForwardEuler,
    /// Classical RK4 with `substeps` equal sub-steps per sample (1 to [`MAX_SUBSTEPS`]).
    Rk4 {
        /// Sub-steps per sample.
        substeps: u8,
    },
    /// The exact solution of the model over the sample, in closed form in the rotor frame, where the
    /// current dynamics are linear and time-invariant at constant speed (see the module documentation).
    Exact,
}

/// The largest number of RK4 sub-steps accepted per sample.
pub const MAX_SUBSTEPS: u8 = 16;

/// What [`Discretisation::Rk4`]'s `substeps` must be (in the words of a [`FieldError`]).
const SUBSTEPS_RANGE: &str = "1 to 16 (MAX_SUBSTEPS)";

impl Default for Discretisation {
    /// [`Exact`](Discretisation::Exact): no discretisation error at any speed, and cheaper than RK4
    /// with two sub-steps, the previous default (see `tests/exact.rs`).
    fn default() -> Self {
        Discretisation::Exact
    }
}

/// Sines and cosines of `θ` and `2θ` at one stage.
#[derive(Clone, Copy)]
struct Trig<T> {
    s1: T,
    c1: T,
    s2: T,
    c2: T,
}

impl<T: Real> Trig<T> {
    fn new(theta: T) -> Self {
        let (s1, c1) = theta.sin_cos();
        let (s2, c2) = (theta + theta).sin_cos();
        Self { s1, c1, s2, c2 }
    }

    /// The same for `θ + δ`, given `(sin δ, cos δ)` and `(sin 2δ, cos 2δ)`.
    fn rotated(&self, d1: (T, T), d2: (T, T)) -> Self {
        Self {
            s1: self.s1 * d1.1 + self.c1 * d1.0,
            c1: self.c1 * d1.1 - self.s1 * d1.0,
            s2: self.s2 * d2.1 + self.c2 * d2.0,
            c2: self.c2 * d2.1 - self.s2 * d2.0,
        }
    }
}

/// The salient PMSM process model (and, through [`MeasurementModel`], its current measurement).
///
/// ```
/// use ekf::ProcessModel;
/// use nalgebra::{SVector, Vector2};
/// use pmsm_model::params::MotorParams;
/// use sensorless_drive::model::{Discretisation, PmsmModel};
///
/// let m = PmsmModel::new(&MotorParams::<f64>::chbeb2009(), Discretisation::default()).unwrap();
/// // At 4000 rpm (2094 rad/s electrical) with no current and no voltage the back-EMF drives current.
/// let x = SVector::<f64, 4>::new(0.0, 0.0, 2094.4, 0.0);
/// let next = m.predict(&x, &Vector2::new(0.0, 0.0), 500e-6);
/// assert!(next[1] < -1.0 && (next[3] - 2094.4 * 500e-6).abs() < 1e-12);
/// let check = ekf::check_process_jacobian(&m, &x, &Vector2::new(50.0, -20.0), 500e-6);
/// assert!(check.max_rel_error < 1e-7);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct PmsmModel<T: Copy> {
    rs: T,
    ld: T,
    lq: T,
    psi_f: T,
    sigma: T,
    delta: T,
    inv_det: T,
    rotor: RotorFrame<T>,
    discretisation: Discretisation,
    /// The d-axis flux curve the constants follow, if one was given.
    d_axis: Option<DAxisSchedule<T>>,
}

/// How far (A) the estimated d current may move from where the model last linearised the d-axis flux
/// curve before it does so again: over ±0.2 A the tangent's error is of second order (below 1e-6 Wb on
/// the built-in motor's curve), and a reschedule, which solves the curve, happens a few times per ampere.
pub const D_AXIS_SCHEDULE_STEP: f64 = 0.2;

/// The d-axis flux curve of [`PmsmModel::with_d_axis_flux`] and where it was last linearised.
#[derive(Debug, Clone, Copy, PartialEq)]
struct DAxisSchedule<T> {
    curve: SaturatingD<T>,
    /// The curve's d flux at no current: its magnet's.
    magnet: T,
    /// The d current of the tangent in use (NaN before the first).
    at: T,
}

/// The motor's constants in the rotor-frame current dynamics that [`Discretisation::Exact`] solves,
/// `di/dt = A(ω) i + L⁻¹ v_dq(t) + c(ω)` with `A = μ I + N`, `N = [[h, ω b], [−ω d, −h]]`, `L = diag(Ld, Lq)`
/// and `c = (0, −ω ψf / Lq)`; below, `a = Rs/Ld`, `e = Rs/Lq`, `b = Lq/Ld = 1/d`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RotorFrame<T> {
    /// `a e = Rs² / (Ld Lq)`, `det A` at standstill.
    ae: T,
    /// `a + e = −tr A`.
    a_plus_e: T,
    /// `μ = −(a + e)/2`, the real part of both eigenvalues of `A` at every speed.
    mu: T,
    /// `h = (e − a)/2`, the saliency's share of the decay (`N² = (h² − ω²) I`).
    h: T,
    /// `h²`.
    h2: T,
    /// `b = Lq/Ld`.
    b: T,
    /// `d = Ld/Lq`.
    d: T,
    /// `e/Ld`, `2/Ld`, `a/Lq`, `2/Lq`: the entries of the steady-state admittance `M`.
    e_ld: T,
    two_ld: T,
    a_lq: T,
    two_lq: T,
    /// `e (a − e)/Ld`, `a (a − e)/Lq`: of its speed derivative `dM/dω`.
    kappa_d: T,
    kappa_q: T,
    /// `ψf/Ld`, `a ψf/Lq`: of the short-circuit current `k`.
    psi_ld: T,
    a_psi_lq: T,
    /// `1/Ld`, `1/Lq` and `1/(Ld Lq)`: of the derivatives with respect to `ψf` and `Rs`.
    inv_ld: T,
    inv_lq: T,
    inv_ldlq: T,
    /// `dμ/dRs = −(1/Ld + 1/Lq)/2` and `dh/dRs = (1/Lq − 1/Ld)/2`.
    mu_rs: T,
    h_rs: T,
}

impl<T: Real> RotorFrame<T> {
    fn new(rs: T, ld: T, lq: T, psi_f: T) -> Self {
        Self::with(rs, psi_f, (ld, lq), |v| v / ld, |v| v / lq)
    }

    /// The constants with the divisions by `Ld` and `Lq` made by `over_ld` and `over_lq`: exact
    /// divisions for a model built once, multiplications by the reciprocals for the adaptive
    /// estimator's model of every sample (a division costs as much as several dependent
    /// multiplications).
    #[inline(always)]
    fn with(rs: T, psi_f: T, (ld, lq): (T, T), over_ld: impl Fn(T) -> T, over_lq: impl Fn(T) -> T) -> Self {
        let (a, e) = (over_ld(rs), over_lq(rs));
        let half = T::of(0.5);
        let h = (e - a) * half;
        let two = T::of(2.0);
        let (inv_ld, inv_lq) = (over_ld(T::one()), over_lq(T::one()));
        Self {
            ae: a * e,
            a_plus_e: a + e,
            mu: -(a + e) * half,
            h,
            h2: h * h,
            b: over_ld(lq),
            d: over_lq(ld),
            e_ld: over_ld(e),
            two_ld: over_ld(two),
            a_lq: over_lq(a),
            two_lq: over_lq(two),
            kappa_d: over_ld(e * (a - e)),
            kappa_q: over_lq(a * (a - e)),
            psi_ld: over_ld(psi_f),
            a_psi_lq: over_lq(a * psi_f),
            inv_ld,
            inv_lq,
            inv_ldlq: inv_ld * inv_lq,
            mu_rs: -(inv_ld + inv_lq) * half,
            h_rs: (inv_lq - inv_ld) * half,
        }
    }
}

/// The largest `|y|` for which the first 7 terms of the series reach full `f64` precision (the first
/// term left out is below `10⁻¹⁹`); as `y = −x²` it covers the decay `x = μ Ts` of every motor with
/// `(Rs/Ld + Rs/Lq) Ts ≤ 0.5` (0.22 for the built-in one at 500 µs).
const SHORT_LIMIT: f64 = 0.0625;

/// `e^x = cosh x + x sinh x / x` from the series at `y = −x²`: its first 7 terms for `x² ≤`
/// [`SHORT_LIMIT`], where the sum loses at most a factor `e^{2|x|} ≤ 1.7` to cancellation; all of them
/// up to [`SERIES_LIMIT`], as `1 / (cosh |x| + sinh |x|)` for a negative `x` to avoid the
/// cancellation; the library's `exp` beyond.
#[inline(always)]
fn exp<T: Real>(x: T) -> T {
    let y = -x * x;
    let p = Series::at(y);
    if y.abs() <= T::of(SHORT_LIMIT) {
        p.sum::<7>(&SERIES[0]) + x * p.sum::<7>(&SERIES[1])
    } else if y.abs() <= T::of(SERIES_LIMIT) {
        let e = p.cos() + x.abs() * p.sinc();
        if x < T::zero() { T::one() / e } else { e }
    } else {
        x.exp()
    }
}

/// `(cos √y, sin √y / √y, d/dy (sin √y / √y))` for any real `y`: `y = ν² Ts²` of the oscillation of the
/// rotor-frame currents, whose square `ν² = ω² − h²` is negative (the `cosh`, `sinh` of an overdamped
/// decay) below `|h|`.
#[inline(always)]
fn oscillation<T: Real>(y: T) -> (T, T, T) {
    if y.abs() <= T::of(SERIES_LIMIT) {
        let p = Series::at(y);
        (p.cos(), p.sinc(), p.sinc_slope())
    } else {
        oscillation_far(y)
    }
}

/// [`oscillation`] beyond [`SERIES_LIMIT`], from the library functions; the derivative is
/// `(cos √y − sin √y / √y) / 2y`, well conditioned there.
#[cold]
#[inline(never)]
fn oscillation_far<T: Real>(y: T) -> (T, T, T) {
    let r = y.abs().sqrt();
    let (c, s) = if y > T::zero() {
        let (sin, cos) = r.sin_cos();
        (cos, sin / r)
    } else {
        (r.cosh(), r.sinh() / r)
    };
    (c, s, (c - s) / (y + y))
}

impl<T: Real> PmsmModel<T> {
    /// The model of motor `p` (only `Rs`, `Ld`, `Lq`, `ψf` are used) with the given discretisation.
    ///
    /// # Errors
    /// `discretisation.substeps` for RK4 with 0 or more than [`MAX_SUBSTEPS`] sub-steps.
    pub fn new(p: &MotorParams<T>, discretisation: Discretisation) -> Result<Self, FieldError> {
        discretisation.validate()?;
        Ok(Self::of(p.rs(), p.ld(), p.lq(), p.psi_f(), discretisation, None))
    }

    fn of(
        rs: T,
        ld: T,
        lq: T,
        psi_f: T,
        discretisation: Discretisation,
        d_axis: Option<DAxisSchedule<T>>,
    ) -> Self {
        let half = T::of(0.5);
        Self {
            rs,
            ld,
            lq,
            psi_f,
            sigma: (ld + lq) * half,
            delta: (ld - lq) * half,
            inv_det: T::one() / (ld * lq),
            rotor: RotorFrame::new(rs, ld, lq, psi_f),
            discretisation,
            d_axis,
        }
    }

    /// This model with the resistance `rs` and the magnet flux `psi_f` in place of its own (the adaptive
    /// estimator's per-sample model; a d-axis curve is not carried over).
    #[inline]
    pub(crate) fn with_resistance_and_flux(&self, rs: T, psi_f: T) -> Self {
        let (inv_ld, inv_lq) = (self.rotor.inv_ld, self.rotor.inv_lq);
        let over_ld = |v: T| v * inv_ld;
        let over_lq = |v: T| v * inv_lq;
        let rotor = RotorFrame::with(rs, psi_f, (self.ld, self.lq), over_ld, over_lq);
        Self { rs, psi_f, rotor, d_axis: None, ..*self }
    }

    /// The model with the d-axis flux `ψd(id)` of `curve` in place of `Ld id + ψf`: before each
    /// prediction ([`MotorModel::schedule`]) the model takes the curve's tangent at the estimated d
    /// current, `Ld = ∂ψd/∂id` there and `ψf` the tangent's intercept, whenever that current has moved
    /// by more than [`D_AXIS_SCHEDULE_STEP`]. Every discretisation then applies unchanged, since the
    /// model stays linear over a sample.
    ///
    /// Deep in field weakening the d current demagnetises the rotor and the incremental inductance
    /// rises (on the built-in motor's curve from 5.47 mH at `id = 0` to 5.8 mH at −8 A): with the constant
    /// `Ld` the estimator reads the difference as a speed error, which the speed loop turns into a
    /// deeper field weakening (`crates/sensorless-sim/tests/field_weakening.rs`).
    ///
    /// ```
    /// use ekf::ProcessModel;
    /// use nalgebra::{SVector, Vector2};
    /// use pmsm_model::magnetics::{MagneticModel, SaturatingD};
    /// use pmsm_model::frames::Dq;
    /// use pmsm_model::params::MotorParams;
    /// use sensorless_drive::model::{Discretisation, MotorModel, PmsmModel};
    ///
    /// let p = MotorParams::<f64>::chbeb2009();
    /// let curve = SaturatingD::chbeb2009();
    /// let mut m = PmsmModel::new(&p, Discretisation::Exact)?.with_d_axis_flux(curve);
    /// // At θ = 0 the d current is iα: −8 A.
    /// let x = SVector::<f64, 4>::new(-8.0, 3.0, 2000.0, 0.0);
    /// m.schedule(&x);
    /// let slope = curve.incremental_inductance(curve.flux(Dq::new(-8.0, 0.0))).d;
    /// assert!((m.parameters().1 - slope).abs() < 1e-12 && slope > 1.05 * p.ld());
    /// // The tangent meets the curve there: the same flux at −8 A.
    /// assert!((m.parameters().1 * -8.0 + m.parameters().3 - curve.flux(Dq::new(-8.0, 0.0)).d).abs() < 1e-12);
    /// # Ok::<(), pmsm_model::FieldError>(())
    /// ```
    #[must_use]
    pub fn with_d_axis_flux(mut self, curve: SaturatingD<T>) -> Self {
        let magnet = curve.flux(Dq::new(T::zero(), T::zero())).d;
        self.d_axis = Some(DAxisSchedule { curve, magnet, at: T::nan() });
        self
    }

    /// The model of motor `p` as `tuning` asks for it: its discretisation, and the d-axis flux curve
    /// when the tuning has one.
    ///
    /// # Errors
    /// As [`PmsmModel::new`].
    pub(crate) fn tuned(p: &MotorParams<T>, tuning: &EkfTuning<T>) -> Result<Self, FieldError> {
        let model = Self::new(p, tuning.discretisation)?;
        Ok(match tuning.d_axis_flux {
            Some(curve) => model.with_d_axis_flux(curve),
            None => model,
        })
    }

    /// What the d-axis curve's tangent in use adds to the magnet's flux (its intercept less the
    /// curve's flux at no current): the iron's share, to which an estimator that learns the magnet
    /// adds its own estimate. Zero without a curve, and before the first tangent.
    #[inline]
    pub(crate) fn d_axis_offset(&self) -> T {
        match self.d_axis {
            Some(d) if !d.at.is_nan() => self.psi_f - d.magnet,
            _ => T::zero(),
        }
    }

    /// The tangent of the d-axis curve at the d current of `x`, if it has moved far enough.
    pub(crate) fn follow_d_axis(&mut self, x: &SVector<T, 4>) {
        let Some(d) = self.d_axis else { return };
        let (s, c) = sin_cos(x[3]);
        let id = c * x[0] + s * x[1];
        // Where the tangent already is, or on a state the filter will refuse anyway.
        if (id - d.at).abs() <= T::of(D_AXIS_SCHEDULE_STEP) || !id.is_finite() {
            return;
        }
        let psi_d = d.curve.flux(Dq::new(id, T::zero()));
        let ld = d.curve.incremental_inductance(psi_d).d;
        let psi_f = psi_d.d - ld * id;
        let at = Some(DAxisSchedule { at: id, ..d });
        *self = Self::of(self.rs, ld, self.lq, psi_f, self.discretisation, at);
    }

    /// The discretisation in use.
    pub fn discretisation(&self) -> Discretisation {
        self.discretisation
    }

    /// `(Rs, Ld, Lq, ψf)` of the model.
    pub fn parameters(&self) -> (T, T, T, T) {
        (self.rs, self.ld, self.lq, self.psi_f)
    }

    /// `d(iα, iβ)/dt`, and with `jac` its 2×4 derivative with respect to `[iα, iβ, ω, θ]`.
    ///
    /// Same formula as `pmsm_model::alpha_beta::current_derivative` (a test holds them equal), written
    /// on precomputed sines so that the stages of a sample share them.
    #[inline(always)]
    fn current_rate(
        &self,
        i: [T; 2],
        omega: T,
        t: &Trig<T>,
        v: [T; 2],
        jac: Option<&mut [[T; 4]; 2]>,
    ) -> [T; 2] {
        let td = self.delta + self.delta;
        // L'(θ) i and ψf e'(θ), e' = (−sin θ, cos θ)
        let li_a = td * (-t.s2 * i[0] + t.c2 * i[1]);
        let li_b = td * (t.c2 * i[0] + t.s2 * i[1]);
        let emf_a = -self.psi_f * t.s1;
        let emf_b = self.psi_f * t.c1;
        let ra = v[0] - self.rs * i[0] - omega * (li_a + emf_a);
        let rb = v[1] - self.rs * i[1] - omega * (li_b + emf_b);
        // L⁻¹(θ) = [[m00, m01], [m01, m11]]
        let m00 = (self.sigma - self.delta * t.c2) * self.inv_det;
        let m01 = -self.delta * t.s2 * self.inv_det;
        let m11 = (self.sigma + self.delta * t.c2) * self.inv_det;
        let f = [m00 * ra + m01 * rb, m01 * ra + m11 * rb];
        if let Some(j) = jac {
            // ∂r/∂i = −Rs I − ω L'(θ)
            let (dri_00, dri_01) = (-self.rs + omega * td * t.s2, -omega * td * t.c2);
            let (dri_10, dri_11) = (-omega * td * t.c2, -self.rs - omega * td * t.s2);
            // ∂r/∂ω = −(L' i + ψf e')
            let (drw_a, drw_b) = (-(li_a + emf_a), -(li_b + emf_b));
            // ∂r/∂θ = −ω (L'' i + ψf e''), L'' = 4Δ [[−c2, −s2], [−s2, c2]], e'' = (−cos θ, −sin θ)
            let fd = td + td;
            let drt_a = -omega * (fd * (-t.c2 * i[0] - t.s2 * i[1]) - self.psi_f * t.c1);
            let drt_b = -omega * (fd * (-t.s2 * i[0] + t.c2 * i[1]) - self.psi_f * t.s1);
            // ∂L⁻¹/∂θ = 2Δ/(Ld Lq) [[s2, −c2], [−c2, −s2]]
            let k = td * self.inv_det;
            let (dm00, dm01, dm11) = (k * t.s2, -k * t.c2, -k * t.s2);
            *j = [
                [
                    m00 * dri_00 + m01 * dri_10,
                    m00 * dri_01 + m01 * dri_11,
                    m00 * drw_a + m01 * drw_b,
                    dm00 * ra + dm01 * rb + m00 * drt_a + m01 * drt_b,
                ],
                [
                    m01 * dri_00 + m11 * dri_10,
                    m01 * dri_01 + m11 * dri_11,
                    m01 * drw_a + m11 * drw_b,
                    dm01 * ra + dm11 * rb + m01 * drt_a + m11 * drt_b,
                ],
            ];
        }
        f
    }

    /// [`Discretisation::Exact`]: the map and, with `jac`, its Jacobian (see the module documentation);
    /// with `params`, the derivatives of the currents with respect to `Rs` and `ψf` (rows `iα`, `iβ`,
    /// columns `Rs`, `ψf`).
    #[inline(always)]
    fn exact(
        &self,
        x: [T; 4],
        v: [T; 2],
        dt: T,
        jac: Option<&mut [[T; 4]; 4]>,
        params: Option<&mut [[T; 2]; 2]>,
    ) -> [T; 4] {
        let k = &self.rotor;
        let (w, theta) = (x[2], x[3]);
        let two = T::of(2.0);
        // The frame at the start, and the turn over the sample that gives the frame at the end.
        let (s0, c0) = sin_cos(theta);
        let (sw, cw) = sin_cos(w * dt);
        let (c1, s1) = (c0 * cw - s0 * sw, s0 * cw + c0 * sw);
        let park = |c: T, s: T, v: [T; 2]| [c * v[0] + s * v[1], c * v[1] - s * v[0]];
        let i0 = park(c0, s0, [x[0], x[1]]);
        let v0 = park(c0, s0, v);
        let v1 = park(cw, sw, v0);

        // The particular solution M v_dq(t) + k_sc: the steady state under the αβ voltage (a vector
        // turning backwards at ω in this frame), M = [Re m, Im m] with m = −(A − jω)⁻¹ (1/Ld, j/Lq),
        // whose determinant is D = ae + jω(a + e); and the short-circuit current k_sc = −A⁻¹ c.
        let q = w * k.a_plus_e;
        let inv_d2 = T::one() / (k.ae * k.ae + q * q);
        // rd + j ri = 1/D.
        let (rd, ri) = (k.ae * inv_d2, -q * inv_d2);
        let m = [
            [k.e_ld * rd - k.two_ld * w * ri, k.e_ld * ri + k.two_ld * w * rd],
            [-k.two_lq * w * rd - k.a_lq * ri, k.a_lq * rd - k.two_lq * w * ri],
        ];
        let inv_g = T::one() / (k.ae + w * w);
        let ksc = [-k.psi_ld * w * w * inv_g, -k.a_psi_lq * w * inv_g];

        // The homogeneous solution e^{A t} = e^{μ t} (cos νt I + sin νt / ν N), N² = −ν² I.
        let y = (w * w - k.h2) * dt * dt;
        let (cy, sy, dsy) = oscillation(y);
        let decay = exp(k.mu * dt);
        let sn = dt * sy;
        let phi = [
            [decay * (cy + sn * k.h), decay * sn * w * k.b],
            [-decay * sn * w * k.d, decay * (cy - sn * k.h)],
        ];
        let mv = |v: [T; 2]| [m[0][0] * v[0] + m[0][1] * v[1], m[1][0] * v[0] + m[1][1] * v[1]];
        let fv = |v: [T; 2]| [phi[0][0] * v[0] + phi[0][1] * v[1], phi[1][0] * v[0] + phi[1][1] * v[1]];
        let (mv0, mv1) = (mv(v0), mv(v1));
        let u0 = [i0[0] - mv0[0] - ksc[0], i0[1] - mv0[1] - ksc[1]];
        let fu0 = fv(u0);
        let z1 = [mv1[0] + ksc[0] + fu0[0], mv1[1] + ksc[1] + fu0[1]];
        let out = |z: [T; 2]| [c1 * z[0] - s1 * z[1], s1 * z[0] + c1 * z[1]];
        let i1 = out(z1);
        // What a change of M, k_sc and Φ (by dm, dk, dΦ) does to z₁, added to `base`: Rs and ψf reach the
        // currents only through them, and ω through them and the turn of the end frame (its `base`).
        let response = |base: [T; 2], dm: &[[T; 2]; 2], dk: [T; 2], dphi: &[[T; 2]; 2]| {
            let dmv = |v: [T; 2]| [dm[0][0] * v[0] + dm[0][1] * v[1], dm[1][0] * v[0] + dm[1][1] * v[1]];
            let (dmv0, dmv1) = (dmv(v0), dmv(v1));
            let fd = fv([dmv0[0] + dk[0], dmv0[1] + dk[1]]);
            let dfu0 = [dphi[0][0] * u0[0] + dphi[0][1] * u0[1], dphi[1][0] * u0[0] + dphi[1][1] * u0[1]];
            [base[0] + dmv1[0] + dk[0] + dfu0[0] - fd[0], base[1] + dmv1[1] + dk[1] + dfu0[1] - fd[1]]
        };

        if let Some(j) = jac {
            // d/dθ of a rotor-frame vector P(θ) v is G P(θ) v, G v = (v_q, −v_d).
            let g = |v: [T; 2]| [v[1], -v[0]];
            // Currents: P(θ₁)ᵀ Φ P(θ₀).
            let fp = [
                [phi[0][0] * c0 - phi[0][1] * s0, phi[0][0] * s0 + phi[0][1] * c0],
                [phi[1][0] * c0 - phi[1][1] * s0, phi[1][0] * s0 + phi[1][1] * c0],
            ];
            let di = [out([fp[0][0], fp[1][0]]), out([fp[0][1], fp[1][1]])];
            // θ₀ turns both frames: P(θ₁)ᵀ (M G v₁ − G z₁ + Φ (G i₀ − M G v₀)).
            let (mg1, gz1) = (mv(g(v1)), g(z1));
            let turned = [mg1[0] - gz1[0], mg1[1] - gz1[1]];
            let mg0 = mv(g(v0));
            let fg = fv([i0[1] - mg0[0], -i0[0] - mg0[1]]);
            let dtheta = out([turned[0] + fg[0], turned[1] + fg[1]]);
            // ω turns the end frame by dt and changes M, k_sc and Φ:
            // dM/dω = [Re m', Im m'] with m' = (a − e)/D² (j e/Ld, a/Lq),
            let (sd, si) = (rd * rd - ri * ri, two * rd * ri);
            let dm = [[-k.kappa_d * si, k.kappa_d * sd], [k.kappa_q * sd, k.kappa_q * si]];
            // dk/dω = −(ψf/Ld · 2ω ae, a ψf/Lq · (ae − ω²)) / (ae + ω²)²,
            let inv_g2 = inv_g * inv_g;
            let dk = [-k.psi_ld * two * w * k.ae * inv_g2, -k.a_psi_lq * (k.ae - w * w) * inv_g2];
            // dΦ/dω = e^{μ dt} (C' I + S' N + S dN/dω), y' = 2ω dt².
            let dy = two * w * dt * dt;
            let (dc, ds) = (-sy * dy / two, dt * dsy * dy);
            let dphi = [
                [decay * (dc + ds * k.h), decay * (ds * w + sn) * k.b],
                [-decay * (ds * w + sn) * k.d, decay * (dc - ds * k.h)],
            ];
            let domega = out(response([dt * turned[0], dt * turned[1]], &dm, dk, &dphi));
            let (o, z) = (T::one(), T::zero());
            *j = [
                [di[0][0], di[1][0], domega[0], dtheta[0]],
                [di[0][1], di[1][1], domega[1], dtheta[1]],
                [z, z, o, z],
                [z, z, dt, o],
            ];
        }

        if let Some(pj) = params {
            // Rs moves a = Rs/Ld and e = Rs/Lq, so every constant but b and d. With D' = dD/dRs =
            // 2 Rs/(Ld Lq) + jω (1/Ld + 1/Lq) and the numerators n₀ = (e + 2jω)/Ld, n₁ = (ja − 2ω)/Lq of
            // m = n/D: m' = (n' − m D')/D, n₀' = 1/(Ld Lq), n₁' = j/(Ld Lq).
            let dae = two * self.rs * k.inv_ldlq;
            let dq = -two * w * k.mu_rs;
            let slope = |re: T, im: T, n_re: T, n_im: T| {
                let (p_re, p_im) = (n_re - (re * dae - im * dq), n_im - (re * dq + im * dae));
                [p_re * rd - p_im * ri, p_re * ri + p_im * rd]
            };
            let z = T::zero();
            let dm = [slope(m[0][0], m[0][1], k.inv_ldlq, z), slope(m[1][0], m[1][1], z, k.inv_ldlq)];
            // dk/dRs from g = ae + ω², g' = 2 Rs/(Ld Lq): k₀ = −(ψf/Ld) ω²/g, k₁ = −(a ψf/Lq) ω/g.
            let inv_g2 = inv_g * inv_g;
            let dk = [
                k.psi_ld * w * w * dae * inv_g2,
                (k.a_psi_lq * dae * inv_g2 - self.psi_f * k.inv_ldlq * inv_g) * w,
            ];
            // dΦ/dRs = μ' dt Φ + e^{μ dt} (C' I + S' N + S dN/dRs), dN/dRs = h' diag(1, −1),
            // y' = −2 h h' dt².
            let dy = -two * k.h * k.h_rs * dt * dt;
            let (dc, ds) = (-sy * dy / two, dt * dsy * dy);
            let turn = k.mu_rs * dt;
            let dphi = [
                [
                    decay * (dc + ds * k.h + sn * k.h_rs) + turn * phi[0][0],
                    decay * ds * w * k.b + turn * phi[0][1],
                ],
                [
                    -decay * ds * w * k.d + turn * phi[1][0],
                    decay * (dc - ds * k.h - sn * k.h_rs) + turn * phi[1][1],
                ],
            ];
            let drs = out(response([-z, -z], &dm, dk, &dphi));
            // ψf reaches only k_sc, linearly: (I − Φ) ∂k_sc/∂ψf.
            let k_psi = [-k.inv_ld * w * w * inv_g, -k.a_lq * w * inv_g];
            let f_psi = fv(k_psi);
            let dpsi = out([k_psi[0] - f_psi[0], k_psi[1] - f_psi[1]]);
            *pj = [[drs[0], dpsi[0]], [drs[1], dpsi[1]]];
        }
        [i1[0], i1[1], w, theta + w * dt]
    }

    /// The one-sample map from `x = [iα, iβ, ω, θ]` with voltage `v` held for `dt`; with `jac`, also its
    /// Jacobian `∂f/∂x`. The returned angle is not wrapped.
    pub fn propagate(&self, x: [T; 4], v: [T; 2], dt: T, jac: Option<&mut [[T; 4]; 4]>) -> [T; 4] {
        match self.discretisation {
            Discretisation::Exact => self.exact(x, v, dt, jac, None),
            Discretisation::ForwardEuler => self.stepped(x, v, dt, 0, jac),
            Discretisation::Rk4 { substeps } => self.stepped(x, v, dt, substeps.max(1), jac),
        }
    }

    /// [`propagate`](Self::propagate) with its Jacobian, and the derivatives of the predicted currents
    /// with respect to `Rs` and `ψf` (rows `iα`, `iβ`; columns `Rs`, `ψf`): for the exact map in closed
    /// form from the same pass, for the time-stepping ones by central differences of the map through
    /// [`with_resistance_and_flux`](Self::with_resistance_and_flux) (steps of 10⁻⁶ relative, where
    /// the map's round-off is far below them).
    #[inline]
    pub(crate) fn propagate_with_parameters(
        &self,
        x: [T; 4],
        v: [T; 2],
        dt: T,
    ) -> ([T; 4], [[T; 4]; 4], [[T; 2]; 2]) {
        let mut j = [[T::zero(); 4]; 4];
        let mut pj = [[T::zero(); 2]; 2];
        let y = match self.discretisation {
            Discretisation::Exact => self.exact(x, v, dt, Some(&mut j), Some(&mut pj)),
            _ => {
                let y = self.propagate(x, v, dt, Some(&mut j));
                for (c, value) in [self.rs, self.psi_f].into_iter().enumerate() {
                    let step = T::of(1e-6) * value.abs().max(T::of(1e-3));
                    let at = |p: T| {
                        let (rs, psi_f) = if c == 0 { (p, self.psi_f) } else { (self.rs, p) };
                        self.with_resistance_and_flux(rs, psi_f).propagate(x, v, dt, None)
                    };
                    let (up, down) = (at(value + step), at(value - step));
                    for r in 0..2 {
                        pj[r][c] = (up[r] - down[r]) / (step + step);
                    }
                }
                y
            }
        };
        (y, j, pj)
    }

    /// The map of a time-stepping discretisation: forward Euler for `substeps == 0`, else RK4 with
    /// that many sub-steps; the Jacobian by forward-mode differentiation through the stages.
    #[inline(always)]
    fn stepped(&self, x: [T; 4], v: [T; 2], dt: T, substeps: u8, jac: Option<&mut [[T; 4]; 4]>) -> [T; 4] {
        let omega = x[2];
        let mut i = [x[0], x[1]];
        let mut theta = x[3];
        let mut t = Trig::new(theta);
        // Tangent rows of the currents and of θ with respect to x_k (the ω row is always e_ω).
        let mut ti =
            [[T::one(), T::zero(), T::zero(), T::zero()], [T::zero(), T::one(), T::zero(), T::zero()]];
        let mut tt = [T::zero(), T::zero(), T::zero(), T::one()];
        let want = jac.is_some();
        if substeps == 0 {
            let mut d = [[T::zero(); 4]; 2];
            let f = self.current_rate(i, omega, &t, v, want.then_some(&mut d));
            i = [i[0] + dt * f[0], i[1] + dt * f[1]];
            theta = theta + dt * omega;
            for r in 0..2 {
                for c in 0..4 {
                    ti[r][c] = ti[r][c] + dt * d[r][c];
                }
            }
            tt[2] = dt;
        } else {
            let n = T::of(f64::from(substeps));
            let h = dt / n;
            let half = h * T::of(0.5);
            let d1 = (omega * half).sin_cos();
            let d2 = (d1.0 * d1.1 * T::of(2.0), d1.1 * d1.1 - d1.0 * d1.0);
            let sixth = h / T::of(6.0);
            for _ in 0..substeps {
                let mid = t.rotated(d1, d2);
                let end = mid.rotated(d1, d2);
                // Stage k: state i + a_k h K_{k−1} at angle θ + a_k h ω, tangent S_k = T + a_k h dK_{k−1}.
                let mut ks = [[T::zero(); 2]; 4];
                let mut dks = [[[T::zero(); 4]; 2]; 4];
                for stage in 0..4 {
                    let (a, trig) = match stage {
                        0 => (T::zero(), &t),
                        1 | 2 => (half, &mid),
                        _ => (h, &end),
                    };
                    let prev = if stage == 0 { [T::zero(); 2] } else { ks[stage - 1] };
                    let xi = [i[0] + a * prev[0], i[1] + a * prev[1]];
                    let mut d = [[T::zero(); 4]; 2];
                    ks[stage] = self.current_rate(xi, omega, trig, v, want.then_some(&mut d));
                    if want {
                        let dprev = if stage == 0 { [[T::zero(); 4]; 2] } else { dks[stage - 1] };
                        // S rows: currents ti + a dprev, ω row e_ω, θ row tt + a e_ω.
                        let mut s = [[T::zero(); 4]; 4];
                        for c in 0..4 {
                            s[0][c] = ti[0][c] + a * dprev[0][c];
                            s[1][c] = ti[1][c] + a * dprev[1][c];
                            s[3][c] = tt[c];
                        }
                        s[2][2] = T::one();
                        s[3][2] = s[3][2] + a;
                        for r in 0..2 {
                            for c in 0..4 {
                                dks[stage][r][c] = d[r][0] * s[0][c]
                                    + d[r][1] * s[1][c]
                                    + d[r][2] * s[2][c]
                                    + d[r][3] * s[3][c];
                            }
                        }
                    }
                }
                let two = T::of(2.0);
                for r in 0..2 {
                    i[r] = i[r] + sixth * (ks[0][r] + two * ks[1][r] + two * ks[2][r] + ks[3][r]);
                    if want {
                        for c in 0..4 {
                            ti[r][c] = ti[r][c]
                                + sixth
                                    * (dks[0][r][c] + two * dks[1][r][c] + two * dks[2][r][c] + dks[3][r][c]);
                        }
                    }
                }
                tt[2] = tt[2] + h;
                theta = theta + h * omega;
                t = end;
            }
        }
        if let Some(j) = jac {
            *j = [ti[0], ti[1], [T::zero(), T::zero(), T::one(), T::zero()], tt];
        }
        [i[0], i[1], omega, theta]
    }
}

/// [`wrap_2pi`] of the angle at the end of a sample, which is at most a turn past `[0, 2π)` unless the
/// update moved it out: one comparison and a subtraction (the same one `wrap_2pi` makes) instead of
/// its `floor`, a library call on x86-64 without SSE4.1.
#[inline(always)]
pub(crate) fn advanced<T: Real>(theta: T) -> T {
    let tau = T::TAU();
    let r = if theta >= tau { theta - tau } else { theta };
    if r >= T::zero() && r < tau { r } else { wrap_2pi(theta) }
}

impl<T: Scalar> ProcessModel<T, 4, 2> for PmsmModel<T> {
    /// The speed is constant over the sample and the angle advances by `ω dt`, whatever the
    /// discretisation: rows `[0 0 1 0]` and `[0 0 dt 1]`.
    const PROCESS_PATTERN: Pattern<4, 4> = Pattern::from_rows([
        [Any, Any, Any, Any],
        [Any, Any, Any, Any],
        [Zero, Zero, One, Zero],
        [Zero, Zero, Any, One],
    ]);

    #[inline]
    fn predict(&self, x: &SVector<T, 4>, u: &SVector<T, 2>, dt: T) -> SVector<T, 4> {
        let y = self.propagate([x[0], x[1], x[2], x[3]], [u[0], u[1]], dt, None);
        SVector::<T, 4>::new(y[0], y[1], y[2], advanced(y[3]))
    }

    #[inline]
    fn process_jacobian(&self, x: &SVector<T, 4>, u: &SVector<T, 2>, dt: T) -> SMatrix<T, 4, 4> {
        self.predict_with_jacobian(x, u, dt).1
    }

    /// The prediction and the exact Jacobian of the discrete map, from one pass through its computation.
    #[inline]
    fn predict_with_jacobian(
        &self,
        x: &SVector<T, 4>,
        u: &SVector<T, 2>,
        dt: T,
    ) -> (SVector<T, 4>, SMatrix<T, 4, 4>) {
        let mut j = [[T::zero(); 4]; 4];
        let y = self.propagate([x[0], x[1], x[2], x[3]], [u[0], u[1]], dt, Some(&mut j));
        (SVector::<T, 4>::new(y[0], y[1], y[2], advanced(y[3])), SMatrix::<T, 4, 4>::from_fn(|r, c| j[r][c]))
    }
}

impl<T: Scalar> MeasurementModel<T, 4, 2> for PmsmModel<T> {
    /// `H = [I 0]`: the filter never evaluates it and copies `P Hᵀ`, `H P Hᵀ` out of `P`.
    const MEASUREMENT_PATTERN: Pattern<2, 4> = Pattern::selection(0);

    #[inline]
    fn measure(&self, x: &SVector<T, 4>) -> SVector<T, 2> {
        SVector::<T, 2>::new(x[0], x[1])
    }

    #[inline]
    fn measurement_jacobian(&self, _x: &SVector<T, 4>) -> SMatrix<T, 2, 4> {
        let (o, z) = (T::one(), T::zero());
        SMatrix::<T, 2, 4>::new(o, z, z, z, z, o, z, z)
    }
}

/// A motor model the drive's EKF runs on: `N` states that hold the electrical angle and speed among
/// others, the αβ voltage as input and the αβ currents as measurement.
///
/// The 4-state [`PmsmModel`] is one instance; a model that adds states (load torque, resistance, flux
/// linkage) is another, and runs in the same [`EkfEstimator`](crate::EkfEstimator) through the
/// [`Estimator`](crate::Estimator) seam without any change to the drive.
pub trait MotorModel<T: Scalar, const N: usize>: ProcessModel<T, N, 2> + MeasurementModel<T, N, 2> {
    /// Index of the electrical angle θ (rad) in the state.
    const ANGLE: usize;
    /// Index of the electrical speed ω (rad/s) in the state.
    const SPEED: usize;

    /// The state of a seed: no current, electrical angle `angle` (rad) and speed `omega` (rad/s); any
    /// further state at its nominal value.
    fn seed_state(&self, angle: T, omega: T) -> SVector<T, N>;

    /// The process noise `Q` per sample for `tuning`.
    fn process_noise(&self, tuning: &EkfTuning<T>) -> SMatrix<T, N, N>;

    /// The covariance of a seed whose angle has standard deviation `sigma` (rad) and whose speed has
    /// `speed_sigma` (rad/s; `None`: the tuning's `p0_speed`, a start from standstill).
    fn seed_covariance(&self, tuning: &EkfTuning<T>, sigma: T, speed_sigma: Option<T>) -> SMatrix<T, N, N>;

    /// Replaces the motor the model believes in (a commissioning result); on error nothing changes.
    ///
    /// # Errors
    /// The [`FieldError`] of a parameter the model cannot use.
    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), FieldError>;

    /// Adapts the model to the operating point of state `x`, before the filter steps from it (a model
    /// whose constants depend on where it runs, such as [`PmsmModel::with_d_axis_flux`]); the default
    /// does nothing.
    #[inline]
    fn schedule(&mut self, x: &SVector<T, N>) {
        let _ = x;
    }
}

/// Noise and initial-uncertainty settings of the EKF (per sample; variances).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfTuning<T> {
    /// How the motor model is discretised.
    pub discretisation: Discretisation,
    /// Process noise of each current, A² per sample (covers voltage errors: dead time, PWM, Vdc).
    pub q_current: T,
    /// Process noise of the speed, (rad/s)² per sample: the random walk that stands for the unknown load.
    pub q_speed: T,
    /// Process noise of the angle, rad² per sample.
    pub q_angle: T,
    /// Measurement noise of each of iα, iβ, A².
    pub r_current: T,
    /// Initial variance of the currents, A².
    pub p0_current: T,
    /// Initial variance of the speed, (rad/s)² (the drive starts from standstill).
    pub p0_speed: T,
    /// Smallest standard deviation given to a seeded angle, rad (covers the detector's systematic error).
    pub min_seed_sigma: T,
    /// The innovation gate: a sample whose NIS exceeds it is not used (the prediction alone goes on;
    /// `ekf::Ekf::step_gated`): 10⁵, some 300 standard deviations, above what the filter sees in any
    /// transient of the presets (a start seeded 90° off peaks at 1.9·10⁴, every other below 400): only
    /// a measurement that cannot be the motor's (a glitch of amperes, a failing sensor, an overflowing
    /// value) is rejected.
    pub max_nis: T,
    /// Rejected samples in a row after which the estimator refuses (the drive faults): 5, 2.5 ms at the
    /// preset's rate.
    pub max_rejected: u16,
    /// The motor's d-axis flux curve, for a model that follows it ([`PmsmModel::with_d_axis_flux`]);
    /// `None`: the constant `Ld` (the default).
    pub d_axis_flux: Option<SaturatingD<T>>,
}

impl<T: Scalar> EkfTuning<T> {
    /// This tuning, whose process noises are per sample of `from` seconds, for samples of `to` seconds:
    /// each is the variance of a random walk, which grows with the time it covers. The measurement
    /// noise and the initial variances are per sample or absolute, and stay.
    ///
    /// ```
    /// use sensorless_drive::EkfTuning;
    /// let t = EkfTuning::<f64>::chbeb2009(0.02, 40.0 / 4096.0);
    /// let fast = t.resampled(500e-6, 100e-6);
    /// assert!((fast.q_speed - t.q_speed / 5.0).abs() < 1e-12 * t.q_speed);
    /// assert_eq!(fast.r_current, t.r_current);
    /// assert_eq!(t.resampled(500e-6, 500e-6), t);
    /// ```
    #[must_use]
    pub fn resampled(mut self, from: T, to: T) -> Self {
        let r = to / from;
        self.q_current *= r;
        self.q_speed *= r;
        self.q_angle *= r;
        self
    }

    /// The tuning used throughout the project for the built-in motor, with measurement noise for a sensor
    /// of `noise_rms` amperes rms per phase and ADC step `lsb` amperes. The Clarke transform of three
    /// independent phase errors gives iα and iβ a variance of 2/3 of the phase variance each.
    ///
    /// ```
    /// let t = sensorless_drive::EkfTuning::<f64>::chbeb2009(0.02, 40.0 / 4096.0);
    /// assert!(t.validate().is_ok());
    /// assert!((t.r_current - (0.02f64.powi(2) + (40.0f64 / 4096.0).powi(2) / 12.0) * 2.0 / 3.0).abs() < 1e-15);
    /// ```
    pub fn chbeb2009(noise_rms: T, lsb: T) -> Self {
        let phase_var = noise_rms * noise_rms + lsb * lsb / T::of(12.0);
        Self {
            discretisation: Discretisation::default(),
            q_current: T::of(4e-4),
            q_speed: T::of(4.0),
            q_angle: T::of(1e-6),
            // A floor for a noise-free, unquantised sensor; a NaN input stays NaN for `validate`.
            r_current: {
                let r = phase_var * T::of(2.0 / 3.0);
                if r < T::of(1e-8) { T::of(1e-8) } else { r }
            },
            p0_current: T::of(1e-2),
            p0_speed: T::of(1.0),
            min_seed_sigma: T::of(5f64.to_radians()),
            max_nis: T::of(1e5),
            max_rejected: 5,
            d_axis_flux: None,
        }
    }

    /// The measurement noise `R = r_current · I` of the two measured currents.
    pub fn measurement_noise(&self) -> SMatrix<T, 2, 2> {
        SMatrix::from_diagonal_element(self.r_current)
    }

    /// Checks every setting; the error names the field.
    ///
    /// # Errors
    /// A [`FieldError`] for a variance that is negative or not finite (`r_current`, `p0_*` and
    /// `min_seed_sigma` must be positive), or for the discretisation.
    pub fn validate(&self) -> Result<(), FieldError> {
        use pmsm_model::error::{non_negative, positive};
        non_negative("q_current", self.q_current)?;
        non_negative("q_speed", self.q_speed)?;
        non_negative("q_angle", self.q_angle)?;
        positive("r_current", self.r_current)?;
        positive("p0_current", self.p0_current)?;
        positive("p0_speed", self.p0_speed)?;
        positive("min_seed_sigma", self.min_seed_sigma)?;
        positive("max_nis", self.max_nis)?;
        self.discretisation.validate()
    }
}

impl Discretisation {
    /// Checks the number of sub-steps.
    ///
    /// # Errors
    /// `discretisation.substeps` for RK4 with 0 or more than [`MAX_SUBSTEPS`] sub-steps.
    pub fn validate(&self) -> Result<(), FieldError> {
        match *self {
            Discretisation::Rk4 { substeps } if !(1..=MAX_SUBSTEPS).contains(&substeps) => {
                Err(FieldError::new("discretisation.substeps", f64::from(substeps), SUBSTEPS_RANGE))
            }
            _ => Ok(()),
        }
    }
}

impl<T: Scalar> MotorModel<T, 4> for PmsmModel<T> {
    const ANGLE: usize = 3;
    const SPEED: usize = 2;

    fn seed_state(&self, angle: T, omega: T) -> SVector<T, 4> {
        SVector::<T, 4>::new(T::zero(), T::zero(), omega, wrap_2pi(angle))
    }

    /// `diag(q_current, q_current, q_speed, q_angle)`.
    fn process_noise(&self, t: &EkfTuning<T>) -> SMatrix<T, 4, 4> {
        SMatrix::from_diagonal(&SVector::<T, 4>::new(t.q_current, t.q_current, t.q_speed, t.q_angle))
    }

    /// `diag(p0_current, p0_current, p0_speed or σω², σ²)`.
    fn seed_covariance(&self, t: &EkfTuning<T>, sigma: T, speed_sigma: Option<T>) -> SMatrix<T, 4, 4> {
        let p_speed = speed_sigma.map_or(t.p0_speed, |s| s * s);
        SMatrix::from_diagonal(&SVector::<T, 4>::new(t.p0_current, t.p0_current, p_speed, sigma * sigma))
    }

    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), FieldError> {
        let d_axis = self.d_axis.map(|d| DAxisSchedule { at: T::nan(), ..d });
        *self = Self { d_axis, ..Self::new(motor, self.discretisation)? };
        Ok(())
    }

    #[inline]
    fn schedule(&mut self, x: &SVector<T, 4>) {
        self.follow_d_axis(x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_model::alpha_beta::current_derivative;
    use pmsm_model::frames::AlphaBeta;

    fn model(d: Discretisation) -> PmsmModel<f64> {
        PmsmModel::new(&MotorParams::chbeb2009(), d).unwrap()
    }

    #[test]
    fn stage_rate_equals_the_plant_crate_formula() {
        let p = MotorParams::<f64>::chbeb2009();
        let m = model(Discretisation::default());
        for k in 0..50 {
            let th = 0.37 * f64::from(k);
            let (i, w, v) = ([3.0 - 0.2 * f64::from(k), 1.5], 100.0 * f64::from(k) - 2000.0, [40.0, -70.0]);
            let ours = m.current_rate(i, w, &Trig::new(th), v, None);
            let theirs =
                current_derivative(&p, AlphaBeta::new(i[0], i[1]), w, th, AlphaBeta::new(v[0], v[1]));
            let scale = theirs.norm().max(1.0);
            assert!(
                (ours[0] - theirs.alpha).abs() < 1e-12 * scale
                    && (ours[1] - theirs.beta).abs() < 1e-12 * scale
            );
        }
    }

    #[test]
    fn series_functions_match_the_library() {
        // The reduction keeps sin and cos to a few ulp of the angle over every turn it handles, and the
        // library takes over beyond.
        for k in -1400..=1400 {
            let th = f64::from(k) * 0.0503;
            let ((s, c), (ls, lc)) = (sin_cos(th), th.sin_cos());
            let tol = 4.0 * f64::EPSILON * th.abs().max(1.0);
            assert!((s - ls).abs() <= tol && (c - lc).abs() <= tol, "θ = {th}: {s} {c} / {ls} {lc}");
            let ((s, c), (ls, lc)) = (sin_cos(th as f32), (th as f32).sin_cos());
            let tol = 4.0 * f32::EPSILON * (th as f32).abs().max(1.0);
            assert!((s - ls).abs() <= tol && (c - lc).abs() <= tol, "θ = {th} (f32)");
        }
        for k in -200..=200 {
            let x = f64::from(k) * 0.01;
            assert!((exp(x) - x.exp()).abs() <= 4.0 * f64::EPSILON * x.exp(), "e^{x}");
            assert!((exp(x as f32) - (x as f32).exp()).abs() <= 4.0 * f32::EPSILON * (x as f32).exp());
        }
        for k in -300..=300 {
            let y = f64::from(k) * 0.01;
            let (c, s, ds) = oscillation(y);
            let r = y.abs().sqrt();
            let (lc, ls) = if y >= 0.0 {
                (r.cos(), if r > 0.0 { r.sin() / r } else { 1.0 })
            } else {
                (r.cosh(), r.sinh() / r)
            };
            assert!((c - lc).abs() <= 4.0 * f64::EPSILON * lc.abs().max(1.0), "cos √{y}");
            assert!((s - ls).abs() <= 4.0 * f64::EPSILON, "sinc √{y}");
            // The slope against its closed form where that is well conditioned, and its value at 0.
            if y.abs() > 0.5 {
                assert!((ds - (lc - ls) / (2.0 * y)).abs() <= 1e-14, "slope at {y}");
            }
        }
        assert_eq!(oscillation(0.0), (1.0, 1.0, -1.0 / 6.0));
    }

    /// The closed-form derivatives with respect to `Rs` and `ψf` against central differences of the
    /// map, from standstill (where the rotor-frame currents are overdamped) through the split speed to
    /// 4000 rpm and beyond, on resistances and fluxes from half to twice the nameplate's.
    #[test]
    fn parameter_columns_are_the_derivatives_of_the_exact_map() {
        let p = MotorParams::<f64>::chbeb2009();
        let nominal = model(Discretisation::Exact);
        for (k, w) in
            [0.0, 1e-3, 30.0, -300.0, 628.3, 1047.0, -2094.4, 2094.4, 3141.6].into_iter().enumerate()
        {
            for (rs, psi_f) in [(1.0, 1.0), (0.5, 2.0), (2.0, 0.5), (1.3, 0.9)] {
                let m = nominal.with_resistance_and_flux(rs * p.rs(), psi_f * p.psi_f());
                let theta = 0.37 + 1.9 * k as f64;
                let x = [-7.0 + k as f64, 3.0 - 0.5 * k as f64, w, theta % core::f64::consts::TAU];
                let v = [40.0 - 30.0 * k as f64, 190.0 - 20.0 * k as f64];
                let (y, _, pj) = m.propagate_with_parameters(x, v, 500e-6);
                assert_eq!(y, m.propagate(x, v, 500e-6, None), "the same map at {w} rad/s");
                let (mrs, mpsi) = (m.rs, m.psi_f);
                for (c, value) in [mrs, mpsi].into_iter().enumerate() {
                    let at = |q: f64| {
                        let (r, f) = if c == 0 { (q, mpsi) } else { (mrs, q) };
                        m.with_resistance_and_flux(r, f).propagate(x, v, 500e-6, None)
                    };
                    // Wide steps, so that the map's round-off stays far below the differences: the map
                    // is affine in ψf (no truncation error), and in Rs Richardson's extrapolation of two
                    // central differences leaves an error of the fourth order in the step.
                    let central = |h: f64| {
                        let (up, down) = (at(value + h), at(value - h));
                        [(up[0] - down[0]) / (2.0 * h), (up[1] - down[1]) / (2.0 * h)]
                    };
                    let h = if c == 0 { 1e-2 } else { 1.0 } * value;
                    let (d1, d2) = (central(h), central(2.0 * h));
                    let fd =
                        if c == 0 { [(4.0 * d1[0] - d2[0]) / 3.0, (4.0 * d1[1] - d2[1]) / 3.0] } else { d1 };
                    // At standstill the flux has no effect: both zero, exactly.
                    let scale = fd[0].abs().max(fd[1].abs()).max(f64::MIN_POSITIVE);
                    for r in 0..2 {
                        let err = (pj[r][c] - fd[r]).abs() / scale;
                        assert!(
                            err < 1e-8,
                            "{w} rad/s, Rs ×{rs}, ψf ×{psi_f}, row {r}, col {c}: {} against {}",
                            pj[r][c],
                            fd[r]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn substeps_out_of_range_are_rejected() {
        let p = MotorParams::<f64>::chbeb2009();
        for n in [0, MAX_SUBSTEPS + 1] {
            let e = PmsmModel::new(&p, Discretisation::Rk4 { substeps: n }).unwrap_err();
            assert_eq!(e.field, "discretisation.substeps");
            assert_eq!(e.value, f64::from(n));
        }
    }
}
