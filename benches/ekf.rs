//! EKF cost. Run with `cargo bench --bench ekf` (the `scaling` group for the faer backend needs
//! `--features ekf/faer`, or `--all-features` in the workspace).
//!
//! * `pmsm_step`: one predict + update of the classic 4-state sensorless-PMSM EKF (states [iα, iβ, ω, θ],
//!   inputs [vα, vβ], measurements [iα, iβ], non-salient, forward Euler at Ts = 500 µs, Table III
//!   parameters) on a fixed seeded trace, in f64 and f32: `ekf` for both covariance forms with the
//!   model's declared structure (sparse `F`, `H = [I 0]`) and without it (`ekf_general_*`, the general
//!   path), against kfilter 0.5 (the fastest published Rust EKF crate we found) on the same model,
//!   trace and noise, and a straightforward hand-written nalgebra step. Budget: 500 µs per step.
//! * `scaling`: one step of a dense linear-Gaussian filter with N = 4 … 256 states and N/2
//!   measurements, on the fixed-size nalgebra filter and on the dynamic faer filter.
//!
//! Every `pmsm_step` row times the same out-of-line call, [`step`], once per iteration. With
//! `EKF_BENCH_COUNT=f64/ekf_Joseph` (any part of a row's name) the binary instead makes [`COUNT_STEPS`]
//! such calls for each matching row and exits, for `valgrind --tool=callgrind --toggle-collect=ekf::step`:
//! the instructions collected divided by [`COUNT_STEPS`] are the row's instructions per step (see
//! docs/performance.md).

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion};
use ekf::{CovarianceForm, Ekf, MeasurementModel, ProcessModel};
use kfilter::kalman::{EKF1M, KalmanFilter, KalmanPredictInput};
use kfilter::system::StepReturn;
use nalgebra::{RealField, SMatrix, SVector, Vector2, Vector4};

#[path = "../crates/ekf/tests/common/mod.rs"]
mod common;

use common::General;
use common::pmsm::{Currents, Pmsm, TS, Trace};

const TRACE_LEN: usize = 4096;
/// Steps per row in the instruction-counting mode: the trace once.
const COUNT_STEPS: usize = TRACE_LEN;

/// The scalars the rows run in: nalgebra's (ours) and kfilter's nalgebra's real fields at once.
trait Real: RealField + Copy + kf_nalgebra::RealField {}
impl<T: RealField + Copy + kf_nalgebra::RealField> Real for T {}

fn trace<T: RealField + Copy>() -> Vec<(Vector2<T>, Vector2<T>)> {
    let mut t = Trace::new(3);
    (0..TRACE_LEN).map(|_| t.next_sample()).map(|s| (common::cast(&s.u), common::cast(&s.z))).collect()
}

/// One predict + update of the classic model by one implementation.
trait PmsmFilter<T: Real> {
    /// Steps on input `u` and measurement `z`; false if the implementation refused the step.
    fn step(&mut self, u: &Vector2<T>, z: &Vector2<T>) -> bool;
    fn state(&self) -> Vector4<T>;
}

/// The timed and counted unit, out of line so that every implementation pays the same call and
/// callgrind can attribute its instructions.
#[inline(never)]
fn step<T: Real, F: PmsmFilter<T>>(filter: &mut F, u: &Vector2<T>, z: &Vector2<T>) -> bool {
    filter.step(u, z)
}

/// `ekf` on the model as declared (`M = Pmsm`, `Currents`) or with its declarations hidden
/// (`General<…>`).
struct Ours<T: Real, P, H> {
    filter: Ekf<T, 4, 2>,
    process: P,
    measurement: H,
}

impl<T: Real, P: ProcessModel<T, 4, 2>, H: MeasurementModel<T, 4, 2>> PmsmFilter<T> for Ours<T, P, H> {
    fn step(&mut self, u: &Vector2<T>, z: &Vector2<T>) -> bool {
        let dt = nalgebra::convert(TS);
        self.filter.step(&self.process, u, dt, &self.measurement, z).is_ok()
    }
    fn state(&self) -> Vector4<T> {
        *self.filter.state()
    }
}

