//! An EKF that estimates the stator resistance and the magnet flux alongside the currents, the speed
//! and the angle: six states `[iα, iβ, ω, θ, Rs, ψf]`, the two parameters random walks, each let move
//! only where the measurements can tell it from the other.
//!
//! **What is observable where.** In steady state the q-axis voltage is `vq = Rs iq + ω (Ld id + ψf)`:
//! one equation for two unknowns, so `Rs` and `ψf` cannot both be estimated at one operating point. The
//! resistance's share `Rs iq` dominates at low speed and needs current; the flux's `ω ψf` dominates at
//! speed. So `Rs` adapts below [`AdaptiveSettings::split_speed`] when the current exceeds
//! [`AdaptiveSettings::min_current`], and `ψf` above that speed; the other is held (its process noise
//! zero, so it stays where it is, with no transient at the switch). Each absorbs what the other's error
//! does to the q-axis voltage at the operating point: the model's voltages, and with them the angle,
//! are right where the drive runs, even when the two values are not both the motor's.
//!
//! [`AdaptiveEstimator`] implements the drive's [`Estimator`] seam; [`Drive::with_parts`] takes it in
//! place of the 4-state [`EkfEstimator`](crate::EkfEstimator). The parameters it has learned survive
//! a reseed (a restart after a fault keeps them).
//!
//! [`Drive::with_parts`]: crate::Drive::with_parts

use ekf::Entry::{Any, One, Zero};
use ekf::{Ekf, MeasurementModel, Pattern, ProcessModel};
use nalgebra::{SMatrix, SVector};
use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::params::MotorParams;

use crate::DriveError;
use crate::estimator::{self, EkfEstimatorError, Estimate, Estimator, EstimatorInput, Seed};
use crate::model::{EkfTuning, PmsmModel, Scalar, advanced};

/// How the parameters adapt (variances per sample, speeds electrical).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveSettings<T> {
    /// Random walk of `Rs` per sample while it adapts (Ω²).
    pub q_rs: T,
    /// Random walk of `ψf` per sample while it adapts (Wb²).
    pub q_psi_f: T,
    /// Initial variance of `Rs` (Ω²): how far the nameplate may be off.
    pub p0_rs: T,
    /// Initial variance of `ψf` (Wb²).
    pub p0_psi_f: T,
    /// Speed (rad/s) below which `Rs` adapts and above which `ψf` does, with a ±10 % band of hysteresis.
    pub split_speed: T,
    /// Current amplitude (A) below which `Rs` is held (there is no `Rs i` to see).
    pub min_current: T,
    /// The range the estimates are kept in, as factors of the nameplate values: `(low, high)`.
    pub bounds: (T, T),
}

impl<T: Scalar> AdaptiveSettings<T> {
    /// Settings for a motor of nameplate `motor`, maximum speed `max_speed_rpm` and current limit
    /// `max_current` (A), sampled at 500 µs: `Rs` known to ±35 %, `ψf` to ±16 % (one standard
    /// deviation); random walks of 0.36 % of `Rs` and 0.065 % of `ψf` per sample, which let `Rs` settle
    /// in some 0.1 s and `ψf` in about 0.25 s (fast enough for a magnet that loses 10 % in a minute,
    /// `Scenario::thermal` of the harness; with a quarter of that walk `ψf` lags such a drift and the
    /// lag reads as 4.8 % of `Rs` at low speed); the split at 30 % of the maximum speed (628 rad/s, 1200 rpm
    /// on the built-in motor); `Rs` held below a fifteenth of the current limit; the estimates kept
    /// within ×0.5…×2.
    pub fn fitted(motor: &MotorParams<T>, max_speed_rpm: T, max_current: T) -> Self {
        let (rs, psi) = (motor.rs(), motor.psi_f());
        let sq = |v: T| v * v;
        let omega_max = max_speed_rpm * T::of(core::f64::consts::PI / 30.0) * motor.np();
        Self {
            q_rs: sq(T::of(0.005 / 1.4) * rs),
            q_psi_f: sq(T::of(4e-5 / 0.061_466_666_666_666_67) * psi),
            p0_rs: sq(T::of(0.5 / 1.4) * rs),
            p0_psi_f: sq(T::of(0.01 / 0.061_466_666_666_666_67) * psi),
            split_speed: T::of(0.3) * omega_max,
            min_current: max_current / T::of(15.0),
            bounds: (T::of(0.5), T::of(2.0)),
        }
    }

