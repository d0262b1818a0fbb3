//! The PMSM as the EKF sees it: states `[iα, iβ, ω, θ]`, inputs `[vα, vβ]`, measurements `[iα, iβ]`.
//!
//! The continuous model is the salient αβ model of `pmsm_model::alpha_beta` (linear magnetics):
//! `L(θ) di/dt = v − Rs i − ω L'(θ) i − ω ψf (−sin θ, cos θ)`, `dω/dt = 0` (the load torque is unknown:
//! ω is a random walk driven by the process noise) and `dθ/dt = ω`. The voltage is the αβ command held
//! over the sample (zero-order hold), which is what the inverter produces on average.
//!
//! **Discretisation.** At `Ts = 500 µs` and 4000 rpm the rotor turns 60° electrical per sample, so forward
//! Euler (`x + Ts f(x)`) mispredicts the rotating back-EMF badly. [`Discretisation::Rk4`] integrates the
//! model over the sample with classical RK4 sub-steps. Because `ω` is constant over the sample, `θ` is
//! known exactly at every stage (`θ + t ω`): its sines and cosines are obtained by rotating the first
//! ones by `ω h / 2`, so one prediction costs two `sin_cos` whatever the number of sub-steps.
//!
//! **Jacobian.** [`ProcessModel::process_jacobian`] is the exact derivative of the discrete map actually
//! used (forward-mode differentiation through the RK4 stages), not of the continuous model; the tests
//! check it against the `ekf` crate's central differences. The filter gets the prediction and the
//! Jacobian from one call, [`ProcessModel::predict_with_jacobian`], which walks the stages once.
//!
//! [`MotorModel`] is what the drive's EKF needs of a model whatever its state dimension; [`PmsmModel`]
//! is its 4-state instance, and [`EkfTuning`] the noise settings that give its `Q`, `R` and seed
//! covariance.

use ekf::{MeasurementModel, ProcessModel};
use nalgebra::{RealField, SMatrix, SVector};
use pmsm_model::frames::wrap_2pi;
use pmsm_model::params::MotorParams;
use pmsm_model::{FieldError, Real};

/// The scalar of the drive's filter and controller: `f32` or `f64` (both [`Real`] and nalgebra's
/// [`RealField`]).
pub trait Scalar: Real + RealField + Copy {}

impl<T: Real + RealField + Copy> Scalar for T {}

/// How the continuous model is turned into the one-sample map `x_{k+1} = f(x_k, u_k)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Discretisation {
    /// `x + Ts·ẋ(x)`: the textbook EKF for PMSMs, biased at high speed (kept as the baseline).
    ForwardEuler,
    /// Classical RK4 with `substeps` equal sub-steps per sample (1 to [`MAX_SUBSTEPS`]).
    Rk4 {
        /// Sub-steps per sample.
        substeps: u8,
    },
}

/// The largest number of RK4 sub-steps accepted per sample.
pub const MAX_SUBSTEPS: u8 = 16;

/// What [`Discretisation::Rk4`]'s `substeps` must be (in the words of a [`FieldError`]).
const SUBSTEPS_RANGE: &str = "1 to 16 (MAX_SUBSTEPS)";

impl Default for Discretisation {
    /// Two RK4 sub-steps: 30° electrical per sub-step at 4000 rpm (see `docs/results.md`).
    fn default() -> Self {
        Discretisation::Rk4 { substeps: 2 }
    }
}

/// Sines and cosines of `θ` and `2θ` at one stage.
#[derive(Clone, Copy)]
struct Trig<T> {
    s1: T,
    c1: T,
    s2: T,
    c2: T,
}

impl<T: Real> Trig<T> {
    fn new(theta: T) -> Self {
        let (s1, c1) = theta.sin_cos();
        let (s2, c2) = (theta + theta).sin_cos();
        Self { s1, c1, s2, c2 }
    }

    /// The same for `θ + δ`, given `(sin δ, cos δ)` and `(sin 2δ, cos 2δ)`.
    fn rotated(&self, d1: (T, T), d2: (T, T)) -> Self {
        Self {
            s1: self.s1 * d1.1 + self.c1 * d1.0,
            c1: self.c1 * d1.1 - self.s1 * d1.0,
            s2: self.s2 * d2.1 + self.c2 * d2.0,
            c2: self.c2 * d2.1 - self.s2 * d2.0,
        }
    }
}

