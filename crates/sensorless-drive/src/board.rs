//! The board seam: what a user implements for their hardware, and the call that services it.
//!
//! A [`PowerStage`] reads the phase currents, the DC-link voltage and the gate driver's fault input,
//! and drives the inverter: duties, single switch states, gates off, and a restart of the PWM carrier
//! after the pulse test. The pulse test itself goes through the detector's seam,
//! [`pulse_position::Probe`], which the same board implements. Errors follow embedded-hal: each board
//! has its own error type exposing a generic [`PowerStageErrorKind`].
//!
//! [`Drive::service`] is what a PWM interrupt calls: one sample, one step, one command applied. Boards
//! that cannot block for a pulse drive [`Drive::step`] themselves and answer
//! [`Command::Pulse`] on a later call (see `docs/porting.md`).

use foc_controller::{CurrentControl, InputError};
use pmsm_model::frames::Abc;
use pmsm_model::inverter::SwitchState;
use pulse_position::{Probe, ProbeError};

use crate::drive::{Command, Drive, Output, PulseResponse, Sample};
use crate::estimator::Estimator;
use crate::model::Scalar;

/// The generic category of a power-stage failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum PowerStageErrorKind {
    /// The ADC did not deliver a conversion in time.
    Adc,
    /// The PWM timer refused a setting.
    Pwm,
    /// Anything else.
    Other,
}

/// An error of a [`PowerStage`] implementation.
pub trait PowerStageError: core::fmt::Debug {
    /// The generic category of this error.
    fn kind(&self) -> PowerStageErrorKind;
}

impl PowerStageError for core::convert::Infallible {
    fn kind(&self) -> PowerStageErrorKind {
        match *self {}
    }
}

/// What the board measured at a sampling instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement<T> {
    /// Phase currents (A).
    pub currents: Abc<T>,
    /// DC-link voltage (V).
    pub dc_voltage: T,
    /// Whether the gate driver's fault input is active.
    pub fault_input: bool,
}

/// An inverter with its current and DC-link sensing, as the drive sees it.
///
/// ```
/// use pmsm_model::frames::Abc;
/// use sensorless_drive::{Measurement, PowerStage};
///
/// /// A bench supply with the motor disconnected: nothing flows, duties are remembered.
/// #[derive(Default)]
/// struct Bench { duties: Option<Abc<f32>> }
/// impl PowerStage<f32> for Bench {
///     type Error = core::convert::Infallible;
///     fn measure(&mut self) -> Result<Measurement<f32>, Self::Error> {
///         Ok(Measurement { dc_voltage: 48.0, ..Measurement::default() })
///     }
///     fn set_duties(&mut self, d: Abc<f32>) -> Result<(), Self::Error> {
///         self.duties = Some(d);
///         Ok(())
///     }
///     fn disable(&mut self) -> Result<(), Self::Error> {
///         self.duties = None;
///         Ok(())
///     }
/// }
/// let mut b = Bench::default();
/// b.set_switch_state(pmsm_model::inverter::SwitchState::S100).unwrap();
/// assert_eq!(b.duties, Some(Abc::new(1.0, 0.0, 0.0)));
/// ```
pub trait PowerStage<T> {
    /// The board's own error type.
    type Error: PowerStageError;

    /// The measurements of this sampling instant.
    ///
    /// # Errors
    /// The board could not measure.
    fn measure(&mut self) -> Result<Measurement<T>, Self::Error>;

    /// Holds these upper-switch duties (each in `[0, 1]`) from now on.
    ///
    /// # Errors
    /// The PWM refused them.
    fn set_duties(&mut self, duties: Abc<T>) -> Result<(), Self::Error>;

    /// Turns all six gates off.
    ///
    /// # Errors
    /// The board could not.
    fn disable(&mut self) -> Result<(), Self::Error>;

    /// Holds one switch state (a current controller that switches itself). The default holds duties of
    /// exactly 0 or 1, which a PWM with full-period compare values turns into the state.
    ///
    /// # Errors
    /// As [`set_duties`](Self::set_duties).
    fn set_switch_state(&mut self, state: SwitchState) -> Result<(), Self::Error>
    where
        T: Scalar,
    {
        let d = |k: usize| if state.leg(k) { T::one() } else { T::zero() };
        self.set_duties(Abc::new(d(0), d(1), d(2)))
    }