    /// These settings, whose random walks are per sample of `from` seconds ([`AdaptiveSettings::fitted`]:
    /// 500 µs), for samples of `to` seconds, as `EkfTuning::resampled` does the filter's: the same
    /// settling times at another sampling period.
    ///
    /// ```
    /// use sensorless_drive::adaptive::AdaptiveSettings;
    /// let s = AdaptiveSettings::<f64>::chbeb2009();
    /// let fast = s.resampled(500e-6, 100e-6);
    /// assert!((fast.q_rs - s.q_rs / 5.0).abs() < 1e-12 * s.q_rs);
    /// assert_eq!((fast.p0_rs, fast.split_speed), (s.p0_rs, s.split_speed));
    /// ```
    #[must_use]
    pub fn resampled(mut self, from: T, to: T) -> Self {
        let r = to / from;
        self.q_rs *= r;
        self.q_psi_f *= r;
        self
    }

    /// [`AdaptiveSettings::fitted`] to the built-in motor (4000 rpm, 15 A): `Rs` within 0.5 Ω, `ψf`
    /// within 10 mWb, the split at 628 rad/s, `Rs` held below 1 A.
    pub fn chbeb2009() -> Self {
        Self::fitted(&MotorParams::chbeb2009(), T::of(4000.0), T::of(15.0))
    }

    /// Checks every setting; the error names the field.
    ///
    /// # Errors
    /// A [`FieldError`] for a negative or non-finite variance, a non-positive speed or current, or
    /// bounds that do not contain 1.
    pub fn validate(&self) -> Result<(), FieldError> {
        use pmsm_model::error::{non_negative, positive};
        non_negative("q_rs", self.q_rs)?;
        non_negative("q_psi_f", self.q_psi_f)?;
        positive("p0_rs", self.p0_rs)?;
        positive("p0_psi_f", self.p0_psi_f)?;
        positive("split_speed", self.split_speed)?;
        positive("min_current", self.min_current)?;
        let (lo, hi) = self.bounds;
        if !(lo > T::zero() && lo <= T::one()) {
            return Err(FieldError::new("bounds.low", lo.to_f64(), "in (0, 1]"));
        }
        if !(hi >= T::one() && Float::is_finite(hi)) {
            return Err(FieldError::new("bounds.high", hi.to_f64(), "finite and >= 1"));
        }
        Ok(())
    }
}

/// The six-state model: the drive's 4-state model with `Rs` and `ψf` taken from the state.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveModel<T: Copy> {
    nominal: PmsmModel<T>,
}

impl<T: Scalar> AdaptiveModel<T> {
    /// The 4-state model at the state's `Rs` and `ψf`. On the d-axis flux curve
    /// (`EkfTuning::d_axis_flux`) the state's `ψf` is the magnet's, and the curve's tangent adds the
    /// iron's share at the estimated d current: the learned magnet moves the curve, and the curve
    /// gives the incremental `Ld` the field weakening needs.
    #[inline]
    fn at(&self, x: &SVector<T, 6>) -> PmsmModel<T> {
        self.nominal.with_resistance_and_flux(x[4], x[5] + self.nominal.d_axis_offset())
    }

    /// Takes the d-axis curve's tangent at the d current of `x` (nothing without a curve).
    #[inline]
    fn schedule(&mut self, x: &SVector<T, 6>) {
        self.nominal.follow_d_axis(&head(x));
    }
}

fn head<T: Scalar>(x: &SVector<T, 6>) -> SVector<T, 4> {
    SVector::<T, 4>::new(x[0], x[1], x[2], x[3])
}

