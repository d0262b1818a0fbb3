//! Reference frames and the transforms between them — the one place in the workspace where they live.
//!
//! Conventions (see `docs/conventions.md`):
//! - phase axes a, b, c at 0°, +120°, −120°;
//! - **amplitude-invariant** Clarke transform: a balanced set of peak `I` gives `|iαβ| = I` and
//!   `iα = ia`;
//! - Park rotates αβ by the electrical angle θ of the rotor d axis (magnet north):
//!   `d = α cos θ + β sin θ`, `q = −α sin θ + β cos θ`.
//!
//! Other crates reuse these types rather than re-deriving the transforms.

use crate::Real;
use core::ops::{Add, Mul, Neg, Sub};

/// 1/√3 (a literal: `f64::sqrt` is not available in `core`).
const FRAC_1_SQRT_3: f64 = 0.577_350_269_189_625_8;
/// √3/2.
const SQRT_3_2: f64 = 0.866_025_403_784_438_6;

/// Three phase quantities (currents, voltages or flux linkages) on the a, b, c axes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Abc<T> {
    /// Phase a (axis at 0°).
    pub a: T,
    /// Phase b (axis at +120°).
    pub b: T,
    /// Phase c (axis at −120°).
    pub c: T,
}

/// A space vector in the stationary two-axis frame (α on phase a).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AlphaBeta<T> {
    /// α component (along phase a).
    pub alpha: T,
    /// β component (90° ahead of α).
    pub beta: T,
}

/// A space vector in the rotor frame (d on the magnet north axis, q 90° ahead).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Dq<T> {
    /// Direct-axis component.
    pub d: T,
    /// Quadrature-axis component.
    pub q: T,
}

impl<T> Abc<T> {
    /// Builds a phase triple.
    pub const fn new(a: T, b: T, c: T) -> Self {
        Self { a, b, c }
    }
}

impl<T> AlphaBeta<T> {
    /// Builds an αβ vector.
    pub const fn new(alpha: T, beta: T) -> Self {
        Self { alpha, beta }
    }
}

impl<T> Dq<T> {
    /// Builds a dq vector.
    pub const fn new(d: T, q: T) -> Self {
        Self { d, q }
    }
}

impl<T: Real> Abc<T> {
    /// Amplitude-invariant Clarke transform; the zero-sequence component is dropped.
    ///
    /// ```
    /// use pmsm_model::frames::Abc;
    /// let v = Abc::new(1.0, -0.5, -0.5).to_alpha_beta();
    /// assert!((v.alpha - 1.0_f64).abs() < 1e-15 && v.beta.abs() < 1e-15);
    /// ```
    #[inline]
    pub fn to_alpha_beta(self) -> AlphaBeta<T> {
        let third = T::of(1.0 / 3.0);
        AlphaBeta {
            alpha: (self.a + self.a - self.b - self.c) * third,
            beta: (self.b - self.c) * T::of(FRAC_1_SQRT_3),
        }
    }

    /// Zero-sequence component `(a + b + c) / 3`.
    #[inline]
    pub fn zero_sequence(self) -> T {
        (self.a + self.b + self.c) * T::of(1.0 / 3.0)
    }

    /// Phase `k` (0 = a, 1 = b, 2 = c); any other index gives phase c.
    #[inline]
    pub fn phase(self, k: usize) -> T {
        match k {
            0 => self.a,
            1 => self.b,
            _ => self.c,
        }
    }

    /// The triple as an array `[a, b, c]`.
    #[inline]
    pub fn to_array(self) -> [T; 3] {
        [self.a, self.b, self.c]
    }

    /// Applies `f` to each phase.
    #[inline]
    pub fn map(self, mut f: impl FnMut(T) -> T) -> Self {
        Abc::new(f(self.a), f(self.b), f(self.c))
    }
}

impl<T: Real> AlphaBeta<T> {
    /// Inverse amplitude-invariant Clarke transform (zero sequence = 0).
    #[inline]
    pub fn to_abc(self) -> Abc<T> {
        let h = T::of(0.5);
        let s = T::of(SQRT_3_2) * self.beta;
        Abc { a: self.alpha, b: -h * self.alpha + s, c: -h * self.alpha - s }
    }

