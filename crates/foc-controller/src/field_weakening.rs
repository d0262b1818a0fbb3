//! Field weakening and maximum torque per volt (MTPV): the current reference above base speed.
//!
//! Below base speed the reference is the [`CurrentStrategy`]'s (`id = 0` or MTPA) for the speed loop's
//! amplitude `is`. Above it that current needs more voltage than the DC link gives, and the reference
//! moves onto the voltage limit. This stage, off unless [`FocConfig::field_weakening`] is set, computes
//! it each sample as a **feedforward** from the controller's steady-state model
//!
//! `vd = Rs id − ω Lq iq`, `vq = Rs iq + ω (Ld id + ψf)`, `|v| ≤ V`,
//!
//! with `V` planned from the DC link measured at that sample, and a slow **feedback** trims `V` so that
//! the current controller actually uses the intended share of its voltage (see
//! [`FieldWeakening`] for why both).
//!
//! **The reference.** Let `T* = Te(base(is))` be the torque the strategy gives for `is`:
//!
//! 1. if `base(is)` fits the voltage, it is the reference (region [`OperatingRegion::Base`]);
//! 2. otherwise the reference is the point of least current with torque `T*` on the voltage boundary
//!    (region [`OperatingRegion::FieldWeakening`]): the curve of constant torque enters the voltage
//!    region there, coming from `base(is)`, and the current grows along that curve away from MTPA;
//! 3. if `T*` is more than the limits allow, the reference is the point of largest torque
//!    ([`OperatingPoint::max_torque`]): on the current circle where it cuts the voltage boundary while
//!    the boundary's own torque peak, the MTPV point, lies outside the circle (region `FieldWeakening`),
//!    or the MTPV point itself once it is inside (region [`OperatingRegion::Mtpv`]). The motor of
//!    Table III has `ψf/Ld = 11.2 A < Im = 15 A`, so it reaches MTPV: above 5908 rpm at 182.4 V
//!    (6561 rpm by the closed form without `Rs`, whose drop takes voltage from the flux);
//! 4. if no current within `Im` fits the voltage at all (a motor with `ψf/Ld > Im` well above the
//!    speed its circle allows, or a collapsing link), the current of least voltage on the circle
//!    (region [`OperatingRegion::Overspeed`]).
//!
//! **Solving it.** With `Rs` the voltage region is an ellipse tilted in the current plane and its
//! intersections with the circle and the torque hyperbolas are roots of quartics, so the boundary is
//! parametrised by `id`: for each `id` the largest `q = ±iq` on it is the root of a quadratic. In the
//! coordinates `(id, q)` in which the requested torque is positive, the torque along that boundary,
//! `q (ψf + (Ld − Lq) id)`, is a product of a concave and a positive affine function, hence
//! log-concave and unimodal: a few golden-section steps bracket its peak (MTPV) without knowing where
//! it is, and the root of its slope finishes; on the flank towards `id = 0` the torque and the current
//! are monotone, so the circle crossing and the point of torque `T*` are bracketed roots (all roots by
//! the Illinois variant of regula falsi: bracketing like bisection, converging like the secant).
//! Negative speed is positive speed with `iq` reversed (the voltage magnitude is unchanged), and
//! braking differs from motoring only by the sign of the resistive term, so one solver covers all four
//! quadrants (a light braking torque near the boundary's right end enters through its lower half).
//! Below base speed the only cost is one voltage evaluation of `base(Im)`; above it 20–40
//! evaluations of the boundary, each a square root.
//!
//! **The speed loop.** The torque is held to `T*`, so the loop sees the same torque per ampere of `is`
//! above base speed as below it (its tuning holds). When the torque is cut (step 3), the speed PI
//! tracks the amplitude whose base reference has the torque actually commanded (back-calculation, as
//! for every other limit in this crate), so it does not wind up while the voltage limits the torque.

use crate::config::{FocConfig, Machine};
use crate::current::hold_gain;
use crate::error::{InputError, check, check_input, finite_input, non_negative};
use crate::reference::{CurrentReference, CurrentStrategy};
use pmsm_model::frames::{AlphaBeta, Dq};
use pmsm_model::{FieldError, Real};

