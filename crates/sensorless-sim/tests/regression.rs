//! The restructured drive (no_std core behind the board seam, harness runner) gives the results of the
//! first-wave drive: the paper scenario's trace, recorded before the restructuring, is reproduced to
//! 1e-6 A and 1e-6 rad at every control period.

use sensorless_sim::{Scenario, SimConfig, run};

#[test]
fn the_paper_trace_is_that_of_the_first_wave_drive() {
    let golden = include_str!("data/paper-trace-v0.1.csv");
    let rows: Vec<Vec<f64>> = golden
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("t,"))
        .map(|l| l.split(',').map(|x| x.parse().expect("a number")).collect())
        .collect();
    let trace = run(&SimConfig::chbeb2009(), &Scenario::paper()).unwrap();
    assert_eq!(trace.records.len(), rows.len());
    let wrap = |d: f64| (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    let (mut worst_a, mut worst_rad, mut worst_v) = (0.0f64, 0.0f64, 0.0f64);
    for (r, g) in trace.records.iter().zip(&rows) {
        assert!((r.t - g[0]).abs() < 1e-9, "sample at {} s, recorded at {} s", r.t, g[0]);
        worst_rad = worst_rad.max(wrap(r.theta - g[1]).abs()).max(wrap(r.theta_hat - g[2]).abs());
        worst_a = worst_a.max((r.i_alpha - g[3]).abs()).max((r.i_beta - g[4]).abs());
        worst_v = worst_v.max((r.v_alpha - g[5]).abs()).max((r.v_beta - g[6]).abs());
    }
    println!("largest difference: {worst_a:.1e} A, {worst_rad:.1e} rad, {worst_v:.1e} V");
    assert!(worst_a <= 1e-6 && worst_rad <= 1e-6, "{worst_a} A, {worst_rad} rad");
    assert!(worst_v <= 1e-4, "{worst_v} V");
}
