//! The dq current controller: two PI loops with decoupling, the DC-link voltage limit, compensation
//! of the sample-and-hold, and space-vector modulation.
//!
//! One sample, in order:
//! 1. Park the measured αβ current with the sampled angle θ.
//! 2. PI on each axis, plus the decoupling feedforward from the motor model:
//!    `vd = PI_d − ω Lq īq`, `vq = PI_q + ω (Ld īd + ψf)`, with `ī` the mean current expected over
//!    the coming sample, `ī = i + κ (i* − i)`. The loop moves the current by `(1 − p)` of the error
//!    per sample (`p` its closed-loop pole), so `κ = (1 − p)/2`; with the measured current alone
//!    (`κ = 0`) an iq step at 2000 rpm pushes id to 1.2 A, with `κ = (1 − p)/2` to 0.13 A.
//! 3. Divide by the hold gain (below) and limit to the circle `|v| ≤ m Vdc/√3` of the DC-link
//!    voltage measured at this sample (a sagging link shrinks the circle at once), **d axis first**:
//!    the d voltage is kept and the q voltage gets what is left, so near the limit the drive loses
//!    torque rather than control of the d current (whose drift would raise the voltage demand further).
//! 4. Inverse Park with the advanced angle `θ + k_adv ω Ts`, then SVPWM, then (if configured) the
//!    dead-time correction of the duties for the measured current rotated to the same advanced angle
//!    (see [`crate::deadtime`]).
//! 5. Both PIs track the voltage actually applied (anti-windup, see [`crate::Pi`]). With field
//!    weakening configured ([`crate::FocConfig::field_weakening`]) an axis the limit cut holds its
//!    integrator instead (conditional integration), see below.
//!
//! **Why the advance and the hold gain.** The duties are held for the whole sample `Ts` (the αβ
//! voltage is constant) while the rotor turns by `ω Ts` — 60° electrical at 4000 rpm. Seen from the
//! rotor, the voltage rotates backwards through that angle, so its mean over the sample is the
//! command rotated back by `ω Ts / 2` and shortened by `sinc(ω Ts / 2) = sin(x)/x`. Rotating the
//! command forward by half the hold (`k_adv = 0.5`; `1.5` when the hardware applies the duties one
//! sample late) and dividing it by the sinc makes the *mean* rotor-frame voltage equal the
//! controller's demand. The limit in step 3 is applied to what the inverter must produce, i.e. after
//! the division.
//!
//! **Why field weakening holds the integrator of a cut axis.** Tracking the applied voltage makes the
//! PI's output continue from the limit, which is right when an axis's own demand saturates: the output
//! leaves the limit as soon as its error asks for less. With the d-first circle the q axis is also
//! cut when the *d* axis takes the voltage, which under field weakening is the normal response to a
//! DC-link sag or a jump of the field-weakening reference: for a sample the d PI asks for the whole
//! circle and vq is cut to zero. Tracking would then pull the q integrator down by the whole
//! back-EMF feedforward (about −100 V at 4000 rpm), and once d has moved the q loop would restart
//! from a starved voltage and recover only at its integral rate. Held, the integrator cannot wind up
//! either (it does not move while cut), and q gets its demand back as soon as the circle leaves room:
//! on a 316 → 250 V step at 4000 rpm under rated torque (`Ts` = 100 µs) the currents are back within
//! 5 % of their references after 1.2 ms instead of 12.3 ms. Without field weakening the controller
//! keeps tracking, so its results are unchanged.

use crate::config::FocConfig;
use crate::deadtime::DeadTimeCompensator;
use crate::error::InputError;
use crate::pi::{Pi, PiGains};
use crate::seams::{Actuation, CurrentCommand, CurrentControl, CurrentSample};
use crate::svpwm::{Modulation, Svpwm, voltage_circle};
use pmsm_model::frames::{AlphaBeta, Dq, Rotation};
use pmsm_model::{FieldError, Real};

