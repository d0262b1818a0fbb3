//! The simulation harness of the sensorless drive: the `no_std` drive core (`sensorless-drive`) run
//! against the `pmsm-model` plant, behind the same board seam a real inverter implements.
//!
//! - [`config`]: [`SimConfig`], the plant's truth and the drive settings a user would write for it.
//! - [`scenario`]: what a run does (references, load, start, the estimator's parameter errors) and the
//!   named presets.
//! - [`board`]: [`SimBoard`], the plant, inverter and current sensor as a `PowerStage` and a `Probe`
//!   ([`SinglePrecision`]: the same for an `f32` drive).
//! - [`runner`]: [`Runner`], the co-simulation loop, and [`run()`] for the default drive.
//! - [`trace`]: per-period [`Record`]s, every pulse and short ([`PulseRecord`]), events and the
//!   [`Summary`].
//! - [`commission`]: the drive core's commissioning sequence run on a configured motor, against its
//!   truth.
//! - [`sweep`]: Monte Carlo runs on all cores and their statistics.
//!
//! Every figure that compares against the truth reads it here, from the plant; the core only ever sees
//! the board's measurements.
//!
//! ```
//! use sensorless_sim::{Scenario, SimConfig, run};
//! let mut s = Scenario::paper();
//! s.duration = 0.1;
//! let trace = run(&SimConfig::chbeb2009(), &s)?;
//! let d = &trace.summary.detections[0];
//! assert!(d.error_deg.unwrap().abs() < 10.0); // the pulse test found the rotor
//! assert!(trace.records.last().unwrap().speed_rpm > 500.0); // and the drive started
//! # Ok::<(), sensorless_sim::SimError>(())
//! ```

pub mod board;
pub mod commission;
pub mod config;
mod error;
pub mod runner;
pub mod scenario;
pub mod sweep;
pub mod trace;

pub use board::{SimBoard, SinglePrecision};
pub use config::{CurrentLoop, DEAD_TIME_BAND, Identified, Magnetics, PlantOptions, SimConfig};
pub use error::{ConfigError, SimError};
pub use runner::{Runner, run, run_drive};
pub use scenario::{Injection, Mismatch, PlantFactors, Scenario, Start};
pub use trace::{
    CatchSummary, CommissioningSummary, DetectionMethod, DetectionSummary, FaultRecord, PulseKind,
    PulseRecord, Record, Summary, Trace,
};