impl<T: Scalar> ProcessModel<T, 6, 2> for AdaptiveModel<T> {
    /// The 4-state model's structure, with `Rs` and `ψf` random walks (identity rows) that reach only
    /// the currents.
    const PROCESS_PATTERN: Pattern<6, 6> = Pattern::from_rows([
        [Any, Any, Any, Any, Any, Any],
        [Any, Any, Any, Any, Any, Any],
        [Zero, Zero, One, Zero, Zero, Zero],
        [Zero, Zero, Any, One, Zero, Zero],
        [Zero, Zero, Zero, Zero, One, Zero],
        [Zero, Zero, Zero, Zero, Zero, One],
    ]);

    fn predict(&self, x: &SVector<T, 6>, u: &SVector<T, 2>, dt: T) -> SVector<T, 6> {
        let y = self.at(x).predict(&head(x), u, dt);
        SVector::<T, 6>::new(y[0], y[1], y[2], y[3], x[4], x[5])
    }

    fn process_jacobian(&self, x: &SVector<T, 6>, u: &SVector<T, 2>, dt: T) -> SMatrix<T, 6, 6> {
        self.predict_with_jacobian(x, u, dt).1
    }

    /// The 4-state block is the model's exact Jacobian, and so are the columns of `Rs` and `ψf` for
    /// [`Discretisation::Exact`](crate::Discretisation::Exact) (central differences for the others):
    /// see `PmsmModel::propagate_with_parameters`.
    #[inline]
    fn predict_with_jacobian(
        &self,
        x: &SVector<T, 6>,
        u: &SVector<T, 2>,
        dt: T,
    ) -> (SVector<T, 6>, SMatrix<T, 6, 6>) {
        let (y, f, p) = self.at(x).propagate_with_parameters([x[0], x[1], x[2], x[3]], [u[0], u[1]], dt);
        let jac = SMatrix::<T, 6, 6>::from_fn(|r, c| match (r, c) {
            (0..4, 0..4) => f[r][c],
            (0..2, 4..6) => p[r][c - 4],
            _ if r == c => T::one(),
            _ => T::zero(),
        });
        (SVector::<T, 6>::new(y[0], y[1], y[2], advanced(y[3]), x[4], x[5]), jac)
    }
}

impl<T: Scalar> MeasurementModel<T, 6, 2> for AdaptiveModel<T> {
    const MEASUREMENT_PATTERN: Pattern<2, 6> = Pattern::selection(0);

    fn measure(&self, x: &SVector<T, 6>) -> SVector<T, 2> {
        SVector::<T, 2>::new(x[0], x[1])
    }

    fn measurement_jacobian(&self, _x: &SVector<T, 6>) -> SMatrix<T, 2, 6> {
        let mut h = SMatrix::<T, 2, 6>::zeros();
        h[(0, 0)] = T::one();
        h[(1, 1)] = T::one();
        h
    }
}

/// Which parameters adapt now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Gate {
    rs: bool,
    psi_f: bool,
}

/// The sensorless estimator with online `Rs` and `ψf` (see the module documentation).
///
/// ```
/// use sensorless_drive::adaptive::{AdaptiveEstimator, AdaptiveSettings};
/// use sensorless_drive::{DriveSettings, Estimator};
///
/// let s = DriveSettings::<f64>::chbeb2009();
/// let mut e = AdaptiveEstimator::new(&s.motor, s.ekf, AdaptiveSettings::chbeb2009())?;
/// assert_eq!(e.parameters(), (s.motor.rs(), s.motor.psi_f()));
/// # Ok::<(), sensorless_drive::DriveError>(())
/// ```
#[derive(Debug, Clone)]
pub struct AdaptiveEstimator<T: Scalar> {
    model: AdaptiveModel<T>,
    tuning: EkfTuning<T>,
    settings: AdaptiveSettings<T>,
    nominal: (T, T),
    filter: Ekf<T, 6, 2>,
    gate: Gate,
    nis: Option<T>,
    /// Samples rejected by the innovation gate since the last accepted one.
    rejected: u16,
}

