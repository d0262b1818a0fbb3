//! A 5-state motor model for the drive's EKF that also estimates the load torque: the speed follows the
//! rotor's equation of motion instead of a random walk.
//!
//! Why: the 4-state [`PmsmModel`] holds the speed constant over a sample and lets its process noise
//! `q_speed` absorb every acceleration, so the estimate trails a speed ramp or a load step by what the
//! currents' innovations need to pull it along, and the angle trails with it. Here the speed changes by
//! what the electrical torque and the load give it,
//!
//! ```text
//! dω/dt = (np/J)·(Te − TL) − (B/J)·ω,   Te = 1.5·np·(ψf·iq + (Ld − Lq)·id·iq),   dTL/dt = noise
//! ```
//!
//! (`ω` electrical, `J` and `B` on the shaft), so a commanded acceleration is predicted and only the
//! load is left to learn. State `[iα, iβ, ω, θ, TL]`, input and measurement as the 4-state model's.
//!
//! Observability: `TL` is seen through the speed's change against the torque the currents make, so it
//! needs what the speed needs (back-EMF, away from standstill) and nothing more; it needs `J`, and a
//! wrong `J` reads part of an acceleration as load (a steady load is right whatever `J`). Friction and
//! load are told apart only by their dependence on speed; `B` from the motor is kept and `TL` takes the
//! rest.
//!
//! Over a sample the currents and the angle come from the 4-state model's map at the speed at the
//! start ([`PmsmModel::propagate`]); the speed then advances by the acceleration at the start of the
//! sample, and the angle by its half, `½·a·dt²`. The Jacobian is exact for that map.

use ekf::Entry::{Any, One, Zero};
use ekf::{MeasurementModel, Pattern, ProcessModel};
use nalgebra::{SMatrix, SVector};
use pmsm_model::FieldError;
use pmsm_model::error::{non_negative, positive};
use pmsm_model::frames::wrap_2pi;
use pmsm_model::params::MotorParams;
use pmsm_model::series::sin_cos;

use crate::model::{EkfTuning, MotorModel, PmsmModel, Scalar, advanced};

/// Noise settings of the load-torque state and of the speed, per sample (variances).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadSettings<T> {
    /// Process noise of the speed, (rad/s)² per sample: what the equation of motion leaves out.
    pub q_speed: T,
    /// Process noise of the load torque, (N m)² per sample: how fast the load may change.
    pub q_load: T,
    /// Initial variance of the load torque at a seed, (N m)².
    pub p0_load: T,
}

impl<T: Scalar> LoadSettings<T> {
    /// Settings for a motor of rated torque `rated_torque` (N m) at 500 µs: the load may change by 5 %
    /// of it per sample (1σ: a rated step is learnt in a few ms), and starts unknown within the rated
    /// torque; the speed's own noise is a tenth of the built-in 4-state tuning's, since the equation of
    /// motion carries the accelerations. On the built-in motor a smaller load noise (2 %) left a rated
    /// load step 0.9° off instead of 0.55°, and a smaller speed noise (1 %) changed little.
    ///
    /// ```
    /// let s = sensorless_drive::load::LoadSettings::<f64>::for_rated_torque(3.3);
    /// assert!(s.validate().is_ok());
    /// assert!((s.q_load - (0.05f64 * 3.3).powi(2)).abs() < 1e-12);
    /// ```
    pub fn for_rated_torque(rated_torque: T) -> Self {
        let sq = |v: T| v * v;
        Self { q_speed: T::of(0.4), q_load: sq(T::of(0.05) * rated_torque), p0_load: sq(rated_torque) }
    }

    /// These settings, whose random walks are per sample of `from` seconds, for samples of `to`
    /// seconds (as [`EkfTuning::resampled`]).
    #[must_use]
    pub fn resampled(mut self, from: T, to: T) -> Self {
        let r = to / from;
        self.q_speed *= r;
        self.q_load *= r;
        self
    }

    /// Checks every setting; the error names the field.
    ///
    /// # Errors
    /// A [`FieldError`] for a negative or non-finite noise, or a non-positive `p0_load`.
    pub fn validate(&self) -> Result<(), FieldError> {
        non_negative("q_speed", self.q_speed)?;
        non_negative("q_load", self.q_load)?;
        positive("p0_load", self.p0_load)?;
        Ok(())
    }
}

/// The rotor's equation of motion in the models' units (electrical speed, N m): what the 5-state model
/// here and the adaptive estimator's model (`crate::adaptive`) add to the electrical map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Mechanics<T> {
    /// `np / J` (electrical rad/s² per N m).
    torque_gain: T,
    /// `B / J` (1/s).
    damping: T,
    /// `1.5·np`.
    k: T,
    /// `Ld − Lq` (H).
    saliency: T,
}

