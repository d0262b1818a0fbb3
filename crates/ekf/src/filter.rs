//! The fixed-size extended Kalman filter: state, covariance, noise matrices and the predict/update steps.
//!
//! Every step is computed into temporaries and committed only when all of it succeeded, so an error
//! (a NaN from a sensor, an innovation covariance that is not positive definite) leaves the filter exactly
//! as it was and the caller can skip the sample and carry on.

use nalgebra::{RealField, SMatrix, SVector};

use crate::error::{Error, Quantity};
use crate::linalg::{
    add_abt, add_abt_lower, all_finite, check_covariance, check_finite, check_finite_scalar, is_positive,
    ldl, mirror_lower, mul, negative_zeros, report, symmetrise,
};
use crate::model::{MeasurementModel, ProcessModel};

/// How the covariance is updated after a measurement, chosen at run time.
///
/// Both forms use the same optimal gain `K = P Hᵀ S⁻¹` and give the same result in exact arithmetic; they
/// differ in how round-off propagates. See the crate documentation for measurements in `f32`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum CovarianceForm {
    /// Joseph form `P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ`: a sum of two positive semidefinite terms, so
    /// `P⁺` stays positive semidefinite under round-off and errors in `K` enter only to second order.
    /// About twice the work of the standard form. The default.
    #[default]
    Joseph,
    /// Standard form `P⁺ = P − K (P Hᵀ)ᵀ`, made exactly symmetric like every covariance the filter
    /// computes (one triangle formed, then mirrored). Cheapest; a difference of two terms, so it can lose
    /// positive definiteness when a measurement is much more precise than the prior.
    Symmetrised,
}

/// What an update learnt from its measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation<T: RealField + Copy, const M: usize> {
    /// The innovation `y = z − h(x⁻)`.
    pub residual: SVector<T, M>,
    /// Its covariance `S = H P⁻ Hᵀ + R`.
    pub covariance: SMatrix<T, M, M>,
    /// The normalised innovation squared `yᵀ S⁻¹ y`, chi-square with `M` degrees of freedom when the
    /// filter is consistent.
    pub nis: T,
}

/// An extended Kalman filter with `N` states and a default measurement of dimension `M`.
///
/// The filter owns the estimate, its covariance, the process noise `Q` and the measurement noise `R` of
/// its main measurement; further sensors with other dimensions use [`update_with`](Self::update_with).
/// Everything lives on the stack; nothing is allocated.
///
/// ```
/// use ekf::{Ekf, MeasurementModel, ProcessModel};
/// use nalgebra::{SMatrix, SVector, Vector1, Vector2};
///
/// /// Constant velocity: [position, velocity], no input.
/// struct Cv;
/// impl ProcessModel<f64, 2, 0> for Cv {
///     fn predict(&self, x: &Vector2<f64>, _u: &SVector<f64, 0>, dt: f64) -> Vector2<f64> {
///         Vector2::new(x[0] + dt * x[1], x[1])
///     }
/// }
/// /// Position sensor.
/// struct Pos;
/// impl MeasurementModel<f64, 2, 1> for Pos {
///     fn measure(&self, x: &Vector2<f64>) -> Vector1<f64> { Vector1::new(x[0]) }
/// }
///
/// let q = SMatrix::<f64, 2, 2>::new(1e-4, 0.0, 0.0, 1e-3);
/// let r = SMatrix::<f64, 1, 1>::new(0.01);
/// let mut f = Ekf::new(Vector2::zeros(), SMatrix::identity(), q, r)?;
/// for k in 1..=50 {
///     let z = Vector1::new(0.5 * k as f64 * 0.1); // moving at 0.5 m/s
///     f.step(&Cv, &SVector::zeros(), 0.1, &Pos, &z)?;
/// }
/// assert!((f.state()[1] - 0.5).abs() < 0.05);
/// assert!(f.update(&Pos, &Vector1::new(f64::NAN)).is_err()); // and nothing changed
/// # Ok::<(), ekf::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ekf<T: RealField + Copy, const N: usize, const M: usize> {
    x: SVector<T, N>,
    p: SMatrix<T, N, N>,
    q: SMatrix<T, N, N>,
    r: SMatrix<T, M, M>,
    form: CovarianceForm,
    innovation: Option<Innovation<T, M>>,
}

