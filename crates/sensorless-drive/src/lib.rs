//! The core of a sensorless salient-PMSM drive: what runs on the board, every control period.
//!
//! One call per sampling instant, [`Drive::step`], takes what a board measures — phase currents, the
//! DC-link voltage, the time since the previous call, the answer to the last test pulse — and returns
//! what the power stage must do until the next call ([`Command`]: duties, switch states from a fast
//! current loop, a test pulse, a carrier restart, gates off) with the phase, an event and telemetry.
//! The start-up sequence is a state machine: a short-circuit check of whether the rotor turns (and, if
//! it does, its catch), the pulse test at standstill, an optional resistance measurement, the seed, the
//! sensorless closed loop, and the fault phase with its restart policy.
//!
//! - [`drive`]: the state machine and the step (`Drive`, `Sample`, `Command`, `Output`).
//! - [`estimator`]: the estimator seam (`Estimator`) and the EKF behind it (`EkfEstimator`).
//! - [`injection`]: saliency tracking by high-frequency injection at zero and low speed
//!   (`SaliencyTracker`), handing over to the estimator with speed.
//! - [`model`]: the EKF's motor models, generic over the state dimension (`MotorModel`; the 4-state
//!   `PmsmModel`), and the filter's noise settings.
//! - [`board`]: the board seam (`PowerStage`) and [`Drive::service`], what a PWM interrupt calls.
//! - [`commission`]: the standstill resistance measurement.
//! - [`inductance`]: the inductances each pulse test measures, handed to the estimator.
//! - [`protection`] and [`fault`]: the checks that stop the drive, the restart policy, and the reasons
//!   as plain data.
//! - [`settings`]: everything the drive is told, validated once at construction.
//!
//! The current controller is a seam of `foc-controller` (`CurrentControl`: the dq PI by default, or the
//! abc hysteresis controller). `no_std` without the default `std` feature (enable `libm`), generic over
//! `f32`/`f64`, no allocation. The simulation harness that runs this core against the plant model is the
//! separate `sensorless-sim` crate.
//!
//! ```
//! use pmsm_model::frames::Abc;
//! use sensorless_drive::{Command, Drive, DriveSettings, PhaseKind, PulseResponse, Sample};
//!
//! let mut drive = Drive::new(DriveSettings::<f32>::chbeb2009())?;
//! let idle = Sample { dc_voltage: 316.0, dt: 500e-6, ..Sample::default() };
//! // Every start begins by checking whether the rotor turns: the first command shorts the winding.
//! let out = drive.step(&idle);
//! let Command::Short { duration, .. } = out.command else { panic!("{:?}", out.command) };
//! assert_eq!(out.phase, PhaseKind::Catch);
//! assert_eq!(duration, 25e-6);
//! // A board that cannot apply it says so, and the drive stops with the reason.
//! let failed = Sample { pulse: Some(PulseResponse::Failed(pulse_position::ProbeErrorKind::Hardware)), ..idle };
//! assert_eq!(drive.step(&failed).phase, PhaseKind::Fault);
//! # Ok::<(), sensorless_drive::DriveError>(())
//! ```
#![cfg_attr(not(feature = "std"), no_std)]

pub mod adaptive;
pub mod align;
pub mod board;
pub mod commission;
mod current_mode;
pub mod drive;
mod error;
pub mod estimator;
pub mod fault;
pub mod inductance;
pub mod injection;
pub mod load;
pub mod model;
pub mod protection;
pub mod settings;

pub use align::{Alignment, AlignmentReport, AlignmentSettings};
pub use board::{Measurement, PowerStage, PowerStageError, PowerStageErrorKind, ServiceError};
pub use commission::{CommissionSettings, ResistanceEstimate, ResistanceMeasurement};
pub use drive::{
    Command, DefaultEstimator, Drive, Event, Output, PulseRequest, PulseResponse, Sample, Telemetry,
};
pub use error::DriveError;
pub use estimator::{
    EkfEstimator, EkfEstimatorError, Estimate, Estimator, EstimatorError, EstimatorErrorKind, EstimatorInput,
    Seed,
};
pub use fault::{DetectionFailure, FaultReason, PhaseKind, SensorCheck};
pub use inductance::InductanceUpdate;
pub use injection::{InjectionSettings, SaliencyTracker};
pub use model::{Discretisation, EkfTuning, MotorModel, PmsmModel, Scalar};
pub use protection::{MonitorConfig, NIS_WINDOW, RestartPolicy, SensorSettings};
pub use settings::{CatchSettings, DriveSettings, MotionCheck};

// The README's examples run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
