//! Support common to the integration tests: a seeded random generator and test models.
#![allow(dead_code, unreachable_pub)]

pub mod pmsm;

use ekf::{MeasurementModel, ProcessModel};
use nalgebra::{RealField, SMatrix, SVector};
use pmsm_model::rng::SplitMix64;

/// The workspace's seeded generator (SplitMix64 with Box–Muller normals, from `pmsm-model`), with the
/// matrix helpers the tests need.
pub struct Rng(SplitMix64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(SplitMix64::new(seed))
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0.uniform()
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        self.0.gaussian()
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

/// A model with its declared Jacobian patterns hidden, so that the filter takes the general path: the
/// twin against which the structured path is checked and timed.
#[derive(Debug, Clone, Copy)]
pub struct General<M>(pub M);

impl<T: RealField + Copy, M: ProcessModel<T, N, U>, const N: usize, const U: usize> ProcessModel<T, N, U>
    for General<M>
{
    fn predict(&self, x: &SVector<T, N>, u: &SVector<T, U>, dt: T) -> SVector<T, N> {
        self.0.predict(x, u, dt)
    }
    fn process_jacobian(&self, x: &SVector<T, N>, u: &SVector<T, U>, dt: T) -> SMatrix<T, N, N> {
        self.0.process_jacobian(x, u, dt)
    }
    fn predict_with_jacobian(
        &self,
        x: &SVector<T, N>,
        u: &SVector<T, U>,
        dt: T,
    ) -> (SVector<T, N>, SMatrix<T, N, N>) {
        self.0.predict_with_jacobian(x, u, dt)
    }
}

impl<T: RealField + Copy, M: MeasurementModel<T, N, K>, const N: usize, const K: usize>
    MeasurementModel<T, N, K> for General<M>
{
    fn measure(&self, x: &SVector<T, N>) -> SVector<T, K> {
        self.0.measure(x)
    }
    fn measurement_jacobian(&self, x: &SVector<T, N>) -> SMatrix<T, K, N> {
        self.0.measurement_jacobian(x)
    }
}
