//! Field-oriented control (FOC) for a salient-pole PMSM, usable with any angle source — an encoder
//! or an estimator such as an EKF.
//!
//! One call per sample, [`FocController::step`], runs the whole chain:
//!
//! speed PI ([`SpeedController`]) → current reference, `id = 0` or MTPA ([`CurrentReference`]), and
//! above base speed, if configured, field weakening and MTPV at the voltage limit of the measured DC
//! link ([`field_weakening`]) → a current controller. The default is the dq PI ([`CurrentController`]): decoupled dq current PIs
//! with the voltage limit of the DC link measured at each sample and sample-and-hold compensation →
//! space-vector PWM ([`Svpwm`]) → optional dead-time compensation of the duties
//! ([`DeadTimeCompensator`]). Any [`CurrentControl`] can take its place
//! ([`FocController::with_current_controller`]), such as the hysteresis controller
//! ([`HysteresisController`]), which switches the legs itself at a fast rate between samples.
//!
//! [`FocController::step_current`] bypasses the speed loop (start-up, tests). The seams are three
//! small traits in [`seams`]: [`AngleSource`], [`PwmSink`] and [`CurrentControl`]. The gains follow the
//! rules in [`tuning`]; the preset [`FocConfig::chbeb2009`] is tuned for the built-in motor (Table III
//! of Chbeb et al. 2009).
//!
//! Conventions are those of `pmsm-model`, whose frames this crate reuses: amplitude-invariant
//! Clarke/Park, θ the electrical angle of the d axis (magnet north) from phase a, speeds in electrical
//! rad/s. Generic over `f32`/`f64`, `no_std` without the default `std` feature (enable `libm`), no
//! allocation; configuration is validated at construction and invalid inputs are rejected with
//! typed errors.
#![doc = include_str!("../README.md")]
#![cfg_attr(not(feature = "std"), no_std)]

mod config;
mod controller;
pub mod current;
pub mod deadtime;
mod error;
pub mod field_weakening;
pub mod hysteresis;
mod pi;
mod reference;
pub mod seams;
mod speed;
mod svpwm;
pub mod tuning;

pub use config::{FocConfig, Machine, Tuning};
pub use controller::{CurrentInput, FocController, FocInput, FocOutput};
pub use current::CurrentController;
pub use deadtime::{DeadTimeCompensation, DeadTimeCompensator};
pub use error::InputError;
pub use field_weakening::{
    FieldWeakening, FieldWeakeningReference, FieldWeakeningStatus, OperatingPoint, OperatingRegion,
};
pub use hysteresis::{HysteresisConfig, HysteresisController};
pub use pi::{Pi, PiGains};
pub use pmsm_model::FieldError;
pub use reference::{CurrentReference, CurrentStrategy, LowSpeedCurrent};
pub use seams::{
    Actuation, AngleSource, CurrentCommand, CurrentControl, CurrentControlError, CurrentSample, PwmSink,
    RotorState,
};
pub use speed::{SpeedController, SpeedStep};
pub use svpwm::{Edges, Modulation, Segment, Svpwm};