/// The salient PMSM process model (and, through [`MeasurementModel`], its current measurement).
///
/// ```
/// use ekf::ProcessModel;
/// use nalgebra::{SVector, Vector2};
/// use pmsm_model::params::MotorParams;
/// use sensorless_drive::model::{Discretisation, PmsmModel};
///
/// let m = PmsmModel::new(&MotorParams::<f64>::chbeb2009(), Discretisation::default()).unwrap();
/// // At 4000 rpm (2094 rad/s electrical) with no current and no voltage the back-EMF drives current.
/// let x = SVector::<f64, 4>::new(0.0, 0.0, 2094.4, 0.0);
/// let next = m.predict(&x, &Vector2::new(0.0, 0.0), 500e-6);
/// assert!(next[1] < -1.0 && (next[3] - 2094.4 * 500e-6).abs() < 1e-12);
/// let check = ekf::check_process_jacobian(&m, &x, &Vector2::new(50.0, -20.0), 500e-6);
/// assert!(check.max_rel_error < 1e-7);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct PmsmModel<T: Copy> {
    rs: T,
    ld: T,
    lq: T,
    psi_f: T,
    sigma: T,
    delta: T,
    inv_det: T,
    discretisation: Discretisation,
}

impl<T: Real> PmsmModel<T> {
    /// The model of motor `p` (only `Rs`, `Ld`, `Lq`, `ψf` are used) with the given discretisation.
    ///
    /// # Errors
    /// `discretisation.substeps` for RK4 with 0 or more than [`MAX_SUBSTEPS`] sub-steps.
    pub fn new(p: &MotorParams<T>, discretisation: Discretisation) -> Result<Self, FieldError> {
        discretisation.validate()?;
        let half = T::of(0.5);
        Ok(Self {
            rs: p.rs(),
            ld: p.ld(),
            lq: p.lq(),
            psi_f: p.psi_f(),
            sigma: (p.ld() + p.lq()) * half,
            delta: (p.ld() - p.lq()) * half,
            inv_det: T::one() / (p.ld() * p.lq()),
            discretisation,
        })
    }

    /// The discretisation in use.
    pub fn discretisation(&self) -> Discretisation {
        self.discretisation
    }

    /// `(Rs, Ld, Lq, ψf)` of the model.
    pub fn parameters(&self) -> (T, T, T, T) {
        (self.rs, self.ld, self.lq, self.psi_f)
    }

