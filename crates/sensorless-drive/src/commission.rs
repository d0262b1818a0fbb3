//! Standstill resistance commissioning: the optional step between the pulse test and the EKF seed that
//! measures the stator resistance `Rs` the filter is then given.
//!
//! Why: at a current-limited start the back-EMF is small and a resistance error of the EKF's model is an
//! input error of the same size, which biases the speed estimate that the speed loop closes through
//! (`docs/results.md`, parameter mismatch). The resistance is the one parameter that is easy to measure
//! at standstill once the d axis is known.
//!
//! How: the FOC current loop, in current mode at the detected angle and zero speed, holds `id = −I`, then
//! `id = +I`, with `iq = 0`, so the torque `1.5 np (ψf iq + (Ld − Lq) id iq)` is zero. After each level has
//! settled, the commanded d voltage and the measured d current are averaged, and
//! `Rs = (v̄d(+I) − v̄d(−I)) / (īd(+I) − īd(−I))`. The difference of two levels cancels a current-sensor
//! offset and any voltage error that does not change with the current; the d-axis inductance (saturated
//! or not) does not enter a DC measurement, and opposite levels make whatever torque the detection's
//! angle error leaves change sign, so the rotor hardly moves. A last stretch at zero current lets the
//! winding discharge, since the EKF is seeded at zero current. The commanded voltage is what the EKF uses
//! as its input too; with dead-time compensation on, it is also the voltage the inverter applies.
//!
//! The full commissioning sequence, which identifies every parameter from the nameplate alone, is in
//! the submodules: [`sequence`] ([`Commissioning`]) runs [`staircase`] (`Rs` and the inverter's voltage
//! error), the pulse test's inductances, [`flux`] (`ψf` from shorts after an I–f start) and
//! [`mechanics`] (`J` and `B`), with the fits of [`lsq`].
//!
//! [`ResistanceMeasurement`] is driven one control period at a time with the drive's own controller, so it
//! runs the same on hardware; the drive runs it as its commission phase when
//! [`DriveSettings::commission`](crate::DriveSettings::commission) is set, and hands the result to its
//! estimator ([`Estimator::set_motor`](crate::Estimator::set_motor)).

use foc_controller::{CurrentControl, FocController, FocOutput, InputError};
use num_traits::Float;
use pmsm_model::FieldError;
use pmsm_model::error::check;
use pmsm_model::frames::{Abc, Dq};

use crate::current_mode;
use crate::fault::FaultReason;
use crate::model::Scalar;

pub mod flux;
pub mod lsq;
pub mod mechanics;
pub mod sequence;
pub mod staircase;

pub use flux::{FluxEstimate, FluxFromShorts, OpenLoopStart, ShortReading};
pub use mechanics::{MechanicsEstimate, MechanicsFit};
pub use sequence::{CommissionFailure, CommissionReport, CommissionStage, Commissioning, Nameplate};
pub use staircase::{Level, StaircaseEstimate, StaircaseMeasurement, StaircaseSettings};

/// How the resistance is measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommissionSettings<T> {
    /// Magnitude `I` of the two d-current levels (A), at most the controller's current limit.
    pub current: T,
    /// Time each level is held before averaging starts, and the discharge time at the end (s).
    pub settle: T,
    /// Averaging time of each level (s).
    pub average: T,
}

impl<T: Scalar> CommissionSettings<T> {
    /// ±2 A, 8 ms to settle, 8 ms averaged per level: 40 ms in all at `Ts` = 500 µs. The current loop
    /// (1000 rad/s) settles to 2 % in 4 ms, but what is left of its transient reads as an inductive
    /// voltage: with 5 ms the estimate is 0.7 % high, with 8 ms the bias is gone. Longer averaging or
    /// more current would lower the noise, but the rotor moves as the square of the time (and in
    /// proportion to the current) under the torque that the detection's angle error leaves. Measured
    /// figures in `docs/results.md`.
    pub fn chbeb2009() -> Self {
        Self { current: T::of(2.0), settle: T::of(8e-3), average: T::of(8e-3) }
    }

