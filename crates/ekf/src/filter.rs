//! The fixed-size extended Kalman filter: state, covariance, noise matrices and the predict/update steps.
//!
//! Every step is computed into temporaries and committed only when all of it succeeded, so an error
//! (a NaN from a sensor, an innovation covariance that is not positive definite) leaves the filter exactly
//! as it was and the caller can skip the sample and carry on.
//!
//! A step is computed first by a fast pass that tests only what decides whether it is sound (the inputs
//! a model may ignore, the factorisation of `S`, the result), as one block of straight-line code; only
//! when that fails is it computed again by a pass that tests every value in the documented order, whose
//! error names the cause. See [`FAST`].

use nalgebra::{RealField, SMatrix, SVector};

use crate::error::{Error, Quantity};
use crate::linalg::{
    add_ab_rows, add_abt_lower, add_abt_rows, add_abt_structured, all_finite, check_covariance, check_finite,
    check_finite_scalar, factor, finite_lower, finite_lower_diagonal_positive, is_positive, lower_start,
    mirror_lower, mul, mul_covariance, mul_structured, negative_zeros, report, symmetrise,
};
use crate::model::{MeasurementModel, Pattern, ProcessModel};
use crate::uncertainty::{self, check_scaling};

/// How the covariance is updated after a measurement, chosen at run time.
///
/// Both forms use the same optimal gain `K = P Hᵀ S⁻¹` and give the same result in exact arithmetic; they
/// differ in how round-off propagates. See the crate documentation for measurements in `f32`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum CovarianceForm {
    /// Joseph form `P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ`: a sum of two positive semidefinite terms,
    /// valid for any gain, so errors in `K` enter only to second order, and a measurement much more
    /// precise than the prior keeps the accuracy of its posterior variance (≈ `R`) where the standard
    /// form keeps only its leading digits. Computed as `A + (K R − A Hᵀ) Kᵀ` with `A = (I − K H) P`, an
    /// identity for any `K` in which the round-off of `A` cancels as in the congruence; about
    /// `N·M·(M + N/2)` multiply-adds more than the standard form (`N·M·(1 + N/2)` with a diagonal `R`).
    /// The default.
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

/// The outcome of a gated step ([`Ekf::step_gated`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gated<T: RealField + Copy, const M: usize> {
    /// The measurement was within the gate: the update is committed.
    Accepted(Innovation<T, M>),
    /// The measurement's NIS exceeded the gate: only the prediction is committed. The innovation is
    /// the rejected one (the stored [`Ekf::innovation`] stays the last accepted).
    Rejected(Innovation<T, M>),
}

impl<T: RealField + Copy, const M: usize> Gated<T, M> {
    /// The innovation, accepted or not.
    pub fn innovation(&self) -> &Innovation<T, M> {
        match self {
            Gated::Accepted(i) | Gated::Rejected(i) => i,
        }
    }
}

