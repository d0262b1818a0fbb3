//! The magnet flux `ψf` from short circuits of the turning rotor, after an open-loop I–f start.
//!
//! Why not from the I–f voltages: the board measures no voltage, so the back-EMF would have to be read
//! from the commanded voltage, which carries the inverter's error, and an I–f start holds its current
//! near the magnet's axis (the rotor trails the current by the small load angle), where `id > 0`
//! saturates the d axis and the flux `ψf + Ld·id` is no longer linear in the current. A short from zero
//! current needs neither: a zero vector applies no inverter voltage to err, and its current grows from
//! zero along −q, so it stays where the pulse test measured the inductances.
//!
//! How: [`OpenLoopStart`] turns a current vector of fixed amplitude, starting along the detected d axis,
//! at a frequency ramped linearly to the target speed and then held; the rotor follows it, its d axis
//! trailing by the load angle the acceleration needs. Then the gates are opened until the current has
//! gone, and the winding is shorted repeatedly, each time from zero current for the same `t`
//! ([`FluxFromShorts`]). With the speed `ω` constant over a short, the linear salient model's current
//! after it is `ψf·x₁(ω, t)` (`pulse_position::motion::ShortCircuit` for `ψf = 1`): linear in `ψf`. The
//! angle of each read-back against the previous one gives `ω` (both sit at the same angle to the rotor),
//! and each read-back's size over `|x₁(ω, t)|` gives one `ψf`. Their mean is the estimate, its
//! uncertainty their scatter over `√n`. The last read-back also gives the rotor's angle, for the seed of
//! the closed loop that follows.

use num_traits::Float;
use pmsm_model::frames::{AlphaBeta, angle_diff, wrap_2pi};
use pmsm_model::params::{MotorParams, MotorSpec};
use pulse_position::motion::ShortCircuit;

use super::lsq::Mean;
use crate::model::Scalar;

/// An I–f start: the reference frame's angle and speed over time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpenLoopStart<T> {
    /// Current amplitude (A), along the reference frame's d axis.
    pub current: T,
    /// Target electrical speed (rad/s, signed).
    pub speed: T,
    /// Ramp time from standstill to `speed` (s).
    pub ramp: T,
    /// Time held at `speed` after the ramp (s), for the rotor to settle into step.
    pub hold: T,
}

impl<T: Scalar> OpenLoopStart<T> {
    /// The reference's electrical speed (rad/s) at time `t` (s) since the start.
    pub fn speed_at(&self, t: T) -> T {
        if t >= self.ramp { self.speed } else { self.speed * Float::max(t, T::zero()) / self.ramp }
    }

    /// Whether the start is over at time `t` (s).
    pub fn is_over(&self, t: T) -> bool {
        t >= self.ramp + self.hold
    }

    /// The total time (s).
    pub fn duration(&self) -> T {
        self.ramp + self.hold
    }
}

/// One short's read-back: the αβ current at its end and when it ended (s, any origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShortReading<T> {
    /// Current at the end of the short (A).
    pub current: AlphaBeta<T>,
    /// The time the short ended (s).
    pub at: T,
}

/// The flux estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FluxEstimate<T> {
    /// Magnet flux linkage `ψf` (Wb).
    pub psi_f: T,
    /// Its standard deviation (Wb).
    pub psi_f_sigma: T,
    /// Electrical speed at the last short (rad/s).
    pub speed: T,
    /// The rotor's electrical angle at the end of the last short (rad, `[0, 2π)`).
    pub angle: T,
    /// When the last short ended (s).
    pub at: T,
    /// Shorts used.
    pub shorts: usize,
}

