//! The estimator seam: where the drive gets the rotor angle and speed from, and the EKF behind it.
//!
//! Once per control period the drive hands an [`Estimator`] the measured αβ current and the mean αβ
//! voltage applied since the previous sample, and takes back an [`Estimate`]. The seam is small, in the
//! style of embedded-hal: each implementation has its own error type exposing a generic
//! [`EstimatorErrorKind`]. [`EkfEstimator`] is the sensorless implementation, an extended Kalman filter
//! on any [`MotorModel`] (the 4-state [`PmsmModel`] by default); an encoder, an injection tracker or a
//! fusion of several estimators can stand behind the same trait. What
//! [`Drive::new`](crate::Drive::new) builds is [`DefaultEstimator`](crate::DefaultEstimator): the
//! adaptive EKF, or the 4-state one, as the settings say.

use ekf::{Ekf, Gated, Innovation, MeasurementModel, ProcessModel, Quantity};
use nalgebra::{SMatrix, SVector};
use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::frames::AlphaBeta;
use pmsm_model::params::MotorParams;

use crate::error::DriveError;
use crate::model::{EkfTuning, MotorModel, PmsmModel, Scalar};

/// What an estimator is given at a sampling instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EstimatorInput<T> {
    /// The measured stator current, αβ (A).
    pub i_ab: AlphaBeta<T>,
    /// The mean αβ voltage applied over the interval that ends at this sample (V); `None` for the
    /// first sample after a seed, when no interval has been driven yet.
    pub v_ab: Option<AlphaBeta<T>>,
    /// The length of that interval (s).
    pub dt: T,
}

/// The rotor as an estimator sees it at the sampling instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate<T> {
    /// Electrical angle of the d axis (rad, `[0, 2π)`).
    pub theta: T,
    /// Electrical speed (rad/s).
    pub omega: T,
    /// Normalised innovation squared of this sample's measurement, where the estimator has one (the
    /// drive's divergence monitor watches it); `None` otherwise.
    pub nis: Option<T>,
}

/// Where an estimator starts: a detected (or otherwise known) angle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Seed<T> {
    /// Electrical angle (rad).
    pub angle: T,
    /// Its standard deviation (rad).
    pub sigma: T,
    /// Electrical speed (rad/s); zero from standstill.
    pub omega: T,
    /// Its standard deviation (rad/s); `None` for a start from standstill, where the estimator's own
    /// initial uncertainty applies.
    pub speed_sigma: Option<T>,
    /// The stator current measured at the seed's instant (A, αβ), for a seed while current flows (a
    /// hand-over in the run): the estimator starts from it. `None` for a start from zero current.
    pub currents: Option<AlphaBeta<T>>,
}

/// The generic category of an estimator failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum EstimatorErrorKind {
    /// A measurement or input was not a finite number.
    NonFiniteInput,
    /// The estimator's own numbers broke down (a covariance lost definiteness, a result overflowed).
    Numerical,
    /// A seed or setting the estimator cannot use.
    InvalidSetting,
    /// Measurements far outside the prediction, rejected one after the other beyond the allowed run
    /// (a sensor that is failing, or an estimate that has lost the rotor).
    Rejected,
    /// Anything else.
    Other,
}

/// An error of an [`Estimator`] implementation.
pub trait EstimatorError: core::fmt::Debug {
    /// The generic category of this error.
    fn kind(&self) -> EstimatorErrorKind;
}

impl EstimatorError for core::convert::Infallible {
    fn kind(&self) -> EstimatorErrorKind {
        match *self {}
    }
}

impl EstimatorError for ekf::Error {
    fn kind(&self) -> EstimatorErrorKind {
        match self.quantity() {
            Quantity::Measurement | Quantity::Input | Quantity::TimeStep => {
                EstimatorErrorKind::NonFiniteInput
            }
            Quantity::State | Quantity::Covariance | Quantity::ProcessNoise | Quantity::MeasurementNoise => {
                EstimatorErrorKind::InvalidSetting
            }
            _ => EstimatorErrorKind::Numerical,
        }
    }
}

impl EstimatorError for FieldError {
    fn kind(&self) -> EstimatorErrorKind {
        EstimatorErrorKind::InvalidSetting
    }
}

