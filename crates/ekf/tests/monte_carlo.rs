//! Monte Carlo consistency on a nonlinear model with known noise: a pendulum observed through the
//! position of its bob. With the true noise covariances the filter's NEES (state error normalised by P)
//! and NIS must have chi-square statistics: their averages over runs lie in the 95 % chi-square bounds.

mod common;

use common::Rng;
use ekf::{Ekf, MeasurementModel, ProcessModel, chi_square_quantile};
use nalgebra::{SMatrix, SVector, Vector2};

const DT: f64 = 0.01;
const G_OVER_L: f64 = 9.81;
const ARM: f64 = 1.0;

struct Pendulum;
impl ProcessModel<f64, 2, 0> for Pendulum {
    fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, dt: f64) -> Vector2<f64> {
        Vector2::new(x[0] + dt * x[1], x[1] - dt * G_OVER_L * x[0].sin())
    }
    fn process_jacobian(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, dt: f64) -> SMatrix<f64, 2, 2> {
        SMatrix::<f64, 2, 2>::new(1.0, dt, -dt * G_OVER_L * x[0].cos(), 1.0)
    }
}

struct Bob;
impl MeasurementModel<f64, 2, 2> for Bob {
    fn measure(&self, x: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(ARM * x[0].sin(), -ARM * x[0].cos())
    }
    fn measurement_jacobian(&self, x: &Vector2<f64>) -> SMatrix<f64, 2, 2> {
        SMatrix::<f64, 2, 2>::new(ARM * x[0].cos(), 0.0, ARM * x[0].sin(), 0.0)
    }
}

const RUNS: usize = 400;
const STEPS: usize = 300;

/// Per-step sums over runs of NEES and NIS.
fn run_batch(seeds: std::ops::Range<u64>) -> (Vec<f64>, Vec<f64>) {
    let q = SMatrix::<f64, 2, 2>::new(1e-6, 0.0, 0.0, 1e-4);
    let r = SMatrix::<f64, 2, 2>::identity() * 0.02f64.powi(2);
    let p0 = SMatrix::<f64, 2, 2>::new(0.05f64.powi(2), 0.0, 0.0, 0.1f64.powi(2));
    let (mut nees, mut nis) = (vec![0.0; STEPS], vec![0.0; STEPS]);
    for seed in seeds {
        let mut rng = Rng::new(seed);
        let mut truth = Vector2::new(0.8, 0.0);
        let x0 = truth + rng.gaussian(&p0);
        let mut f = Ekf::new(x0, p0, q, r).expect("valid");
        for k in 0..STEPS {
            truth = Pendulum.predict(&truth, &SVector::zeros(), DT) + rng.gaussian(&q);
            let z = Bob.measure(&truth) + rng.gaussian(&r);
            let inn = f.step(&Pendulum, &SVector::zeros(), DT, &Bob, &z).expect("step");
            let e = truth - f.state();
            nees[k] += (e.transpose() * f.covariance().try_inverse().expect("P invertible") * e)[0];
            nis[k] += inn.nis;
        }
    }
    (nees, nis)
}

#[test]
fn average_nees_and_nis_lie_in_their_chi_square_bounds() {
    let half = RUNS as u64 / 2;
    let (a, b) = std::thread::scope(|s| {
        let h = s.spawn(move || run_batch(0..half));
        let b = run_batch(half..RUNS as u64);
        (h.join().expect("batch thread"), b)
    });
    // Both quantities have 2 degrees of freedom; averaged over RUNS runs, RUNS·mean is χ²(2·RUNS).
    let dof = 2.0 * RUNS as f64;
    let (lo, hi) =
        (chi_square_quantile(0.025, dof) / RUNS as f64, chi_square_quantile(0.975, dof) / RUNS as f64);
    for (name, sums) in [("NEES", (&a.0, &b.0)), ("NIS", (&a.1, &b.1))] {
        let avg: Vec<f64> = sums.0.iter().zip(sums.1).map(|(x, y)| (x + y) / RUNS as f64).collect();
        let inside = avg.iter().filter(|v| (lo..=hi).contains(*v)).count() as f64 / STEPS as f64;
        let overall = avg.iter().sum::<f64>() / STEPS as f64;
        println!(
            "{name}: time-averaged {overall:.3}, per-step bounds [{lo:.3}, {hi:.3}], {:.1} % of steps inside",
            100.0 * inside
        );
        // Per step the average is inside the 95 % bounds 95 % of the time for a consistent filter; allow
        // some slack for the linearisation and the step-to-step correlation.
        assert!(inside > 0.88, "{name}: only {:.1} % of per-step averages inside the bounds", 100.0 * inside);
        assert!((lo..=hi).contains(&overall), "{name}: time-averaged {overall} outside [{lo}, {hi}]");
    }
}