/// Settings of field weakening ([`FocConfig::field_weakening`]), validated by
/// [`FocController::new`](crate::FocController::new) with errors naming
/// `field_weakening.voltage_fraction` or `field_weakening.feedback_gain`.
///
/// **Feedforward and feedback.** The reference is computed each sample from the voltage ellipse of the
/// measured DC link and speed, so it follows a sagging link or an acceleration at once, without
/// waiting for the current controller to saturate; a pure voltage-feedback loop on `id` must first
/// lose current control before it acts, and is only as fast as an integrator that must not fight the
/// current loop. But the ellipse is the controller's *model*: `ψf` drops with temperature, `Lq`
/// saturates, the inverter drops volts, and the sampled current is not the mean one. So a slow
/// integrator compares the voltage the current controller actually used at the last sample with the
/// intended share `voltage_fraction` of its circle and trims the voltage the feedforward plans for,
/// within `[0.5, 1]` of the circle: in steady state the voltage used is the intended one, while the
/// transients are the feedforward's. (With the Table III motor's ψf 10 % low in the model, the
/// feedforward alone sits on the voltage limit; trimmed, 95 % is used and the current is the exact
/// model's. A model that overestimates the voltage by more than the headroom is trimmed only up to
/// the whole circle: it stays on the safe side, with more d current than needed.) It integrates only
/// while the voltage binds or would (the reference off the base region, or more than the share used):
/// below base speed the used share sits under it and would wind the trim up. A switching current
/// controller has no voltage command; the feedback then reads the mean voltage of its ticks over the
/// last sample ([`CurrentControl::applied_voltage`](crate::CurrentControl::applied_voltage)).
///
/// ```
/// use foc_controller::{FieldWeakening, FocConfig, FocController};
/// let fw = FieldWeakening::<f64>::recommended();
/// assert_eq!((fw.voltage_fraction, fw.feedback_gain), (0.95, 20.0));
/// let cfg = FocConfig::chbeb2009().with_field_weakening(Some(fw));
/// assert!(FocController::new(cfg).is_ok());
/// let bad = FieldWeakening { voltage_fraction: 1.2, ..fw };
/// let e = FocController::new(cfg.with_field_weakening(Some(bad))).unwrap_err();
/// assert_eq!(e.field, "field_weakening.voltage_fraction");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldWeakening<T> {
    /// Share of the voltage circle `m Vdc/√3` the reference is planned for, in `[0.5, 1]`. The rest
    /// is the current controller's headroom for its transients (a current step at speed needs volts
    /// beyond the steady state); the same share of the hold-shortened mean voltage is planned.
    pub voltage_fraction: T,
    /// Integral gain of the voltage feedback (1/s, ≥ 0, `gain · Ts ≤ 1`): the bandwidth (rad/s) of the
    /// loop that trims the planned voltage until the used share equals `voltage_fraction`. `0` leaves
    /// the feedforward alone.
    pub feedback_gain: T,
}

impl<T: Real> FieldWeakening<T> {
    /// 95 % of the circle, trimmed at 20 rad/s: well below the current loops (1000–5000 rad/s) and the
    /// speed loop (about 200 rad/s at `Ts` = 500 µs), so that the trim never fights them; the 5 %
    /// headroom lets the current loop move the current at speed without saturating.
    ///
    /// ```
    /// use foc_controller::FieldWeakening;
    /// assert_eq!(FieldWeakening::<f32>::recommended().voltage_fraction, 0.95);
    /// ```
    pub fn recommended() -> Self {
        Self { voltage_fraction: T::of(0.95), feedback_gain: T::of(20.0) }
    }

    /// Checks both fields for a controller sampled every `ts` (s, already validated).
    pub(crate) fn validate(&self, ts: T) -> Result<(), FieldError> {
        check(
            "field_weakening.voltage_fraction",
            self.voltage_fraction,
            |v| v >= T::of(MIN_FRACTION) && v <= T::one(),
            "in [0.5, 1]",
        )?;
        let k = non_negative("field_weakening.feedback_gain", self.feedback_gain)?;
        check(
            "field_weakening.feedback_gain",
            k,
            |k| k * ts <= T::one(),
            "finite, >= 0 and <= 1/sample_time",
        )?;
        Ok(())
    }
}

/// The least share of the circle the feedback may plan for: below it the model would be off by a
/// factor of two, which is a configuration error rather than something to trim.
const MIN_FRACTION: f64 = 0.5;

/// Where a current reference lies in the speed–torque plane.
///
/// ```
/// use foc_controller::OperatingRegion;
/// assert_ne!(OperatingRegion::Base, OperatingRegion::Mtpv);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum OperatingRegion {
    /// The strategy's own reference fits the voltage (below base speed, or a light load above it).
    Base,
    /// On the voltage limit: the requested torque with the least current, or, when the torque is cut,
    /// the largest torque on the current circle.
    FieldWeakening,
    /// The largest torque the voltage allows, reached inside the current circle: maximum torque per
    /// volt.
    Mtpv,
    /// No current within the limit fits the voltage: the current of least voltage on the circle; the
    /// machine cannot be held at this speed and link.
    Overspeed,
}

/// A current reference with what the limits made of the request.
///
/// ```
/// use foc_controller::{CurrentStrategy, FieldWeakeningReference, Machine, OperatingRegion};
/// use pmsm_model::params::MotorParams;
/// let m = Machine::from_params(&MotorParams::<f64>::chbeb2009());
/// let fw = FieldWeakeningReference::new(&m, CurrentStrategy::Mtpa).unwrap();
/// let p = fw.point(2.0, 100.0, 182.0, 15.0).unwrap(); // 2 A at 190 rpm: nothing to weaken
/// assert_eq!((p.region, p.torque_limited), (OperatingRegion::Base, false));
/// assert!(p.max_torque > 7.6); // MTPA at 15 A
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatingPoint<T> {
    /// The current reference (A).
    pub i_dq: Dq<T>,
    /// Its torque by the model, `1.5 np (ψf iq + (Ld − Lq) id iq)` (N m).
    pub torque: T,
    /// The largest torque in the requested direction that the current and voltage limits allow at
    /// this speed and voltage (N m, signed as the request; `0` in [`OperatingRegion::Overspeed`]).
    pub max_torque: T,
    /// Where the reference lies.
    pub region: OperatingRegion,
    /// Whether the requested torque was more than the limits allow and was cut to
    /// [`max_torque`](Self::max_torque).
    pub torque_limited: bool,
}