    /// `d(iα, iβ)/dt`, and with `jac` its 2×4 derivative with respect to `[iα, iβ, ω, θ]`.
    ///
    /// Same formula as `pmsm_model::alpha_beta::current_derivative` (a test holds them equal), written
    /// on precomputed sines so that the stages of a sample share them.
    #[inline(always)]
    fn current_rate(
        &self,
        i: [T; 2],
        omega: T,
        t: &Trig<T>,
        v: [T; 2],
        jac: Option<&mut [[T; 4]; 2]>,
    ) -> [T; 2] {
        let td = self.delta + self.delta;
        // L'(θ) i and ψf e'(θ), e' = (−sin θ, cos θ)
        let li_a = td * (-t.s2 * i[0] + t.c2 * i[1]);
        let li_b = td * (t.c2 * i[0] + t.s2 * i[1]);
        let emf_a = -self.psi_f * t.s1;
        let emf_b = self.psi_f * t.c1;
        let ra = v[0] - self.rs * i[0] - omega * (li_a + emf_a);
        let rb = v[1] - self.rs * i[1] - omega * (li_b + emf_b);
        // L⁻¹(θ) = [[m00, m01], [m01, m11]]
        let m00 = (self.sigma - self.delta * t.c2) * self.inv_det;
        let m01 = -self.delta * t.s2 * self.inv_det;
        let m11 = (self.sigma + self.delta * t.c2) * self.inv_det;
        let f = [m00 * ra + m01 * rb, m01 * ra + m11 * rb];
        if let Some(j) = jac {
            // ∂r/∂i = −Rs I − ω L'(θ)
            let (dri_00, dri_01) = (-self.rs + omega * td * t.s2, -omega * td * t.c2);
            let (dri_10, dri_11) = (-omega * td * t.c2, -self.rs - omega * td * t.s2);
            // ∂r/∂ω = −(L' i + ψf e')
            let (drw_a, drw_b) = (-(li_a + emf_a), -(li_b + emf_b));
            // ∂r/∂θ = −ω (L'' i + ψf e''), L'' = 4Δ [[−c2, −s2], [−s2, c2]], e'' = (−cos θ, −sin θ)
            let fd = td + td;
            let drt_a = -omega * (fd * (-t.c2 * i[0] - t.s2 * i[1]) - self.psi_f * t.c1);
            let drt_b = -omega * (fd * (-t.s2 * i[0] + t.c2 * i[1]) - self.psi_f * t.s1);
            // ∂L⁻¹/∂θ = 2Δ/(Ld Lq) [[s2, −c2], [−c2, −s2]]
            let k = td * self.inv_det;
            let (dm00, dm01, dm11) = (k * t.s2, -k * t.c2, -k * t.s2);
            *j = [
                [
                    m00 * dri_00 + m01 * dri_10,
                    m00 * dri_01 + m01 * dri_11,
                    m00 * drw_a + m01 * drw_b,
                    dm00 * ra + dm01 * rb + m00 * drt_a + m01 * drt_b,
                ],
                [
                    m01 * dri_00 + m11 * dri_10,
                    m01 * dri_01 + m11 * dri_11,
                    m01 * drw_a + m11 * drw_b,
                    dm01 * ra + dm11 * rb + m01 * drt_a + m11 * drt_b,
                ],
            ];
        }
        f
    }

    /// The one-sample map from `x = [iα, iβ, ω, θ]` with voltage `v` held for `dt`; with `jac`, also its
    /// Jacobian `∂f/∂x`. The returned angle is not wrapped.
    pub fn propagate(&self, x: [T; 4], v: [T; 2], dt: T, jac: Option<&mut [[T; 4]; 4]>) -> [T; 4] {
        let omega = x[2];
        let mut i = [x[0], x[1]];
        let mut theta = x[3];
        let mut t = Trig::new(theta);
        // Tangent rows of the currents and of θ with respect to x_k (the ω row is always e_ω).
        let mut ti =
            [[T::one(), T::zero(), T::zero(), T::zero()], [T::zero(), T::one(), T::zero(), T::zero()]];
        let mut tt = [T::zero(), T::zero(), T::zero(), T::one()];
        let want = jac.is_some();
        match self.discretisation {
            Discretisation::ForwardEuler => {
                let mut d = [[T::zero(); 4]; 2];
                let f = self.current_rate(i, omega, &t, v, want.then_some(&mut d));
                i = [i[0] + dt * f[0], i[1] + dt * f[1]];
                theta = theta + dt * omega;
                for r in 0..2 {
                    for c in 0..4 {
                        ti[r][c] = ti[r][c] + dt * d[r][c];
                    }
                }
                tt[2] = dt;
            }
            Discretisation::Rk4 { substeps } => {
                let n = T::of(f64::from(substeps.max(1)));
                let h = dt / n;
                let half = h * T::of(0.5);
                let d1 = (omega * half).sin_cos();
                let d2 = (d1.0 * d1.1 * T::of(2.0), d1.1 * d1.1 - d1.0 * d1.0);
                let sixth = h / T::of(6.0);
                for _ in 0..substeps.max(1) {
                    let mid = t.rotated(d1, d2);
                    let end = mid.rotated(d1, d2);
                    // Stage k: state i + a_k h K_{k−1} at angle θ + a_k h ω, tangent S_k = T + a_k h dK_{k−1}.
                    let mut ks = [[T::zero(); 2]; 4];
                    let mut dks = [[[T::zero(); 4]; 2]; 4];
                    for stage in 0..4 {
                        let (a, trig) = match stage {
                            0 => (T::zero(), &t),
                            1 | 2 => (half, &mid),
                            _ => (h, &end),
                        };
                        let prev = if stage == 0 { [T::zero(); 2] } else { ks[stage - 1] };
                        let xi = [i[0] + a * prev[0], i[1] + a * prev[1]];
                        let mut d = [[T::zero(); 4]; 2];
                        ks[stage] = self.current_rate(xi, omega, trig, v, want.then_some(&mut d));
                        if want {
                            let dprev = if stage == 0 { [[T::zero(); 4]; 2] } else { dks[stage - 1] };
                            // S rows: currents ti + a dprev, ω row e_ω, θ row tt + a e_ω.
                            let mut s = [[T::zero(); 4]; 4];
                            for c in 0..4 {
                                s[0][c] = ti[0][c] + a * dprev[0][c];
                                s[1][c] = ti[1][c] + a * dprev[1][c];
                                s[3][c] = tt[c];
                            }
                            s[2][2] = T::one();
                            s[3][2] = s[3][2] + a;
                            for r in 0..2 {
                                for c in 0..4 {
                                    dks[stage][r][c] = d[r][0] * s[0][c]
                                        + d[r][1] * s[1][c]
                                        + d[r][2] * s[2][c]
                                        + d[r][3] * s[3][c];
                                }
                            }
                        }
                    }
                    let two = T::of(2.0);
                    for r in 0..2 {
                        i[r] = i[r] + sixth * (ks[0][r] + two * ks[1][r] + two * ks[2][r] + ks[3][r]);
                        if want {
                            for c in 0..4 {
                                ti[r][c] = ti[r][c]
                                    + sixth
                                        * (dks[0][r][c]
                                            + two * dks[1][r][c]
                                            + two * dks[2][r][c]
                                            + dks[3][r][c]);
                            }
                        }
                    }
                    tt[2] = tt[2] + h;
                    theta = theta + h * omega;
                    t = end;
                }
            }
        }
        if let Some(j) = jac {
            *j = [ti[0], ti[1], [T::zero(), T::zero(), T::one(), T::zero()], tt];
        }
        [i[0], i[1], omega, theta]
    }
}