    /// Samples of settling and of averaging per level at control period `ts`.
    fn samples(&self, ts: T) -> (usize, usize) {
        let n = |t: T| Float::ceil(t / ts - T::of(1e-9)).to_f64().max(0.0) as usize;
        (n(self.settle), n(self.average).max(1))
    }

    /// The time the measurement takes at control period `ts` (s): two levels and the discharge.
    ///
    /// ```
    /// let s = sensorless_drive::CommissionSettings::<f64>::chbeb2009();
    /// assert!((s.duration(500e-6) - 0.040).abs() < 1e-12);
    /// ```
    pub fn duration(&self, ts: T) -> T {
        let (settle, average) = self.samples(ts);
        T::of((3 * settle + 2 * average) as f64) * ts
    }

    /// Checks the settings against the current limit `max_current` (A); the error names the field.
    ///
    /// ```
    /// let mut s = sensorless_drive::CommissionSettings::<f64>::chbeb2009();
    /// s.current = 20.0;
    /// assert_eq!(s.validate(15.0).unwrap_err().field, "current");
    /// ```
    ///
    /// # Errors
    /// `current` outside `(0, max_current]`, `settle` negative or above 1 s, `average` outside
    /// `(0, 1]` s.
    pub fn validate(&self, max_current: T) -> Result<(), FieldError> {
        check("current", self.current, |i| i > T::zero() && i <= max_current, "in (0, max_current] A")?;
        check("settle", self.settle, |s| s >= T::zero() && s <= T::one(), "in [0, 1] s")?;
        check("average", self.average, |a| a > T::zero() && a <= T::one(), "in (0, 1] s")?;
        Ok(())
    }
}

/// The result of a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResistanceEstimate<T> {
    /// The stator resistance (Ω).
    pub rs: T,
    /// Mean d voltage at `−I` and at `+I` (V).
    pub v_d: [T; 2],
    /// Mean measured d current at `−I` and at `+I` (A).
    pub i_d: [T; 2],
    /// Samples averaged per level.
    pub samples: usize,
}

/// A resistance measurement in progress (see the module documentation): call
/// [`step`](Self::step) once per control period with the drive's controller until it
/// [`is_complete`](Self::is_complete) (after [`CommissionSettings::duration`]), then read the
/// [`estimate`](Self::estimate).
///
/// ```
/// use foc_controller::{FocConfig, FocController};
/// use pmsm_model::inverter::PwmMode;
/// use pmsm_model::magnetics::Linear;
/// use pmsm_model::params::{InverterParams, MotorParams};
/// use pmsm_model::sim::{RotorMode, Simulator};
/// use sensorless_drive::{CommissionSettings, ResistanceMeasurement};
///
/// // Noise-free currents, averaged inverter: the estimate is exact but for the loop's transient.
/// let p = MotorParams::<f64>::chbeb2009();
/// let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Locked);
/// sim.set_angle(1.0);
/// let mut foc = FocController::new(FocConfig::chbeb2009())?;
/// let mut m = ResistanceMeasurement::new(1.0, CommissionSettings::chbeb2009(), 500e-6, 18.0)?;
/// while !m.is_complete() {
///     let out = m.step(&mut foc, sim.currents(), 316.0).expect("no fault");
///     let duties = out.and_then(|o| o.duties()).expect("a duty controller");
///     sim.step_pwm(duties, &InverterParams::chbeb2009(), PwmMode::Averaged, 500e-6);
/// }
/// let rs = m.estimate().unwrap().rs;
/// assert!((rs / p.rs() - 1.0).abs() < 2e-3, "{rs}");
/// # Ok::<(), pmsm_model::FieldError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResistanceMeasurement<T> {
    angle: T,
    current: T,
    overcurrent: T,
    settle: usize,
    average: usize,
    k: usize,
    /// Sums of the d voltage and the measured `id` over the averaging window of each level.
    sums: [(T, T); 2],
    estimate: Option<ResistanceEstimate<T>>,
}

