//! A small seeded random generator for reproducible sensor noise and Monte Carlo tests.
//!
//! SplitMix64 (Steele, Lea & Flood 2014) passes BigCrush, needs eight bytes of state and no
//! dependency, which is all a noise model needs; Gaussian samples come from the Box–Muller transform.

use crate::Real;
use num_traits::Float;

/// SplitMix64 generator with a Box–Muller Gaussian on top.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitMix64 {
    state: u64,
    spare: Option<f64>,
}

impl SplitMix64 {
    /// A generator from a seed; equal seeds give equal streams.
    ///
    /// ```
    /// use pmsm_model::rng::SplitMix64;
    /// let (mut a, mut b) = (SplitMix64::new(7), SplitMix64::new(7));
    /// assert_eq!(a.next_u64(), b.next_u64());
    /// ```
    pub const fn new(seed: u64) -> Self {
        Self { state: seed, spare: None }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal sample.
    pub fn gaussian<T: Real>(&mut self) -> T {
        if let Some(z) = self.spare.take() {
            return T::of(z);
        }
        // 1 − u lies in (0, 1], so the logarithm is finite; num-traits routes to std or libm.
        let r = (-2.0 * Float::ln(1.0 - self.uniform())).sqrt();
        let (s, c) = Float::sin_cos(core::f64::consts::TAU * self.uniform());
        self.spare = Some(r * s);
        T::of(r * c)
    }
}
