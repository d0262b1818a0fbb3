//! Property tests: after any sequence of predictions and updates on random valid models and noise, `P`
//! (and any congruence scaling) stays exactly symmetric and positive definite; a rejected step leaves the filter bit-for-bit unchanged.
//! On models that declare their structure, the fast path and the checked path (pattern checks on, every
//! step by the diagnosing pass) give the same results and the same errors, bit for bit.

mod common;

use common::{Rng, is_spd};
use ekf::Entry::{Any, One, Zero};
use ekf::{CovarianceForm, Ekf, MeasurementModel, Pattern, ProcessModel};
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
    Predict {
        dt: f64,
    },
    Update,
    BadInput(usize),
    BadMeasurement(usize),
    BadTimeStep,
    Scale([f64; N]),
    BadScale(usize),
    /// State `i`'s deviation replaced by `a` times itself plus `b` times state `j`'s.
    Shear {
        i: usize,
        j: usize,
        a: f64,
        b: f64,
    },
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => (0.001f64..0.5).prop_map(|dt| Op::Predict { dt }),
        4 => Just(Op::Update),
        1 => (0..N).prop_map(Op::BadInput),
        1 => (0..M).prop_map(Op::BadMeasurement),
        1 => Just(Op::BadTimeStep),
        2 => prop::array::uniform4(0.3f64..1.5).prop_map(Op::Scale),
        1 => (0..N).prop_map(Op::BadScale),
        2 => (0..N, 1..N, 0.3f64..1.5, -2.0f64..2.0).prop_map(|(i, d, a, b)| Op::Shear { i, j: (i + d) % N, a, b }),
    ]
}

/// The correlation coefficient of states `i` and `j`.
fn correlation(p: &SMatrix<f64, N, N>, i: usize, j: usize) -> f64 {
    p[(i, j)] / (p[(i, i)] * p[(j, j)]).sqrt()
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
                Op::Scale(d) => f.scale_covariance(&SVector::from(d)),
                Op::BadScale(i) => {
                    let mut d = [1.0; N];
                    d[i] = [0.0, -0.5, f64::NAN, f64::INFINITY][i];
                    f.scale_covariance(&SVector::from(d))
                }
                Op::Shear { i, j, a, b } => f.shear_covariance(i, j, a, b),
            };
            match (&op, result) {
                (Op::Predict { .. } | Op::Update | Op::Scale(_) | Op::Shear { .. }, Ok(())) => {}
                (Op::BadInput(_) | Op::BadMeasurement(_) | Op::BadTimeStep | Op::BadScale(_), Err(_)) => {}
                (op, r) => prop_assert!(false, "{op:?} gave {r:?}"),
            }
            if matches!(op, Op::BadInput(_) | Op::BadMeasurement(_) | Op::BadTimeStep | Op::BadScale(_)) {
                prop_assert_eq!(before, f, "a rejected step changed the filter");
            }
            if let Op::Scale(d) = &op {
                // A congruence by a positive diagonal: each variance by its factor's square, each
                // correlation coefficient unchanged, the estimate untouched.
                let (p0, p) = (before.covariance(), f.covariance());
                for i in 0..N {
                    prop_assert!((p[(i, i)] / p0[(i, i)] / (d[i] * d[i]) - 1.0).abs() < 1e-14);
                    for j in 0..i {
                        prop_assert!((correlation(p, i, j) - correlation(p0, i, j)).abs() < 1e-13);
                    }
                }
                prop_assert_eq!(before.state(), f.state());
            }
            if let Op::Shear { i, j, a, b } = op {
                // The congruence `E P Eᵀ`, against the naive product; the estimate untouched.
                let mut e = SMatrix::<f64, N, N>::identity();
                e[(i, i)] = a;
                e[(i, j)] = b;
                let expected = e * before.covariance() * e.transpose();
                prop_assert!((f.covariance() - expected).amax() <= 1e-13 * expected.amax());
                prop_assert_eq!(before.state(), f.state());
            }
            prop_assert!(is_spd(f.covariance()), "P not symmetric positive definite after {op:?}: {}", f.covariance());
        }
    }
}

/// The declared structure of [`Declared`]'s process Jacobian.
const F: Pattern<N, N> = Pattern::from_rows([
    [Any, Zero, Any, Zero],
    [Zero, One, Any, Zero],
    [Zero, Zero, Any, Any],
    [Any, Zero, Zero, One],
]);

/// `x' = A x + u·dt + k·sin(x)` with `A` and the sine following [`F`] (rows 1 and 3 integrate), and the
/// measurement `z = [x₂, x₀]`, a declared selection. `poison` makes the process Jacobian NaN at an
/// entry declared `Any`, the case of a model that fails.
struct Declared {
    a: SMatrix<f64, N, N>,
    k: f64,
    poison: bool,
}

impl Declared {
    fn bends(i: usize) -> bool {
        F.entry(i, i) == Any
    }
}