impl<T: Scalar> ResistanceMeasurement<T> {
    /// A measurement along the electrical angle `angle` (rad, the detected d axis) at control period
    /// `sample_time` (s), tripping above `overcurrent` amperes of phase current. The level `I` is checked
    /// against the controller's current limit when the drive is built
    /// ([`CommissionSettings::validate`]).
    ///
    /// # Errors
    /// `settings.*` (against an unlimited current), `angle` not finite, `sample_time` or `overcurrent`
    /// not finite and positive.
    pub fn new(
        angle: T,
        settings: CommissionSettings<T>,
        sample_time: T,
        overcurrent: T,
    ) -> Result<Self, FieldError> {
        settings.validate(T::infinity()).map_err(|e| e.within("settings"))?;
        check("angle", angle, |_| true, "finite (rad)")?;
        check("sample_time", sample_time, |t| t > T::zero(), "finite and > 0 s")?;
        check("overcurrent", overcurrent, |i| i > T::zero(), "finite and > 0 A")?;
        let (settle, average) = settings.samples(sample_time);
        Ok(Self {
            angle,
            current: settings.current,
            overcurrent,
            settle,
            average,
            k: 0,
            sums: [(T::zero(), T::zero()); 2],
            estimate: None,
        })
    }

    /// The d-axis angle the current is held along (rad).
    pub fn angle(&self) -> T {
        self.angle
    }

    /// Whether the measurement is over (both levels and the discharge): the drive may be seeded.
    pub fn is_complete(&self) -> bool {
        self.k >= 2 * (self.settle + self.average) + self.settle
    }

    /// The result, available from the end of the second level on (before the discharge).
    pub fn estimate(&self) -> Option<&ResistanceEstimate<T>> {
        self.estimate.as_ref()
    }

    /// One control period with the measured phase currents `i_abc` (A) and DC-link voltage
    /// `dc_voltage` (V), through the current loop of `foc`: the controller's output for the coming
    /// period, or `None` once the measurement is complete (hold zero voltage).
    ///
    /// The d voltage averaged is the controller's mean voltage for the coming period when it knows it
    /// (duty controllers), otherwise the mean the controller applied over the period that just ended.
    ///
    /// # Errors
    /// [`FaultReason::Overcurrent`] or [`FaultReason::InvalidSample`] for the measured currents,
    /// [`FaultReason::Controller`] for an input the controller refuses, and
    /// [`FaultReason::ResistanceMeasurement`] at the end of the second level when the current did not
    /// follow the command (less than half the commanded span) or the estimate is not a positive number.
    /// After an error the machine should be held at zero voltage.
    pub fn step<C>(
        &mut self,
        foc: &mut FocController<T, C>,
        i_abc: Abc<T>,
        dc_voltage: T,
    ) -> Result<Option<FocOutput<T>>, FaultReason<T>>
    where
        C: CurrentControl<T>,
        C::Error: From<InputError>,
    {
        if self.is_complete() {
            return Ok(None);
        }
        let level_len = self.settle + self.average;
        let level = self.k / level_len;
        let i_d_ref = match level {
            0 => -self.current,
            1 => self.current,
            _ => T::zero(),
        };
        let held = current_mode::step(
            foc,
            i_abc,
            dc_voltage,
            self.overcurrent,
            self.angle,
            Dq::new(i_d_ref, T::zero()),
        )?;
        let out = held.out;
        if level < 2 && self.k % level_len >= self.settle {
            let v_d = held.v_dq.map_or(T::nan(), |v| v.d);
            let s = &mut self.sums[level];
            *s = (s.0 + v_d, s.1 + out.i_dq.d);
        }
        self.k += 1;
        if self.k == 2 * level_len {
            self.estimate = Some(self.finish()?);
        }
        Ok(Some(out))
    }

    fn finish(&self) -> Result<ResistanceEstimate<T>, FaultReason<T>> {
        let n = T::of(self.average as f64);
        let v_d = [self.sums[0].0 / n, self.sums[1].0 / n];
        let i_d = [self.sums[0].1 / n, self.sums[1].1 / n];
        let span = i_d[1] - i_d[0];
        let rs = (v_d[1] - v_d[0]) / span;
        let commanded = T::of(2.0) * self.current;
        if !(span > T::of(0.5) * commanded && Float::is_finite(rs) && rs > T::zero()) {
            return Err(FaultReason::ResistanceMeasurement {
                rs,
                current_span: span,
                commanded_span: commanded,
            });
        }
        Ok(ResistanceEstimate { rs, v_d, i_d, samples: self.average })
    }
}