/// The current reference with the voltage limit: the strategy's reference below base speed, field
/// weakening and MTPV above it (see the [module docs](self)). Pure and `Copy`; the controller keeps one,
/// and it can be used on its own (planning, tests, a torque-speed envelope).
///
/// ```
/// use foc_controller::{CurrentStrategy, FieldWeakeningReference, Machine, OperatingRegion};
/// use pmsm_model::params::MotorParams;
/// let m = Machine::from_params(&MotorParams::<f64>::chbeb2009());
/// let fw = FieldWeakeningReference::new(&m, CurrentStrategy::Mtpa).unwrap();
/// let w = 8000.0 / 60.0 * std::f64::consts::TAU * 5.0; // 8000 rpm, electrical rad/s
/// let p = fw.point(15.0, w, 182.0, 15.0).unwrap(); // as much torque as possible
/// assert_eq!(p.region, OperatingRegion::Mtpv); // ψf/Ld = 11.2 A < 15 A
/// assert!(p.torque_limited && (p.torque - 3.39).abs() < 0.01); // 3.4 N m at 182 V and 15 A
/// assert!(fw.voltage(p.i_dq, w).norm() <= 182.0 + 1e-9 && p.i_dq.norm() < 15.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldWeakeningReference<T> {
    base: CurrentReference<T>,
    rs: T,
    ld: T,
    lq: T,
    psi_f: T,
    /// `1.5 np`: torque per unit of flux torque `iq (ψf + (Ld − Lq) id)`.
    torque_gain: T,
}

impl<T: Real> FieldWeakeningReference<T> {
    /// The reference for the motor model `machine` (validated; the error names its field) over the
    /// strategy `strategy`.
    ///
    /// ```
    /// use foc_controller::{CurrentStrategy, FieldWeakeningReference, Machine};
    /// use pmsm_model::params::MotorParams;
    /// let mut m = Machine::from_params(&MotorParams::<f32>::chbeb2009());
    /// m.psi_f = f32::NAN;
    /// let e = FieldWeakeningReference::new(&m, CurrentStrategy::ZeroD).unwrap_err();
    /// assert_eq!(e.field, "machine.psi_f");
    /// ```
    pub fn new(machine: &Machine<T>, strategy: CurrentStrategy) -> Result<Self, FieldError> {
        machine.validate()?;
        Ok(Self::from_valid(machine, strategy))
    }

    pub(crate) fn from_valid(m: &Machine<T>, strategy: CurrentStrategy) -> Self {
        Self {
            base: CurrentReference::new(strategy, m.ld, m.lq, m.psi_f),
            rs: m.rs,
            ld: m.ld,
            lq: m.lq,
            psi_f: m.psi_f,
            torque_gain: T::of(1.5) * m.pole_pairs,
        }
    }

    /// The reference below base speed (the strategy's).
    ///
    /// ```
    /// use foc_controller::{CurrentStrategy, FieldWeakeningReference, Machine};
    /// use pmsm_model::params::MotorParams;
    /// let m = Machine::from_params(&MotorParams::<f64>::chbeb2009());
    /// let fw = FieldWeakeningReference::new(&m, CurrentStrategy::Mtpa).unwrap();
    /// assert_eq!(fw.base().strategy(), CurrentStrategy::Mtpa);
    /// ```
    pub fn base(&self) -> &CurrentReference<T> {
        &self.base
    }

    /// The model's torque of the current `i` (A): `1.5 np (ψf iq + (Ld − Lq) id iq)` (N m).
    ///
    /// ```
    /// use foc_controller::{CurrentStrategy, FieldWeakeningReference, Machine};
    /// use pmsm_model::{frames::Dq, params::MotorParams};
    /// let m = Machine::from_params(&MotorParams::<f64>::chbeb2009());
    /// let fw = FieldWeakeningReference::new(&m, CurrentStrategy::ZeroD).unwrap();
    /// assert!((fw.torque(Dq::new(0.0, 10.0)) - 4.61).abs() < 1e-9); // Kt = 0.461 N m/A
    /// ```
    #[inline]
    pub fn torque(&self, i: Dq<T>) -> T {
        self.torque_gain * self.base.flux_torque(i)
    }

