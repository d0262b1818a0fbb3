//! Umbrella crate of the sensorless salient-PMSM workspace: sensorless speed control of a salient-pole
//! PMSM with an extended Kalman filter, started by a pulse-test initial rotor position detector.
//!
//! It re-exports the workspace's libraries under one name; each is also usable alone:
//!
//! - [`pmsm_model`]: motor, inverter and sensor models and the plant simulator;
//! - [`ekf`]: the extended Kalman filter;
//! - [`pulse_position`]: initial rotor position and magnet polarity from voltage pulses;
//! - [`foc_controller`]: field-oriented control;
//! - [`sensorless_drive`]: the `no_std` drive core that assembles them: state machine, estimator and
//!   board seams, the control step;
//! - [`sensorless_sim`]: the simulation harness that runs the core against the plant, with scenarios.
//!
//! ```
//! use sensorless_pmsm::sensorless_sim::{Scenario, SimConfig, run};
//! let mut scenario = Scenario::paper();
//! scenario.duration = 0.05;
//! let trace = run(&SimConfig::chbeb2009(), &scenario).unwrap();
//! assert!(trace.summary.detections[0].error_deg.unwrap().abs() < 10.0);
//! ```

pub use ekf;
pub use foc_controller;
pub use pmsm_model;
pub use pulse_position;
pub use sensorless_drive;
pub use sensorless_sim;