impl<T: Scalar> Mechanics<T> {
    /// The mechanics of `motor` (its `J`, `B`, pole pairs and inductances).
    pub(crate) fn of(motor: &MotorParams<T>) -> Self {
        let np = motor.np();
        Self {
            torque_gain: np / motor.inertia(),
            damping: motor.friction() / motor.inertia(),
            k: T::of(1.5) * np,
            saliency: motor.ld() - motor.lq(),
        }
    }

    /// The acceleration (electrical rad/s²) at currents, speed and angle `x`, load torque `tl` and
    /// magnet flux `psi_f`, and its derivatives with respect to `iα`, `iβ`, `ω`, `θ`, `TL` and `ψf`.
    #[inline]
    pub(crate) fn acceleration(&self, x: [T; 4], tl: T, psi_f: T) -> (T, [T; 6]) {
        // The series, not the library's call: a third of its cost, within an ulp or two.
        let (s, c) = sin_cos(x[3]);
        let (i_d, i_q) = (c * x[0] + s * x[1], c * x[1] - s * x[0]);
        let (kf, kr) = (self.k * psi_f, self.k * self.saliency);
        let te = kf * i_q + kr * i_d * i_q;
        // ∂Te/∂id and ∂Te/∂iq, then through the rotation: ∂id/∂θ = iq, ∂iq/∂θ = −id.
        let (dte_d, dte_q) = (kr * i_q, kf + kr * i_d);
        let g = self.torque_gain;
        let a = g * (te - tl) - self.damping * x[2];
        let da = [
            g * (dte_d * c - dte_q * s),
            g * (dte_d * s + dte_q * c),
            -self.damping,
            g * (dte_d * i_q - dte_q * i_d),
            -g,
            g * self.k * i_q,
        ];
        (a, da)
    }

    /// The speed and angle at the end of a sample of `dt` that starts at speed `omega` with acceleration
    /// `a`, from the angle `theta` the electrical map reached at constant speed: `ω + a·dt` and
    /// `θ + ½·a·dt²`, the angle wrapped to `[0, 2π)`.
    #[inline]
    pub(crate) fn advance(omega: T, theta: T, a: T, dt: T) -> (T, T) {
        let theta = theta + T::of(0.5) * dt * dt * a;
        (omega + dt * a, if theta >= T::zero() { advanced(theta) } else { wrap_2pi(theta) })
    }
}

/// The 5-state model (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadTorqueModel<T: Copy> {
    electrical: PmsmModel<T>,
    settings: LoadSettings<T>,
    mechanics: Mechanics<T>,
    /// The motor's `ψf` (Wb), which the torque is computed with.
    psi_f: T,
}

impl<T: Scalar> LoadTorqueModel<T> {
    /// The model of `motor` (its `Rs`, `Ld`, `Lq`, `ψf`, `J`, `B` and pole pairs) with the electrical
    /// part as `tuning` sets it (discretisation, d-axis flux curve) and the load noises `settings`.
    ///
    /// ```
    /// use sensorless_drive::load::{LoadSettings, LoadTorqueModel};
    /// use sensorless_drive::{EkfEstimator, EkfTuning};
    /// let motor = pmsm_model::params::MotorParams::<f64>::chbeb2009();
    /// let tuning = EkfTuning::chbeb2009(0.02, 40.0 / 4096.0);
    /// let model = LoadTorqueModel::new(&motor, &tuning, LoadSettings::for_rated_torque(3.3)).unwrap();
    /// let ekf = EkfEstimator::new(model, tuning).unwrap();
    /// assert_eq!(ekf.state().len(), 5);
    /// ```
    ///
    /// # Errors
    /// `settings.*` (within `load`), or the electrical model's refusal of `tuning`'s discretisation.
    pub fn new(
        motor: &MotorParams<T>,
        tuning: &EkfTuning<T>,
        settings: LoadSettings<T>,
    ) -> Result<Self, FieldError> {
        settings.validate().map_err(|e| e.within("load"))?;
        let electrical = PmsmModel::tuned(motor, tuning)?;
        Ok(Self::of(electrical, motor, settings))
    }

    fn of(electrical: PmsmModel<T>, motor: &MotorParams<T>, settings: LoadSettings<T>) -> Self {
        Self { electrical, settings, mechanics: Mechanics::of(motor), psi_f: motor.psi_f() }
    }

    /// The load noises.
    pub fn settings(&self) -> &LoadSettings<T> {
        &self.settings
    }