impl<T: Scalar> AdaptiveEstimator<T> {
    /// The estimator for `motor` (its nameplate `Rs` and `ψf` are where the estimates start).
    ///
    /// # Errors
    /// `ekf.*` or `adaptive.*` for settings out of range, or a motor the model cannot use.
    pub fn new(
        motor: &MotorParams<T>,
        tuning: EkfTuning<T>,
        settings: AdaptiveSettings<T>,
    ) -> Result<Self, DriveError> {
        tuning.validate().map_err(|e| e.within("ekf"))?;
        settings.validate().map_err(|e| e.within("adaptive"))?;
        let nominal = PmsmModel::tuned(motor, &tuning).map_err(|e| e.within("ekf"))?;
        let model = AdaptiveModel { nominal };
        let gate = Gate { rs: false, psi_f: false };
        let x0 = SVector::<T, 6>::new(T::zero(), T::zero(), T::zero(), T::zero(), motor.rs(), motor.psi_f());
        let nominal = (motor.rs(), motor.psi_f());
        let p0 = Self::covariance(
            &tuning,
            &settings,
            tuning.min_seed_sigma,
            None,
            (settings.p0_rs, settings.p0_psi_f),
        );
        let filter =
            Ekf::new(x0, p0, Self::process_noise(&tuning, &settings, gate), tuning.measurement_noise())?;
        Ok(Self { model, tuning, settings, nominal, filter, gate, nis: None, rejected: 0 })
    }

    /// The estimates `(Rs, ψf)` now.
    pub fn parameters(&self) -> (T, T) {
        let x = self.filter.state();
        (x[4], x[5])
    }

    /// Whether `Rs` and `ψf` adapt at this sample: `(rs, psi_f)`.
    pub fn adapting(&self) -> (bool, bool) {
        (self.gate.rs, self.gate.psi_f)
    }

    /// The filter.
    pub fn filter(&self) -> &Ekf<T, 6, 2> {
        &self.filter
    }

    fn process_noise(t: &EkfTuning<T>, s: &AdaptiveSettings<T>, g: Gate) -> SMatrix<T, 6, 6> {
        let on = |yes: bool, q: T| if yes { q } else { T::zero() };
        SMatrix::from_diagonal(&SVector::<T, 6>::new(
            t.q_current,
            t.q_current,
            t.q_speed,
            t.q_angle,
            on(g.rs, s.q_rs),
            on(g.psi_f, s.q_psi_f),
        ))
    }

    fn covariance(
        t: &EkfTuning<T>,
        _s: &AdaptiveSettings<T>,
        sigma: T,
        speed_sigma: Option<T>,
        parameters: (T, T),
    ) -> SMatrix<T, 6, 6> {
        let p_speed = speed_sigma.map_or(t.p0_speed, |s| s * s);
        SMatrix::from_diagonal(&SVector::<T, 6>::new(
            t.p0_current,
            t.p0_current,
            p_speed,
            sigma * sigma,
            parameters.0,
            parameters.1,
        ))
    }

    /// The gate at state `x`, with ±10 % of hysteresis around the split speed.
    fn gate_at(&self, x: &SVector<T, 6>) -> Gate {
        let s = &self.settings;
        let w = Float::abs(x[2]);
        let band = T::of(0.1) * s.split_speed;
        let low = if self.gate.rs { w < s.split_speed + band } else { w < s.split_speed - band };
        let high = if self.gate.psi_f { w > s.split_speed - band } else { w > s.split_speed + band };
        // Squares rather than `hypot`, a library call: the same decision but for rounding at the limit.
        let current = x[0] * x[0] + x[1] * x[1] > s.min_current * s.min_current;
        Gate { rs: low && current, psi_f: high }
    }

    /// Keeps the parameter estimates within their bounds (a state the filter drove beyond them, far
    /// from any motor, is put back on the bound with its covariance unchanged).
    fn bound(&mut self) -> Result<(), ekf::Error> {
        let (lo, hi) = self.settings.bounds;
        let x = *self.filter.state();
        let clamp = |v: T, n: T| Float::min(Float::max(v, lo * n), hi * n);
        let (rs, psi) = (clamp(x[4], self.nominal.0), clamp(x[5], self.nominal.1));
        if rs != x[4] || psi != x[5] {
            let mut y = x;
            y[4] = rs;
            y[5] = psi;
            let p = *self.filter.covariance();
            self.filter.reset(y, p)?;
        }
        Ok(())
    }
}

