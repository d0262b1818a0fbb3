//! The classic sensorless-PMSM EKF model, used by the f32 soak test and by the criterion bench.
//!
//! States `[iα, iβ, ω, θ]` (A, A, electrical rad/s, electrical rad), inputs `[vα, vβ]` (V), measurements
//! `[iα, iβ]`. Non-salient motor with `L = (Ld + Lq)/2`, speed as a random walk, forward Euler at
//! `Ts = 500 µs`, analytic Jacobian; parameters from Chbeb et al. 2009, Table III, with
//! `ψf = Kt/(1.5·np)` (amplitude-invariant αβ frame). The αβ voltage equations are
//! `L diα/dt = vα − Rs iα + ψf ω sin θ` and `L diβ/dt = vβ − Rs iβ − ψf ω cos θ`.
#![allow(dead_code, unreachable_pub)]

use core::f64::consts::PI;

use ekf::Entry::{Any, One, Zero};
use ekf::{MeasurementModel, Pattern, ProcessModel};
use nalgebra::{RealField, SMatrix, Vector2, Vector4};

use super::Rng;

/// Stator resistance, Ω.
pub const RS: f64 = 1.4;
/// Mean of Ld = 5.47 mH and Lq = 7.58 mH, H.
pub const L: f64 = (5.47e-3 + 7.58e-3) / 2.0;
/// Magnet flux linkage Kt/(1.5 np) with Kt = 0.461 Nm/A, np = 5, Wb.
pub const PSI_F: f64 = 0.461 / 7.5;
/// Pole pairs.
pub const NP: f64 = 5.0;
/// Sampling period, s.
pub const TS: f64 = 500e-6;

/// The filter model with its constants pre-divided (they are evaluated every step).
#[derive(Debug, Clone, Copy)]
pub struct Pmsm<T> {
    /// 1 − Ts·Rs/L.
    decay: T,
    /// Ts/L.
    gain: T,
    /// Ts·ψf/L.
    emf: T,
    ts: T,
}

impl<T: RealField + Copy> Pmsm<T> {
    pub fn chbeb2009() -> Self {
        let c = nalgebra::convert::<f64, T>;
        Self { decay: c(1.0 - TS * RS / L), gain: c(TS / L), emf: c(TS * PSI_F / L), ts: c(TS) }
    }
}

/// Wraps an angle into [−π, π), so that a long run keeps full precision in θ.
fn wrap<T: RealField + Copy>(a: T) -> T {
    let two_pi = T::two_pi();
    a - two_pi * ((a + T::pi()) / two_pi).floor()
}

impl<T: RealField + Copy> ProcessModel<T, 4, 2> for Pmsm<T> {
    // The currents decay independently, the speed is a random walk and the angle integrates it.
    const PROCESS_PATTERN: Pattern<4, 4> = Pattern::from_rows([
        [Any, Zero, Any, Any],
        [Zero, Any, Any, Any],
        [Zero, Zero, One, Zero],
        [Zero, Zero, Any, One],
    ]);

    fn predict(&self, x: &Vector4<T>, u: &Vector2<T>, _dt: T) -> Vector4<T> {
        let (s, c) = x[3].sin_cos();
        Vector4::new(
            self.decay * x[0] + self.gain * u[0] + self.emf * x[2] * s,
            self.decay * x[1] + self.gain * u[1] - self.emf * x[2] * c,
            x[2],
            wrap(x[3] + self.ts * x[2]),
        )
    }

    fn process_jacobian(&self, x: &Vector4<T>, _u: &Vector2<T>, _dt: T) -> SMatrix<T, 4, 4> {
        let (s, c) = x[3].sin_cos();
        let (o, z) = (T::one(), T::zero());
        let (ew, e) = (self.emf * x[2], self.emf);
        #[rustfmt::skip]
        let f = SMatrix::<T, 4, 4>::new(
            self.decay, z, e * s, ew * c,
            z, self.decay, -e * c, ew * s,
            z, z, o, z,
            z, z, self.ts, o,
        );
        f
    }
}

/// Currents are measured directly.
#[derive(Debug, Clone, Copy)]
pub struct Currents;

impl<T: RealField + Copy> MeasurementModel<T, 4, 2> for Currents {
    const MEASUREMENT_PATTERN: Pattern<2, 4> = Pattern::selection(0);

