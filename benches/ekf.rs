//! EKF cost. Run with `cargo bench --bench ekf` (the `scaling` group for the faer backend needs
//! `--features ekf/faer`, or `--all-features` in the workspace).
//!
//! * `pmsm_step`: one predict + update of the classic 4-state sensorless-PMSM EKF (states [iα, iβ, ω, θ],
//!   inputs [vα, vβ], measurements [iα, iβ], non-salient, forward Euler at Ts = 500 µs, Table III
//!   parameters) on a fixed seeded trace, in f64 and f32, for both covariance forms, against a
//!   straightforward hand-written nalgebra implementation of the same step. Budget: 500 µs per step.
//! * `scaling`: one step of a dense linear-Gaussian filter with N = 4 … 256 states and N/2
//!   measurements, on the fixed-size nalgebra filter and on the dynamic faer filter.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use ekf::{CovarianceForm, Ekf, MeasurementModel, ProcessModel};
use nalgebra::{RealField, SMatrix, SVector, Vector2, Vector4};

#[path = "../crates/ekf/tests/common/mod.rs"]
mod common;

use common::pmsm::{Currents, Pmsm, TS, Trace};

const TRACE_LEN: usize = 4096;

fn trace<T: RealField + Copy>() -> Vec<(Vector2<T>, Vector2<T>)> {
    let mut t = Trace::new(3);
    (0..TRACE_LEN).map(|_| t.next_sample()).map(|s| (common::cast(&s.u), common::cast(&s.z))).collect()
}

/// The same step written the plain way: explicit inverse of S, Joseph update, no checks.
struct Handwritten<T: RealField + Copy> {
    x: Vector4<T>,
    p: SMatrix<T, 4, 4>,
    q: SMatrix<T, 4, 4>,
    r: SMatrix<T, 2, 2>,
}

impl<T: RealField + Copy> Handwritten<T> {
    fn step(&mut self, model: &Pmsm<T>, u: &Vector2<T>, z: &Vector2<T>) {
        let dt = nalgebra::convert(TS);
        let f = model.process_jacobian(&self.x, u, dt);
        self.x = model.predict(&self.x, u, dt);
        self.p = f * self.p * f.transpose() + self.q;
        let h = Currents.measurement_jacobian(&self.x);
        let s = h * self.p * h.transpose() + self.r;
        let Some(s_inv) = s.try_inverse() else { return };
        let k = self.p * h.transpose() * s_inv;
        self.x += k * (z - Currents.measure(&self.x));
        let a = SMatrix::<T, 4, 4>::identity() - k * h;
        self.p = a * self.p * a.transpose() + k * self.r * k.transpose();
    }
}

fn pmsm_for<T: RealField + Copy>(c: &mut Criterion, name: &str) {
    let (q, r, p0) = common::pmsm::noise::<T>();
    let samples = trace::<T>();
    let model = Pmsm::<T>::chbeb2009();
    let x0 = Vector4::new(T::zero(), T::zero(), T::zero(), nalgebra::convert(0.3));
    let dt: T = nalgebra::convert(TS);
    let mut g = c.benchmark_group("pmsm_step");
    for form in [CovarianceForm::Joseph, CovarianceForm::Symmetrised] {
        let mut f = Ekf::new(x0, p0, q, r).expect("valid bench noise").with_form(form);
        let mut k = 0;
        g.bench_function(format!("{name}/ekf_{form:?}"), |b| {
            b.iter(|| {
                let (u, z) = &samples[k % TRACE_LEN];
                k += 1;
                // By reference, like the hand-written step's state below: copying the returned
                // innovation out again would add a store-forwarding stall that is the bench's, not
                // the filter's.
                black_box(&f.step(&model, black_box(u), dt, &Currents, black_box(z)));
            })
        });
    }
    let mut hand = Handwritten { x: x0, p: p0, q, r };
    let mut k = 0;
    g.bench_function(format!("{name}/handwritten"), |b| {
        b.iter(|| {
            let (u, z) = &samples[k % TRACE_LEN];
            k += 1;
            hand.step(&model, black_box(u), black_box(z));
            black_box(&hand.x);
        })
    });
    g.finish();
}

fn pmsm_step(c: &mut Criterion) {
    pmsm_for::<f64>(c, "f64");
    pmsm_for::<f32>(c, "f32");
}

/// Dense linear-Gaussian model `x' = A x`, `z = C x`, built identically for both backends.
struct Dense<const N: usize, const M: usize> {
    a: SMatrix<f64, N, N>,
    c: SMatrix<f64, M, N>,
}

impl<const N: usize, const M: usize> Dense<N, M> {
    fn boxed(seed: u64) -> Box<Self> {
        let mut rng = common::Rng::new(seed);
        let scale = 0.9 / (N as f64).sqrt();
        Box::new(Self { a: rng.matrix(scale), c: rng.matrix(1.0) })
    }
}

