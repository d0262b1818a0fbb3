//! Functions common to the scenario tests.
#![allow(dead_code)]

use sensorless_drive::{DriveConfig, Scenario, Summary, Trace, run};

/// Runs `f` over `items` on all available cores, keeping the order.
pub(crate) fn parallel_map<I: Sync, O: Send>(items: &[I], f: impl Fn(&I) -> O + Sync) -> Vec<O> {
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get()).min(items.len().max(1));
    let chunk = items.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> =
            items.chunks(chunk).map(|c| s.spawn(|| c.iter().map(&f).collect::<Vec<O>>())).collect();
        handles.into_iter().flat_map(|h| h.join().expect("worker panicked")).collect()
    })
}

/// Runs a scenario on the default drive.
pub(crate) fn run_default(s: &Scenario) -> Trace {
    run(&DriveConfig::chbeb2009(), s).expect("valid scenario")
}

/// `|mean| + 2σ` of the steady angle error (degrees electrical).
pub(crate) fn angle_bound(s: &Summary) -> f64 {
    s.angle_error_mean_deg.expect("steady window").abs() + 2.0 * s.angle_error_std_deg.expect("steady window")
}
