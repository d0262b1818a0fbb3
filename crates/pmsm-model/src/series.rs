//! Elementary functions by their Taylor series, summed by Estrin's scheme, for the hot paths of the
//! drive: `sin_cos` of an angle within a few turns ([`sin_cos`], which [`Rotation::new`] uses), and the
//! entire functions `cos √y`, `sin √y / √y` and the latter's derivative ([`Series`]), from which the
//! EKF's exact discretisation takes every transcendental value of its map. The library's functions
//! beyond the ranges where the series reach full precision.
//!
//! [`Rotation::new`]: crate::frames::Rotation::new

use crate::Real;

/// Terms of the Taylor series in `y` of `cos √y`, `sin √y / √y` and the latter's derivative that
/// [`Series`] sums: enough for full `f64` precision up to [`SERIES_LIMIT`].
pub const SERIES_TERMS: usize = 11;

/// The largest `|y|` the series are summed for; beyond, the library functions are called. At
/// `y = 2.5` the first term left out is below `2·10⁻¹⁷`. It covers `|ν Ts| ≤ 1.58` (6000 rpm at
/// 500 µs for the built-in motor) and `|μ Ts| ≤ 1.58`.
pub const SERIES_LIMIT: f64 = 2.5;

/// `cos √y = Σ (−y)^k / (2k)!`, `sin √y / √y = Σ (−y)^k / (2k + 1)!` and the latter's derivative.
pub const SERIES: [[f64; SERIES_TERMS]; 3] = {
    let mut s = [[0.0; SERIES_TERMS]; 3];
    let (mut cos, mut sinc) = (1.0, 1.0);
    let mut k = 0;
    while k < SERIES_TERMS {
        s[0][k] = cos;
        s[1][k] = sinc;
        if k > 0 {
            s[2][k - 1] = k as f64 * sinc;
        }
        let n = (2 * k + 1) as f64;
        cos = -cos / (n * (n + 1.0));
        sinc = -sinc / ((n + 1.0) * (n + 2.0));
        k += 1;
    }
    s[2][SERIES_TERMS - 1] = SERIES_TERMS as f64 * sinc;
    s
};

/// The entire functions `cos √y`, `sin √y / √y` and `d/dy (sin √y / √y)` of a real `y` (for `y < 0`,
/// `cosh √−y` and `sinh √−y / √−y`), by their series for `|y| ≤` [`SERIES_LIMIT`]. They give every
/// transcendental value of the EKF's exact map (`sensorless_drive::model`): the sines of an angle (reduced to `|r| ≤ π/4`, `y = r²`), the
/// oscillation of the rotor-frame currents (`y = ν² Ts²`, negative for an overdamped `ν² < 0`) and
/// their decay (`e^x = cosh x + x sinh x / x`, `y = −x²`). The series are summed by Estrin's scheme on
/// shared powers of `y`, in a few dependent multiply-adds instead of Horner's ten.
#[derive(Clone, Copy)]
pub struct Series<T> {
    y: T,
    y2: T,
    y4: T,
    y8: T,
}

impl<T: Real> Series<T> {
    /// The powers of `y` the sums share.
    #[inline(always)]
    pub fn at(y: T) -> Self {
        let y2 = y * y;
        let y4 = y2 * y2;
        Self { y, y2, y4, y8: y4 * y4 }
    }

    /// `Σ c[k] y^k` over the first `N` (7, 9 or [`SERIES_TERMS`] = 11) coefficients, never more than 7
    /// in a type of at most `f32` precision, where the first term left out is below `8·10⁻⁹` for
    /// `|y| ≤` [`SERIES_LIMIT`] (the branches are on constants: each use compiles to one sum).
    #[inline(always)]
    pub fn sum<const N: usize>(&self, c: &[f64; SERIES_TERMS]) -> T {
        let pair = |k: usize| T::of(c[k]) + T::of(c[k + 1]) * self.y;
        let low = pair(0) + pair(2) * self.y2;
        if N <= 7 || T::epsilon() > T::of(1e-10) {
            return low + (pair(4) + T::of(c[6]) * self.y2) * self.y4;
        }
        let mid = pair(4) + pair(6) * self.y2;
        let high = if N <= 9 { T::of(c[8]) } else { pair(8) + T::of(c[10]) * self.y2 };
        (low + mid * self.y4) + high * self.y8
    }

    /// `cos √y` to full precision for `|y| ≤` [`SERIES_LIMIT`].
    #[inline(always)]
    pub fn cos(&self) -> T {
        self.sum::<SERIES_TERMS>(&SERIES[0])
    }

    /// `sin √y / √y` to full precision for `|y| ≤` [`SERIES_LIMIT`].
    #[inline(always)]
    pub fn sinc(&self) -> T {
        self.sum::<SERIES_TERMS>(&SERIES[1])
    }

    /// `d/dy (sin √y / √y)` to full precision for `|y| ≤` [`SERIES_LIMIT`].
    #[inline(always)]
    pub fn sinc_slope(&self) -> T {
        self.sum::<SERIES_TERMS>(&SERIES[2])
    }
}

/// The largest `|θ|` (rad) whose sine and cosine [`sin_cos`] computes itself: a few turns either side
/// of the filter's `[0, 2π)`, where the reduction below is exact.
pub const SIN_COS_RANGE: f64 = 64.0;

/// `π/2` in three parts of at most 17 significant bits, so that `k·part` is exact in `f32` and `f64`
/// for `|k| ≤ 64` (Cody–Waite reduction).
const HALF_PI: [f64; 3] = [1.570_785_522_460_937_5, 1.080_427_318_811_416_6e-5, 6.077_100_506_506_192e-11];

/// `(sin θ, cos θ)`: `θ` reduced by the nearest multiple `k` of `π/2` to `|r| ≤ π/4`, the series at
/// `y = r²`, the quadrant from `k`. The library's `sin_cos` beyond [`SIN_COS_RANGE`] (and for NaN).
/// Within an ulp or two of the library's, at a third of its cost and with no call.
///
/// ```
/// use pmsm_model::series::sin_cos;
/// for k in -700..700 {
///     let theta = 0.09 * f64::from(k);
///     let ((s, c), (ls, lc)) = (sin_cos(theta), theta.sin_cos());
///     assert!((s - ls).abs() <= 2.0 * f64::EPSILON && (c - lc).abs() <= 2.0 * f64::EPSILON);
/// }
/// ```
#[inline(always)]
pub fn sin_cos<T: Real>(theta: T) -> (T, T) {
    if !(theta.abs() <= T::of(SIN_COS_RANGE)) {
        return theta.sin_cos();
    }
    // Adding and removing 1.5/ε rounds to the nearest integer: no rounding instruction needed (SSE2
    // has none, `round` would be a library call).
    let magic = T::of(1.5) / T::epsilon();
    let k = (theta * T::FRAC_2_PI() + magic) - magic;
    let r = ((theta - k * T::of(HALF_PI[0])) - k * T::of(HALF_PI[1])) - k * T::of(HALF_PI[2]);
    // |r| ≤ π/4: nine terms reach full precision (the first left out is below 2·10⁻¹⁸).
    let p = Series::at(r * r);
    let (s, c) = (r * p.sum::<9>(&SERIES[1]), p.sum::<9>(&SERIES[0]));
    match k.to_i32().unwrap_or(0) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}