impl<const N: usize, const M: usize> ProcessModel<f64, N, 0> for Dense<N, M> {
    fn predict(&self, x: &SVector<f64, N>, _u: &SVector<f64, 0>, _dt: f64) -> SVector<f64, N> {
        self.a * x
    }
    fn process_jacobian(&self, _x: &SVector<f64, N>, _u: &SVector<f64, 0>, _dt: f64) -> SMatrix<f64, N, N> {
        self.a
    }
}

impl<const N: usize, const M: usize> MeasurementModel<f64, N, M> for Dense<N, M> {
    fn measure(&self, x: &SVector<f64, N>) -> SVector<f64, M> {
        self.c * x
    }
    fn measurement_jacobian(&self, _x: &SVector<f64, N>) -> SMatrix<f64, M, N> {
        self.c
    }
}

/// Runs `iters` nalgebra steps on a thread with a large stack: at N = 256 one matrix is 512 KiB and a
/// step keeps several on the stack.
fn nalgebra_steps<const N: usize, const M: usize>(iters: u64) -> Duration {
    std::thread::Builder::new()
        .stack_size(256 << 20)
        .spawn(move || {
            let model = Dense::<N, M>::boxed(5);
            let eye = || Box::new(SMatrix::<f64, N, N>::identity());
            let mut f = Box::new(
                Ekf::new(SVector::zeros(), *eye(), *eye() * 0.01, SMatrix::<f64, M, M>::identity())
                    .expect("valid")
                    .with_form(CovarianceForm::Symmetrised),
            );
            let z = SVector::<f64, M>::from_element(0.1);
            let start = Instant::now();
            for _ in 0..iters {
                black_box(f.step(&*model, &SVector::zeros(), 1.0, &*model, black_box(&z)).is_ok());
            }
            start.elapsed()
        })
        .expect("spawn bench thread")
        .join()
        .expect("bench thread")
}

use ekf::dynamic::faer::{self, Col, ColMut, ColRef, Mat, MatMut};
use ekf::dynamic::{DynEkf, DynMeasurementModel, DynProcessModel};

/// The same dense model on faer matrices (native, not through the `Fixed` adapter, so no copies).
struct DynDense {
    a: Mat<f64>,
    c: Mat<f64>,
}

impl DynProcessModel<f64> for DynDense {
    fn state_dim(&self) -> usize {
        self.a.nrows()
    }
    fn input_dim(&self) -> usize {
        0
    }
    fn predict(&self, x: ColRef<'_, f64>, _u: ColRef<'_, f64>, _dt: f64, mut out: ColMut<'_, f64>) {
        out.copy_from(&self.a * x);
    }
    fn process_jacobian(&self, _x: ColRef<'_, f64>, _u: ColRef<'_, f64>, _dt: f64, mut out: MatMut<'_, f64>) {
        out.copy_from(&self.a);
    }
}

impl DynMeasurementModel<f64> for DynDense {
    fn state_dim(&self) -> usize {
        self.a.nrows()
    }
    fn measurement_dim(&self) -> usize {
        self.c.nrows()
    }
    fn measure(&self, x: ColRef<'_, f64>, mut out: ColMut<'_, f64>) {
        out.copy_from(&self.c * x);
    }
    fn measurement_jacobian(&self, _x: ColRef<'_, f64>, mut out: MatMut<'_, f64>) {
        out.copy_from(&self.c);
    }
}

fn faer_steps<const N: usize, const M: usize>(iters: u64) -> Duration {
    let fixed = Dense::<N, M>::boxed(5);
    let model = DynDense {
        a: Mat::from_fn(N, N, |i, j| fixed.a[(i, j)]),
        c: Mat::from_fn(M, N, |i, j| fixed.c[(i, j)]),
    };
    let mut f = DynEkf::new(
        Col::zeros(N),
        Mat::identity(N, N),
        Mat::<f64>::identity(N, N) * faer::Scale(0.01),
        Mat::identity(M, M),
    )
    .expect("valid")
    .with_form(CovarianceForm::Symmetrised);
    let (u, z) = (Col::<f64>::zeros(0), Col::<f64>::from_fn(M, |_| 0.1));
    let start = Instant::now();
    for _ in 0..iters {
        black_box(f.predict(&model, u.as_ref(), 1.0).is_ok());
        black_box(f.update(&model, black_box(z.as_ref())).is_ok());
    }
    start.elapsed()
}

fn scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("scaling");
    g.sample_size(10).warm_up_time(Duration::from_millis(200)).measurement_time(Duration::from_millis(800));
    macro_rules! sizes {
        ($($n:literal / $m:literal),*) => {$(
            g.bench_function(BenchmarkId::new("nalgebra", $n), |b| b.iter_custom(nalgebra_steps::<$n, $m>));
            g.bench_function(BenchmarkId::new("faer", $n), |b| b.iter_custom(faer_steps::<$n, $m>));
        )*};
    }
    sizes!(4 / 2, 8 / 4, 16 / 8, 32 / 16, 64 / 32, 128 / 64, 256 / 128);
    g.finish();
}

criterion_group!(benches, pmsm_step, scaling);
criterion_main!(benches);