impl<T: Scalar> Estimator<T> for AdaptiveEstimator<T> {
    type Error = EkfEstimatorError;

    /// Seeds the currents, speed and angle as [`EkfEstimator`](crate::EkfEstimator) does; the parameter
    /// estimates and their variances are kept.
    fn seed(&mut self, seed: Seed<T>) -> Result<(), Self::Error> {
        let sigma = estimator::seed_sigma(seed.sigma, self.tuning.min_seed_sigma);
        let (rs, psi) = self.parameters();
        let p = self.filter.covariance();
        let kept = (p[(4, 4)], p[(5, 5)]);
        let angle = pmsm_model::frames::wrap_2pi(seed.angle);
        let x0 = SVector::<T, 6>::new(T::zero(), T::zero(), seed.omega, angle, rs, psi);
        let settings = &self.settings;
        let p0 = |t: &EkfTuning<T>| Self::covariance(t, settings, sigma, seed.speed_sigma, kept);
        estimator::reset_to_seed(&mut self.filter, &self.model, x0, &self.tuning, p0, seed.currents)?;
        self.nis = None;
        Ok(())
    }

    fn update(&mut self, input: &EstimatorInput<T>) -> Result<Estimate<T>, Self::Error> {
        let gate = self.gate_at(self.filter.state());
        if gate != self.gate {
            self.filter.set_process_noise(Self::process_noise(&self.tuning, &self.settings, gate))?;
            self.gate = gate;
        }
        if input.v_ab.is_some() {
            self.model.schedule(self.filter.state());
        }
        let innovation =
            estimator::filter_sample(&mut self.filter, &self.model, input, &self.tuning, &mut self.rejected)?;
        self.bound()?;
        self.nis = Some(innovation.nis);
        Ok(self.estimate())
    }

    fn estimate(&self) -> Estimate<T> {
        let x = self.filter.state();
        Estimate { theta: x[3], omega: x[2], nis: self.nis }
    }