    /// Restarts the PWM carrier after the pulse test and returns at its next sampling instant; the
    /// default does nothing (a carrier that kept running, sampled at its own rate).
    ///
    /// # Errors
    /// The board could not.
    fn resync(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

impl<T, B: PowerStage<T> + ?Sized> PowerStage<T> for &mut B {
    type Error = B::Error;
    fn measure(&mut self) -> Result<Measurement<T>, Self::Error> {
        (**self).measure()
    }
    fn set_duties(&mut self, duties: Abc<T>) -> Result<(), Self::Error> {
        (**self).set_duties(duties)
    }
    fn disable(&mut self) -> Result<(), Self::Error> {
        (**self).disable()
    }
    fn set_switch_state(&mut self, state: SwitchState) -> Result<(), Self::Error>
    where
        T: Scalar,
    {
        (**self).set_switch_state(state)
    }
    fn resync(&mut self) -> Result<(), Self::Error> {
        (**self).resync()
    }
}

/// A board failure while [`Drive::service`] used it; the drive's state is as the last step left it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ServiceError<E> {
    /// The power stage failed.
    PowerStage(E),
}

impl<T: Scalar, E: Estimator<T>, C: CurrentControl<T>> Drive<T, E, C>
where
    C::Error: From<InputError>,
{
    /// Services `board` for one sampling instant: measures, steps with `dt` (s, the time since the
    /// previous call), and applies the command. A [`Command::Pulse`] is applied through the board's
    /// [`Probe`] at once (blocking for the pulse and its decay) and the test goes on until it asks for
    /// something else, so the whole pulse test runs within one call. [`Command::Switching`] is left to
    /// the caller's fast loop ([`Drive::tick`]).
    ///
    /// Returns the output of the last step taken.
    ///
    /// # Errors
    /// [`ServiceError::PowerStage`] when the board fails to measure or to apply a command. A probe
    /// failure during the pulse test is not an error: the drive faults with its kind.
    pub fn service<B>(
        &mut self,
        board: &mut B,
        dt: T,
    ) -> Result<Output<T>, ServiceError<<B as PowerStage<T>>::Error>>
    where
        B: PowerStage<T> + Probe<T>,
    {
        let mut sample = self.sample_of(board.measure().map_err(ServiceError::PowerStage)?, dt, None);
        loop {
            let out = self.step(&sample);
            let applied = match out.command {
                Command::Duties(d) => board.set_duties(d),
                Command::Disable => board.disable(),
                Command::Resync => board.resync(),
                Command::Switching => Ok(()),
                Command::Pulse(request) => {
                    let (duration, timeout) = (request.duration, request.decay_timeout);
                    let response = apply(board, |b| b.pulse(request.vector, duration), timeout);
                    sample = self.answer(board, duration, response)?;
                    continue;
                }
                Command::Short { duration, decay_timeout } => {
                    let response = apply(board, |b| b.short(duration), decay_timeout);
                    sample = self.answer(board, duration, response)?;
                    continue;
                }
            };
            applied.map_err(ServiceError::PowerStage)?;
            return Ok(out);
        }
    }

    fn sample_of(&self, m: Measurement<T>, dt: T, pulse: Option<PulseResponse<T>>) -> Sample<T> {
        Sample { currents: m.currents, dc_voltage: m.dc_voltage, dt, pulse, fault_input: m.fault_input }
    }

    /// The sample that answers a pulse or short of `duration` with `response`, taken at once.
    fn answer<B: PowerStage<T>>(
        &self,
        board: &mut B,
        duration: T,
        response: PulseResponse<T>,
    ) -> Result<Sample<T>, ServiceError<B::Error>> {
        let elapsed = match response {
            PulseResponse::Applied { decay_time, .. } => duration + decay_time,
            PulseResponse::Failed(_) => duration,
        };
        let m = board.measure().map_err(ServiceError::PowerStage)?;
        Ok(self.sample_of(m, elapsed, Some(response)))
    }
}

/// One pulse or short (`apply`) and the decay after it through the board's probe.
fn apply<T: Scalar, P: Probe<T>>(
    probe: &mut P,
    apply: impl FnOnce(&mut P) -> Result<pulse_position::PhaseCurrents<T>, P::Error>,
    timeout: T,
) -> PulseResponse<T> {
    let peak = match apply(probe) {
        Ok(i) => Abc::new(i.a, i.b, i.c),
        Err(e) => return PulseResponse::Failed(e.kind()),
    };
    match probe.decay(timeout) {
        Ok(decay_time) => PulseResponse::Applied { peak, decay_time },
        Err(e) => PulseResponse::Failed(e.kind()),
    }
}