impl<T: Scalar> ProcessModel<T, 4, 2> for PmsmModel<T> {
    #[inline]
    fn predict(&self, x: &SVector<T, 4>, u: &SVector<T, 2>, dt: T) -> SVector<T, 4> {
        let y = self.propagate([x[0], x[1], x[2], x[3]], [u[0], u[1]], dt, None);
        SVector::<T, 4>::new(y[0], y[1], y[2], wrap_2pi(y[3]))
    }

    #[inline]
    fn process_jacobian(&self, x: &SVector<T, 4>, u: &SVector<T, 2>, dt: T) -> SMatrix<T, 4, 4> {
        self.predict_with_jacobian(x, u, dt).1
    }

    /// The prediction and the exact Jacobian of the discrete map from one pass through the RK4 stages.
    #[inline]
    fn predict_with_jacobian(
        &self,
        x: &SVector<T, 4>,
        u: &SVector<T, 2>,
        dt: T,
    ) -> (SVector<T, 4>, SMatrix<T, 4, 4>) {
        let mut j = [[T::zero(); 4]; 4];
        let y = self.propagate([x[0], x[1], x[2], x[3]], [u[0], u[1]], dt, Some(&mut j));
        (SVector::<T, 4>::new(y[0], y[1], y[2], wrap_2pi(y[3])), SMatrix::<T, 4, 4>::from_fn(|r, c| j[r][c]))
    }
}

impl<T: Scalar> MeasurementModel<T, 4, 2> for PmsmModel<T> {
    #[inline]
    fn measure(&self, x: &SVector<T, 4>) -> SVector<T, 2> {
        SVector::<T, 2>::new(x[0], x[1])
    }

    #[inline]
    fn measurement_jacobian(&self, _x: &SVector<T, 4>) -> SMatrix<T, 2, 4> {
        let (o, z) = (T::one(), T::zero());
        SMatrix::<T, 2, 4>::new(o, z, z, z, z, o, z, z)
    }
}