    /// A commissioned motor: its `Rs` and `ψf` become the nameplate the estimates start from again.
    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), Self::Error> {
        let nominal =
            PmsmModel::tuned(motor, &self.tuning).map_err(|e| EkfEstimatorError::Motor(e.within("model")))?;
        let mut x = *self.filter.state();
        x[4] = motor.rs();
        x[5] = motor.psi_f();
        let p = *self.filter.covariance();
        self.filter.reset(x, p)?;
        self.model = AdaptiveModel { nominal };
        self.nominal = (motor.rs(), motor.psi_f());
        Ok(())
    }

    /// The estimates `(Rs, ψf)`, as [`AdaptiveEstimator::parameters`].
    fn learned_parameters(&self) -> Option<(T, T)> {
        Some(self.parameters())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(d: crate::Discretisation) -> AdaptiveModel<f64> {
        AdaptiveModel { nominal: PmsmModel::new(&MotorParams::chbeb2009(), d).unwrap() }
    }

    /// The Jacobian as the filter reads it (through the declared structure) against the `ekf` crate's
    /// central differences of the 6-state map, from standstill to 4000 rpm, for every discretisation.
    #[test]
    fn the_jacobian_is_the_derivative_of_the_map() {
        use crate::Discretisation::{Exact, ForwardEuler, Rk4};
        for d in [Exact, Rk4 { substeps: 2 }, ForwardEuler] {
            let m = model(d);
            for (w, theta) in [(0.0, 0.3), (523.6, 2.0), (-1047.0, 6.1), (2094.4, 4.0), (-2094.4, 1.0)] {
                for (rs, psi_f) in [(1.7, 0.058), (0.8, 0.12), (2.8, 0.031)] {
                    let x = SVector::<f64, 6>::new(-1.0, 6.0, w, theta, rs, psi_f);
                    let u = SVector::<f64, 2>::new(40.0, -120.0);
                    let c = ekf::check_process_jacobian(&m, &x, &u, 500e-6);
                    assert!(c.max_rel_error < 1e-7, "{d:?}, {w} rad/s, Rs {rs}, ψf {psi_f}: {c:?}");
                }
            }
        }
    }

    /// The model through the filter against its naive twin: the same map with the `ekf` crate's
    /// central-difference Jacobian and no declared structure (the general path), on measurements of a
    /// motor whose `Rs` and `ψf` are 30 % and 10 % off the nameplate, with both parameters adapting.
    #[test]
    fn the_filter_follows_its_central_difference_twin() {
        struct Twin(AdaptiveModel<f64>);
        impl ProcessModel<f64, 6, 2> for Twin {
            fn predict(&self, x: &SVector<f64, 6>, u: &SVector<f64, 2>, dt: f64) -> SVector<f64, 6> {
                self.0.predict(x, u, dt)
            }
        }
        impl MeasurementModel<f64, 6, 2> for Twin {
            fn measure(&self, x: &SVector<f64, 6>) -> SVector<f64, 2> {
                self.0.measure(x)
            }
        }
        let p = MotorParams::<f64>::chbeb2009();
        let m = model(crate::Discretisation::Exact);
        let twin = Twin(m.clone());
        let q =
            SMatrix::<f64, 6, 6>::from_diagonal(&SVector::<f64, 6>::new(4e-4, 4e-4, 4.0, 1e-6, 1e-5, 1e-8));
        let p0 =
            SMatrix::<f64, 6, 6>::from_diagonal(&SVector::<f64, 6>::new(1e-2, 1e-2, 1.0, 1e-4, 0.25, 1e-4));
        let r = SMatrix::<f64, 2, 2>::from_diagonal_element(2.7e-4);
        let x0 = SVector::<f64, 6>::new(0.0, 0.0, 1000.0, 0.5, p.rs(), p.psi_f());
        let mut fast = Ekf::new(x0, p0, q, r).unwrap().with_pattern_check(false);
        let mut naive = fast;
        let mut truth = SVector::<f64, 6>::new(0.0, 0.0, 1000.0, 0.5, 1.3 * p.rs(), 0.9 * p.psi_f());
        let mut rng = pmsm_model::rng::SplitMix64::new(7);
        for k in 0..400 {
            let phase = 1000.0 * 500e-6 * f64::from(k) + 0.5 + 1.2;
            let u = SVector::<f64, 2>::new(-60.0 * phase.sin(), 60.0 * phase.cos());
            truth = m.predict(&truth, &u, 500e-6);
            let z = SVector::<f64, 2>::new(truth[0], truth[1])
                + SVector::<f64, 2>::new(rng.gaussian::<f64>(), rng.gaussian::<f64>()) * 0.016;
            fast.step(&m, &u, 500e-6, &m, &z).unwrap();
            naive.step(&twin, &u, 500e-6, &twin, &z).unwrap();
        }
        let (x, y) = (fast.state(), naive.state());
        for i in 0..6 {
            assert!(
                (x[i] - y[i]).abs() <= 1e-8 * x[i].abs().max(1.0),
                "state {i}: {} against {}",
                x[i],
                y[i]
            );
        }
        let (pf, pn) = (fast.covariance(), naive.covariance());
        assert!((pf - pn).amax() <= 1e-8 * pn.amax(), "{pf} against {pn}");
        // The resistance was learnt (the motor's is 1.82 Ω): the filters did work.
        assert!(x[4] > 1.05 * p.rs(), "Rs {}", x[4]);
    }

    #[test]
    fn fitted_to_the_built_in_motor_is_the_documented_settings() {
        let s = AdaptiveSettings::<f64>::chbeb2009();
        assert!((s.p0_rs - 0.25).abs() < 1e-12 && (s.p0_psi_f - 1e-4).abs() < 1e-12);
        assert!((s.split_speed - 628.3185307179587).abs() < 1e-9 && (s.min_current - 1.0).abs() < 1e-12);
        assert!(s.validate().is_ok());
        let bad = AdaptiveSettings { bounds: (1.2, 2.0), ..s };
        assert_eq!(bad.validate().unwrap_err().field, "bounds.low");
    }
}