/// A source of the rotor angle and speed, updated once per control period.
///
/// Implementations must be atomic: an error leaves the estimate exactly as it was.
///
/// ```
/// use pmsm_model::frames::AlphaBeta;
/// use sensorless_drive::{Estimate, Estimator, EstimatorInput, Seed};
///
/// /// A rotor turning at a known constant speed (a test double).
/// struct Constant { theta: f64, omega: f64 }
/// impl Estimator<f64> for Constant {
///     type Error = core::convert::Infallible;
///     fn seed(&mut self, s: Seed<f64>) -> Result<(), Self::Error> {
///         self.theta = s.angle;
///         Ok(())
///     }
///     fn update(&mut self, input: &EstimatorInput<f64>) -> Result<Estimate<f64>, Self::Error> {
///         if input.v_ab.is_some() {
///             self.theta += self.omega * input.dt;
///         }
///         Ok(self.estimate())
///     }
///     fn estimate(&self) -> Estimate<f64> {
///         Estimate { theta: self.theta, omega: self.omega, nis: None }
///     }
/// }
/// let mut e = Constant { theta: 0.0, omega: 100.0 };
/// e.seed(Seed { angle: 1.0, sigma: 0.1, omega: 100.0, ..Seed::default() }).unwrap();
/// let input = EstimatorInput { i_ab: AlphaBeta::default(), v_ab: Some(AlphaBeta::default()), dt: 1e-3 };
/// assert!((e.update(&input).unwrap().theta - 1.1).abs() < 1e-12);
/// ```
pub trait Estimator<T> {
    /// The estimator's own error type.
    type Error: EstimatorError;

    /// Starts (or restarts) the estimate at `seed`.
    ///
    /// # Errors
    /// A seed the estimator cannot use (non-finite); on error nothing changes.
    fn seed(&mut self, seed: Seed<T>) -> Result<(), Self::Error>;

    /// Takes one sample: the interval since the previous one is accounted for with `input.v_ab` over
    /// `input.dt`, then the measured current corrects the estimate.
    ///
    /// # Errors
    /// Bad inputs or a numerical breakdown; on error the estimate is unchanged.
    fn update(&mut self, input: &EstimatorInput<T>) -> Result<Estimate<T>, Self::Error>;

    /// The current estimate (after the last successful update or seed).
    fn estimate(&self) -> Estimate<T>;

    /// Replaces the motor parameters the estimator believes in (e.g. a commissioned resistance).
    /// Estimators that use no motor model keep the default, which ignores them.
    ///
    /// # Errors
    /// Parameters the estimator cannot use; on error nothing changes.
    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), Self::Error> {
        let _ = motor;
        Ok(())
    }

    /// The motor parameters the estimator learns while it runs, `(Rs, ψf)` (Ω, Wb), for telemetry;
    /// `None`, the default, for one whose parameters are fixed.
    fn learned_parameters(&self) -> Option<(T, T)> {
        None
    }

    /// How many samples the estimator has taken again with a jump of the load, for telemetry
    /// ([`AdaptiveEstimator::load_jumps`](crate::adaptive::AdaptiveEstimator::load_jumps)); `None`, the
    /// default, for one that does not test for them.
    fn load_jumps(&self) -> Option<u32> {
        None
    }

    /// The drive has faulted while this estimator ran: what it learned since its last seed may be the
    /// fault's doing (a divergence, a wrong polarity) rather than the motor's. The default does
    /// nothing: an estimator that learns nothing beyond its state has nothing to forget.
    fn faulted(&mut self) {}
}

impl<T, E: Estimator<T> + ?Sized> Estimator<T> for &mut E {
    type Error = E::Error;
    fn seed(&mut self, seed: Seed<T>) -> Result<(), Self::Error> {
        (**self).seed(seed)
    }
    fn update(&mut self, input: &EstimatorInput<T>) -> Result<Estimate<T>, Self::Error> {
        (**self).update(input)
    }
    fn estimate(&self) -> Estimate<T> {
        (**self).estimate()
    }
    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), Self::Error> {
        (**self).set_motor(motor)
    }
    fn learned_parameters(&self) -> Option<(T, T)> {
        (**self).learned_parameters()
    }
    fn load_jumps(&self) -> Option<u32> {
        (**self).load_jumps()
    }
    fn faulted(&mut self) {
        (**self).faulted();
    }
}

/// Why an [`EkfEstimator`] refused a call: the filter's error, or a motor its model cannot use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EkfEstimatorError {
    /// The filter rejected a number (see [`ekf::Error`]).
    Filter(ekf::Error),
    /// The model rejected new motor parameters.
    Motor(FieldError),
    /// More than `EkfTuning::max_rejected` samples in a row were outside the innovation gate; the last
    /// one's NIS.
    Rejected {
        /// Samples rejected in a row.
        count: u16,
        /// The NIS of the last one.
        nis: f64,
    },
}

impl EstimatorError for EkfEstimatorError {
    fn kind(&self) -> EstimatorErrorKind {
        match self {
            EkfEstimatorError::Filter(e) => e.kind(),
            EkfEstimatorError::Motor(e) => e.kind(),
            EkfEstimatorError::Rejected { .. } => EstimatorErrorKind::Rejected,
        }
    }
}