/// A motor model the drive's EKF runs on: `N` states that hold the electrical angle and speed among
/// others, the αβ voltage as input and the αβ currents as measurement.
///
/// The 4-state [`PmsmModel`] is one instance; a model that adds states (load torque, resistance, flux
/// linkage) is another, and runs in the same [`EkfEstimator`](crate::EkfEstimator) through the
/// [`Estimator`](crate::Estimator) seam without any change to the drive.
pub trait MotorModel<T: Scalar, const N: usize>: ProcessModel<T, N, 2> + MeasurementModel<T, N, 2> {
    /// Index of the electrical angle θ (rad) in the state.
    const ANGLE: usize;
    /// Index of the electrical speed ω (rad/s) in the state.
    const SPEED: usize;

    /// The state of a seed: no current, electrical angle `angle` (rad) and speed `omega` (rad/s); any
    /// further state at its nominal value.
    fn seed_state(&self, angle: T, omega: T) -> SVector<T, N>;

    /// The process noise `Q` per sample for `tuning`.
    fn process_noise(&self, tuning: &EkfTuning<T>) -> SMatrix<T, N, N>;

    /// The covariance of a seed whose angle has standard deviation `sigma` (rad) and whose speed has
    /// `speed_sigma` (rad/s; `None`: the tuning's `p0_speed`, a start from standstill).
    fn seed_covariance(&self, tuning: &EkfTuning<T>, sigma: T, speed_sigma: Option<T>) -> SMatrix<T, N, N>;

    /// Replaces the motor the model believes in (a commissioning result); on error nothing changes.
    ///
    /// # Errors
    /// The [`FieldError`] of a parameter the model cannot use.
    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), FieldError>;
}

/// Noise and initial-uncertainty settings of the EKF (per sample; variances).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfTuning<T> {
    /// How the motor model is discretised.
    pub discretisation: Discretisation,
    /// Process noise of each current, A² per sample (covers voltage errors: dead time, PWM, Vdc).
    pub q_current: T,
    /// Process noise of the speed, (rad/s)² per sample: the random walk that stands for the unknown load.
    pub q_speed: T,
    /// Process noise of the angle, rad² per sample.
    pub q_angle: T,
    /// Measurement noise of each of iα, iβ, A².
    pub r_current: T,
    /// Initial variance of the currents, A².
    pub p0_current: T,
    /// Initial variance of the speed, (rad/s)² (the drive starts from standstill).
    pub p0_speed: T,
    /// Smallest standard deviation given to a seeded angle, rad (covers the detector's systematic error).
    pub min_seed_sigma: T,
}

impl<T: Scalar> EkfTuning<T> {
    /// The tuning used throughout the project for the built-in motor, with measurement noise for a sensor
    /// of `noise_rms` amperes rms per phase and ADC step `lsb` amperes. The Clarke transform of three
    /// independent phase errors gives iα and iβ a variance of 2/3 of the phase variance each.
    ///
    /// ```
    /// let t = sensorless_drive::EkfTuning::<f64>::chbeb2009(0.02, 40.0 / 4096.0);
    /// assert!(t.validate().is_ok());
    /// assert!((t.r_current - (0.02f64.powi(2) + (40.0f64 / 4096.0).powi(2) / 12.0) * 2.0 / 3.0).abs() < 1e-15);
    /// ```
    pub fn chbeb2009(noise_rms: T, lsb: T) -> Self {
        let phase_var = noise_rms * noise_rms + lsb * lsb / T::of(12.0);
        Self {
            discretisation: Discretisation::default(),
            q_current: T::of(4e-4),
            q_speed: T::of(4.0),
            q_angle: T::of(1e-6),
            // A floor for a noise-free, unquantised sensor; a NaN input stays NaN for `validate`.
            r_current: {
                let r = phase_var * T::of(2.0 / 3.0);
                if r < T::of(1e-8) { T::of(1e-8) } else { r }
            },
            p0_current: T::of(1e-2),
            p0_speed: T::of(1.0),
            min_seed_sigma: T::of(5f64.to_radians()),
        }
    }

    /// The measurement noise `R = r_current · I` of the two measured currents.
    pub fn measurement_noise(&self) -> SMatrix<T, 2, 2> {
        SMatrix::from_diagonal_element(self.r_current)
    }

