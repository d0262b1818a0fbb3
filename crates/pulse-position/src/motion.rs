//! Whether the rotor turns, and if so its angle and speed, from short-circuit currents: what a drive
//! checks before any pulse test (which needs a stopped rotor) and what it needs to catch a spinning one.
//!
//! Shorting the winding (a zero vector) from zero current lets only the back-EMF drive current. On the
//! linear salient model with the speed constant over the short, the rotor-frame current after a short
//! of `t` is `x(t) = A⁻¹ (e^{A t} − I) b` with `A = [[−R/Ld, ω Lq/Ld], [−ω Ld/Lq, −R/Lq]]` and
//! `b = (0, −ω ψf/Lq)` ([`ShortCircuit`]): it starts along −q (for ω > 0) and bends towards −d, the
//! demagnetising direction, with a magnitude that grows with `|ω|`. So:
//!
//! 1. **Magnitude.** Shorts of doubling length from `first_short` until the current is readable: its
//!    size gives `|ω|`. No readable current even at `max_short` means the rotor is at rest (slower than
//!    `rest_speed`).
//! 2. **Rotation.** A second short of the same length a spacing `Δ` later (chosen from `|ω|` to turn the
//!    rotor by about a radian): both currents sit at the same angle to the rotor, so the angle between
//!    them is `ω Δ` — speed and direction — and the angle of the last one, less that of `x(t)`, is the
//!    rotor's.
//!
//! [`MotionCheck`] runs this without blocking, like [`crate::DetectionSequence`]: it asks for a short
//! (and when), and is handed the read-back.

use crate::{FieldError, PhaseCurrents, Scalar, of};
use pmsm_model::params::MotorParams;

/// The short-circuit response of the linear salient model (see the module documentation).
///
/// ```
/// use pmsm_model::params::MotorParams;
/// use pulse_position::motion::ShortCircuit;
/// let m = ShortCircuit::new(&MotorParams::<f64>::chbeb2009());
/// // At 1000 rpm (523.6 rad/s electrical) a 100 µs short drives about 0.42 A along −q, a little −d.
/// let (id, iq) = m.current(523.6, 100e-6);
/// assert!(iq < -0.4 && iq > -0.45 && id < 0.0 && id > -0.03, "{id} {iq}");
/// // At rest it drives nothing.
/// assert_eq!(m.current(0.0, 100e-6), (0.0, 0.0));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShortCircuit<T> {
    rs: T,
    ld: T,
    lq: T,
    psi_f: T,
}

impl<T: Scalar> ShortCircuit<T> {
    /// The model of motor `p` (its `Rs`, `Ld`, `Lq` and `ψf`).
    pub fn new(p: &MotorParams<T>) -> Self
    where
        T: pmsm_model::Real,
    {
        Self { rs: p.rs(), ld: p.ld(), lq: p.lq(), psi_f: p.psi_f() }
    }

    /// The rotor-frame current `(id, iq)` (A) after a short of `t` seconds from zero current at
    /// electrical speed `omega` (rad/s).
    pub fn current(&self, omega: T, t: T) -> (T, T) {
        let (r, ld, lq) = (self.rs, self.ld, self.lq);
        let (a00, a01, a10, a11) = (-r / ld, omega * lq / ld, -omega * ld / lq, -r / lq);
        let b1 = -omega * self.psi_f / lq;
        // e^{A t} for a 2×2 A through its eigenvalues s ± ν (real or complex).
        let s = (a00 + a11) * of(0.5);
        let det = a00 * a11 - a01 * a10;
        let disc = s * s - det;
        let (c, k) = if disc < T::zero() {
            let nu = (-disc).sqrt();
            ((nu * t).cos(), (nu * t).sin() / nu)
        } else if disc > T::zero() {
            let nu = disc.sqrt();
            ((nu * t).cosh(), (nu * t).sinh() / nu)
        } else {
            (T::one(), t)
        };
        let g = (s * t).exp();
        // Only the second column of e^{At} meets b = (0, b1).
        let e01 = g * k * a01;
        let e11 = g * (c + k * (a11 - s));
        // (e^{At} − I) b, then A⁻¹ of it.
        let (y0, y1) = (e01 * b1, (e11 - T::one()) * b1);
        ((a11 * y0 - a01 * y1) / det, (-a10 * y0 + a00 * y1) / det)
    }

    /// `|x(t)|` (A): the size of the current after a short of `t` at speed `omega`.
    pub fn magnitude(&self, omega: T, t: T) -> T {
        let (id, iq) = self.current(omega, t);
        id.hypot(iq)
    }