impl<T: RealField + Copy, const N: usize, const M: usize> Ekf<T, N, M> {
    /// A filter at estimate `x0` with covariance `p0` (finite, symmetric, positive definite), process
    /// noise `q` (finite, symmetric, positive semidefinite) and measurement noise `r` (finite, symmetric,
    /// positive definite). Uses the [`CovarianceForm::Joseph`] update.
    ///
    /// # Errors
    /// [`Error::NonFinite`], [`Error::NotSymmetric`] or [`Error::NotPositiveDefinite`] naming the matrix.
    pub fn new(
        x0: SVector<T, N>,
        p0: SMatrix<T, N, N>,
        q: SMatrix<T, N, N>,
        r: SMatrix<T, M, M>,
    ) -> Result<Self, Error> {
        check_finite(&x0, Quantity::State)?;
        check_covariance(&p0, Quantity::Covariance, false)?;
        check_covariance(&q, Quantity::ProcessNoise, true)?;
        check_covariance(&r, Quantity::MeasurementNoise, false)?;
        let (mut p, mut q, mut r) = (p0, q, r);
        symmetrise(&mut p);
        symmetrise(&mut q);
        symmetrise(&mut r);
        Ok(Self { x: x0, p, q, r, form: CovarianceForm::default(), innovation: None })
    }

    /// The same filter with another covariance update form.
    #[must_use]
    pub fn with_form(mut self, form: CovarianceForm) -> Self {
        self.form = form;
        self
    }

    /// Switches the covariance update form for the following updates.
    pub fn set_form(&mut self, form: CovarianceForm) {
        self.form = form;
    }

    /// The covariance update form in use.
    pub fn form(&self) -> CovarianceForm {
        self.form
    }

    /// The state estimate.
    pub fn state(&self) -> &SVector<T, N> {
        &self.x
    }

    /// The state covariance.
    pub fn covariance(&self) -> &SMatrix<T, N, N> {
        &self.p
    }

    /// The process noise covariance `Q`.
    pub fn process_noise(&self) -> &SMatrix<T, N, N> {
        &self.q
    }

    /// The measurement noise covariance `R` of the main measurement.
    pub fn measurement_noise(&self) -> &SMatrix<T, M, M> {
        &self.r
    }

    /// The innovation of the last successful [`update`](Self::update) or [`step`](Self::step), if any.
    pub fn innovation(&self) -> Option<&Innovation<T, M>> {
        self.innovation.as_ref()
    }

    /// Replaces the estimate and its covariance (e.g. to re-seed the filter), with the checks of
    /// [`new`](Self::new). Clears the stored innovation.
    ///
    /// # Errors
    /// As [`new`](Self::new); on error nothing changes.
    pub fn reset(&mut self, x: SVector<T, N>, p: SMatrix<T, N, N>) -> Result<(), Error> {
        check_finite(&x, Quantity::State)?;
        check_covariance(&p, Quantity::Covariance, false)?;
        let mut p = p;
        symmetrise(&mut p);
        self.x = x;
        self.p = p;
        self.innovation = None;
        Ok(())
    }

    /// Replaces `Q` (finite, symmetric, positive semidefinite).
    ///
    /// # Errors
    /// As [`new`](Self::new); on error nothing changes.
    pub fn set_process_noise(&mut self, q: SMatrix<T, N, N>) -> Result<(), Error> {
        check_covariance(&q, Quantity::ProcessNoise, true)?;
        self.q = q;
        symmetrise(&mut self.q);
        Ok(())
    }

