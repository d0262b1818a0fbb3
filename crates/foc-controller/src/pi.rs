//! Discrete PI controller with output limits and back-calculation anti-windup.
//!
//! Form: `u_k = Kp e_k + x_k`, `x_{k+1} = x_k + Ki Ts e_k` (forward-Euler integrator, so the output at
//! a sample depends on the error at that sample without an extra delay).
//!
//! **Anti-windup: back-calculation with full tracking.** After the output has been limited — by the
//! controller's own clamp or by anything downstream (the dq voltage circle, the modulator's hexagon) —
//! the integrator is recomputed from the output that was *actually applied*:
//! `x_{k+1} = u_applied − Kp e_k + Ki Ts e_k`. While unsaturated this is the plain integrator; while
//! saturated the integrator holds exactly the value that reproduces the limit, so it cannot wind up and
//! the output leaves the limit as soon as the error asks for less. The scheme was chosen over
//! conditional integration because it needs no knowledge of *which* limit acted: the current
//! controller limits a 2-D voltage vector, and tracking the applied vector handles that the same way
//! as a scalar clamp.
//!
//! The same type serves the current loops (error in A, output in V) and the speed loop (error in
//! rad/s, output in A).

use crate::error::{check, non_negative};
use pmsm_model::{FieldError, Real};

/// Proportional and integral gains of a [`Pi`] controller (`u = Kp e + Ki ∫e dt`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiGains<T> {
    /// Proportional gain `Kp` (output units per error unit).
    pub kp: T,
    /// Integral gain `Ki` (output units per error unit and second).
    pub ki: T,
}

/// A discrete PI controller with output limits and back-calculation anti-windup.
///
/// ```
/// use foc_controller::{Pi, PiGains};
/// let mut pi = Pi::new(PiGains { kp: 2.0_f64, ki: 100.0 }, 1e-3, -5.0, 5.0).unwrap();
/// assert_eq!(pi.step(1.0), 2.0); // Kp e
/// assert!((pi.step(1.0) - 2.1).abs() < 1e-12); // Kp e + Ki Ts e
/// assert_eq!(pi.step(100.0), 5.0); // clamped
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pi<T> {
    kp: T,
    ki_ts: T,
    min: T,
    max: T,
    integral: T,
}

impl<T: Real> Pi<T> {
    /// A controller with `gains`, sample period `ts` (s) and output limits `[min, max]`.
    ///
    /// Gains must be finite and non-negative, `ts > 0`, and `min < max` (both finite).
    pub fn new(gains: PiGains<T>, ts: T, min: T, max: T) -> Result<Self, FieldError> {
        let kp = non_negative("kp", gains.kp)?;
        let ki = non_negative("ki", gains.ki)?;
        let ts = check("ts", ts, |v| v > T::zero(), "finite and > 0")?;
        let min = check("min", min, |_| true, "finite")?;
        check("max", max, |v| v > min, "finite and > min")?;
        Ok(Self { kp, ki_ts: ki * ts, min, max, integral: T::zero() })
    }

    /// One sample: clamps `Kp e + x` to the limits, tracks the clamped output and returns it.
    #[inline]
    pub fn step(&mut self, error: T) -> T {
        let u = self.unlimited(error).max(self.min).min(self.max);
        self.track(error, u);
        u
    }

    /// The output this sample would give before any limit (`Kp e + x`), without changing state.
    #[inline]
    pub fn unlimited(&self, error: T) -> T {
        self.kp * error + self.integral
    }

    /// Ends a sample whose output was limited elsewhere: `applied` is what was really applied for
    /// `error` (anti-windup by back-calculation). Use with [`Pi::unlimited`].
    #[inline]
    pub fn track(&mut self, error: T, applied: T) {
        self.integral = applied - self.kp * error + self.ki_ts * error;
    }

    /// The integrator state `x` (the output for zero error).
    pub fn integral(&self) -> T {
        self.integral
    }

    /// Presets the integrator, e.g. for a bumpless hand-over from another controller; the value is
    /// clamped to the output limits (non-finite values reset it to zero).
    pub fn set_integral(&mut self, x: T) {
        self.integral = if x.is_finite() { x.max(self.min).min(self.max) } else { T::zero() };
    }

    /// Puts the integrator back where [`integral`](Self::integral) read it, unclamped: an undo, which
    /// must return the state exactly (tracking may leave the integrator beyond the limits).
    pub(crate) fn restore_integral(&mut self, x: T) {
        self.integral = x;
    }

    /// Output limits `(min, max)`.
    pub fn limits(&self) -> (T, T) {
        (self.min, self.max)
    }

    /// Clears the integrator.
    pub fn reset(&mut self) {
        self.integral = T::zero();
    }
}