    /// The model's steady-state voltage for the current `i` (A) at the electrical speed `omega`
    /// (rad/s): `vd = Rs id − ω Lq iq`, `vq = Rs iq + ω (Ld id + ψf)` (V).
    ///
    /// ```
    /// use foc_controller::{CurrentStrategy, FieldWeakeningReference, Machine};
    /// use pmsm_model::{frames::Dq, params::MotorParams};
    /// let m = Machine::from_params(&MotorParams::<f64>::chbeb2009());
    /// let fw = FieldWeakeningReference::new(&m, CurrentStrategy::ZeroD).unwrap();
    /// let v = fw.voltage(Dq::new(0.0, 0.0), 1000.0);
    /// assert!(v.d == 0.0 && (v.q - 61.467).abs() < 1e-3); // the back-EMF ω ψf
    /// ```
    #[inline]
    pub fn voltage(&self, i: Dq<T>, omega: T) -> Dq<T> {
        Dq::new(self.rs * i.d - omega * self.lq * i.q, self.rs * i.q + omega * (self.ld * i.d + self.psi_f))
    }

    /// The reference for the speed loop's signed amplitude `amplitude` (A, held to `±max_current`) at
    /// the electrical speed `omega` (rad/s) when the steady-state voltage may be `voltage` (V, the
    /// magnitude in the rotor frame) and the current `max_current` (A). Passing `±max_current` gives the
    /// largest torque in that direction. Inputs must be finite, `voltage` and `max_current` > 0; the
    /// error names `amplitude`, `omega`, `voltage` or `max_current`.
    ///
    /// ```
    /// use foc_controller::{CurrentStrategy, FieldWeakeningReference, Machine, OperatingRegion};
    /// use pmsm_model::params::MotorParams;
    /// let m = Machine::from_params(&MotorParams::<f64>::chbeb2009());
    /// let fw = FieldWeakeningReference::new(&m, CurrentStrategy::Mtpa).unwrap();
    /// let w = 6000.0 / 60.0 * std::f64::consts::TAU * 5.0;
    /// let base = fw.base().dq(5.0);
    /// let p = fw.point(5.0, w, 182.0, 15.0).unwrap();
    /// assert_eq!(p.region, OperatingRegion::FieldWeakening);
    /// // The torque of 5 A of MTPA, on the voltage limit, with id further negative.
    /// assert!((p.torque - fw.torque(base)).abs() < 1e-9 && p.i_dq.d < base.d);
    /// assert!((fw.voltage(p.i_dq, w).norm() - 182.0).abs() < 1e-6);
    /// assert_eq!(fw.point(5.0, w, 0.0, 15.0).unwrap_err().field, "voltage");
    /// ```
    pub fn point(
        &self,
        amplitude: T,
        omega: T,
        voltage: T,
        max_current: T,
    ) -> Result<OperatingPoint<T>, InputError> {
        finite_input("amplitude", amplitude)?;
        finite_input("omega", omega)?;
        let positive = |v: T| v > T::zero();
        let v = check_input("voltage", voltage, positive, "finite and > 0")?;
        let im = check_input("max_current", max_current, positive, "finite and > 0")?;
        Ok(self.point_valid(amplitude.max(-im).min(im), omega, v, im))
    }

    /// [`point`](Self::point) for valid inputs with `|is| ≤ im`.
    pub(crate) fn point_valid(&self, is: T, omega: T, v: T, im: T) -> OperatingPoint<T> {
        let one = T::one();
        // The requested torque's sign s: in (id, q = s iq) it is positive. With ω < 0 the mirror
        // iq → −iq, ω → −ω keeps |v|, so the boundary is that of |ω| with the resistive term's sign
        // σ = s sign(ω) (braking lowers the voltage by as much as motoring raises it).
        let s = if is < T::zero() { -one } else { one };
        let sigma = if omega < T::zero() { -s } else { s };
        let b = Boundary::new(self, omega.abs(), sigma, v);
        let unfold = |x: T, q: T| Dq::new(x, s * q);
        let signed = |t: T| s * self.torque_gain * t;
        let base = self.base.dq(is);
        let base = (base.d, s * base.q);
        let demand = b.torque(base.0, base.1);
        let strongest = self.base.dq(s * im);
        let strongest = (strongest.d, s * strongest.q);
        if b.fits(strongest.0, strongest.1) {
            let max = signed(b.torque(strongest.0, strongest.1));
            return OperatingPoint {
                i_dq: unfold(base.0, base.1),
                torque: signed(demand),
                max_torque: max,
                region: OperatingRegion::Base,
                torque_limited: false,
            };
        }
        let env = b.envelope(im);
        let point = |x: T, q: T, region, torque_limited| OperatingPoint {
            i_dq: unfold(x, q),
            torque: signed(b.torque(x, q)),
            max_torque: if env.region == OperatingRegion::Overspeed { T::zero() } else { signed(env.torque) },
            region,
            torque_limited,
        };
        if b.fits(base.0, base.1) {
            return point(base.0, base.1, OperatingRegion::Base, false);
        }
        if env.region == OperatingRegion::Overspeed || demand >= env.torque {
            return point(env.x, env.q, env.region, true);
        }
        let (x, q) = b.weakened(demand, base.0, &env);
        point(x, q, OperatingRegion::FieldWeakening, false)
    }