/// Between our nalgebra and kfilter's: the same column-major array in another crate version's type, so
/// a move, which costs kfilter nothing a native user would not pay.
fn to_kf<T: Real, const R: usize, const C: usize>(m: &SMatrix<T, R, C>) -> kf_nalgebra::SMatrix<T, R, C> {
    kf_nalgebra::SMatrix::from_data(kf_nalgebra::ArrayStorage(m.data.0))
}
fn from_kf<T: Real, const R: usize, const C: usize>(m: &kf_nalgebra::SMatrix<T, R, C>) -> SMatrix<T, R, C> {
    SMatrix::from_data(nalgebra::ArrayStorage(m.data.0))
}

/// kfilter's step function: a plain `fn`, so the model and `Q` are rebuilt from constants inside it
/// (the compiler folds them), as a kfilter user would write it.
fn kfilter_model<T: Real>(x: kf_nalgebra::SVector<T, 4>, u: kf_nalgebra::SVector<T, 2>) -> StepReturn<T, 4> {
    let model = Pmsm::<T>::chbeb2009();
    let (state, jacobian) = model.predict_with_jacobian(&from_kf(&x), &from_kf(&u), nalgebra::convert(TS));
    StepReturn {
        state: to_kf(&state),
        jacobian: to_kf(&jacobian),
        covariance: to_kf(&common::pmsm::noise::<T>().0),
    }
}

/// kfilter 0.5's EKF with one linear measurement (`H = [I 0]`): `P⁻ = F P Fᵀ + Q`, then
/// `K = P Hᵀ S⁻¹` with an explicit inverse, `P⁺ = (I − K H) P` symmetrised.
struct Kfilter<T: Real>(EKF1M<T, 4, 2, 2>);

impl<T: Real> PmsmFilter<T> for Kfilter<T> {
    fn step(&mut self, u: &Vector2<T>, z: &Vector2<T>) -> bool {
        // Its predict cannot fail; the update fails when S is not invertible.
        let _ = self.0.predict(to_kf(u));
        self.0.update(to_kf(z)).is_ok()
    }
    fn state(&self) -> Vector4<T> {
        from_kf(self.0.state())
    }
}

/// The same step written the plain way: explicit inverse of S, Joseph update, no checks.
struct Handwritten<T: RealField + Copy> {
    model: Pmsm<T>,
    x: Vector4<T>,
    p: SMatrix<T, 4, 4>,
    q: SMatrix<T, 4, 4>,
    r: SMatrix<T, 2, 2>,
}

impl<T: Real> PmsmFilter<T> for Handwritten<T> {
    fn step(&mut self, u: &Vector2<T>, z: &Vector2<T>) -> bool {
        let dt = nalgebra::convert(TS);
        let f = self.model.process_jacobian(&self.x, u, dt);
        self.x = self.model.predict(&self.x, u, dt);
        self.p = f * self.p * f.transpose() + self.q;
        let h = Currents.measurement_jacobian(&self.x);
        let s = h * self.p * h.transpose() + self.r;
        let Some(s_inv) = s.try_inverse() else { return false };
        let k = self.p * h.transpose() * s_inv;
        self.x += k * (z - Currents.measure(&self.x));
        let a = SMatrix::<T, 4, 4>::identity() - k * h;
        self.p = a * self.p * a.transpose() + k * self.r * k.transpose();
        true
    }
    fn state(&self) -> Vector4<T> {
        self.x
    }
}

/// What is done with each row of `pmsm_step`: a generic method, so that every row runs its own
/// monomorphic [`step`].
trait Rows<T: Real> {
    fn row<F: PmsmFilter<T>>(&mut self, name: &str, filter: F);
}

/// Hands every row of `pmsm_step` for one scalar type, started from the same estimate, to `rows`.
fn pmsm_rows<T: Real>(rows: &mut impl Rows<T>) {
    let (q, r, p0) = common::pmsm::noise::<T>();
    let model = Pmsm::<T>::chbeb2009();
    let x0 = Vector4::new(T::zero(), T::zero(), T::zero(), nalgebra::convert(0.3));
    let ours = |form: CovarianceForm| Ekf::new(x0, p0, q, r).expect("valid bench noise").with_form(form);
    for form in [CovarianceForm::Joseph, CovarianceForm::Symmetrised] {
        rows.row(
            &format!("ekf_{form:?}"),
            Ours { filter: ours(form), process: model, measurement: Currents },
        );
        let general = Ours { filter: ours(form), process: General(model), measurement: General(Currents) };
        rows.row(&format!("ekf_general_{form:?}"), general);
    }
    let h = Currents.measurement_jacobian(&x0);
    let kf = EKF1M::new_ekf_with_input(kfilter_model::<T>, to_kf(&h), to_kf(&r), to_kf(&x0), to_kf(&p0));
    rows.row("kfilter", Kfilter(kf));
    rows.row("handwritten", Handwritten { model, x: x0, p: p0, q, r });
}

