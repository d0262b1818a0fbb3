//! Inertia `J` and viscous friction `B` from segments of known torque, with the sensorless loop
//! running on the identified electrical parameters.
//!
//! How: the rotor, turning after the flux measurement, is driven through segments of constant q
//! current in the estimator's frame: zero (it coasts on its friction), a positive step (it
//! accelerates), zero again, and a negative step (it brakes). Over each segment, after its first
//! `skip` seconds (the estimator's transient), the estimated mechanical speed `Ω̂` is fitted to a straight
//! line in time (slope `a_k`, its standard error from the residual scatter), and the torque
//! `Te = 1.5·np·(ψf·iq + (Ld − Lq)·id·iq)` of the measured currents and the speed are averaged. Each
//! segment then says `J·a_k + B·Ω_k = T_k`; written as `a_k = T_k/J − (B/J)·Ω_k`, the segments' slopes
//! are fitted by weighted least squares (weights their inverse variances) for `1/J` and `B/J`.
//!
//! Two segments of different torque at about the same speed give `J` whatever `B` is (the friction
//! torque is common to both); the coasts pin `B` down, poorly when it is small (the built-in motor's
//! 0.86 mN m s/rad decelerates it by some 30 rad/s² at 1000 rpm).
//!
//! A load torque that does not depend on speed is indistinguishable from friction over one speed, and
//! a torque error of the identified `ψf` is a proportional error of `J`, twice: the estimated speed
//! scales by `ψf/ψ̂f` as well.

use num_traits::Float;

use super::lsq::{Mean, Normal};
use crate::model::Scalar;

/// The result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MechanicsEstimate<T> {
    /// Inertia (kg m²).
    pub inertia: T,
    /// Its standard deviation (kg m²).
    pub inertia_sigma: T,
    /// Viscous friction on the mechanical speed (N m s/rad), never below zero.
    pub friction: T,
    /// Its standard deviation (N m s/rad).
    pub friction_sigma: T,
    /// Segments used.
    pub segments: usize,
}

/// One segment's accumulators.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment<T: Scalar> {
    line: Normal<T, 2>,
    torque: Mean<T>,
    speed: Mean<T>,
    /// The first sample's time (the line is fitted about it, for conditioning).
    t0: Option<T>,
}

impl<T: Scalar> Segment<T> {
    fn new() -> Self {
        Self { line: Normal::new(), torque: Mean::new(), speed: Mean::new(), t0: None }
    }
}

/// Up to [`MechanicsFit::CAPACITY`] segments of samples (see the module documentation).
///
/// ```
/// use sensorless_drive::commission::MechanicsFit;
/// // J = 3e-3, B = 1e-3: coast, accelerate at 1 N m, coast, brake at −1 N m.
/// let (j, b) = (3e-3, 1e-3);
/// let mut fit = MechanicsFit::<f64>::new();
/// let mut w: f64 = 100.0;
/// let mut t = 0.0;
/// for torque in [0.0, 1.0, 0.0, -1.0] {
///     for _ in 0..200 {
///         fit.push(t, w, torque);
///         w += (torque - b * w) / j * 1e-3;
///         t += 1e-3;
///     }
///     fit.next_segment();
/// }
/// let m = fit.estimate().unwrap();
/// assert!((m.inertia / j - 1.0).abs() < 0.01, "{m:?}");
/// assert!((m.friction / b - 1.0).abs() < 0.2, "{m:?}");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MechanicsFit<T: Scalar> {
    segments: [Segment<T>; 4],
    current: usize,
}

impl<T: Scalar> Default for MechanicsFit<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Scalar> MechanicsFit<T> {
    /// The most segments.
    pub const CAPACITY: usize = 4;

    /// No samples.
    pub fn new() -> Self {
        Self { segments: [Segment::new(); 4], current: 0 }
    }

    /// Adds a sample of the current segment: time `t` (s), mechanical speed `speed` (rad/s) and air-gap
    /// torque `torque` (N m). Samples beyond the last segment are ignored.
    pub fn push(&mut self, t: T, speed: T, torque: T) {
        let Some(s) = self.segments.get_mut(self.current) else { return };
        let t0 = *s.t0.get_or_insert(t);
        s.line.push([t - t0, T::one()], speed, T::one());
        s.torque.push(torque);
        s.speed.push(speed);
    }

    /// Closes the current segment; the next samples start a new one.
    pub fn next_segment(&mut self) {
        self.current = (self.current + 1).min(Self::CAPACITY);
    }

    /// The estimate from the closed segments (at least two with different torques); `None` when they do
    /// not determine it or give no positive inertia.
    pub fn estimate(&self) -> Option<MechanicsEstimate<T>> {
        let mut normal = Normal::<T, 2>::new();
        let mut used = 0;
        for s in self.segments.iter().take(self.current) {
            let Some(line) = s.line.solve() else { continue };
            // A noise-free line has no scatter: a floor keeps its weight finite.
            let sigma = Float::max(line.sigma[0], T::of(1e-9) * (T::one() + Float::abs(line.beta[0])));
            normal.push([s.torque.mean(), -s.speed.mean()], line.beta[0], T::one() / (sigma * sigma));
            used += 1;
        }
        let fit = normal.solve_weighted()?;
        let inv_j = fit.beta[0];
        if !(inv_j > T::zero()) {
            return None;
        }
        let inertia = T::one() / inv_j;
        let inertia_sigma = inertia * inertia * fit.sigma[0];
        let friction = fit.beta[1] * inertia;
        let friction_sigma = Float::sqrt(
            (fit.sigma[1] * inertia) * (fit.sigma[1] * inertia)
                + (fit.beta[1] * inertia_sigma) * (fit.beta[1] * inertia_sigma),
        );
        Some(MechanicsEstimate {
            inertia,
            inertia_sigma,
            friction: Float::max(friction, T::zero()),
            friction_sigma,
            segments: used,
        })
    }
}
