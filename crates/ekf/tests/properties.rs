//! Property tests: after any sequence of predictions and updates on random valid models and noise, `P`
//! stays exactly symmetric and positive definite; a rejected step leaves the filter bit-for-bit unchanged.

mod common;

use common::{Rng, is_spd};
use ekf::{CovarianceForm, Ekf, MeasurementModel, ProcessModel};
use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;

const N: usize = 4;
const M: usize = 2;

/// `x' = A x + u + k·sin(x)`, `z = C x + k·tanh(x)` (first M states).
struct Model {
    a: SMatrix<f64, N, N>,
    c: SMatrix<f64, M, N>,
    k: f64,
}

impl ProcessModel<f64, N, N> for Model {
    fn predict(&self, x: &SVector<f64, N>, u: &SVector<f64, N>, dt: f64) -> SVector<f64, N> {
        self.a * x + u * dt + x.map(f64::sin) * self.k
    }
    fn process_jacobian(&self, x: &SVector<f64, N>, _u: &SVector<f64, N>, _dt: f64) -> SMatrix<f64, N, N> {
        self.a + SMatrix::from_diagonal(&x.map(f64::cos)) * self.k
    }
}

impl MeasurementModel<f64, N, M> for Model {
    fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, M> {
        self.c * x + SVector::<f64, M>::from_fn(|i, _| self.k * x[i].tanh())
    }
    // Numerical Jacobian on purpose: the default path is exercised too.
}

#[derive(Debug, Clone)]
enum Op {
    Predict { dt: f64 },
    Update,
    BadInput(usize),
    BadMeasurement(usize),
    BadTimeStep,
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => (0.001f64..0.5).prop_map(|dt| Op::Predict { dt }),
        4 => Just(Op::Update),
        1 => (0..N).prop_map(Op::BadInput),
        1 => (0..M).prop_map(Op::BadMeasurement),
        1 => Just(Op::BadTimeStep),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn covariance_stays_spd_and_errors_change_nothing(
        seed in any::<u64>(),
        joseph in any::<bool>(),
        ops in prop::collection::vec(op(), 1..60),
        q_scale in 1e-6f64..1.0,
        r_scale in 1e-4f64..10.0,
    ) {
        let mut rng = Rng::new(seed);
        let model = Model { a: rng.matrix(0.5), c: rng.matrix(1.0), k: rng.range(-0.3, 0.3) };
        let q = rng.spd::<N>(q_scale * 1e-3, q_scale);
        let r = rng.spd::<M>(r_scale * 1e-2, r_scale);
        let form = if joseph { CovarianceForm::Joseph } else { CovarianceForm::Symmetrised };
        let mut f = Ekf::new(rng.matrix(1.0), rng.spd::<N>(0.01, 1.0), q, r).expect("valid").with_form(form);
        for op in ops {
            let before = f;
            let mut u = rng.matrix::<N, 1>(1.0);
            let mut z = rng.matrix::<M, 1>(1.0);
            let result = match op {
                Op::Predict { dt } => f.predict(&model, &u, dt).map(|_| ()),
                Op::Update => f.update(&model, &z).map(|_| ()),
                Op::BadInput(i) => { u[i] = f64::NAN; f.predict(&model, &u, 0.1).map(|_| ()) }
                Op::BadMeasurement(i) => { z[i] = f64::INFINITY; f.update(&model, &z).map(|_| ()) }
                Op::BadTimeStep => f.predict(&model, &u, f64::NAN).map(|_| ()),
            };
            match (&op, result) {
                (Op::Predict { .. } | Op::Update, Ok(())) => {}
                (Op::BadInput(_) | Op::BadMeasurement(_) | Op::BadTimeStep, Err(_)) => {}
                (op, r) => prop_assert!(false, "{op:?} gave {r:?}"),
            }
            if matches!(op, Op::BadInput(_) | Op::BadMeasurement(_) | Op::BadTimeStep) {
                prop_assert_eq!(before, f, "a rejected step changed the filter");
            }
            prop_assert!(is_spd(f.covariance()), "P not symmetric positive definite after {op:?}: {}", f.covariance());
        }
    }
}