    /// The speed `|ω|` (rad/s, at most `limit`) whose short of `t` drives a current of size `magnitude`,
    /// by bisection (the size grows with `|ω|` while `|ω| t` stays below about 1); `None` above `limit`.
    pub fn speed_of(&self, magnitude: T, t: T, limit: T) -> Option<T> {
        if !(self.magnitude(limit, t) >= magnitude) {
            return None;
        }
        let (mut lo, mut hi) = (T::zero(), limit);
        for _ in 0..60 {
            let mid = (lo + hi) * of(0.5);
            if self.magnitude(mid, t) < magnitude {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some((lo + hi) * of(0.5))
    }
}

/// Settings of the motion check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionConfig<T> {
    /// The first short (s); each unreadable one doubles it. Default 25 µs.
    pub first_short: T,
    /// The longest short (s). Default 4 ms: at 50 rpm on the built-in motor it drives 0.6 A.
    pub max_short: T,
    /// Current (A) a short's read-back must reach to be used; shorts double until it does or reach
    /// `max_short`, where any current above the rest level still serves. Default 1 A.
    pub readable_current: T,
    /// Noise of each phase reading (A rms), which sets how far above it "readable" must be and the
    /// uncertainty of the result. Default 20 mA.
    pub noise_rms: T,
    /// Electrical speed (rad/s) below which the rotor counts as at rest: the pulse test's limit. A rotor
    /// between it and the readable speed is too slow to catch and must be braked. Default 5 rad/s
    /// (10 rpm on 5 pole pairs).
    pub rest_speed: T,
    /// Fastest electrical speed to look for (rad/s). Default 3000 rad/s (5700 rpm on 5 pole pairs).
    pub max_speed: T,
    /// Rotation (rad electrical) the spacing between the two shorts aims for. Default 1 rad.
    pub target_rotation: T,
    /// Longest spacing between the two shorts (s). Default 30 ms.
    pub max_spacing: T,
    /// Longest decay after a short (s). Default 2 ms.
    pub decay_timeout: T,
}

impl<T: Scalar> Default for MotionConfig<T> {
    fn default() -> Self {
        Self {
            first_short: of(25e-6),
            max_short: of(4e-3),
            readable_current: T::one(),
            noise_rms: of(0.02),
            rest_speed: of(5.0),
            max_speed: of(3000.0),
            target_rotation: T::one(),
            max_spacing: of(30e-3),
            decay_timeout: of(2e-3),
        }
    }
}

impl<T: Scalar> MotionConfig<T> {
    /// Checks the settings; the error names the field.
    ///
    /// # Errors
    /// A time, current or speed that is not finite and positive, or a longest short below the first.
    pub fn validate(&self) -> Result<(), FieldError> {
        let fields = [
            ("first_short", self.first_short),
            ("max_short", self.max_short),
            ("readable_current", self.readable_current),
            ("rest_speed", self.rest_speed),
            ("max_speed", self.max_speed),
            ("target_rotation", self.target_rotation),
            ("max_spacing", self.max_spacing),
            ("decay_timeout", self.decay_timeout),
        ];
        for (field, v) in fields {
            if !(v > T::zero() && v.is_finite()) {
                return Err(FieldError::new(field, crate::saliency::to_f64(v), "positive and finite"));
            }
        }
        if !(self.noise_rms >= T::zero() && self.noise_rms.is_finite()) {
            return Err(FieldError::new(
                "noise_rms",
                crate::saliency::to_f64(self.noise_rms),
                "non-negative and finite",
            ));
        }
        if !(self.max_short >= self.first_short) {
            return Err(FieldError::new(
                "max_short",
                crate::saliency::to_f64(self.max_short),
                "at least first_short",
            ));
        }
        Ok(())
    }
}

impl<T: Scalar> MotionConfig<T> {
    /// This configuration made able to tell "at rest" at its noise (the condition of
    /// [`MotionCheck::new`]: a rotor at `rest_speed` must drive six noise deviations in the longest
    /// short). First `max_short` is doubled, at most up to `max_spacing`; the short-circuit current of a
    /// slow rotor is about `ω ψf / R` at most, so a noisy sensor may need more: then `rest_speed` is
    /// doubled, at most eight times — the pulse test then runs on rotors that slow (at 40 rad/s it would
    /// see the rotor turn by 27° in its 12 ms). The defaults suit the built-in motor at 20 mA.
    ///
    /// ```
    /// use pmsm_model::params::MotorParams;
    /// use pulse_position::motion::{MotionCheck, MotionConfig, ShortCircuit};
    /// let model = ShortCircuit::new(&MotorParams::<f64>::chbeb2009());
    /// assert_eq!(MotionConfig::<f64>::default().fitted(&model)?, MotionConfig::default());
    /// let noisy = MotionConfig { noise_rms: 0.05, ..MotionConfig::default() };
    /// assert!(MotionCheck::new(noisy, model).is_err()); // 4 ms cannot tell 5 rad/s from 50 mA
    /// let fitted = noisy.fitted(&model)?;
    /// assert_eq!((fitted.max_short, fitted.rest_speed), (16e-3, 10.0));
    /// assert!(MotionCheck::new(fitted, model).is_ok());
    /// # Ok::<(), pulse_position::FieldError>(())
    /// ```
    ///
    /// # Errors
    /// An invalid setting, or no short up to `max_spacing` long enough even at eight times
    /// `rest_speed` (`noise_rms` named: the sensor is too noisy for the check on this motor).
    pub fn fitted(mut self, model: &ShortCircuit<T>) -> Result<Self, FieldError> {
        self.validate()?;
        let slowest = self.rest_speed * of(8.0);
        while !self.tells_rest(model) {
            if self.max_short + self.max_short <= self.max_spacing {
                self.max_short = self.max_short + self.max_short;
            } else if self.rest_speed + self.rest_speed <= slowest {
                self.rest_speed = self.rest_speed + self.rest_speed;
            } else {
                return Err(FieldError::new(
                    "noise_rms",
                    crate::saliency::to_f64(self.noise_rms),
                    "small enough that shorts up to max_spacing tell a rotor at 8 × rest_speed from rest",
                ));
            }
        }
        Ok(self)
    }

