//! Sensorless speed control of a salient-pole PMSM: the EKF's motor model, the start-up state machine
//! (pulse detection → EKF seeding → closed loop), the control step and the simulated scenarios.
//!
//! - [`model`]: the PMSM process and measurement models on the `ekf` crate's traits.
//! - [`commission`]: the optional standstill measurement of `Rs` between the pulse test and the seed.
//! - [`drive`]: the state machine and the per-sample control step (EKF + FOC + modulation), generic over
//!   `f32`/`f64`, usable on its own with real hardware behind the `pulse_position::Probe` seam.
//! - [`config`], [`scenario`], [`run`](mod@run): the simulated drive, what a run does, and the runner that
//!   returns a [`Trace`] (per-sample [`Record`]s and a [`Summary`]).
//!
//! ```
//! use sensorless_drive::{DriveConfig, Scenario, run};
//! let mut s = Scenario::paper();
//! s.duration = 0.1;
//! let trace = run(&DriveConfig::chbeb2009(), &s)?;
//! let d = &trace.summary.detections[0];
//! assert!(d.error_deg.unwrap().abs() < 10.0); // the pulse test found the rotor
//! assert!(trace.records.last().unwrap().speed_rpm > 500.0); // and the drive started
//! # Ok::<(), sensorless_drive::DriveError>(())
//! ```
pub mod commission;
pub mod config;
pub mod drive;
mod error;
pub mod model;
pub mod run;
pub mod scenario;

pub use commission::{CommissionSettings, ResistanceCommissioning, ResistanceEstimate};
pub use config::{DEAD_TIME_BAND, DriveConfig, Magnetics, PlantOptions};
pub use drive::{ControllerConfig, EkfTuning, FaultReason, MonitorConfig, Phase, PhaseKind, SensorlessDrive};
pub use error::{ConfigError, DriveError};
pub use run::{CommissioningSummary, DetectionSummary, FaultRecord, Record, Summary, Trace, run};
pub use scenario::{Mismatch, Scenario, Start};

// The README's examples run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
