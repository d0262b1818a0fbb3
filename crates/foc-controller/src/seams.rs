//! The two seams of the controller: where the rotor angle comes from and where the duties go.
//!
//! Both are deliberately tiny so that an encoder, an observer (the drive puts its EKF here), a
//! simulator or a timer peripheral can stand behind them without adapters inside this crate.

use pmsm_model::frames::Abc;

/// Rotor angle and speed at the sampling instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RotorState<T> {
    /// Electrical angle of the d axis from phase a (rad).
    pub theta: T,
    /// Electrical speed `dθ/dt` (rad/s).
    pub omega: T,
}

/// A source of the rotor angle and speed for the current sample: an encoder, an estimator, ...
pub trait AngleSource<T> {
    /// The rotor state at the current sampling instant.
    fn rotor(&mut self) -> RotorState<T>;
}

/// A known rotor state is its own source (a sensor reading taken elsewhere, or a test).
impl<T: Copy> AngleSource<T> for RotorState<T> {
    fn rotor(&mut self) -> RotorState<T> {
        *self
    }
}

/// Where the duties go: PWM compare registers, a simulator, a log.
pub trait PwmSink<T> {
    /// Applies the upper-switch duties (each in `[0, 1]`) from now until the next sample.
    fn set_duties(&mut self, duties: Abc<T>);
}

/// Storing into an [`Abc`] keeps the last duties (handy in tests).
impl<T> PwmSink<T> for Abc<T> {
    fn set_duties(&mut self, duties: Abc<T>) {
        *self = duties;
    }
}
