//! Linear models: the EKF must be the Kalman filter, and its covariance must converge to the solution of
//! the discrete algebraic Riccati equation, here computed independently by the structure-preserving
//! doubling algorithm (Chu, Fan, Lin 2005).

mod common;

use common::Rng;
use ekf::{CovarianceForm, Ekf, MeasurementModel, ProcessModel};
use nalgebra::{SMatrix, SVector};

const N: usize = 4;
const M: usize = 2;
const U: usize = 1;

struct Linear {
    a: SMatrix<f64, N, N>,
    b: SMatrix<f64, N, U>,
    c: SMatrix<f64, M, N>,
}

impl ProcessModel<f64, N, U> for Linear {
    fn predict(&self, x: &SVector<f64, N>, u: &SVector<f64, U>, _dt: f64) -> SVector<f64, N> {
        self.a * x + self.b * u
    }
    fn process_jacobian(&self, _x: &SVector<f64, N>, _u: &SVector<f64, U>, _dt: f64) -> SMatrix<f64, N, N> {
        self.a
    }
}

impl MeasurementModel<f64, N, M> for Linear {
    fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, M> {
        self.c * x
    }
    fn measurement_jacobian(&self, _x: &SVector<f64, N>) -> SMatrix<f64, M, N> {
        self.c
    }
}

/// A random model with spectral radius below 1.2 (unstable modes allowed; the pair is observable with
/// probability one).
fn model(rng: &mut Rng) -> Linear {
    let a = rng.matrix::<N, N>(1.0);
    let radius = a.complex_eigenvalues().iter().map(|l| l.norm()).fold(0.0, f64::max);
    Linear { a: a * (rng.range(0.5, 1.2) / radius), b: rng.matrix(1.0), c: rng.matrix(1.0) }
}

/// Stabilising solution of `P = A P Aᵀ − A P Cᵀ (C P Cᵀ + R)⁻¹ C P Aᵀ + Q` (the prior covariance of the
/// steady-state filter) by doubling: `H_k → P` quadratically.
fn dare_doubling(
    a: &SMatrix<f64, N, N>,
    c: &SMatrix<f64, M, N>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
) -> SMatrix<f64, N, N> {
    let i = SMatrix::<f64, N, N>::identity();
    let mut ak = a.transpose();
    let mut gk = c.transpose() * r.try_inverse().expect("R is invertible") * c;
    let mut hk = *q;
    for _ in 0..60 {
        let w = (i + gk * hk).try_inverse().expect("I + G H is invertible for SPD G, H");
        let a_next = ak * w * ak;
        let g_next = gk + ak * w * gk * ak.transpose();
        let h_next = hk + ak.transpose() * hk * w * ak;
        let done = (h_next - hk).amax() <= 1e-15 * h_next.amax();
        (ak, gk, hk) = (a_next, g_next, h_next);
        if done {
            break;
        }
    }
    hk
}

#[test]
fn ekf_on_a_linear_model_is_the_kalman_filter() {
    let mut rng = Rng::new(11);
    for trial in 0..50 {
        let m = model(&mut rng);
        let (q, r, p0) = (rng.spd::<N>(0.01, 0.5), rng.spd::<M>(0.05, 1.0), rng.spd::<N>(0.1, 2.0));
        let x0 = rng.matrix::<N, 1>(1.0);
        for form in [CovarianceForm::Joseph, CovarianceForm::Symmetrised] {
            let mut f = Ekf::new(x0, p0, q, r).expect("valid").with_form(form);
            // The Kalman filter in its information-free textbook form, written out here.
            let (mut x, mut p) = (x0, p0);
            let mut truth = x0 + rng.gaussian(&p0);
            for _ in 0..40 {
                let u = rng.matrix::<U, 1>(1.0);
                truth = m.a * truth + m.b * u + rng.gaussian(&q);
                let z = m.c * truth + rng.gaussian(&r);
                f.step(&m, &u, 1.0, &m, &z).expect("linear step");
                x = m.a * x + m.b * u;
                p = m.a * p * m.a.transpose() + q;
                let s = m.c * p * m.c.transpose() + r;
                let k = p * m.c.transpose() * s.try_inverse().expect("S invertible");
                x += k * (z - m.c * x);
                p = (SMatrix::<f64, N, N>::identity() - k * m.c) * p;
            }
            let scale = p.amax();
            assert!(
                (f.state() - x).amax() < 1e-9 * (1.0 + x.amax()),
                "trial {trial} {form:?}: state differs"
            );
            assert!((f.covariance() - p).amax() < 1e-9 * scale, "trial {trial} {form:?}: covariance differs");
        }
    }
}

#[test]
fn covariance_converges_to_the_riccati_solution() {
    let mut rng = Rng::new(12);
    for trial in 0..30 {
        let m = model(&mut rng);
        let (q, r) = (rng.spd::<N>(0.01, 0.5), rng.spd::<M>(0.05, 1.0));
        let p_inf = dare_doubling(&m.a, &m.c, &q, &r);
        // The doubling solution satisfies its equation to round-off ...
        let s = m.c * p_inf * m.c.transpose() + r;
        let residual = m.a * p_inf * m.a.transpose()
            - m.a * p_inf * m.c.transpose() * s.try_inverse().expect("S") * m.c * p_inf * m.a.transpose()
            + q
            - p_inf;
        assert!(residual.amax() < 1e-10 * p_inf.amax(), "trial {trial}: DARE residual {}", residual.amax());
        // ... and the filter's prior covariance converges to it.
        let mut f = Ekf::new(SVector::zeros(), SMatrix::identity() * 10.0, q, r).expect("valid");
        let (u, z) = (SVector::<f64, U>::zeros(), SVector::<f64, M>::zeros());
        for _ in 0..400 {
            f.update(&m, &z).expect("update");
            f.predict(&m, &u, 1.0).expect("predict");
        }
        let err = (f.covariance() - p_inf).amax() / p_inf.amax();
        assert!(err < 1e-9, "trial {trial}: |P − P∞|/|P∞| = {err:e}");
    }
}