    /// Park transform by the electrical angle `theta`.
    #[inline]
    pub fn to_dq(self, theta: T) -> Dq<T> {
        Rotation::new(theta).park(self)
    }

    /// Euclidean magnitude (the peak of the phase quantity for a balanced set).
    #[inline]
    pub fn norm(self) -> T {
        self.alpha.hypot(self.beta)
    }

    /// Angle of the vector from the α axis, in (−π, π].
    #[inline]
    pub fn angle(self) -> T {
        self.beta.atan2(self.alpha)
    }

    /// Unit vector at angle `theta` from α.
    #[inline]
    pub fn from_angle(theta: T) -> Self {
        let (s, c) = theta.sin_cos();
        AlphaBeta { alpha: c, beta: s }
    }
}

impl<T: Real> Dq<T> {
    /// Inverse Park transform by the electrical angle `theta`.
    #[inline]
    pub fn to_alpha_beta(self, theta: T) -> AlphaBeta<T> {
        Rotation::new(theta).inverse_park(self)
    }

    /// Euclidean magnitude.
    #[inline]
    pub fn norm(self) -> T {
        self.d.hypot(self.q)
    }
}

/// A precomputed rotation by an angle, for applying Park and inverse Park repeatedly without
/// recomputing `sin` and `cos`.
///
/// ```
/// use pmsm_model::frames::{AlphaBeta, Rotation};
/// let r = Rotation::new(0.3_f64);
/// let v = AlphaBeta::new(1.2, -0.4);
/// let back = r.inverse_park(r.park(v));
/// assert!((back.alpha - v.alpha).abs() < 1e-15 && (back.beta - v.beta).abs() < 1e-15);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotation<T> {
    /// `sin θ`.
    pub sin: T,
    /// `cos θ`.
    pub cos: T,
}

impl<T: Real> Rotation<T> {
    /// The rotation by `theta` (rad), by [`crate::series::sin_cos`] (within an ulp or two of the
    /// library's `sin_cos`, which a controller would otherwise call twice per sample).
    #[inline]
    pub fn new(theta: T) -> Self {
        let (sin, cos) = crate::series::sin_cos(theta);
        Self { sin, cos }
    }

    /// αβ → dq.
    #[inline]
    pub fn park(self, v: AlphaBeta<T>) -> Dq<T> {
        Dq { d: v.alpha * self.cos + v.beta * self.sin, q: -v.alpha * self.sin + v.beta * self.cos }
    }

    /// dq → αβ.
    #[inline]
    pub fn inverse_park(self, v: Dq<T>) -> AlphaBeta<T> {
        AlphaBeta { alpha: v.d * self.cos - v.q * self.sin, beta: v.d * self.sin + v.q * self.cos }
    }

    /// The rotation by `θ + delta`, from this one by `θ`, by the angle-sum formulas: an integrator's
    /// stages move the angle by a small step, for which the sine and cosine of the step are short
    /// polynomials, far cheaper than a `sin_cos` of the whole angle. Steps of more than 1/32 rad take
    /// `sin_cos`. Each call adds about one rounding (the result drifts off the unit circle by that
    /// much), so a caller chaining it over many steps should start again from [`Rotation::new`] now
    /// and then. A zero step returns this rotation unchanged.
    ///
    /// ```
    /// use pmsm_model::frames::Rotation;
    /// // Within an ulp of `sin_cos` of the (exactly representable) sum.
    /// let r = Rotation::new(1.0_f64).advanced(0.015625);
    /// let exact = Rotation::new(1.015625_f64);
    /// assert!((r.sin - exact.sin).abs() <= f64::EPSILON && (r.cos - exact.cos).abs() <= f64::EPSILON);
    /// ```
    #[inline]
    pub fn advanced(self, delta: T) -> Self {
        // Taylor series to the first neglected term below f64's half ulp at |δ| = 1/32: δ⁹/9! for the
        // sine (relative to δ), δ⁸/8! for the cosine. cos δ − 1 is kept apart so the result is this
        // rotation plus a small correction, which keeps its rounding to about one ulp.
        let (s, cm1) = if delta.abs() <= T::of(1.0 / 32.0) {
            let d2 = delta * delta;
            let s = delta
                + delta * d2 * (T::of(-1.0 / 6.0) + d2 * (T::of(1.0 / 120.0) + d2 * T::of(-1.0 / 5040.0)));
            let cm1 = d2 * (T::of(-0.5) + d2 * (T::of(1.0 / 24.0) + d2 * T::of(-1.0 / 720.0)));
            (s, cm1)
        } else {
            let (s, c) = delta.sin_cos();
            (s, c - T::one())
        };
        Self {
            sin: self.sin + (self.sin * cm1 + self.cos * s),
            cos: self.cos + (self.cos * cm1 - self.sin * s),
        }
    }
}

