//! The optimised step (Cholesky solves, committed temporaries) against a plain textbook EKF written here
//! with an explicit inverse, on many random nonlinear models, for every covariance form, in f64 and f32.

mod common;

use common::{Rng, cast};
use ekf::{CovarianceForm, Ekf, MeasurementModel, ProcessModel};
use nalgebra::{RealField, SMatrix, SVector};

const N: usize = 5;
const M: usize = 3;
const U: usize = 2;

/// `x' = A x + B u + a·sin(x)`, `z = C x + c·x³` (elementwise on the first M states).
#[derive(Clone, Copy)]
struct Random<T: RealField + Copy> {
    a: SMatrix<T, N, N>,
    b: SMatrix<T, N, U>,
    c: SMatrix<T, M, N>,
    bend: T,
    cube: T,
}

impl<T: RealField + Copy> ProcessModel<T, N, U> for Random<T> {
    fn predict(&self, x: &SVector<T, N>, u: &SVector<T, U>, dt: T) -> SVector<T, N> {
        self.a * x + self.b * u + x.map(|v| v.sin()) * (self.bend * dt)
    }
    fn process_jacobian(&self, x: &SVector<T, N>, _u: &SVector<T, U>, dt: T) -> SMatrix<T, N, N> {
        self.a + SMatrix::from_diagonal(&x.map(|v| v.cos())) * (self.bend * dt)
    }
}

impl<T: RealField + Copy> MeasurementModel<T, N, M> for Random<T> {
    fn measure(&self, x: &SVector<T, N>) -> SVector<T, M> {
        self.c * x + SVector::<T, M>::from_fn(|i, _| self.cube * x[i] * x[i] * x[i])
    }
    fn measurement_jacobian(&self, x: &SVector<T, N>) -> SMatrix<T, M, N> {
        let three = nalgebra::convert::<f64, T>(3.0);
        self.c
            + SMatrix::<T, M, N>::from_fn(
                |i, j| if i == j { three * self.cube * x[i] * x[i] } else { T::zero() },
            )
    }
}

/// One textbook EKF step.
fn textbook<T: RealField + Copy>(
    m: &Random<T>,
    form: CovarianceForm,
    (x, p): (SVector<T, N>, SMatrix<T, N, N>),
    (q, r): (&SMatrix<T, N, N>, &SMatrix<T, M, M>),
    (u, dt, z): (&SVector<T, U>, T, &SVector<T, M>),
) -> (SVector<T, N>, SMatrix<T, N, N>, T) {
    let half = nalgebra::convert::<f64, T>(0.5);
    let f = m.process_jacobian(&x, u, dt);
    let x = m.predict(&x, u, dt);
    let p = f * p * f.transpose() + q;
    let p = (p + p.transpose()) * half;
    let h = m.measurement_jacobian(&x);
    let y = z - m.measure(&x);
    let s = h * p * h.transpose() + r;
    let s_inv = s.try_inverse().expect("S invertible");
    let k = p * h.transpose() * s_inv;
    let i_kh = SMatrix::<T, N, N>::identity() - k * h;
    let p_new = match form {
        CovarianceForm::Joseph => i_kh * p * i_kh.transpose() + k * r * k.transpose(),
        CovarianceForm::Symmetrised => i_kh * p,
    };
    (x + k * y, (p_new + p_new.transpose()) * half, (y.transpose() * s_inv * y)[0])
}

fn compare<T: RealField + Copy>(tol: f64, seed: u64) {
    let mut rng = Rng::new(seed);
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        let a = rng.matrix::<N, N>(0.15) + SMatrix::identity() * 0.6;
        let model64 = Random {
            a,
            b: rng.matrix(1.0),
            c: rng.matrix(1.0),
            bend: rng.range(-0.5, 0.5),
            cube: rng.range(-0.1, 0.1),
        };
        let model = Random::<T> {
            a: cast(&model64.a),
            b: cast(&model64.b),
            c: cast(&model64.c),
            bend: nalgebra::convert(model64.bend),
            cube: nalgebra::convert(model64.cube),
        };
        let (q, r, p0) =
            (cast(&rng.spd::<N>(0.01, 0.2)), cast(&rng.spd::<M>(0.05, 0.5)), cast(&rng.spd::<N>(0.1, 1.0)));
        let x0: SVector<T, N> = cast(&rng.matrix::<N, 1>(1.0));
        for form in [CovarianceForm::Joseph, CovarianceForm::Symmetrised] {
            let mut f = Ekf::new(x0, p0, q, r).expect("valid").with_form(form);
            let (mut x, mut p) = (x0, p0);
            for _ in 0..20 {
                let u: SVector<T, U> = cast(&rng.matrix::<U, 1>(1.0));
                let z: SVector<T, M> = cast(&rng.matrix::<M, 1>(1.0));
                let dt = nalgebra::convert::<f64, T>(0.1);
                let inn = f.step(&model, &u, dt, &model, &z).unwrap_or_else(|e| panic!("{form:?}: {e}"));
                let nis;
                (x, p, nis) = textbook(&model, form, (x, p), (&q, &r), (&u, dt, &z));
                let rel = |d: T, s: T| (d / (T::one() + s)).to_subset().unwrap_or(f64::INFINITY);
                let e = rel((f.state() - x).amax(), x.amax())
                    .max(rel((f.covariance() - p).amax(), p.amax()))
                    .max(rel((inn.nis - nis).abs(), nis));
                worst = worst.max(e);
                // Restart from the optimised filter's values so round-off does not compound.
                (x, p) = (*f.state(), *f.covariance());
            }
        }
    }
    assert!(worst < tol, "worst relative difference {worst:e} exceeds {tol:e}");
}

#[test]
fn optimised_step_equals_textbook_f64() {
    // Differences are round-off of a few hundred flops on O(1) numbers, amplified by the conditioning of S.
    compare::<f64>(1e-12, 21);
}

#[test]
fn optimised_step_equals_textbook_f32() {
    compare::<f32>(5e-5, 22);
}