    fn step(
        &self,
        x: &SVector<T, 5>,
        u: &SVector<T, 2>,
        dt: T,
        jac: Option<&mut SMatrix<T, 5, 5>>,
    ) -> SVector<T, 5> {
        let mut j4 = [[T::zero(); 4]; 4];
        let want = jac.is_some();
        let y =
            self.electrical.propagate([x[0], x[1], x[2], x[3]], [u[0], u[1]], dt, want.then_some(&mut j4));
        let (a, da) = self.mechanics.acceleration([x[0], x[1], x[2], x[3]], x[4], self.psi_f);
        let half = T::of(0.5) * dt * dt;
        if let Some(j) = jac {
            *j = SMatrix::zeros();
            for r in 0..4 {
                for c in 0..4 {
                    j[(r, c)] = j4[r][c];
                }
            }
            for (c, d) in da.iter().take(5).enumerate() {
                j[(2, c)] += dt * *d;
                j[(3, c)] += half * *d;
            }
            j[(4, 4)] = T::one();
        }
        let (omega, theta) = Mechanics::advance(x[2], y[3], a, dt);
        SVector::<T, 5>::new(y[0], y[1], omega, theta, x[4])
    }
}

impl<T: Scalar> ProcessModel<T, 5, 2> for LoadTorqueModel<T> {
    /// The currents do not depend on the load within the sample, and the load is a random walk.
    const PROCESS_PATTERN: Pattern<5, 5> = Pattern::from_rows([
        [Any, Any, Any, Any, Zero],
        [Any, Any, Any, Any, Zero],
        [Any, Any, Any, Any, Any],
        [Any, Any, Any, Any, Any],
        [Zero, Zero, Zero, Zero, One],
    ]);

    #[inline]
    fn predict(&self, x: &SVector<T, 5>, u: &SVector<T, 2>, dt: T) -> SVector<T, 5> {
        self.step(x, u, dt, None)
    }

    #[inline]
    fn process_jacobian(&self, x: &SVector<T, 5>, u: &SVector<T, 2>, dt: T) -> SMatrix<T, 5, 5> {
        self.predict_with_jacobian(x, u, dt).1
    }

    #[inline]
    fn predict_with_jacobian(
        &self,
        x: &SVector<T, 5>,
        u: &SVector<T, 2>,
        dt: T,
    ) -> (SVector<T, 5>, SMatrix<T, 5, 5>) {
        let mut j = SMatrix::zeros();
        let y = self.step(x, u, dt, Some(&mut j));
        (y, j)
    }
}

impl<T: Scalar> MeasurementModel<T, 5, 2> for LoadTorqueModel<T> {
    /// `H = [I 0]`, as the 4-state model's.
    const MEASUREMENT_PATTERN: Pattern<2, 5> = Pattern::selection(0);

    #[inline]
    fn measure(&self, x: &SVector<T, 5>) -> SVector<T, 2> {
        SVector::<T, 2>::new(x[0], x[1])
    }

    #[inline]
    fn measurement_jacobian(&self, _x: &SVector<T, 5>) -> SMatrix<T, 2, 5> {
        SMatrix::<T, 2, 5>::from_fn(|r, c| if r == c { T::one() } else { T::zero() })
    }
}

impl<T: Scalar> MotorModel<T, 5> for LoadTorqueModel<T> {
    const ANGLE: usize = 3;
    const SPEED: usize = 2;

    /// No current, no load.
    fn seed_state(&self, angle: T, omega: T) -> SVector<T, 5> {
        SVector::<T, 5>::new(T::zero(), T::zero(), omega, wrap_2pi(angle), T::zero())
    }

    /// `diag(q_current, q_current, settings.q_speed, q_angle, settings.q_load)`.
    fn process_noise(&self, t: &EkfTuning<T>) -> SMatrix<T, 5, 5> {
        let s = &self.settings;
        SMatrix::from_diagonal(&SVector::<T, 5>::new(
            t.q_current,
            t.q_current,
            s.q_speed,
            t.q_angle,
            s.q_load,
        ))
    }

