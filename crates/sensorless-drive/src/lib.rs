//! Sensorless speed control of a salient-pole PMSM: the EKF's motor model, the start-up state machine
//! (pulse detection → EKF seeding → closed loop), the control step and the simulated scenarios.
//!
//! - [`model`]: the PMSM process and measurement models on the `ekf` crate's traits.
pub mod model;