    /// The signed amplitude whose base reference has the torque `torque` (N m).
    pub(crate) fn amplitude_for(&self, torque: T) -> T {
        self.base.amplitude_for(torque / self.torque_gain)
    }
}

/// The largest torque on the voltage boundary within the circle, and where the boundary's torque
/// flank that field weakening runs along ends.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Envelope<T> {
    x: T,
    q: T,
    /// Flux torque at `(x, q)` (Wb A).
    torque: T,
    region: OperatingRegion,
    /// The boundary's rightmost `id` (where its upper and lower halves meet).
    right: T,
}

/// The voltage boundary `|v| = V` at the speed `w ≥ 0` in the coordinates `(x, q) = (id, s iq)`,
/// `iq = σ q` in the frame of `w` (see [`FieldWeakeningReference::point_valid`]). With
/// `g(x) = ψf + (Ld − Lq) x` and `|v|² − V² = a q² + 2 b(x) q + c(x)`:
/// `a = Rs² + w² Lq²`, `b = σ Rs w g`, `c = Rs² x² + w² (Ld x + ψf)² − V²`; the boundary's halves are
/// `q = (−b ± √(b² − a c)) / a`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Boundary<T> {
    rs: T,
    ld: T,
    lq: T,
    psi_f: T,
    /// `Ld − Lq`.
    dl: T,
    w: T,
    /// `σ Rs w`.
    srw: T,
    v2: T,
    a: T,
    inv_a: T,
}

impl<T: Real> Boundary<T> {
    fn new(r: &FieldWeakeningReference<T>, w: T, sigma: T, v: T) -> Self {
        let a = r.rs * r.rs + w * w * r.lq * r.lq;
        Self {
            rs: r.rs,
            ld: r.ld,
            lq: r.lq,
            psi_f: r.psi_f,
            dl: r.ld - r.lq,
            w,
            srw: sigma * r.rs * w,
            v2: v * v,
            a,
            inv_a: T::one() / a,
        }
    }

    #[inline]
    fn g(&self, x: T) -> T {
        self.psi_f + self.dl * x
    }

    #[inline]
    fn c(&self, x: T) -> T {
        let flux = self.ld * x + self.psi_f;
        self.rs * self.rs * x * x + self.w * self.w * flux * flux - self.v2
    }

    #[inline]
    fn b(&self, x: T) -> T {
        self.srw * self.g(x)
    }

    /// `√(b² − a c)`, zero outside the boundary's `id` range.
    #[inline]
    fn root_disc(&self, x: T) -> T {
        let b = self.b(x);
        (b * b - self.a * self.c(x)).max(T::zero()).sqrt()
    }

    #[inline]
    fn upper(&self, x: T) -> T {
        (self.root_disc(x) - self.b(x)) * self.inv_a
    }

    #[inline]
    fn lower(&self, x: T) -> T {
        (-self.root_disc(x) - self.b(x)) * self.inv_a
    }

    /// Flux torque `q g(x)` (Wb A; positive in the requested direction).
    #[inline]
    fn torque(&self, x: T, q: T) -> T {
        q * self.g(x)
    }

    #[inline]
    fn fits(&self, x: T, q: T) -> bool {
        (self.a * q + T::of(2.0) * self.b(x)) * q + self.c(x) <= T::zero()
    }

    /// The `id` range of the boundary, roots of `b² − a c` (a concave quadratic in `x`).
    fn extent(&self) -> Option<(T, T)> {
        let (r2, w2) = (self.rs * self.rs, self.w * self.w);
        let srw2 = self.srw * self.srw;
        let p = srw2 * self.dl * self.dl - self.a * (r2 + w2 * self.ld * self.ld);
        let h = (srw2 * self.dl - self.a * w2 * self.ld) * self.psi_f;
        let k = self.a * self.v2 - w2 * w2 * self.lq * self.lq * self.psi_f * self.psi_f;
        quadratic_roots(p, h, k)
    }

    /// The `id` range where zero torque fits (`c ≤ 0`), if any.
    fn zero_torque_range(&self) -> Option<(T, T)> {
        let w2 = self.w * self.w;
        let p = self.rs * self.rs + w2 * self.ld * self.ld;
        quadratic_roots(p, w2 * self.ld * self.psi_f, w2 * self.psi_f * self.psi_f - self.v2)
    }

    /// The current of least voltage within the circle: the current of zero voltage,
    /// `−[[Rs, −w Lq], [w Ld, Rs]]⁻¹ (0, w ψf)`, brought onto the circle if outside it.
    fn least_voltage(&self, im: T) -> Envelope<T> {
        let det = self.rs * self.rs + self.w * self.w * self.ld * self.lq;
        let x = -self.w * self.w * self.lq * self.psi_f / det;
        // σ q: the q current in the frame of w; σ q = −Rs w ψf / det, so q = −σ Rs w ψf / det.
        let q = -self.srw * self.psi_f / det;
        let n = x.hypot(q);
        let k = if n > im { im / n } else { T::one() };
        let (x, q) = (x * k, q * k);
        Envelope { x, q, torque: self.torque(x, q), region: OperatingRegion::Overspeed, right: x }
    }