/// Motor constants the current controller needs (the controller's *model*, which may differ from the
/// real motor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Decoupling<T> {
    pub(crate) ld: T,
    pub(crate) lq: T,
    pub(crate) psi_f: T,
    /// `κ` for the d and q axes: `(1 − p)/2`, `1 − p = Kp (1 − e^{−R Ts / L}) / R`.
    pub(crate) kappa: Dq<T>,
}

impl<T: Real> Decoupling<T> {
    /// The model with the feedforward weights `κ` for PI gains `d`, `q` (see the module docs).
    pub(crate) fn new(rs: T, ld: T, lq: T, psi_f: T, d: PiGains<T>, q: PiGains<T>, ts: T) -> Self {
        let kappa = |l: T, kp: T| {
            let one_minus_p = kp * (T::one() - (-rs * ts / l).exp()) / rs;
            (T::of(0.5) * one_minus_p).max(T::zero()).min(T::of(0.5))
        };
        Self { ld, lq, psi_f, kappa: Dq::new(kappa(ld, d.kp), kappa(lq, q.kp)) }
    }
}

/// Decoupled dq current controller with voltage limit, delay compensation and SVPWM: the
/// [`CurrentControl`] that [`crate::FocController::new`] builds. It drives the inverter by duties
/// ([`Actuation::Duties`]) and reports the voltage they apply with each command.
///
/// ```
/// use foc_controller::{CurrentControl, CurrentController, CurrentSample, FocConfig};
/// use pmsm_model::frames::{AlphaBeta, Dq};
/// let mut pi = CurrentController::new(&FocConfig::<f64>::chbeb2009()).unwrap();
/// let s = CurrentSample {
///     i_ab: AlphaBeta::new(0.0, 0.0),
///     theta: 0.0,
///     omega: 0.0,
///     i_dq_ref: Dq::new(0.0, 100.0), // far more than the DC link can drive in one sample
///     dc_voltage: 300.0,
///     ..Default::default()
/// };
/// let cmd = pi.sample(&s).unwrap();
/// assert!(cmd.voltage_limited);
/// // The circle of the sample's DC link, not the configured 316 V: 300 V / √3.
/// assert!((cmd.v_ab.unwrap().norm() - 300.0 / 3f64.sqrt()).abs() < 1e-9);
/// assert!((pi.voltage_limit() - 300.0 / 3f64.sqrt()).abs() < 1e-9);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentController<T> {
    pi_d: Pi<T>,
    pi_q: Pi<T>,
    model: Decoupling<T>,
    modulation_limit: T,
    /// The circle of the last sample (of the configured DC link before the first).
    v_max: T,
    /// `k_adv Ts`: the angle advance is this times ω.
    advance: T,
    half_ts: T,
    hold_compensation: bool,
    dead_time: Option<DeadTimeCompensator<T>>,
    /// Conditional integration on a cut axis instead of tracking (with field weakening).
    hold_cut_axis: bool,
}

impl<T: Real> CurrentController<T> {
    /// Validates `config` and builds the current loop it describes (integrators at zero); the same
    /// controller [`crate::FocController::new`] builds, for use on its own or shared through
    /// [`crate::FocController::with_current_controller`].
    ///
    /// ```
    /// use foc_controller::{CurrentController, FocConfig};
    /// let mut cfg = FocConfig::<f32>::chbeb2009();
    /// cfg.current_q.kp = -1.0;
    /// assert_eq!(CurrentController::new(&cfg).unwrap_err().field, "current_q.kp");
    /// ```
    pub fn new(config: &FocConfig<T>) -> Result<Self, FieldError> {
        config.validate()?;
        Self::from_valid_config(config)
    }