impl core::fmt::Display for EkfEstimatorError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EkfEstimatorError::Filter(e) => e.fmt(f),
            EkfEstimatorError::Motor(e) => e.fmt(f),
            EkfEstimatorError::Rejected { count, nis } => {
                write!(f, "{count} measurements in a row outside the innovation gate (last NIS {nis:.3e})")
            }
        }
    }
}

impl From<ekf::Error> for EkfEstimatorError {
    fn from(e: ekf::Error) -> Self {
        EkfEstimatorError::Filter(e)
    }
}

/// The sensorless estimator: an extended Kalman filter on the motor model `M` with `N` states.
///
/// Each [`update`](Estimator::update) is one atomic [`Ekf::step`] (prediction over the interval with the
/// applied voltage, then the measurement update), or an update alone right after a seed.
///
/// ```
/// use pmsm_model::frames::AlphaBeta;
/// use pmsm_model::params::MotorParams;
/// use sensorless_drive::{EkfEstimator, EkfTuning, Estimator, EstimatorInput, Seed};
///
/// let tuning = EkfTuning::chbeb2009(0.02, 40.0 / 4096.0);
/// let mut ekf = EkfEstimator::pmsm(&MotorParams::<f64>::chbeb2009(), tuning)?;
/// ekf.seed(Seed { angle: 0.5, sigma: 0.1, omega: 0.0, ..Seed::default() }).unwrap();
/// let input = EstimatorInput { i_ab: AlphaBeta::new(0.0, 0.0), v_ab: None, dt: 500e-6 };
/// let e = ekf.update(&input).unwrap();
/// assert!((e.theta - 0.5).abs() < 1e-9 && e.nis.is_some());
/// // A NaN sample is refused and changes nothing.
/// let bad = EstimatorInput { i_ab: AlphaBeta::new(f64::NAN, 0.0), ..input };
/// assert!(ekf.update(&bad).is_err());
/// assert_eq!(ekf.estimate(), e);
/// # Ok::<(), sensorless_drive::DriveError>(())
/// ```
#[derive(Debug, Clone)]
pub struct EkfEstimator<T: Scalar, M, const N: usize> {
    model: M,
    tuning: EkfTuning<T>,
    filter: Ekf<T, N, 2>,
    nis: Option<T>,
    /// Samples rejected by the innovation gate since the last accepted one.
    rejected: u16,
}

/// The run of rejected samples after a gated step: reset by an accepted one, an error past `limit`.
///
/// # Errors
/// [`EkfEstimatorError::Rejected`] when the run exceeds `limit`.
pub(crate) fn gate<T: Scalar>(
    gated: Gated<T, 2>,
    rejected: u16,
    limit: u16,
) -> Result<u16, EkfEstimatorError> {
    match gated {
        Gated::Accepted(_) => Ok(0),
        Gated::Rejected(i) => {
            let count = rejected.saturating_add(1);
            if count > limit {
                return Err(EkfEstimatorError::Rejected { count, nis: i.nis.to_f64() });
            }
            Ok(count)
        }
    }
}

/// The seed's sigma: `max(sigma, floor)`, the floor for a non-finite sigma.
pub(crate) fn seed_sigma<T: Scalar>(sigma: T, floor: T) -> T {
    if Float::is_finite(sigma) { Float::max(sigma, floor) } else { floor }
}

/// Resets `filter` to `x0` with the covariance `p0(tuning)`; for a seed with `currents`, the currents of
/// the state start unknown (`p0_current` of 10⁶ A²) and that measurement sets them: nothing else moves,
/// since the seed's covariance couples nothing. On error the filter is as it was.
pub(crate) fn reset_to_seed<T: Scalar, H: MeasurementModel<T, N, 2>, const N: usize>(
    filter: &mut Ekf<T, N, 2>,
    model: &H,
    x0: SVector<T, N>,
    tuning: &EkfTuning<T>,
    p0: impl Fn(&EkfTuning<T>) -> SMatrix<T, N, N>,
    currents: Option<AlphaBeta<T>>,
) -> Result<(), EkfEstimatorError> {
    let Some(i) = currents else {
        filter.reset(x0, p0(tuning))?;
        return Ok(());
    };
    let before = *filter;
    filter.reset(x0, p0(&EkfTuning { p0_current: T::of(1e6), ..*tuning }))?;
    if let Err(e) = filter.update(model, &SVector::<T, 2>::new(i.alpha, i.beta)) {
        *filter = before;
        return Err(e.into());
    }
    Ok(())
}