    /// `d/dx` of the upper half's torque `q(x) g(x)`, `q = (√D − b)/a`, `D = b² − a c`; not finite
    /// where the half is vertical (the boundary's extreme `id`, `D = 0`).
    fn torque_slope(&self, x: T) -> T {
        let two = T::of(2.0);
        let (root, b) = (self.root_disc(x), self.b(x));
        let db = self.srw * self.dl;
        let dc = two * (self.rs * self.rs * x + self.w * self.w * self.ld * (self.ld * x + self.psi_f));
        let dq = ((two * b * db - self.a * dc) / (two * root) - db) * self.inv_a;
        dq * self.g(x) + (root - b) * self.inv_a * self.dl
    }

    /// The `id` of the upper half's torque peak (MTPV) on `[lo, hi]`, where that torque is unimodal:
    /// golden section until the peak is bracketed away from the ends, then the root of the slope
    /// (superlinear, where golden section alone needs 40 steps for the same precision).
    fn peak(&self, lo: T, hi: T) -> T {
        let torque = |x: T| self.torque(x, self.upper(x));
        let (lo, hi, best) = golden_bracket(torque, lo, hi, BRACKET_STEPS);
        let (s_lo, s_hi) = (self.torque_slope(lo), self.torque_slope(hi));
        if s_lo.is_finite() && s_hi.is_finite() && s_lo > T::zero() && s_hi < T::zero() {
            regula_falsi(|x| self.torque_slope(x), lo, hi, s_lo, s_hi)
        } else if s_lo.is_finite() && s_hi.is_finite() {
            // The slope keeps its sign: the peak is at an end of the range.
            best
        } else {
            golden_bracket(torque, lo, hi, GOLDEN_STEPS).2
        }
    }

    /// The largest torque within the circle `im` on the boundary (the point of least voltage if none
    /// is positive).
    fn envelope(&self, im: T) -> Envelope<T> {
        let overspeed = self.least_voltage(im);
        let Some(extent) = self.extent() else { return overspeed };
        let right = extent.1;
        // The upper half has q ≥ 0 where c ≤ 0 when b > 0 (motoring: the resistive drop adds), and
        // wherever the boundary exists when b < 0 (braking); g > 0 keeps b's sign that of σ.
        let positive_q = if self.srw > T::zero() { self.zero_torque_range() } else { Some(extent) };
        let Some((lo, end)) = positive_q else { return overspeed };
        // Where g > 0: the torque keeps its sign (beyond, more q would mean less torque).
        let (g_lo, g_hi) = if self.dl < T::zero() {
            (-T::infinity(), -self.psi_f / self.dl)
        } else if self.dl > T::zero() {
            (-self.psi_f / self.dl, T::infinity())
        } else {
            (-T::infinity(), T::infinity())
        };
        let lo = lo.max(-im).max(g_lo);
        let hi = end.min(im).min(g_hi);
        if !(lo < hi) {
            return overspeed;
        }
        let x_m = self.peak(lo, hi);
        let q_m = self.upper(x_m);
        let t_m = self.torque(x_m, q_m);
        if !(t_m > T::zero()) {
            return overspeed;
        }
        let over = |x: T| {
            let q = self.upper(x);
            x * x + q * q - im * im
        };
        let at_m = over(x_m);
        if at_m <= T::zero() {
            return Envelope { x: x_m, q: q_m, torque: t_m, region: OperatingRegion::Mtpv, right };
        }
        let at_end = over(end);
        if at_end > T::zero() {
            return overspeed;
        }
        let x = regula_falsi(over, x_m, end, at_m, at_end);
        let q = self.upper(x);
        Envelope { x, q, torque: self.torque(x, q), region: OperatingRegion::FieldWeakening, right }
    }

    /// The point of flux torque `demand` (below the envelope's) with the least current, for a base
    /// point at `id = x_base` that does not fit: where the curve of that torque, followed from the base
    /// point towards negative `id`, enters the voltage region.
    fn weakened(&self, demand: T, x_base: T, env: &Envelope<T>) -> (T, T) {
        let r = x_base.min(env.right);
        let at_r = self.torque(r, self.upper(r)) - demand;
        if at_r <= T::zero() {
            let f = |x: T| self.torque(x, self.upper(x)) - demand;
            let x = regula_falsi(f, env.x, r, env.torque - demand, at_r);
            return (x, self.upper(x));
        }
        // Braking near the boundary's right end: the curve passes below its upper half and enters
        // through the lower one, whose q runs from 0 (at the edge of c ≤ 0) up to the meeting point.
        match self.zero_torque_range() {
            Some((_, zero)) if zero < r => {
                let f = |x: T| self.torque(x, self.lower(x)) - demand;
                let x = regula_falsi(f, zero, r, -demand, self.torque(r, self.lower(r)) - demand);
                (x, self.lower(x))
            }
            _ => (env.x, env.q),
        }
    }
}