    /// The noise of each αβ component of a read-back: √(2/3) of a phase's.
    fn sigma(&self) -> T {
        self.noise_rms * of(0.816_496_580_927_726)
    }

    /// Whether a rotor at `rest_speed` drives at least six deviations of the noise in the longest short.
    fn tells_rest(&self, model: &ShortCircuit<T>) -> bool {
        model.magnitude(self.rest_speed, self.max_short) >= of::<T>(6.0) * self.sigma()
    }
}

fn too_short<T: Scalar>(max_short: T) -> FieldError {
    FieldError::new(
        "max_short",
        crate::saliency::to_f64(max_short),
        "long enough that a rotor at rest_speed drives six noise deviations in it",
    )
}

/// A short the caller must apply: the zero vector for `duration` from zero current, the phase currents
/// read at its end, then the current brought back to zero within `decay_timeout`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShortRequest<T> {
    /// How long to short the winding (s).
    pub duration: T,
    /// The longest the decay after it may take (s).
    pub decay_timeout: T,
    /// The earliest time (s, on the check's clock) at which the short may *end*; the caller waits with
    /// the gates off until then.
    pub not_before: T,
}

/// What the check found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion<T> {
    /// Slower than `rest_speed`: the pulse test may run.
    AtRest,
    /// The rotor turns: its state at the end of the last short.
    Turning {
        /// Electrical angle (rad, `[0, 2π)`) at time `at`.
        angle: T,
        /// Electrical speed (rad/s), signed.
        speed: T,
        /// When the angle held (s, on the check's clock).
        at: T,
        /// Standard deviation of the angle (rad).
        angle_sigma: T,
        /// Standard deviation of the speed (rad/s).
        speed_sigma: T,
    },
    /// The rotor turns, but too slowly to read its angle reliably (or the two shorts disagree): brake and
    /// look again.
    Unreadable {
        /// The speed the current's size suggests (rad/s, unsigned; zero when unknown).
        speed: T,
    },
}

/// The outcome of a read-back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionStep<T> {
    /// Apply this short next.
    Short(ShortRequest<T>),
    /// The check is over.
    Done(Motion<T>),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage<T> {
    /// Doubling the short until its current is readable.
    Size {
        duration: T,
    },
    /// The first readable current: the short length that gave it, its αβ angle `phi`, when it ended,
    /// and the speed its size suggests.
    Turn {
        duration: T,
        phi: T,
        at: T,
        speed: T,
    },
    Done(Motion<T>),
}