    /// Checks every setting; the error names the field.
    ///
    /// # Errors
    /// A [`FieldError`] for a variance that is negative or not finite (`r_current`, `p0_*` and
    /// `min_seed_sigma` must be positive), or for the discretisation.
    pub fn validate(&self) -> Result<(), FieldError> {
        use pmsm_model::error::{non_negative, positive};
        non_negative("q_current", self.q_current)?;
        non_negative("q_speed", self.q_speed)?;
        non_negative("q_angle", self.q_angle)?;
        positive("r_current", self.r_current)?;
        positive("p0_current", self.p0_current)?;
        positive("p0_speed", self.p0_speed)?;
        positive("min_seed_sigma", self.min_seed_sigma)?;
        self.discretisation.validate()
    }
}

impl Discretisation {
    /// Checks the number of sub-steps.
    ///
    /// # Errors
    /// `discretisation.substeps` for RK4 with 0 or more than [`MAX_SUBSTEPS`] sub-steps.
    pub fn validate(&self) -> Result<(), FieldError> {
        match *self {
            Discretisation::Rk4 { substeps } if !(1..=MAX_SUBSTEPS).contains(&substeps) => {
                Err(FieldError::new("discretisation.substeps", f64::from(substeps), SUBSTEPS_RANGE))
            }
            _ => Ok(()),
        }
    }
}

impl<T: Scalar> MotorModel<T, 4> for PmsmModel<T> {
    const ANGLE: usize = 3;
    const SPEED: usize = 2;

    fn seed_state(&self, angle: T, omega: T) -> SVector<T, 4> {
        SVector::<T, 4>::new(T::zero(), T::zero(), omega, wrap_2pi(angle))
    }

    /// `diag(q_current, q_current, q_speed, q_angle)`.
    fn process_noise(&self, t: &EkfTuning<T>) -> SMatrix<T, 4, 4> {
        SMatrix::from_diagonal(&SVector::<T, 4>::new(t.q_current, t.q_current, t.q_speed, t.q_angle))
    }

    /// `diag(p0_current, p0_current, p0_speed or σω², σ²)`.
    fn seed_covariance(&self, t: &EkfTuning<T>, sigma: T, speed_sigma: Option<T>) -> SMatrix<T, 4, 4> {
        let p_speed = speed_sigma.map_or(t.p0_speed, |s| s * s);
        SMatrix::from_diagonal(&SVector::<T, 4>::new(t.p0_current, t.p0_current, p_speed, sigma * sigma))
    }

    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), FieldError> {
        *self = Self::new(motor, self.discretisation)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_model::alpha_beta::current_derivative;
    use pmsm_model::frames::AlphaBeta;

    fn model(d: Discretisation) -> PmsmModel<f64> {
        PmsmModel::new(&MotorParams::chbeb2009(), d).unwrap()
    }

    #[test]
    fn stage_rate_equals_the_plant_crate_formula() {
        let p = MotorParams::<f64>::chbeb2009();
        let m = model(Discretisation::default());
        for k in 0..50 {
            let th = 0.37 * f64::from(k);
            let (i, w, v) = ([3.0 - 0.2 * f64::from(k), 1.5], 100.0 * f64::from(k) - 2000.0, [40.0, -70.0]);
            let ours = m.current_rate(i, w, &Trig::new(th), v, None);
            let theirs =
                current_derivative(&p, AlphaBeta::new(i[0], i[1]), w, th, AlphaBeta::new(v[0], v[1]));
            let scale = theirs.norm().max(1.0);
            assert!(
                (ours[0] - theirs.alpha).abs() < 1e-12 * scale
                    && (ours[1] - theirs.beta).abs() < 1e-12 * scale
            );
        }
    }

    #[test]
    fn substeps_out_of_range_are_rejected() {
        let p = MotorParams::<f64>::chbeb2009();
        for n in [0, MAX_SUBSTEPS + 1] {
            let e = PmsmModel::new(&p, Discretisation::Rk4 { substeps: n }).unwrap_err();
            assert_eq!(e.field, "discretisation.substeps");
            assert_eq!(e.value, f64::from(n));
        }
    }
}