/// The real roots of `p x² + 2 h x + k` (`p ≠ 0`), smaller first, without cancellation.
fn quadratic_roots<T: Real>(p: T, h: T, k: T) -> Option<(T, T)> {
    let d = h * h - p * k;
    if !(d >= T::zero()) || p == T::zero() {
        return None;
    }
    let t = -(h + d.sqrt().copysign(h));
    let (r1, r2) = if t == T::zero() { (-h / p, -h / p) } else { (t / p, k / t) };
    Some((r1.min(r2), r1.max(r2)))
}

/// Golden-section steps that bracket the peak before the slope's root takes over: the bracket
/// shrinks to 0.618^8 ≈ 2 % of its width (≤ 2 Im), clear of the boundary's vertical ends.
const BRACKET_STEPS: usize = 8;

/// Golden-section steps when the slope cannot finish (a peak against a vertical end of the
/// boundary): with the first ones, 0.618^40 ≈ 4e-9 of the width.
const GOLDEN_STEPS: usize = 32;

/// `(√5 − 1)/2`: each golden-section step keeps this share of the bracket.
const INVERSE_GOLDEN_RATIO: f64 = 0.618_033_988_749_894_8;

/// `steps` of golden-section search for the maximum of the unimodal `f` on `[lo, hi]`: the bracket
/// left, and the best point evaluated (an end if `f` is monotone there).
fn golden_bracket<T: Real>(f: impl Fn(T) -> T, mut lo: T, mut hi: T, steps: usize) -> (T, T, T) {
    let r = T::of(INVERSE_GOLDEN_RATIO);
    let (mut x1, mut x2) = (hi - r * (hi - lo), lo + r * (hi - lo));
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..steps {
        if f1 < f2 {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + r * (hi - lo);
            f2 = f(x2);
        } else {
            hi = x2;
            (x2, f2) = (x1, f1);
            x1 = hi - r * (hi - lo);
            f1 = f(x1);
        }
    }
    (lo, hi, if f1 < f2 { x2 } else { x1 })
}

/// Most steps of [`regula_falsi`]; it converges superlinearly, in 6–12 steps on these functions.
const ROOT_STEPS: usize = 60;

/// A root of `f` between `a` and `b`, given `fa = f(a)` and `fb = f(b)` of opposite signs (the end
/// nearer zero if they are not), by the Illinois variant of regula falsi: bracketing like bisection,
/// converging like the secant, with no derivative.
fn regula_falsi<T: Real>(f: impl Fn(T) -> T, mut a: T, mut b: T, mut fa: T, mut fb: T) -> T {
    if fa == T::zero() {
        return a;
    }
    if fb == T::zero() || (fa > T::zero()) == (fb > T::zero()) {
        return if fa.abs() < fb.abs() { a } else { b };
    }
    let half = T::of(0.5);
    let mut kept = 0i8;
    let mut last = a;
    for _ in 0..ROOT_STEPS {
        let x = (a * fb - b * fa) / (fb - fa);
        let fx = f(x);
        // Superlinear convergence: once a step is at rounding level, so is the error.
        let tol = T::of(4.0) * T::epsilon() * (a.abs() + b.abs());
        if fx == T::zero() || !((b - a).abs() > tol) || !((x - last).abs() > tol) {
            return x;
        }
        last = x;
        if (fx > T::zero()) == (fb > T::zero()) {
            (b, fb) = (x, fx);
            if kept == 1 {
                fa = fa * half;
            }
            kept = 1;
        } else {
            (a, fa) = (x, fx);
            if kept == -1 {
                fb = fb * half;
            }
            kept = -1;
        }
    }
    (a * fb - b * fa) / (fb - fa)
}

/// What the feedback knows of the voltage the current controller used at the last sample.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Used<T> {
    /// Nothing yet (or since a reset).
    Unknown,
    /// The share of the circle the last command's voltage took.
    Share(T),
    /// A switching controller: the mean of its ticks, to be read at the next sample, against the
    /// circle of the last sample (V).
    Ticks(T),
}

/// The controller's field weakening: the reference and the feedback that trims its voltage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Weakener<T> {
    reference: FieldWeakeningReference<T>,
    fraction: T,
    gain_ts: T,
    half_ts: T,
    /// Added to `fraction`: the share of the circle planned is `fraction + trim`, in `[0.5, 1]`.
    trim: T,
    region: OperatingRegion,
    used: Used<T>,
}

/// One sample of [`Weakener::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Weakened<T> {
    /// The current reference (A).
    pub(crate) i_dq: Dq<T>,
    /// The amplitude whose base reference has the torque commanded (the speed PI tracks it).
    pub(crate) amplitude: T,
    pub(crate) status: FieldWeakeningStatus<T>,
}