impl ProcessModel<f64, N, N> for Declared {
    const PROCESS_PATTERN: Pattern<N, N> = F;
    fn predict(&self, x: &SVector<f64, N>, u: &SVector<f64, N>, dt: f64) -> SVector<f64, N> {
        self.a * x + u * dt + SVector::from_fn(|i, _| if Self::bends(i) { self.k * x[i].sin() } else { 0.0 })
    }
    fn process_jacobian(&self, x: &SVector<f64, N>, _u: &SVector<f64, N>, _dt: f64) -> SMatrix<f64, N, N> {
        let mut f = self.a
            + SMatrix::from_fn(|i, j| if i == j && Self::bends(i) { self.k * x[i].cos() } else { 0.0 });
        if self.poison {
            f[(2, 3)] = f64::NAN;
        }
        f
    }
}

impl MeasurementModel<f64, N, M> for Declared {
    const MEASUREMENT_PATTERN: Pattern<M, N> = Pattern::select([2, 0]);
    fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, M> {
        SVector::<f64, M>::new(x[2], x[0])
    }
}

#[derive(Debug, Clone)]
enum DeclaredOp {
    Step { dt: f64 },
    Predict { dt: f64 },
    Update,
    BadInput(usize),
    BadMeasurement(usize),
    BadTimeStep,
    BadJacobian,
}

fn declared_op() -> impl Strategy<Value = DeclaredOp> {
    prop_oneof![
        4 => (0.001f64..0.5).prop_map(|dt| DeclaredOp::Step { dt }),
        2 => (0.001f64..0.5).prop_map(|dt| DeclaredOp::Predict { dt }),
        2 => Just(DeclaredOp::Update),
        1 => (0..N).prop_map(DeclaredOp::BadInput),
        1 => (0..M).prop_map(DeclaredOp::BadMeasurement),
        1 => Just(DeclaredOp::BadTimeStep),
        1 => Just(DeclaredOp::BadJacobian),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn declared_structure_fast_and_checked_paths_agree_and_errors_change_nothing(
        seed in any::<u64>(),
        joseph in any::<bool>(),
        ops in prop::collection::vec(declared_op(), 1..60),
        q_scale in 1e-6f64..1.0,
        r_scale in 1e-4f64..10.0,
    ) {
        let mut rng = Rng::new(seed);
        let a = F.apply(&(rng.matrix::<N, N>(0.5)));
        let mut model = Declared { a, k: rng.range(-0.3, 0.3), poison: false };
        let q = rng.spd::<N>(q_scale * 1e-3, q_scale);
        let r = rng.spd::<M>(r_scale * 1e-2, r_scale);
        let form = if joseph { CovarianceForm::Joseph } else { CovarianceForm::Symmetrised };
        let mut fast = Ekf::new(rng.matrix(1.0), rng.spd::<N>(0.01, 1.0), q, r)
            .expect("valid")
            .with_form(form)
            .with_pattern_check(false);
        let mut checked = fast.with_pattern_check(true);
        for op in ops {
            let (before_fast, before_checked) = (fast, checked);
            let mut u = rng.matrix::<N, 1>(1.0);
            let mut z = rng.matrix::<M, 1>(1.0);
            model.poison = matches!(op, DeclaredOp::BadJacobian);
            let mut apply = |f: &mut Ekf<f64, N, M>| match op {
                DeclaredOp::Step { dt } => f.step(&model, &u, dt, &model, &z).map(|_| ()),
                DeclaredOp::BadJacobian => f.step(&model, &u, 0.1, &model, &z).map(|_| ()),
                DeclaredOp::Predict { dt } => f.predict(&model, &u, dt),
                DeclaredOp::Update => f.update(&model, &z).map(|_| ()),
                DeclaredOp::BadInput(i) => { u[i] = f64::NAN; f.predict(&model, &u, 0.1) }
                DeclaredOp::BadMeasurement(i) => { z[i] = f64::INFINITY; f.step(&model, &u, 0.1, &model, &z).map(|_| ()) }
                DeclaredOp::BadTimeStep => f.step(&model, &u, f64::NAN, &model, &z).map(|_| ()),
            };
            let (rf, rc) = (apply(&mut fast), apply(&mut checked));
            // Errors carry NaN values, which do not compare equal: compare what they print.
            prop_assert_eq!(format!("{rf:?}"), format!("{rc:?}"), "the two paths disagree on {:?}", op);
            prop_assert_eq!(fast, checked.with_pattern_check(false), "the two paths computed differently");
            let bad = !matches!(op, DeclaredOp::Step { .. } | DeclaredOp::Predict { .. } | DeclaredOp::Update);
            prop_assert_eq!(bad, rf.is_err(), "{:?} gave {:?}", op, rf);
            if bad {
                prop_assert_eq!(before_fast, fast, "a rejected step changed the filter");
                prop_assert_eq!(before_checked, checked, "a rejected step changed the filter");
            }
            prop_assert!(is_spd(fast.covariance()), "P not symmetric positive definite after {op:?}: {}", fast.covariance());
        }
    }
}