/// Up to [`FluxFromShorts::CAPACITY`] short read-backs of one length, and the flux they give (see the
/// module documentation).
///
/// ```
/// use pmsm_model::frames::AlphaBeta;
/// use pmsm_model::params::MotorParams;
/// use pulse_position::motion::ShortCircuit;
/// use sensorless_drive::commission::{FluxFromShorts, ShortReading};
///
/// let p = MotorParams::<f64>::chbeb2009();
/// let model = ShortCircuit::new(&p);
/// let (omega, t) = (400.0, 200e-6);
/// let mut shorts = FluxFromShorts::new(p.rs(), p.ld(), p.lq(), t).unwrap();
/// for k in 0..6 {
///     let at = 2.5e-3 * k as f64;
///     let (id, iq) = model.current(omega, t);
///     let th = 0.3 + omega * at;
///     let (s, c) = th.sin_cos();
///     shorts.push(ShortReading { current: AlphaBeta::new(id * c - iq * s, id * s + iq * c), at });
/// }
/// let f = shorts.estimate().unwrap();
/// assert!((f.psi_f / p.psi_f() - 1.0).abs() < 1e-9);
/// assert!((f.speed - omega).abs() < 1e-6);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FluxFromShorts<T> {
    unit: ShortCircuit<T>,
    duration: T,
    readings: [Option<ShortReading<T>>; 16],
    n: usize,
}

impl<T: Scalar> FluxFromShorts<T> {
    /// The most read-backs kept.
    pub const CAPACITY: usize = 16;

    /// Shorts of `duration` (s) on a winding of `rs` (Ω), `ld` and `lq` (H).
    ///
    /// # Errors
    /// A parameter that is not finite and positive, named (`rs`, `ld`, `lq`, `duration`).
    pub fn new(rs: T, ld: T, lq: T, duration: T) -> Result<Self, pmsm_model::FieldError> {
        pmsm_model::error::check("duration", duration, |t| t > T::zero(), "finite and > 0 s")?;
        let spec = MotorSpec {
            pole_pairs: 1,
            rs,
            ld,
            lq,
            psi_f: T::one(),
            inertia: T::one(),
            friction: T::zero(),
            leakage: T::zero(),
        };
        let unit = ShortCircuit::new(&MotorParams::new(spec)?);
        Ok(Self { unit, duration, readings: [None; 16], n: 0 })
    }

    /// The short's length (s).
    pub fn duration(&self) -> T {
        self.duration
    }

    /// Read-backs so far.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether none has been pushed.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Adds a read-back; beyond [`CAPACITY`](Self::CAPACITY) the oldest is dropped.
    pub fn push(&mut self, reading: ShortReading<T>) {
        if self.n == Self::CAPACITY {
            self.readings.copy_within(1.., 0);
            self.n -= 1;
        }
        self.readings[self.n] = Some(reading);
        self.n += 1;
    }

    /// The speed between read-backs `a` and `b` (rad/s).
    fn speed_between(a: &ShortReading<T>, b: &ShortReading<T>) -> T {
        let phi = |r: &ShortReading<T>| Float::atan2(r.current.beta, r.current.alpha);
        angle_diff(phi(b), phi(a)) / (b.at - a.at)
    }

    /// The estimate from at least two read-backs; `None` with fewer, or when the read-backs give no
    /// finite positive flux (no current: the rotor is not turning).
    pub fn estimate(&self) -> Option<FluxEstimate<T>> {
        let get = |k: usize| self.readings.get(k).copied().flatten();
        if self.n < 2 {
            return None;
        }
        let mut flux = Mean::new();
        let mut last_speed = T::zero();
        for k in 0..self.n {
            // The speed at a read-back: from its neighbours on both sides where it has them.
            let (a, b) = (k.saturating_sub(1), (k + 1).min(self.n - 1));
            let speed = Self::speed_between(&get(a)?, &get(b)?);
            let x = self.unit.magnitude(speed, self.duration);
            flux.push(get(k)?.current.norm() / x);
            last_speed = speed;
        }
        let last = get(self.n - 1)?;
        let (id, iq) = self.unit.current(last_speed, self.duration);
        let angle = wrap_2pi(Float::atan2(last.current.beta, last.current.alpha) - Float::atan2(iq, id));
        let psi_f = flux.mean();
        (Float::is_finite(psi_f) && psi_f > T::zero()).then_some(FluxEstimate {
            psi_f,
            psi_f_sigma: flux.std_error(),
            speed: last_speed,
            angle,
            at: last.at,
            shorts: self.n,
        })
    }
}
