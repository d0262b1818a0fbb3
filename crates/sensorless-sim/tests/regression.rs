//! The paper scenario's trace is pinned: any change of results, intended or not, shows here as a
//! difference above 1e-6 A or 1e-6 rad at some control period.
//!
//! The pinned trace is that of the current drive (the motion check before the pulse test, the low-speed
//! d current, the decay that learns a creeping rotor's back-EMF). The drive core reproduced the
//! first-wave drive's trace (v0.1, before the `no_std` core) to these tolerances when it was split out
//! of it; the behaviour has changed deliberately since, and each change is in the crates' CHANGELOGs.
//! After such a change, rewrite the file with `SENSORLESS_BLESS=1 cargo test -p sensorless-sim --test
//! regression` and say why in the commit.

use sensorless_sim::{Scenario, SimConfig, run};

const GOLDEN: &str = "tests/data/paper-trace.csv";

#[test]
fn the_paper_trace_is_the_pinned_one() {
    let trace = run(&SimConfig::chbeb2009(), &Scenario::paper()).unwrap();
    if std::env::var_os("SENSORLESS_BLESS").is_some() {
        let mut out = String::from(
            "# The paper scenario (SimConfig::chbeb2009, Scenario::paper): one row per control period; true and\n\
             # estimated angle (rad), true currents (A), commanded voltage (V). Rewritten only for a deliberate\n\
             # change of results (see tests/regression.rs).\n\
             t,theta,theta_hat,ia,ib,va,vb\n",
        );
        for r in &trace.records {
            out += &format!(
                "{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e}\n",
                r.t, r.theta, r.theta_hat, r.i_alpha, r.i_beta, r.v_alpha, r.v_beta
            );
        }
        std::fs::write(GOLDEN, out).unwrap();
    }
    let golden = std::fs::read_to_string(GOLDEN).unwrap();
    let rows: Vec<Vec<f64>> = golden
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("t,"))
        .map(|l| l.split(',').map(|x| x.parse().expect("a number")).collect())
        .collect();
    assert_eq!(trace.records.len(), rows.len());
    let wrap = |d: f64| (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    let (mut worst_a, mut worst_rad, mut worst_v) = (0.0f64, 0.0f64, 0.0f64);
    for (r, g) in trace.records.iter().zip(&rows) {
        assert!((r.t - g[0]).abs() < 1e-9, "sample at {} s, pinned at {} s", r.t, g[0]);
        let same = |a: f64, b: f64| (a - b).abs();
        worst_rad = worst_rad.max(wrap(r.theta - g[1]).abs()).max(wrap(r.theta_hat - g[2]).abs());
        worst_a = worst_a.max(same(r.i_alpha, g[3])).max(same(r.i_beta, g[4]));
        worst_v = worst_v.max(same(r.v_alpha, g[5])).max(same(r.v_beta, g[6]));
    }
    println!("largest difference: {worst_a:.1e} A, {worst_rad:.1e} rad, {worst_v:.1e} V");
    assert!(worst_a <= 1e-6 && worst_rad <= 1e-6, "{worst_a} A, {worst_rad} rad");
    assert!(worst_v <= 1e-4, "{worst_v} V");
}
