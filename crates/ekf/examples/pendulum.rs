//! The filter on a system that is not a motor: a pendulum swinging through large angles (a nonlinear
//! process), observed by a noisy angle sensor (σ = 0.05 rad) at every step. Prints the true and
//! estimated angle and angular velocity every 0.1 s, and the mean NIS, which a consistent filter keeps
//! near the measurement dimension (1).
//!
//! ```text
//! cargo run -p ekf --example pendulum
//! ```

use ekf::{Ekf, MeasurementModel, Pattern, ProcessModel};
use nalgebra::{SMatrix, Vector1, Vector2};
use pmsm_model::rng::SplitMix64;

const G_OVER_L: f64 = 9.81;
const DT: f64 = 0.01;

/// State [angle, angular velocity], no input, explicit Euler.
struct Pendulum;

impl ProcessModel<f64, 2, 1> for Pendulum {
    fn predict(&self, x: &Vector2<f64>, _u: &Vector1<f64>, dt: f64) -> Vector2<f64> {
        Vector2::new(x[0] + dt * x[1], x[1] - dt * G_OVER_L * x[0].sin())
    }

    fn process_jacobian(&self, x: &Vector2<f64>, _u: &Vector1<f64>, dt: f64) -> SMatrix<f64, 2, 2> {
        SMatrix::<f64, 2, 2>::new(1.0, dt, -dt * G_OVER_L * x[0].cos(), 1.0)
    }
}

/// The angle sensor: `H = [1 0]`.
struct Angle;

impl MeasurementModel<f64, 2, 1> for Angle {
    const MEASUREMENT_PATTERN: Pattern<1, 2> = Pattern::selection(0);

    fn measure(&self, x: &Vector2<f64>) -> Vector1<f64> {
        Vector1::new(x[0])
    }
}

fn main() -> Result<(), ekf::Error> {
    let sigma = 0.05;
    let q = SMatrix::<f64, 2, 2>::new(1e-7, 0.0, 0.0, 1e-5);
    let r = SMatrix::<f64, 1, 1>::new(sigma * sigma);
    // Released at 2.5 rad (143°); the filter starts at rest at 2 rad, unsure of both.
    let mut truth = Vector2::new(2.5, 0.0);
    let mut filter = Ekf::new(Vector2::new(2.0, 0.0), SMatrix::from_diagonal(&Vector2::new(0.5, 1.0)), q, r)?;
    let mut noise = SplitMix64::new(7);
    let (u, mut nis_sum) = (Vector1::new(0.0), 0.0);
    println!("t_s,angle,angle_est,velocity,velocity_est");
    for k in 1..=500 {
        truth = Pendulum.predict(&truth, &u, DT);
        filter.predict(&Pendulum, &u, DT)?;
        let z = Vector1::new(truth[0] + sigma * noise.gaussian::<f64>());
        nis_sum += filter.update(&Angle, &z)?.nis;
        if k % 10 == 0 {
            let x = filter.state();
            println!("{:.2},{:.3},{:.3},{:.3},{:.3}", f64::from(k) * DT, truth[0], x[0], truth[1], x[1]);
        }
    }
    println!("mean NIS over 500 updates: {:.2} (a consistent filter: about 1)", nis_sum / 500.0);
    Ok(())
}