impl<T: Real> Weakener<T> {
    /// What [`Weakener::step`] changes: the trim and the region.
    pub(crate) fn undo_point(&self) -> (T, OperatingRegion) {
        (self.trim, self.region)
    }

    /// Puts back a [`Weakener::undo_point`].
    pub(crate) fn undo(&mut self, (trim, region): (T, OperatingRegion)) {
        self.trim = trim;
        self.region = region;
    }

    /// For a validated configuration with field weakening.
    pub(crate) fn from_valid(c: &FocConfig<T>, settings: FieldWeakening<T>) -> Self {
        Self {
            reference: FieldWeakeningReference::from_valid(&c.machine, c.strategy),
            fraction: settings.voltage_fraction,
            gain_ts: settings.feedback_gain * c.sample_time,
            half_ts: T::of(0.5) * c.sample_time,
            trim: T::zero(),
            region: OperatingRegion::Base,
            used: Used::Unknown,
        }
    }

    /// The share of the circle the last sample used: from its command, or for a switching controller
    /// from `ticks`, the mean voltage of its ticks since then.
    pub(crate) fn used(&self, ticks: Option<AlphaBeta<T>>) -> Option<T> {
        match self.used {
            Used::Unknown => None,
            Used::Share(u) => Some(u),
            Used::Ticks(circle) => ticks.map(|v| v.norm() / circle),
        }
    }

    /// One sample: trims the plan by the last sample's `used` share, then gives the reference for the
    /// amplitude `is` (`|is| ≤ im`) at the speed `omega` with the circle `circle` (V) of this sample.
    pub(crate) fn step(&mut self, is: T, omega: T, circle: T, im: T, used: Option<T>) -> Weakened<T> {
        // Integrate only while the voltage binds, or would: below base speed the used share sits
        // under the fraction and the trim would wind up.
        if let Some(u) = used
            && (self.region != OperatingRegion::Base || u > self.fraction)
        {
            let lo = T::of(MIN_FRACTION) - self.fraction;
            self.trim =
                (self.trim + self.gain_ts * (self.fraction - u)).max(lo).min(T::one() - self.fraction);
        }
        // A voltage held over the sample reaches the turning rotor shortened by sinc(ω Ts/2).
        let budget = (self.fraction + self.trim) * circle * hold_gain(omega * self.half_ts);
        let point = self.reference.point_valid(is, omega, budget, im);
        self.region = point.region;
        let amplitude = if point.torque_limited {
            self.reference.amplitude_for(point.torque).max(-im).min(im)
        } else {
            is
        };
        let status = FieldWeakeningStatus {
            region: point.region,
            torque: point.torque,
            max_torque: point.max_torque,
            torque_limited: point.torque_limited,
            voltage_budget: budget,
        };
        Weakened { i_dq: point.i_dq, amplitude, status }
    }

    /// Records the voltage of the command just given (`None`: a switching controller, whose ticks
    /// are read at the next sample) against the circle `circle` (V) it was limited to.
    pub(crate) fn observe(&mut self, v_ab: Option<AlphaBeta<T>>, circle: T) {
        self.used = match v_ab {
            Some(v) => Used::Share(v.norm() / circle),
            None => Used::Ticks(circle),
        };
    }

    /// Back to no trim and no observation.
    pub(crate) fn reset(&mut self) {
        self.trim = T::zero();
        self.region = OperatingRegion::Base;
        self.used = Used::Unknown;
    }
}

/// What field weakening did at a sample ([`FocOutput::field_weakening`](crate::FocOutput)).
///
/// ```
/// use foc_controller::{FieldWeakening, FocConfig, FocController, FocInput, OperatingRegion};
/// let cfg = FocConfig::<f64>::chbeb2009().with_field_weakening(Some(FieldWeakening::recommended()));
/// let mut foc = FocController::new(cfg).unwrap();
/// let out = foc.step(FocInput { speed_ref: 100.0, dc_voltage: 316.0, ..Default::default() }).unwrap();
/// let fw = out.field_weakening.unwrap();
/// assert_eq!((fw.region, fw.torque_limited), (OperatingRegion::Base, false));
/// assert!((fw.voltage_budget - 0.95 * 316.0 / 3f64.sqrt()).abs() < 1e-9); // at standstill
/// assert!(!out.speed_limited());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldWeakeningStatus<T> {
    /// Where the reference lies.
    pub region: OperatingRegion,
    /// The reference's torque by the model (N m).
    pub torque: T,
    /// The largest torque the current and voltage limits allow at this speed and DC link, in the
    /// direction the speed loop asks for (model, N m; `0` in [`OperatingRegion::Overspeed`]).
    pub max_torque: T,
    /// Whether the speed loop asked for more than `max_torque` (the speed PI then tracks the torque
    /// given, so it does not wind up).
    pub torque_limited: bool,
    /// The steady-state rotor-frame voltage the reference was planned for (V): `(voltage_fraction +
    /// trim) · m Vdc/√3 · sinc(ω Ts/2)`, with the measured `Vdc`.
    pub voltage_budget: T,
}