/// Runs every row over the whole trace and checks that they end at the same state as the first, so
/// that the timings compare the same filter. The forms and implementations differ only by round-off,
/// which the filter's contraction keeps from growing.
struct SameFilter<'a, T> {
    name: &'a str,
    samples: &'a [(Vector2<T>, Vector2<T>)],
    tolerance: f64,
    reference: Option<Vector4<f64>>,
}

impl<T: Real> Rows<T> for SameFilter<'_, T> {
    fn row<F: PmsmFilter<T>>(&mut self, row: &str, mut filter: F) {
        let name = self.name;
        for (u, z) in self.samples {
            assert!(filter.step(u, z), "{name}/{row} refused a step of the bench trace");
        }
        let x = filter.state().map(|v| nalgebra::try_convert::<T, f64>(v).unwrap_or(f64::NAN));
        let reference = *self.reference.get_or_insert(x);
        let mut d = x - reference;
        // The angle on the circle: a wrap at ±π may fall on either side.
        d[3] = (d[3] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        let rel = d.amax() / reference.amax();
        assert!(
            rel < self.tolerance,
            "{name}/{row} ends {rel:e} (relative) away from the first row: {x} vs {reference}"
        );
    }
}

/// Times every row with criterion.
struct Timed<'a, 'c, T> {
    name: &'a str,
    samples: &'a [(Vector2<T>, Vector2<T>)],
    group: criterion::BenchmarkGroup<'c, criterion::measurement::WallTime>,
}

impl<T: Real> Rows<T> for Timed<'_, '_, T> {
    fn row<F: PmsmFilter<T>>(&mut self, row: &str, mut filter: F) {
        let samples = self.samples;
        let mut k = 0;
        self.group.bench_function(format!("{}/{row}", self.name), |b| {
            b.iter(|| {
                let (u, z) = &samples[k % TRACE_LEN];
                k += 1;
                black_box(step(&mut filter, black_box(u), black_box(z)));
            })
        });
    }
}

/// The instruction-counting mode: the rows whose `type/row` name contains `filter`, each over
/// [`COUNT_STEPS`] samples through [`step`].
struct Counted<'a, T> {
    name: &'a str,
    filter: &'a str,
    samples: &'a [(Vector2<T>, Vector2<T>)],
}

impl<T: Real> Rows<T> for Counted<'_, T> {
    fn row<F: PmsmFilter<T>>(&mut self, row: &str, mut filter: F) {
        let name = format!("{}/{row}", self.name);
        if !name.contains(self.filter) {
            return;
        }
        eprintln!("counting {name}: {COUNT_STEPS} steps");
        for (u, z) in self.samples.iter().cycle().take(COUNT_STEPS) {
            black_box(step(&mut filter, black_box(u), black_box(z)));
        }
    }
}

fn pmsm_for<T: Real>(c: &mut Criterion, name: &str, tolerance: f64) {
    let samples = trace::<T>();
    pmsm_rows(&mut SameFilter { name, samples: &samples, tolerance, reference: None });
    pmsm_rows(&mut Timed { name, samples: &samples, group: c.benchmark_group("pmsm_step") });
}

fn pmsm_step(c: &mut Criterion) {
    pmsm_for::<f64>(c, "f64", 1e-9);
    pmsm_for::<f32>(c, "f32", 1e-3);
}

fn count_for<T: Real>(name: &str, filter: &str) {
    pmsm_rows(&mut Counted { name, filter, samples: &trace::<T>() });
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

fn main() {
    if let Ok(filter) = std::env::var("EKF_BENCH_COUNT") {
        count_for::<f64>("f64", &filter);
        count_for::<f32>("f32", &filter);
        return;
    }
    let mut c = Criterion::default().configure_from_args();
    pmsm_step(&mut c);
    scaling(&mut c);
    c.final_summary();
}