    /// Replaces `R` (finite, symmetric, positive definite).
    ///
    /// # Errors
    /// As [`new`](Self::new); on error nothing changes.
    pub fn set_measurement_noise(&mut self, r: SMatrix<T, M, M>) -> Result<(), Error> {
        check_covariance(&r, Quantity::MeasurementNoise, false)?;
        self.r = r;
        symmetrise(&mut self.r);
        Ok(())
    }

    /// Time update: `x⁻ = f(x, u, dt)`, `P⁻ = F P Fᵀ + Q` with `F = ∂f/∂x` at the old estimate.
    ///
    /// # Errors
    /// [`Error::NonFinite`] for a non-finite input, time step, model output or resulting covariance; on
    /// error nothing changes.
    pub fn predict<P, const U: usize>(&mut self, model: &P, u: &SVector<T, U>, dt: T) -> Result<(), Error>
    where
        P: ProcessModel<T, N, U> + ?Sized,
    {
        let (x, p) = self.predicted(model, u, dt)?;
        self.x = x;
        self.p = p;
        Ok(())
    }

    /// Measurement update with the main measurement model and the filter's `R`. Returns (and stores) the
    /// innovation.
    ///
    /// # Errors
    /// [`Error::NonFinite`] for a non-finite measurement, model output or result;
    /// [`Error::NotPositiveDefinite`] when `S = H P Hᵀ + R` or the updated covariance is not positive
    /// definite. On error nothing changes.
    pub fn update<H>(&mut self, model: &H, z: &SVector<T, M>) -> Result<Innovation<T, M>, Error>
    where
        H: MeasurementModel<T, N, M> + ?Sized,
    {
        let (x, p, innovation) = updated(&self.x, &self.p, self.form, model, z, &self.r)?;
        self.x = x;
        self.p = p;
        self.innovation = Some(innovation);
        Ok(innovation)
    }

    /// Measurement update with another sensor of dimension `K` and its noise `r` (checked on each call
    /// like [`set_measurement_noise`](Self::set_measurement_noise)). The stored
    /// [`innovation`](Self::innovation) of the main measurement is left alone.
    ///
    /// # Errors
    /// As [`update`](Self::update), plus the checks on `r`; on error nothing changes.
    pub fn update_with<H, const K: usize>(
        &mut self,
        model: &H,
        z: &SVector<T, K>,
        r: &SMatrix<T, K, K>,
    ) -> Result<Innovation<T, K>, Error>
    where
        H: MeasurementModel<T, N, K> + ?Sized,
    {
        check_covariance(r, Quantity::MeasurementNoise, false)?;
        let (x, p, innovation) = updated(&self.x, &self.p, self.form, model, z, r)?;
        self.x = x;
        self.p = p;
        Ok(innovation)
    }

    /// [`predict`](Self::predict) then [`update`](Self::update), atomically: if the update fails the
    /// prediction is not committed either.
    ///
    /// # Errors
    /// Those of the two steps; on error nothing changes.
    pub fn step<P, H, const U: usize>(
        &mut self,
        process: &P,
        u: &SVector<T, U>,
        dt: T,
        measurement: &H,
        z: &SVector<T, M>,
    ) -> Result<Innovation<T, M>, Error>
    where
        P: ProcessModel<T, N, U> + ?Sized,
        H: MeasurementModel<T, N, M> + ?Sized,
    {
        let (xp, pp) = self.predicted(process, u, dt)?;
        let (x, p, innovation) = updated(&xp, &pp, self.form, measurement, z, &self.r)?;
        self.x = x;
        self.p = p;
        self.innovation = Some(innovation);
        Ok(innovation)
    }