/// One sample through `filter`: the gated step over the interval that ends here (counting the run of
/// rejected samples in `rejected`, refused past `tuning.max_rejected`), or the update alone for the first
/// sample after a seed. The innovation, accepted or not.
pub(crate) fn filter_sample<T: Scalar, M, const N: usize>(
    filter: &mut Ekf<T, N, 2>,
    model: &M,
    input: &EstimatorInput<T>,
    tuning: &EkfTuning<T>,
    rejected: &mut u16,
) -> Result<Innovation<T, 2>, EkfEstimatorError>
where
    M: ProcessModel<T, N, 2> + MeasurementModel<T, N, 2>,
{
    let z = SVector::<T, 2>::new(input.i_ab.alpha, input.i_ab.beta);
    match input.v_ab {
        Some(v) => {
            let u = SVector::<T, 2>::new(v.alpha, v.beta);
            let gated = filter.step_gated(model, &u, input.dt, model, &z, tuning.max_nis)?;
            *rejected = gate(gated, *rejected, tuning.max_rejected)?;
            Ok(*gated.innovation())
        }
        None => Ok(filter.update(model, &z)?),
    }
}

impl<T: Scalar> EkfEstimator<T, PmsmModel<T>, 4> {
    /// The 4-state salient-PMSM EKF for `motor` with `tuning`.
    ///
    /// # Errors
    /// [`DriveError::Config`] naming the `ekf.*` setting, or [`DriveError::Filter`] when the noise
    /// matrices are rejected.
    pub fn pmsm(motor: &MotorParams<T>, tuning: EkfTuning<T>) -> Result<Self, DriveError> {
        tuning.validate().map_err(|e| e.within("ekf"))?;
        let model = PmsmModel::tuned(motor, &tuning).map_err(|e| e.within("ekf"))?;
        Self::new(model, tuning)
    }
}

impl<T: Scalar, M: MotorModel<T, N>, const N: usize> EkfEstimator<T, M, N> {
    /// An EKF on `model` with `tuning`, at rest at angle zero until it is seeded.
    ///
    /// # Errors
    /// [`DriveError::Config`] naming the `ekf.*` setting, or [`DriveError::Filter`] when the noise
    /// matrices are rejected.
    pub fn new(model: M, tuning: EkfTuning<T>) -> Result<Self, DriveError> {
        tuning.validate().map_err(|e| e.within("ekf"))?;
        let x0 = model.seed_state(T::zero(), T::zero());
        let p0 = model.seed_covariance(&tuning, tuning.min_seed_sigma, None);
        let filter = Ekf::new(x0, p0, model.process_noise(&tuning), tuning.measurement_noise())?;
        Ok(Self { model, tuning, filter, nis: None, rejected: 0 })
    }

    /// The filter (state, covariance, last innovation).
    pub fn filter(&self) -> &Ekf<T, N, 2> {
        &self.filter
    }

    /// The motor model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The noise settings.
    pub fn tuning(&self) -> &EkfTuning<T> {
        &self.tuning
    }

    /// The full state vector.
    pub fn state(&self) -> &SVector<T, N> {
        self.filter.state()
    }
}

impl<T: Scalar, M: MotorModel<T, N> + Clone, const N: usize> Estimator<T> for EkfEstimator<T, M, N> {
    type Error = EkfEstimatorError;

    /// Seeds at `seed.angle` with `max(seed.sigma, min_seed_sigma)` (a non-finite sigma takes the floor).
    fn seed(&mut self, seed: Seed<T>) -> Result<(), Self::Error> {
        let sigma = seed_sigma(seed.sigma, self.tuning.min_seed_sigma);
        let x0 = self.model.seed_state(seed.angle, seed.omega);
        let model = &self.model;
        let p0 = |t: &EkfTuning<T>| model.seed_covariance(t, sigma, seed.speed_sigma);
        reset_to_seed(&mut self.filter, model, x0, &self.tuning, p0, seed.currents)?;
        self.nis = None;
        Ok(())
    }

    #[inline]
    fn update(&mut self, input: &EstimatorInput<T>) -> Result<Estimate<T>, Self::Error> {
        if input.v_ab.is_some() {
            self.model.schedule(self.filter.state());
        }
        let innovation =
            filter_sample(&mut self.filter, &self.model, input, &self.tuning, &mut self.rejected)?;
        self.nis = Some(innovation.nis);
        Ok(self.estimate())
    }

    #[inline]
    fn estimate(&self) -> Estimate<T> {
        let x = self.filter.state();
        Estimate { theta: x[M::ANGLE], omega: x[M::SPEED], nis: self.nis }
    }

    fn set_motor(&mut self, motor: &MotorParams<T>) -> Result<(), Self::Error> {
        let mut model = self.model.clone();
        model.set_motor(motor).map_err(|e| EkfEstimatorError::Motor(e.within("model")))?;
        self.model = model;
        Ok(())
    }
}