    fn measure(&self, x: &Vector4<T>) -> Vector2<T> {
        Vector2::new(x[0], x[1])
    }

    fn measurement_jacobian(&self, _x: &Vector4<T>) -> SMatrix<T, 2, 4> {
        let (o, z) = (T::one(), T::zero());
        SMatrix::<T, 2, 4>::new(o, z, z, z, z, o, z, z)
    }
}

/// Filter tuning used with the trace: current noise σ = 50 mA, speed random walk of
/// 2000 rad/s² (electrical) over a sample, small model-error terms on the currents and the angle.
// Inline, so that a step function that returns Q every call (kfilter's) builds it from constants.
#[inline]
pub fn noise<T: RealField + Copy>() -> (SMatrix<T, 4, 4>, SMatrix<T, 2, 2>, SMatrix<T, 4, 4>) {
    let c = nalgebra::convert::<f64, T>;
    let q = SMatrix::from_diagonal(&Vector4::new(c(1e-4), c(1e-4), c((2000.0 * TS).powi(2)), c(1e-6)));
    let r = SMatrix::from_diagonal(&Vector2::new(c(0.05 * 0.05), c(0.05 * 0.05)));
    let p0 = SMatrix::from_diagonal(&Vector4::new(c(1.0), c(1.0), c(100.0), c(1.0)));
    (q, r, p0)
}

/// One sample of the trace: the input applied over the sample and the measurement at its end.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    pub u: Vector2<f64>,
    pub z: Vector2<f64>,
    /// True state at the end of the sample.
    pub truth: Vector4<f64>,
}

/// A seeded noisy operating trace: the motor follows a speed profile that sweeps ±1500 electrical rad/s
/// (±2860 rpm) with a 2 s period, reversing through standstill, while the voltage (back-EMF feed-forward
/// plus a q-axis current demand of 3 A with ripple) is held over each sample. The currents come from
/// the continuous equations integrated with 10 sub-steps (RK2) per sample, then 50 mA Gaussian noise is
/// added.
pub struct Trace {
    rng: Rng,
    t: f64,
    x: Vector4<f64>,
}

impl Trace {
    pub fn new(seed: u64) -> Self {
        Self { rng: Rng::new(seed), t: 0.0, x: Vector4::new(0.0, 0.0, 0.0, 0.3) }
    }

    fn speed(t: f64) -> f64 {
        1500.0 * (2.0 * PI * t / 2.0).sin()
    }

    fn derivative(x: &Vector4<f64>, u: &Vector2<f64>, w: f64) -> Vector2<f64> {
        let (s, c) = x[3].sin_cos();
        Vector2::new((u[0] - RS * x[0] + PSI_F * w * s) / L, (u[1] - RS * x[1] - PSI_F * w * c) / L)
    }

    pub fn next_sample(&mut self) -> Sample {
        let (s, c) = self.x[3].sin_cos();
        let w = self.x[2];
        let iq = 3.0 + 0.5 * (2.0 * PI * 37.0 * self.t).sin();
        // Voltage that drives iq along the q axis (−sin θ, cos θ) and cancels the back-EMF.
        let (vd, vq) = (0.0, RS * iq + PSI_F * w);
        let u = Vector2::new(vd * c - vq * s, vd * s + vq * c);
        let sub = 10;
        let h = TS / sub as f64;
        for _ in 0..sub {
            let w0 = Self::speed(self.t);
            let w1 = Self::speed(self.t + h);
            let k1 = Self::derivative(&self.x, &u, w0);
            let mut mid = self.x;
            mid[0] += h * k1[0];
            mid[1] += h * k1[1];
            mid[3] += h * w0;
            let k2 = Self::derivative(&mid, &u, w1);
            self.x[0] += 0.5 * h * (k1[0] + k2[0]);
            self.x[1] += 0.5 * h * (k1[1] + k2[1]);
            self.x[3] = (self.x[3] + 0.5 * h * (w0 + w1)).rem_euclid(2.0 * PI);
            self.x[2] = w1;
            self.t += h;
        }
        let z = Vector2::new(self.x[0] + 0.05 * self.rng.normal(), self.x[1] + 0.05 * self.rng.normal());
        Sample { u, z, truth: self.x }
    }
}