/// The motion check in progress (see the module documentation): ask for the [`pending`](Self::pending)
/// short, apply it, and hand back its read-back with [`respond`](Self::respond).
///
/// ```
/// use pmsm_model::params::MotorParams;
/// use pulse_position::motion::{Motion, MotionCheck, MotionConfig, MotionStep, ShortCircuit};
/// use pulse_position::PhaseCurrents;
///
/// let p = MotorParams::<f64>::chbeb2009();
/// let model = ShortCircuit::new(&p);
/// let (theta0, omega) = (1.0_f64, -800.0); // turning backwards
/// // What a short of `d` ending at `t` reads: the model's current, turned to the rotor's angle then.
/// let read = |d: f64, t: f64| {
///     let (id, iq) = model.current(omega, d);
///     let th = theta0 + omega * t;
///     let (s, c) = th.sin_cos();
///     let (al, be) = (id * c - iq * s, id * s + iq * c);
///     PhaseCurrents::new(al, -0.5 * al + 0.75f64.sqrt() * be, -0.5 * al - 0.75f64.sqrt() * be)
/// };
/// let mut check = MotionCheck::new(MotionConfig::default(), model)?;
/// let mut t = 0.0;
/// let mut next = check.pending().unwrap();
/// let found = loop {
///     t = (t + next.duration).max(next.not_before);
///     match check.respond(read(next.duration, t), t) {
///         MotionStep::Short(r) => next = r,
///         MotionStep::Done(m) => break m,
///     }
///     t += 50e-6; // the decay
/// };
/// let Motion::Turning { angle, speed, at, .. } = found else { panic!("{found:?}") };
/// assert!((speed - omega).abs() < 1.0);
/// let truth = (theta0 + omega * at).rem_euclid(std::f64::consts::TAU);
/// assert!((angle - truth).abs() < 1e-3, "{angle} vs {truth}");
/// # Ok::<(), pulse_position::FieldError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionCheck<T> {
    config: MotionConfig<T>,
    model: ShortCircuit<T>,
    /// Size of a longest short's read-back below which the rotor is at rest (A).
    rest_level: T,
    stage: Stage<T>,
    shorts: u16,
}

impl<T: Scalar> MotionCheck<T> {
    /// A check about to start with the first short.
    ///
    /// "At rest" must mean slower than `rest_speed`, the pulse test's limit, however the noise falls:
    /// a longest short's read-back counts as at rest only below what a rotor at `rest_speed` drives less
    /// two standard deviations of the noise on its size. So that a rotor truly at rest still reads below
    /// that (four deviations of margin), a rotor at `rest_speed` must drive at least six in the longest
    /// short; a shorter one is refused.
    ///
    /// ```
    /// use pmsm_model::params::MotorParams;
    /// use pulse_position::motion::{MotionCheck, MotionConfig, ShortCircuit};
    /// let model = ShortCircuit::new(&MotorParams::<f64>::chbeb2009());
    /// assert!(MotionCheck::new(MotionConfig::default(), model).is_ok());
    /// // 1 ms shorts cannot tell 5 rad/s from 20 mA of noise.
    /// let short = MotionConfig { max_short: 1e-3, ..MotionConfig::default() };
    /// assert_eq!(MotionCheck::new(short, model).unwrap_err().field, "max_short");
    /// ```
    ///
    /// # Errors
    /// The [`FieldError`] of an invalid setting, or `max_short` too short for `rest_speed` at this
    /// noise ([`MotionConfig::fitted`] lengthens it).
    pub fn new(config: MotionConfig<T>, model: ShortCircuit<T>) -> Result<Self, FieldError> {
        config.validate()?;
        if !config.tells_rest(&model) {
            return Err(too_short(config.max_short));
        }
        let rest_level = model.magnitude(config.rest_speed, config.max_short) - of::<T>(2.0) * config.sigma();
        Ok(Self { config, model, rest_level, stage: Stage::Size { duration: config.first_short }, shorts: 0 })
    }

    /// Shorts applied so far.
    pub fn shorts(&self) -> u16 {
        self.shorts
    }

    /// The short to apply next, or `None` once the check is over.
    pub fn pending(&self) -> Option<ShortRequest<T>> {
        let c = &self.config;
        match self.stage {
            Stage::Size { duration } => {
                Some(ShortRequest { duration, decay_timeout: c.decay_timeout, not_before: T::zero() })
            }
            Stage::Turn { duration, at, speed, .. } => {
                let spacing = (c.target_rotation / speed).min(c.max_spacing);
                Some(ShortRequest { duration, decay_timeout: c.decay_timeout, not_before: at + spacing })
            }
            Stage::Done(_) => None,
        }
    }

    /// The verdict, once the check is over.
    pub fn outcome(&self) -> Option<Motion<T>> {
        match self.stage {
            Stage::Done(m) => Some(m),
            _ => None,
        }
    }

