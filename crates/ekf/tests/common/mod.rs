//! Support common to the integration tests: a seeded random generator and test models.
#![allow(dead_code, unreachable_pub)]

pub mod pmsm;

use nalgebra::{RealField, SMatrix, SVector};

/// SplitMix64 with Box–Muller normals: small, seeded and identical on every platform.
pub struct Rng {
    state: u64,
    spare: Option<f64>,
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self { state: seed, spare: None }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }

    pub fn matrix<const R: usize, const C: usize>(&mut self, scale: f64) -> SMatrix<f64, R, C> {
        SMatrix::from_fn(|_, _| scale * self.normal())
    }

    /// A random symmetric positive definite matrix `lo·I + hi·G Gᵀ/N` (G standard normal), so its
    /// eigenvalues lie above `lo` and spread up to a few times `hi`.
    pub fn spd<const N: usize>(&mut self, lo: f64, hi: f64) -> SMatrix<f64, N, N> {
        let g = self.matrix::<N, N>(1.0);
        let m = SMatrix::<f64, N, N>::identity() * lo + g * g.transpose() * (hi / N as f64);
        (m + m.transpose()) * 0.5
    }

    /// A sample of N(0, cov).
    pub fn gaussian<const N: usize>(&mut self, cov: &SMatrix<f64, N, N>) -> SVector<f64, N> {
        let l = cov.cholesky().expect("covariance of a test sample must be positive definite").l();
        l * SVector::<f64, N>::from_fn(|_, _| self.normal())
    }
}

/// Casts a matrix to another real type.
pub fn cast<T: RealField + Copy, const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> SMatrix<T, R, C> {
    m.map(nalgebra::convert)
}

/// True if `p` is exactly symmetric and has a Cholesky factor.
pub fn is_spd<T: RealField + Copy, const N: usize>(p: &SMatrix<T, N, N>) -> bool {
    *p == p.transpose() && p.cholesky().is_some()
}