    #[inline(always)]
    fn predicted<P, const U: usize>(
        &self,
        model: &P,
        u: &SVector<T, U>,
        dt: T,
    ) -> Result<(SVector<T, N>, SMatrix<T, N, N>), Error>
    where
        P: ProcessModel<T, N, U> + ?Sized,
    {
        check_finite(u, Quantity::Input)?;
        check_finite_scalar(dt, Quantity::TimeStep)?;
        let (x, f) = model.predict_with_jacobian(&self.x, u, dt);
        let mut p = self.q;
        add_abt_lower(&mut p, &mul(&f, &self.p), &f);
        mirror_lower(&mut p);
        // A non-finite Jacobian entry always reaches the diagonal of F P Fᵀ (P is positive definite), so
        // checking the results suffices on the fast path; the cause is named on the slow one.
        if !(all_finite(&x) & all_finite(&p)) {
            check_finite(&f, Quantity::ProcessJacobian)?;
            check_finite(&x, Quantity::PredictedState)?;
            check_finite(&p, Quantity::UpdatedCovariance)?;
        }
        Ok((x, p))
    }
}

/// State, covariance and innovation after an update, before they are committed.
type Posterior<T, const N: usize, const K: usize> = (SVector<T, N>, SMatrix<T, N, N>, Innovation<T, K>);

/// The measurement update as a pure function of the prior, so callers commit only on success.
#[inline(always)]
fn updated<T, H, const N: usize, const K: usize>(
    x: &SVector<T, N>,
    p: &SMatrix<T, N, N>,
    form: CovarianceForm,
    model: &H,
    z: &SVector<T, K>,
    r: &SMatrix<T, K, K>,
) -> Result<Posterior<T, N, K>, Error>
where
    T: RealField + Copy,
    H: MeasurementModel<T, N, K> + ?Sized,
{
    check_finite(z, Quantity::Measurement)?;
    let zhat = model.measure(x);
    let h = model.measurement_jacobian(x);
    let y = z - zhat;
    let mut pht = negative_zeros::<T, N, K>();
    add_abt(&mut pht, p, &h);
    let mut s = mul(&h, &pht) + r;
    mirror_lower(&mut s);
    // Non-finite model outputs propagate into y or S; name their source only when that happened.
    if !(all_finite(&y) & all_finite(&s)) {
        check_finite(&zhat, Quantity::PredictedMeasurement)?;
        check_finite(&h, Quantity::MeasurementJacobian)?;
    }
    let l = ldl(&s).map_err(|pivot| Error::NotPositiveDefinite {
        what: Quantity::InnovationCovariance,
        value: report(pivot),
    })?;

    // K = (P Hᵀ) S⁻¹ by triangular solves, never forming S⁻¹.
    let k = l.solve_right(&pht);
    let nis = l.mahalanobis_squared(&y);

    let x_new = x + mul(&k, &y);
    let mut p_new = match form {
        CovarianceForm::Joseph => {
            // (I − K H) P as P − K (H P), with H P = (P Hᵀ)ᵀ exactly because P is exactly symmetric:
            // the same product without forming I − K H for the left factor.
            let mut ap = *p;
            add_abt(&mut ap, &(-k), &pht);
            let a = SMatrix::<T, N, N>::identity() - mul(&k, &h);
            let mut p_new = negative_zeros();
            add_abt_lower(&mut p_new, &ap, &a);
            add_abt_lower(&mut p_new, &mul(&k, r), &k);
            p_new
        }
        CovarianceForm::Symmetrised => {
            let mut p_new = *p;
            add_abt_lower(&mut p_new, &(-k), &pht);
            p_new
        }
    };
    mirror_lower(&mut p_new);
    if !(all_finite(&x_new) & all_finite(&p_new)) {
        check_finite(&x_new, Quantity::State)?;
        check_finite(&p_new, Quantity::UpdatedCovariance)?;
    }
    // A full definiteness test would cost a Cholesky of P; a non-positive diagonal entry is the cheap,
    // certain sign that round-off has destroyed P.
    if let Some(i) = (0..N).find(|&i| !is_positive(p_new[(i, i)])) {
        return Err(Error::NotPositiveDefinite {
            what: Quantity::UpdatedCovariance,
            value: report(p_new[(i, i)]),
        });
    }
    Ok((x_new, p_new, Innovation { residual: y, covariance: s, nis }))
}
