//! Functions common to the scenario tests.
#![allow(dead_code)]

use sensorless_sim::{Scenario, SimConfig, Summary, Trace, run};

pub(crate) use sensorless_sim::sweep::parallel_map;

/// Runs a scenario on the paper's drive: the default one, the EKF at every speed (no saliency tracker).
pub(crate) fn run_default(s: &Scenario) -> Trace {
    run(&SimConfig::ekf_alone(), s).expect("valid scenario")
}

/// `|mean| + 2σ` of the steady angle error (degrees electrical).
pub(crate) fn angle_bound(s: &Summary) -> f64 {
    s.angle_error_mean_deg.expect("steady window").abs() + 2.0 * s.angle_error_std_deg.expect("steady window")
}