    /// [`CurrentController::new`] for a configuration already validated.
    pub(crate) fn from_valid_config(c: &FocConfig<T>) -> Result<Self, FieldError> {
        let m = c.machine;
        let ts = c.sample_time;
        let v_max = voltage_circle(c.modulation_limit, c.dc_voltage);
        // The PI clamps never act: the vector limit below decides and the PIs track it. Sized for the
        // configured DC link; the limit itself follows the sampled one.
        let wide = T::of(4.0) * v_max;
        Ok(Self {
            pi_d: Pi::new(c.current_d, ts, -wide, wide)?,
            pi_q: Pi::new(c.current_q, ts, -wide, wide)?,
            model: Decoupling::new(m.rs, m.ld, m.lq, m.psi_f, c.current_d, c.current_q, ts),
            modulation_limit: c.modulation_limit,
            v_max,
            advance: c.angle_advance * ts,
            half_ts: T::of(0.5) * ts,
            hold_compensation: c.hold_compensation,
            dead_time: c.dead_time_compensation.map(DeadTimeCompensator::new).transpose()?,
            hold_cut_axis: c.field_weakening.is_some(),
        })
    }

    /// [`CurrentControl::sample`] for inputs already known to be valid.
    #[inline]
    fn sample_valid(&mut self, s: &CurrentSample<T>) -> CurrentCommand<T> {
        let CurrentSample { i_ab, theta, omega, i_dq_ref: i_ref, dc_voltage, v_injection } = *s;
        let m = &self.model;
        let i = Rotation::new(theta).park(i_ab);
        let e = i_ref - i;
        let mean = Dq::new(i.d + m.kappa.d * e.d, i.q + m.kappa.q * e.q);
        let ff = Dq::new(-omega * m.lq * mean.q, omega * (m.ld * mean.d + m.psi_f));
        let demand = Dq::new(self.pi_d.unlimited(e.d), self.pi_q.unlimited(e.q)) + ff;

        let g = if self.hold_compensation { hold_gain(omega * self.half_ts) } else { T::one() };
        let wanted = demand * (T::one() / g);
        let modulator = Svpwm::from_valid(dc_voltage);
        let v_max = voltage_circle(self.modulation_limit, dc_voltage);
        let (cmd, circle_limited) = limit_d_first(wanted, v_max);

        let advanced = Rotation::new(theta + self.advance * omega);
        // The injection rides on the command; the loops never see it (their tracking below uses `cmd`).
        let total = cmd + v_injection;
        let Modulation { duties, v_ab, scale } = modulator.modulate(advanced.inverse_park(total));
        // The correction is for the current during the hold: the measured one, turned with the rotor, and
        // ramped by the injection (which alone, through the inductances, moves it in a straight line).
        let duties = match &self.dead_time {
            Some(c) => {
                let mid = advanced.inverse_park(i);
                let turning = AlphaBeta::new(-mid.beta, mid.alpha) * (omega * self.half_ts);
                let ramp = Dq::new(v_injection.d / m.ld, v_injection.q / m.lq) * self.half_ts;
                c.compensate_over_hold(duties, mid, turning + advanced.inverse_park(ramp))
            }
            None => duties,
        };
        let applied = cmd * (scale * g);
        let whole = scale == T::one();
        if !self.hold_cut_axis || (whole && cmd.d == wanted.d) {
            self.pi_d.track(e.d, applied.d - ff.d);
        }
        if !self.hold_cut_axis || (whole && cmd.q == wanted.q) {
            self.pi_q.track(e.q, applied.q - ff.q);
        }
        self.v_max = v_max;
        CurrentCommand {
            actuation: Actuation::Duties(duties),
            v_ab: Some(v_ab),
            v_dq: Some(total * (scale * g)),
            i_dq: i,
            voltage_limited: circle_limited || scale < T::one(),
        }
    }

    /// The dead-time compensator, if configured.
    ///
    /// ```
    /// use foc_controller::{CurrentController, FocConfig};
    /// let pi = CurrentController::new(&FocConfig::<f64>::chbeb2009()).unwrap();
    /// assert!(pi.dead_time_compensator().is_none());
    /// ```
    pub fn dead_time_compensator(&self) -> Option<&DeadTimeCompensator<T>> {
        self.dead_time.as_ref()
    }