    /// The read-back of the pending short: the phase currents at its end, and the time (s, on the check's
    /// clock, any origin) at which it ended. A non-finite read-back ends the check as unreadable.
    pub fn respond(&mut self, peak: PhaseCurrents<T>, at: T) -> MotionStep<T> {
        let c = self.config;
        self.shorts = self.shorts.saturating_add(1);
        let (alpha, beta) = clarke(peak);
        let size = alpha.hypot(beta);
        let readable = c.readable_current.max(of::<T>(10.0) * c.noise_rms);
        let next = match self.stage {
            _ if !(size.is_finite() && at.is_finite()) => {
                Stage::Done(Motion::Unreadable { speed: T::zero() })
            }
            Stage::Size { duration } if size >= readable => {
                match self.model.speed_of(size, duration, c.max_speed) {
                    Some(speed) if speed > T::zero() => {
                        Stage::Turn { duration, phi: beta.atan2(alpha), at, speed }
                    }
                    // A current larger than the fastest speed to look for could drive.
                    _ => Stage::Done(Motion::Unreadable { speed: c.max_speed }),
                }
            }
            Stage::Size { duration } if duration >= c.max_short => {
                let speed = self.model.speed_of(size, duration, c.max_speed).unwrap_or(T::zero());
                if size < self.rest_level {
                    Stage::Done(Motion::AtRest)
                } else if size >= of::<T>(10.0) * c.noise_rms && speed > T::zero() {
                    Stage::Turn { duration, phi: beta.atan2(alpha), at, speed }
                } else {
                    Stage::Done(Motion::Unreadable { speed })
                }
            }
            Stage::Size { duration } => Stage::Size { duration: (duration + duration).min(c.max_short) },
            Stage::Turn { duration, phi, at: at1, speed } => {
                Stage::Done(self.turning(duration, phi, at1, speed, peak, at))
            }
            Stage::Done(m) => Stage::Done(m),
        };
        self.stage = next;
        match self.pending() {
            Some(r) => MotionStep::Short(r),
            None => MotionStep::Done(self.outcome().unwrap_or(Motion::Unreadable { speed: T::zero() })),
        }
    }

    /// The verdict from the two readable shorts of `duration`: the first at angle `phi1` ending at `at1`
    /// with its size suggesting `speed`, the second read as `peak` ending at `at2`.
    fn turning(&self, duration: T, phi1: T, at1: T, speed: T, peak: PhaseCurrents<T>, at2: T) -> Motion<T> {
        let (alpha, beta) = clarke(peak);
        let size = alpha.hypot(beta);
        let dt = at2 - at1;
        let omega = wrap_pi(beta.atan2(alpha) - phi1) / dt;
        // The size and the rotation must tell the same speed: an aliased rotation (more than half a turn
        // between the shorts) or a rotor that changed speed shows up here.
        let agree = omega.abs() > speed * of(0.5) && omega.abs() < speed * of(2.0);
        if !(dt > T::zero() && agree) {
            return Motion::Unreadable { speed };
        }
        let (id, iq) = self.model.current(omega, duration);
        let angle = wrap_2pi(beta.atan2(alpha) - iq.atan2(id));
        let sigma_phi = self.config.noise_rms * of(0.82) / size.max(of(1e-9));
        // The model's error (parameters, saturation) on the angle of x(t): a few degrees.
        let angle_sigma = sigma_phi.hypot(of(5f64.to_radians()));
        let speed_sigma = (of::<T>(1.5) * sigma_phi / dt).hypot(omega.abs() * of(0.05));
        Motion::Turning { angle, speed: omega, at: at2, angle_sigma, speed_sigma }
    }
}

/// The amplitude-invariant Clarke transform of phase currents.
fn clarke<T: Scalar>(i: PhaseCurrents<T>) -> (T, T) {
    let third: T = of(1.0 / 3.0);
    let alpha = (i.a + i.a - i.b - i.c) * third;
    let beta = (i.b - i.c) * of(0.577_350_269_189_625_8);
    (alpha, beta)
}

/// `x` wrapped to `[−π, π)`.
fn wrap_pi<T: Scalar>(x: T) -> T {
    let tau = T::PI() + T::PI();
    let r = (x + T::PI()) % tau;
    (if r < T::zero() { r + tau } else { r }) - T::PI()
}

/// `x` wrapped to `[0, 2π)`.
fn wrap_2pi<T: Scalar>(x: T) -> T {
    let tau = T::PI() + T::PI();
    let r = x % tau;
    if r < T::zero() { r + tau } else { r }
}