/// An extended Kalman filter with `N` states and a default measurement of dimension `M`.
///
/// The filter owns the estimate, its covariance, the process noise `Q` and the measurement noise `R` of
/// its main measurement; further sensors with other dimensions use [`update_with`](Self::update_with).
/// Everything lives on the stack; nothing is allocated.
///
/// A step that fails is computed a second time, with every check in order, to name the cause: the
/// models are then evaluated twice, so they must give the same outputs for the same inputs (they are
/// `&self`, and nothing is cached between calls). The models' declared structure ([`Pattern`]) is used
/// as declared, or checked on every step first while [`pattern_check`](Self::pattern_check) is on.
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
    check_patterns: bool,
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
        Ok(Self {
            x: x0,
            p,
            q,
            r,
            form: CovarianceForm::default(),
            check_patterns: cfg!(debug_assertions),
            innovation: None,
        })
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

    /// The same filter with the check of the models' declared Jacobian patterns on or off (see
    /// [`set_pattern_check`](Self::set_pattern_check)).
    #[must_use]
    pub fn with_pattern_check(mut self, on: bool) -> Self {
        self.check_patterns = on;
        self
    }

    /// Switches the check of the models' declared [`Pattern`]s: while it is on, every prediction and
    /// update compares the Jacobian the model returns with its declaration and fails with
    /// [`Error::PatternViolation`] (changing nothing) where a declared zero or one is not one (to
    /// `√ε` relative, the accuracy of a central-difference Jacobian), or is not finite; a measurement
    /// with a constant declaration is then asked for its Jacobian only to be compared. On by default in
    /// builds with debug assertions (tests, development), off otherwise: the filter then trusts the
    /// declaration, which [`check_process_jacobian`](crate::check_process_jacobian) and
    /// [`check_measurement_jacobian`](crate::check_measurement_jacobian) verify against finite
    /// differences. A model without declarations is never checked.
    pub fn set_pattern_check(&mut self, on: bool) {
        self.check_patterns = on;
    }

    /// True while the models' declared Jacobian patterns are checked on every step.
    pub fn pattern_check(&self) -> bool {
        self.check_patterns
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

    /// Replaces the estimate and keeps its covariance and the stored innovation: an estimate moved
    /// onto a constraint (a parameter kept within its bounds), which needs no check of `P`, only of
    /// the new state's finiteness.
    ///
    /// ```
    /// use nalgebra::{SMatrix, SVector};
    /// let mut f = ekf::Ekf::<f64, 2, 1>::new(SVector::zeros(), SMatrix::identity(), SMatrix::zeros(), SMatrix::identity())?;
    /// f.set_state(SVector::from([1.0, 2.0]))?;
    /// assert_eq!((f.state()[1], f.covariance()[(1, 1)]), (2.0, 1.0));
    /// assert!(f.set_state(SVector::from([f64::NAN, 0.0])).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::NonFinite`] (`what` [`Quantity::State`]) for a state that is not finite; on error
    /// nothing changes.
    pub fn set_state(&mut self, x: SVector<T, N>) -> Result<(), Error> {
        check_finite(&x, Quantity::State)?;
        self.x = x;
        Ok(())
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

    /// Scales the covariance by a congruence with a positive diagonal, `P ← D P D` with
    /// `D = diag(factors)`: each state's standard deviation by its factor, every correlation coefficient
    /// kept. Such a congruence keeps `P` symmetric and positive definite, so only the factors and the
    /// result's finiteness are checked, not the factorisation [`reset`](Self::reset) does: cheap enough
    /// for a schedule of the uncertainty applied at every sample. The estimate and the stored
    /// innovation stay.
    ///
    /// ```
    /// use nalgebra::{SMatrix, SVector};
    /// let p = SMatrix::<f64, 2, 2>::new(4.0, 1.0, 1.0, 9.0);
    /// let mut f = ekf::Ekf::<f64, 2, 1>::new(SVector::zeros(), p, SMatrix::zeros(), SMatrix::identity())?;
    /// f.scale_covariance(&SVector::from([0.5, 1.0]))?;
    /// assert_eq!(*f.covariance(), SMatrix::<f64, 2, 2>::new(1.0, 0.5, 0.5, 9.0));
    /// assert!(f.scale_covariance(&SVector::from([0.0, 1.0])).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::NotPositiveDefinite`] (`what` [`Quantity::Scaling`], `value` the factor) for a factor
    /// that is not positive, [`Error::NonFinite`] for one that is not finite or for a scaled covariance
    /// that overflows; on error nothing changes.
    pub fn scale_covariance(&mut self, factors: &SVector<T, N>) -> Result<(), Error> {
        check_scaling(factors.iter().copied())?;
        // `dᵢ dⱼ` first: the same product for (i, j) and (j, i), so `P` stays exactly symmetric.
        let p = self.p.component_mul(&(factors * factors.transpose()));
        check_finite(&p, Quantity::UpdatedCovariance)?;
        self.p = p;
        Ok(())
    }

    /// Adds `v` to the variance of state `i`: `P ← P + v eᵢ eᵢᵀ`. A positive semidefinite term added
    /// keeps `P` symmetric and positive definite, so only the arguments and the result's finiteness
    /// are checked (no factorisation): the uncertainty a state gathered while nothing measured it,
    /// given back at once. The estimate and the stored innovation stay.
    ///
    /// ```
    /// use nalgebra::{SMatrix, SVector};
    /// let p = SMatrix::<f64, 2, 2>::new(4.0, 1.0, 1.0, 9.0);
    /// let mut f = ekf::Ekf::<f64, 2, 1>::new(SVector::zeros(), p, SMatrix::zeros(), SMatrix::identity())?;
    /// f.add_variance(1, 0.5)?;
    /// assert_eq!(*f.covariance(), SMatrix::<f64, 2, 2>::new(4.0, 1.0, 1.0, 9.5));
    /// assert!(f.add_variance(1, -0.5).is_err() && f.add_variance(2, 0.5).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::OutOfRange`] (`what` [`Quantity::Scaling`], `value` the index) for `i` not a state;
    /// [`Error::NotPositiveDefinite`] (`value` `v`) for a negative `v`; [`Error::NonFinite`] for `v`
    /// not finite or a variance that overflows; on error nothing changes.
    pub fn add_variance(&mut self, i: usize, v: T) -> Result<(), Error> {
        uncertainty::add_variance(&mut self.p, N, i, v)
    }

    /// Replaces, in the covariance, the deviation of state `i` by `a` times itself plus `b` times that
    /// of state `j`: `P ← E P Eᵀ` with `E` the identity but for `E[i,i] = a` and `E[i,j] = b`. With
    /// `a > 0` that congruence is invertible, so `P` stays symmetric and positive definite and, as in
    /// [`scale_covariance`](Self::scale_covariance), only the arguments and the result's finiteness
    /// are checked: `a = s`, `b = (1 − s)·k` shrinks by `s` the spread of state `i` about the line
    /// `k·xⱼ` and keeps the line (`a = s`, `b = 0` is `scale_covariance` of the one state). The
    /// estimate and the stored innovation stay.
    ///
    /// ```
    /// use nalgebra::{SMatrix, SVector};
    /// let p = SMatrix::<f64, 2, 2>::new(4.0, 1.0, 1.0, 9.0);
    /// let mut f = ekf::Ekf::<f64, 2, 1>::new(SVector::zeros(), p, SMatrix::zeros(), SMatrix::identity())?;
    /// f.shear_covariance(1, 0, 0.5, 0.25)?;
    /// let e = SMatrix::<f64, 2, 2>::new(1.0, 0.0, 0.25, 0.5);
    /// assert_eq!(*f.covariance(), e * p * e.transpose());
    /// assert!(f.shear_covariance(1, 1, 0.5, 0.25).is_err());
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::OutOfRange`] (`what` [`Quantity::Scaling`], `value` the index) for `i` or `j` not a
    /// state, or `j` equal to `i`; [`Error::NotPositiveDefinite`] (`value` `a`) for `a` not positive;
    /// [`Error::NonFinite`] for `a` (index 0) or `b` (index 1) not finite, or for a result that
    /// overflows; on error nothing changes.
    pub fn shear_covariance(&mut self, i: usize, j: usize, a: T, b: T) -> Result<(), Error> {
        uncertainty::shear(&mut self.p, &mut SVector::<T, N>::zeros(), N, i, j, a, b)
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

    /// Time update: `x⁻ = f(x, u, dt)`, `P⁻ = F P Fᵀ + Q` with `F = ∂f/∂x` at the old estimate (read
    /// through the model's [`PROCESS_PATTERN`](ProcessModel::PROCESS_PATTERN)).
    ///
    /// # Errors
    /// [`Error::NonFinite`] for a non-finite input, time step, model output or resulting covariance; on
    /// error nothing changes.
    pub fn predict<P, const U: usize>(&mut self, model: &P, u: &SVector<T, U>, dt: T) -> Result<(), Error>
    where
        P: ProcessModel<T, N, U> + ?Sized,
    {
        self.run(
            self.check_patterns && P::PROCESS_PATTERN != Pattern::DENSE,
            |f| {
                let (x, p) = f.predicted::<P, U, FAST>(model, u, dt)?;
                if finite_lower(&x, &p) { Ok((x, p)) } else { Err(FAILED) }
            },
            |f| f.predicted::<P, U, DIAGNOSE>(model, u, dt),
            |f, (x, p)| (f.x, f.p) = (x, p),
        )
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
        self.run(
            self.check_patterns && H::MEASUREMENT_PATTERN != Pattern::DENSE,
            |f| posterior::<T, H, N, M, FAST>(&f.x, &f.p, f.form, false, model, z, &f.r),
            |f| posterior::<T, H, N, M, DIAGNOSE>(&f.x, &f.p, f.form, f.check_patterns, model, z, &f.r),
            Self::commit,
        )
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
        self.run(
            self.check_patterns && H::MEASUREMENT_PATTERN != Pattern::DENSE,
            |f| posterior::<T, H, N, K, FAST>(&f.x, &f.p, f.form, false, model, z, r),
            |f| posterior::<T, H, N, K, DIAGNOSE>(&f.x, &f.p, f.form, f.check_patterns, model, z, r),
            |f, (x, p, innovation)| {
                (f.x, f.p) = (x, p);
                innovation
            },
        )
    }

    /// [`predict`](Self::predict) then [`update`](Self::update), atomically: if the update fails the
    /// prediction is not committed either.
    ///
    /// # Errors
    /// Those of the two steps, the same values in the same order; on error nothing changes.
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
        let declared = P::PROCESS_PATTERN != Pattern::DENSE || H::MEASUREMENT_PATTERN != Pattern::DENSE;
        self.run(
            self.check_patterns && declared,
            |f| f.stepped::<P, H, U, FAST>(process, u, dt, measurement, z),
            |f| f.stepped::<P, H, U, DIAGNOSE>(process, u, dt, measurement, z),
            Self::commit,
        )
    }

    /// [`step`](Self::step) with an innovation gate: a measurement whose NIS exceeds `max_nis` (a
    /// glitch, a sample from a sensor that is failing, many standard deviations from the prediction) is
    /// not used; the prediction alone is committed and the result says [`Gated::Rejected`]. The gate is
    /// chosen per call, so a caller can open it (`T::max_value()`) or tighten it as it goes.
    ///
    /// ```
    /// use ekf::{Ekf, Gated, MeasurementModel, ProcessModel};
    /// use nalgebra::{SMatrix, SVector};
    /// struct Still;
    /// impl ProcessModel<f64, 1, 0> for Still {
    ///     fn predict(&self, x: &SVector<f64, 1>, _u: &SVector<f64, 0>, _dt: f64) -> SVector<f64, 1> { *x }
    /// }
    /// impl MeasurementModel<f64, 1, 1> for Still {
    ///     fn measure(&self, x: &SVector<f64, 1>) -> SVector<f64, 1> { *x }
    /// }
    /// let one = SMatrix::<f64, 1, 1>::new;
    /// let mut f = Ekf::new(SVector::<f64, 1>::new(0.0), one(1.0), one(0.01), one(0.01))?;
    /// let u = SVector::<f64, 0>::zeros();
    /// // 100 standard deviations away: rejected, the estimate unchanged, its variance grown by Q.
    /// let g = f.step_gated(&Still, &u, 1.0, &Still, &SVector::<f64, 1>::new(101.0), 25.0)?;
    /// assert!(matches!(g, Gated::Rejected(i) if i.nis > 25.0));
    /// assert_eq!((f.state()[0], f.covariance()[(0, 0)]), (0.0, 1.01));
    /// assert!(matches!(f.step_gated(&Still, &u, 1.0, &Still, &SVector::<f64, 1>::new(0.5), 25.0)?, Gated::Accepted(_)));
    /// # Ok::<(), ekf::Error>(())
    /// ```
    ///
    /// # Errors
    /// Those of [`step`](Self::step) (a non-finite measurement is an error, not a rejection); on error
    /// nothing changes.
    pub fn step_gated<P, H, const U: usize>(
        &mut self,
        process: &P,
        u: &SVector<T, U>,
        dt: T,
        measurement: &H,
        z: &SVector<T, M>,
        max_nis: T,
    ) -> Result<Gated<T, M>, Error>
    where
        P: ProcessModel<T, N, U> + ?Sized,
        H: MeasurementModel<T, N, M> + ?Sized,
    {
        // The step is committed only when it passes the gate, so that nothing needs saving to undo it.
        let declared = P::PROCESS_PATTERN != Pattern::DENSE || H::MEASUREMENT_PATTERN != Pattern::DENSE;
        let gated = self.run(
            self.check_patterns && declared,
            |f| f.stepped::<P, H, U, FAST>(process, u, dt, measurement, z),
            |f| f.stepped::<P, H, U, DIAGNOSE>(process, u, dt, measurement, z),
            |f, posterior| {
                if posterior.2.nis <= max_nis {
                    Gated::Accepted(f.commit(posterior))
                } else {
                    Gated::Rejected(posterior.2)
                }
            },
        )?;
        if let Gated::Rejected(_) = gated {
            self.predict(process, u, dt)?;
        }
        Ok(gated)
    }

    /// Commits an update of the main measurement.
    #[inline(always)]
    fn commit(&mut self, (x, p, innovation): Posterior<T, N, M>) -> Innovation<T, M> {
        (self.x, self.p) = (x, p);
        self.innovation = Some(innovation);
        innovation
    }

    /// One operation by its passes (see [`FAST`]): the fast pass, committed by `commit` when it
    /// succeeds; otherwise, or when declared patterns are to be checked (`check`), the diagnosing pass,
    /// out of line, which commits (its tests are the fast pass's, taken one at a time) or names the
    /// cause. Each path commits its own result: were the two results merged first, the compiler would
    /// copy the merged one through memory.
    #[inline(always)]
    fn run<R, O>(
        &mut self,
        check: bool,
        fast: impl FnOnce(&Self) -> Result<R, Error>,
        every: impl FnOnce(&Self) -> Result<R, Error>,
        commit: impl Fn(&mut Self, R) -> O,
    ) -> Result<O, Error> {
        if !check && let Ok(r) = fast(self) {
            return Ok(commit(self, r));
        }
        self.run_diagnosing(every, commit)
    }

    /// The diagnosing path of [`run`](Self::run).
    #[cold]
    #[inline(never)]
    fn run_diagnosing<R, O>(
        &mut self,
        every: impl FnOnce(&Self) -> Result<R, Error>,
        commit: impl Fn(&mut Self, R) -> O,
    ) -> Result<O, Error> {
        let r = every(self)?;
        Ok(commit(self, r))
    }

    /// The prediction and update of [`step`](Self::step) in one pass (see [`FAST`]).
    #[inline(always)]
    fn stepped<P, H, const U: usize, const EVERY: bool>(
        &self,
        process: &P,
        u: &SVector<T, U>,
        dt: T,
        measurement: &H,
        z: &SVector<T, M>,
    ) -> Result<Posterior<T, N, M>, Error>
    where
        P: ProcessModel<T, N, U> + ?Sized,
        H: MeasurementModel<T, N, M> + ?Sized,
    {
        // A non-finite prior always reaches the posterior (every entry of x⁻ and P⁻ is a term of x⁺
        // and P⁺), so the fast pass leaves its test to the update's.
        let (x, p) = self.predicted::<P, U, EVERY>(process, u, dt)?;
        posterior::<T, H, N, M, EVERY>(&x, &p, self.form, self.check_patterns, measurement, z, &self.r)
    }

    /// The prediction in one pass (see [`FAST`]). The fast pass does not test the result: a step leaves
    /// that to its update, [`predict`](Self::predict) tests it itself.
    #[inline(always)]
    fn predicted<P, const U: usize, const EVERY: bool>(
        &self,
        model: &P,
        u: &SVector<T, U>,
        dt: T,
    ) -> Result<(SVector<T, N>, SMatrix<T, N, N>), Error>
    where
        P: ProcessModel<T, N, U> + ?Sized,
    {
        // Tested in every pass: a model may ignore an input, so a non-finite one need not show later.
        check_finite(u, Quantity::Input)?;
        check_finite_scalar(dt, Quantity::TimeStep)?;
        let pattern = &P::PROCESS_PATTERN;
        let (x, f) = model.predict_with_jacobian(&self.x, u, dt);
        if EVERY && self.check_patterns {
            check_pattern(pattern, &f, Quantity::ProcessJacobian)?;
        }
        // F (P Fᵀ): the product read through F's pattern row by row, which vectorises worse than the
        // one read column by column, comes second, where only the lower triangle is needed.
        let mut pft = negative_zeros::<T, N, N>();
        add_abt_structured(&mut pft, &self.p, &f, pattern);
        let mut p = self.q;
        add_ab_rows(&mut p, &f, pattern, &pft, lower_start::<T>);
        mirror_lower(&mut p);
        // A non-finite Jacobian entry always reaches the diagonal of F P Fᵀ (P is positive definite), so
        // the fast pass need not test F; the diagnosing one names it, as the filter used it.
        if EVERY {
            check_finite(&pattern.apply(&f), Quantity::ProcessJacobian)?;
            check_finite(&x, Quantity::PredictedState)?;
            check_finite(&p, Quantity::UpdatedCovariance)?;
        }
        Ok((x, p))
    }
}

/// The fast pass through a step (the `EVERY` parameter of the passes): it tests the inputs a model may
/// ignore, the factorisation of `S` and the final result, all that decides whether a step is sound but
/// not why it is not. Only when it fails is the step computed again, from the same uncommitted values,
/// by the [`DIAGNOSE`] pass, which tests every value in the documented order and fails with the first
/// that is wrong. Each pass is compiled with its own tests only.
const FAST: bool = false;
/// The diagnosing pass through a step; see [`FAST`]. It alone checks declared patterns, so while
/// [`Ekf::set_pattern_check`] is on every step is this pass (the same arithmetic, so the same result).
const DIAGNOSE: bool = true;

/// The fast pass's failure: never returned, the diagnosing pass then runs and names the cause.
const FAILED: Error = Error::NotPositiveDefinite { what: Quantity::UpdatedCovariance, value: f64::NAN };

/// Fails when `jacobian` contradicts `pattern` (see [`Ekf::set_pattern_check`]). Central-difference
/// Jacobians give declared zeros exactly and declared ones to round-off, hence the tolerance.
fn check_pattern<T: RealField + Copy, const R: usize, const C: usize>(
    pattern: &Pattern<R, C>,
    jacobian: &SMatrix<T, R, C>,
    what: Quantity,
) -> Result<(), Error> {
    if *pattern == Pattern::DENSE {
        return Ok(());
    }
    // Relative to the largest finite entry: a non-finite one elsewhere must not hide a violation.
    let scale = jacobian.iter().filter(|v| v.is_finite()).fold(T::one(), |m, &v| m.max(v.abs()));
    let tolerance = T::default_epsilon().sqrt() * scale;
    match pattern.violation(jacobian, tolerance) {
        None => Ok(()),
        Some((row, col)) => {
            Err(Error::PatternViolation { what, row, col, value: report(jacobian[(row, col)]) })
        }
    }
}

/// State, covariance and innovation after an update, before they are committed.
type Posterior<T, const N: usize, const K: usize> = (SVector<T, N>, SMatrix<T, N, N>, Innovation<T, K>);

/// The measurement update as a pure function of the prior, so callers commit only on success, in one
/// pass (see [`FAST`]).
///
/// The fast pass tests only the factorisation of `S` and the result: a non-finite measurement,
/// predicted measurement or Jacobian always reaches `S` (which then fails its factorisation) or `x⁺`.
#[inline(always)]
fn posterior<T, H, const N: usize, const K: usize, const EVERY: bool>(
    x: &SVector<T, N>,
    p: &SMatrix<T, N, N>,
    form: CovarianceForm,
    check_patterns: bool,
    model: &H,
    z: &SVector<T, K>,
    r: &SMatrix<T, K, K>,
) -> Result<Posterior<T, N, K>, Error>
where
    T: RealField + Copy,
    H: MeasurementModel<T, N, K> + ?Sized,
{
    let pattern = &H::MEASUREMENT_PATTERN;
    if EVERY {
        check_finite(z, Quantity::Measurement)?;
    }
    let zhat = model.measure(x);
    // A constant declaration is the whole of H: the model is not asked (unless to be checked), and
    // nothing reads this matrix.
    let check_pattern_now = EVERY && check_patterns;
    let h = if pattern.is_constant() && !check_pattern_now {
        SMatrix::<T, K, N>::zeros()
    } else {
        model.measurement_jacobian(x)
    };
    if check_pattern_now {
        check_pattern(pattern, &h, Quantity::MeasurementJacobian)?;
    }
    let y = z - zhat;
    let mut pht = negative_zeros::<T, N, K>();
    add_abt_structured(&mut pht, p, &h, pattern);
    let mut s = mul_structured(&h, pattern, &pht) + r;
    mirror_lower(&mut s);
    if EVERY && !(all_finite(&y) & all_finite(&s)) {
        check_finite(&zhat, Quantity::PredictedMeasurement)?;
        check_finite(&pattern.apply(&h), Quantity::MeasurementJacobian)?;
    }
    let l = factor(&s);
    if EVERY && let Some(pivot) = l.failed_pivot() {
        return Err(Error::NotPositiveDefinite {
            what: Quantity::InnovationCovariance,
            value: report(pivot),
        });
    }

    // K = (P Hᵀ) S⁻¹ by triangular solves, never forming S⁻¹.
    let k = l.solve_right(&pht);
    let nis = l.mahalanobis_squared(&y);

    let x_new = x + mul(&k, &y);
    // A = (I − K H) P = P − K (P Hᵀ)ᵀ, since H P = (P Hᵀ)ᵀ exactly for an exactly symmetric P. Its
    // lower triangle is the standard form.
    let mut p_new = *p;
    match form {
        CovarianceForm::Symmetrised => add_abt_lower(&mut p_new, &(-k), &pht),
        CovarianceForm::Joseph => {
            // (I − K H) P (I − K H)ᵀ + K R Kᵀ = A + (K R − A Hᵀ) Kᵀ, for any gain K. A Hᵀ is taken from
            // the computed A (the columns H reads are computed whole), so that A's round-off, which
            // for a precise measurement is as large as the result, cancels as in the congruence
            // A (I − K H)ᵀ instead of adding to it; for H = [I 0] it is a copy of those columns.
            let full_column = |j| if pattern.reads_column(j) { 0 } else { lower_start::<T>(j) };
            add_abt_rows(&mut p_new, &(-k), &pht, &Pattern::DENSE, full_column);
            let mut aht = negative_zeros::<T, N, K>();
            add_abt_structured(&mut aht, &p_new, &h, pattern);
            add_abt_lower(&mut p_new, &(mul_covariance(&k, r) - aht), &k);
        }
    }
    mirror_lower(&mut p_new);
    if EVERY {
        check_finite(&x_new, Quantity::State)?;
        check_finite(&p_new, Quantity::UpdatedCovariance)?;
        // A full definiteness test would cost a Cholesky of P; a non-positive diagonal entry is the
        // cheap, certain sign that round-off has destroyed P.
        if let Some(i) = (0..N).find(|&i| !is_positive(p_new[(i, i)])) {
            return Err(Error::NotPositiveDefinite {
                what: Quantity::UpdatedCovariance,
                value: report(p_new[(i, i)]),
            });
        }
    } else if !(l.is_definite() & finite_lower_diagonal_positive(&x_new, &p_new)) {
        // One test at the end, so that the step is one block of straight-line code (see `factor`).
        return Err(FAILED);
    }
    Ok((x_new, p_new, Innovation { residual: y, covariance: s, nis }))
}