    /// The radius of the voltage circle the last command was limited to, `m Vdc/√3` at that sample's
    /// DC-link voltage (V); before the first sample, at the configured one.
    ///
    /// ```
    /// use foc_controller::{CurrentController, FocConfig};
    /// let pi = CurrentController::new(&FocConfig::<f64>::chbeb2009()).unwrap();
    /// assert!((pi.voltage_limit() - 316.0 / 3f64.sqrt()).abs() < 1e-9);
    /// ```
    pub fn voltage_limit(&self) -> T {
        self.v_max
    }

    /// The d- and q-axis PI controllers (for inspection).
    ///
    /// ```
    /// use foc_controller::{CurrentController, FocConfig};
    /// let pi = CurrentController::new(&FocConfig::<f64>::chbeb2009()).unwrap();
    /// assert_eq!(pi.pi().0.integral(), 0.0);
    /// ```
    pub fn pi(&self) -> (&Pi<T>, &Pi<T>) {
        (&self.pi_d, &self.pi_q)
    }
}

/// Duties for the coming sample; the inputs are checked first ([`CurrentSample::check`]) and an
/// [`InputError`] leaves the integrators untouched.
impl<T: Real> CurrentControl<T> for CurrentController<T> {
    type Error = InputError;

    #[inline]
    fn sample(&mut self, s: &CurrentSample<T>) -> Result<CurrentCommand<T>, InputError> {
        s.check()?;
        Ok(self.sample_valid(s))
    }

    /// Clears both integrators.
    fn reset(&mut self) {
        self.pi_d.reset();
        self.pi_q.reset();
    }

    fn injects(&self) -> bool {
        true
    }
}

/// `sin(x)/x` for the hold of the voltage over a sample, `x = ω Ts / 2`, clamped to `|x| ≤ π/2`
/// (a sample of more than half an electrical turn is outside any sensible operation; the clamp keeps
/// the gain ≥ 2/π). Degree-8 Taylor polynomial: error < 3e-6 at the clamp, < 1e-10 at 4000 rpm.
#[inline]
pub(crate) fn hold_gain<T: Real>(x: T) -> T {
    let x = x.abs().min(T::FRAC_PI_2());
    let x2 = x * x;
    T::one()
        - x2 * (T::of(1.0 / 6.0)
            - x2 * (T::of(1.0 / 120.0) - x2 * (T::of(1.0 / 5040.0) - x2 * T::of(1.0 / 362_880.0))))
}

/// Limits `v` to the circle of radius `r`, keeping `vd` (clipped to `±r`) and giving `vq` the rest.
#[inline]
fn limit_d_first<T: Real>(v: Dq<T>, r: T) -> (Dq<T>, bool) {
    let d = v.d.max(-r).min(r);
    let q_max = (r * r - d * d).max(T::zero()).sqrt();
    let q = v.q.max(-q_max).min(q_max);
    (Dq::new(d, q), d != v.d || q != v.q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hold_gain_matches_sinc() {
        for k in 0..=100 {
            let x = f64::from(k) * core::f64::consts::FRAC_PI_2 / 100.0;
            let exact = if x == 0.0 { 1.0 } else { x.sin() / x };
            assert!((hold_gain(x) - exact).abs() < 3e-6, "x = {x}");
        }
    }

    #[test]
    fn d_first_limit_keeps_d_and_stays_on_circle() {
        let (v, hit) = limit_d_first(Dq::new(-120.0, 160.0_f64), 182.0);
        assert!(hit);
        assert_eq!(v.d, -120.0);
        assert!((v.d.hypot(v.q) - 182.0).abs() < 1e-9);
        let (v, hit) = limit_d_first(Dq::new(30.0, -40.0_f64), 182.0);
        assert!(!hit && v == Dq::new(30.0, -40.0));
    }
}