    /// `diag(p0_current, p0_current, p0_speed or σω², σ², p0_load)`.
    fn seed_covariance(&self, t: &EkfTuning<T>, sigma: T, speed_sigma: Option<T>) -> SMatrix<T, 5, 5> {
        let p_speed = speed_sigma.map_or(t.p0_speed, |s| s * s);
        SMatrix::from_diagonal(&SVector::<T, 5>::new(
            t.p0_current,
            t.p0_current,
            p_speed,
            sigma * sigma,
            self.settings.p0_load,
        ))
    }

    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), FieldError> {
        let mut electrical = self.electrical.clone();
        MotorModel::<T, 4>::set_motor(&mut electrical, motor)?;
        *self = Self::of(electrical, motor, self.settings);
        Ok(())
    }

    #[inline]
    fn schedule(&mut self, x: &SVector<T, 5>) {
        let x4 = SVector::<T, 4>::new(x[0], x[1], x[2], x[3]);
        MotorModel::<T, 4>::schedule(&mut self.electrical, &x4);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> LoadTorqueModel<f64> {
        let tuning = EkfTuning::chbeb2009(0.02, 40.0 / 4096.0);
        LoadTorqueModel::new(&MotorParams::chbeb2009(), &tuning, LoadSettings::for_rated_torque(3.3)).unwrap()
    }

    #[test]
    fn the_jacobian_and_its_pattern_match_central_differences() {
        let m = model();
        for (x, u) in [
            ([1.2, -3.4, 300.0, 0.7, 1.5], [40.0, -25.0]),
            ([-5.0, 2.0, -800.0, 4.0, -2.0], [-100.0, 60.0]),
            ([0.0, 0.0, 0.0, 6.0, 0.0], [0.0, 0.0]),
        ] {
            let x = SVector::<f64, 5>::from(x);
            let u = SVector::<f64, 2>::from(u);
            let check = ekf::check_process_jacobian(&m, &x, &u, 500e-6);
            assert!(check.max_rel_error < 1e-6, "{check:?} at {x:?}");
        }
    }

    #[test]
    fn the_speed_follows_the_equation_of_motion() {
        let m = model();
        let p = MotorParams::<f64>::chbeb2009();
        let (np, j, b) = (p.np(), p.inertia(), p.friction());
        // A q current of 4 A at θ = 0 (iα = id, iβ = iq), 100 rad/s, a load of 1 N m.
        let x = SVector::<f64, 5>::new(0.0, 4.0, 100.0, 0.0, 1.0);
        let te = 1.5 * np * p.psi_f() * 4.0;
        let a = np / j * (te - 1.0) - b / j * 100.0;
        let dt = 500e-6;
        let y = m.predict(&x, &SVector::zeros(), dt);
        assert!((y[2] - (100.0 + a * dt)).abs() < 1e-9 * a.abs(), "{} against {}", y[2], 100.0 + a * dt);
        assert_eq!(y[4], 1.0);
        // Torque balance: with the load equal to the electrical torque less the friction, the speed holds.
        let balanced = SVector::<f64, 5>::new(0.0, 4.0, 100.0, 0.0, te - b * 100.0 / np);
        assert!((m.predict(&balanced, &SVector::zeros(), dt)[2] - 100.0).abs() < 1e-9);
    }

    #[test]
    fn the_currents_and_the_angle_are_the_4_state_models_at_no_acceleration() {
        let m = model();
        let four =
            PmsmModel::tuned(&MotorParams::chbeb2009(), &EkfTuning::chbeb2009(0.02, 40.0 / 4096.0)).unwrap();
        let x4 = SVector::<f64, 4>::new(1.0, -2.0, 500.0, 1.0);
        let u = SVector::<f64, 2>::new(30.0, 10.0);
        let y4 = four.predict(&x4, &u, 500e-6);
        // The load that cancels the acceleration at this state.
        let (a, _) = m.mechanics.acceleration([1.0, -2.0, 500.0, 1.0], 0.0, m.psi_f);
        let tl = a / m.mechanics.torque_gain;
        let y = m.predict(&SVector::<f64, 5>::new(1.0, -2.0, 500.0, 1.0, tl), &u, 500e-6);
        for k in 0..4 {
            assert!((y[k] - y4[k]).abs() < 1e-9, "state {k}: {} against {}", y[k], y4[k]);
        }
    }

    #[test]
    fn settings_are_checked_by_field() {
        let s = LoadSettings::<f64>::for_rated_torque(3.3);
        assert_eq!(LoadSettings { q_load: -1.0, ..s }.validate().unwrap_err().field, "q_load");
        assert_eq!(LoadSettings { p0_load: 0.0, ..s }.validate().unwrap_err().field, "p0_load");
        let tuning = EkfTuning::chbeb2009(0.02, 40.0 / 4096.0);
        let bad = LoadSettings { q_speed: f64::NAN, ..s };
        let e = LoadTorqueModel::new(&MotorParams::chbeb2009(), &tuning, bad).unwrap_err();
        assert_eq!(e.field, "load.q_speed");
    }
}