/// Wraps an angle into `[0, 2π)`.
///
/// ```
/// use pmsm_model::frames::wrap_2pi;
/// assert!((wrap_2pi(-0.5_f64) - (2.0 * core::f64::consts::PI - 0.5)).abs() < 1e-15);
/// ```
#[inline]
pub fn wrap_2pi<T: Real>(theta: T) -> T {
    let tau = T::TAU();
    let r = theta - (theta / tau).floor() * tau;
    // Rounding can land exactly on 2π for tiny negative inputs.
    if r >= tau { r - tau } else { r }
}

/// Wraps an angle into `[−π, π)`.
#[inline]
pub fn wrap_pi<T: Real>(theta: T) -> T {
    wrap_2pi(theta + T::PI()) - T::PI()
}

/// The signed smallest difference `a − b`, in `[−π, π)`.
#[inline]
pub fn angle_diff<T: Real>(a: T, b: T) -> T {
    wrap_pi(a - b)
}

macro_rules! vector_ops {
    ($ty:ident { $($f:ident),+ }) => {
        impl<T: Real> Add for $ty<T> {
            type Output = Self;
            #[inline]
            fn add(self, o: Self) -> Self { $ty { $($f: self.$f + o.$f),+ } }
        }
        impl<T: Real> Sub for $ty<T> {
            type Output = Self;
            #[inline]
            fn sub(self, o: Self) -> Self { $ty { $($f: self.$f - o.$f),+ } }
        }
        impl<T: Real> Neg for $ty<T> {
            type Output = Self;
            #[inline]
            fn neg(self) -> Self { $ty { $($f: -self.$f),+ } }
        }
        impl<T: Real> Mul<T> for $ty<T> {
            type Output = Self;
            #[inline]
            fn mul(self, k: T) -> Self { $ty { $($f: self.$f * k),+ } }
        }
    };
}
vector_ops!(Abc { a, b, c });
vector_ops!(AlphaBeta { alpha, beta });
vector_ops!(Dq { d, q });

#[cfg(test)]
mod tests {
    use super::Rotation;

    /// The angle-sum step from the library's `sin_cos` against the library's `sin_cos` of the sum, over every step size the simulator takes and
    /// beyond (the `sin_cos` branch): angles on a 2⁻²⁰ grid and steps on a 2⁻⁴⁰ grid, so that the sum
    /// is exact and the reference has no rounding of its own.
    #[test]
    fn advanced_is_within_an_ulp_of_sin_cos() {
        let mut seed = 12345u64;
        let mut uniform = || {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut worst = 0.0f64;
        for _ in 0..20_000 {
            let theta = ((uniform() * 14.0 - 7.0) * 1_048_576.0).round() / 1_048_576.0;
            let delta = ((uniform() * 0.08 - 0.04) * 1_099_511_627_776.0).round() / 1_099_511_627_776.0;
            let (s0, c0) = theta.sin_cos();
            let r = Rotation { sin: s0, cos: c0 }.advanced(delta);
            let (sin, cos) = (theta + delta).sin_cos();
            let exact = Rotation { sin, cos };
            worst = worst.max((r.sin - exact.sin).abs()).max((r.cos - exact.cos).abs());
        }
        assert!(worst <= f64::EPSILON, "{worst:e}");
        let r = Rotation::new(0.7_f64);
        assert_eq!(r.advanced(0.0), r);
    }
}
