//! Above base speed on the sensorless drive: a DC-link sag at 4000 rpm, measured (the currents'
//! recovery is printed, not yet bounded: see the assertions' comment).

use sensorless_sim::{Record, Scenario, SimConfig, Trace, run};

fn drive() -> SimConfig {
    SimConfig::chbeb2009().with_dead_time(1e-6).unwrap()
}

fn between(records: &[Record], t0: f64, t1: f64) -> impl Iterator<Item = &Record> {
    records.iter().filter(move |r| r.t >= t0 && r.t < t1)
}

fn report(name: &str, t: &Trace) {
    let s = &t.summary;
    println!(
        "{name}: steady {:?}±{:?}, faults {:?}",
        s.angle_error_mean_deg, s.angle_error_std_deg, s.faults
    );
}

#[test]
fn dc_link_sag_at_4000_rpm_under_rated_load() {
    // 4000 rpm is 2094 rad/s electrical: the loops and the estimator at 100 µs, the carrier at 10 kHz.
    let cfg = drive().with_sample_time(100e-6, 10e3).unwrap();
    let t = run(&cfg, &Scenario::dc_sag()).unwrap();
    report("dc sag", &t);
    let s = &t.summary;
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    let sag = s.run_start.unwrap() + 0.6;
    // Within 5 % of the reference's size, in the frame the controller regulates.
    let off = |r: &Record| {
        let size = r.i_d_ref.hypot(r.i_q_ref);
        (r.i_d_meas - r.i_d_ref).abs().max((r.i_q_meas - r.i_q_ref).abs()) / size
    };
    let after: Vec<&Record> = between(&t.records, sag, f64::INFINITY).collect();
    let last_out = after.iter().rposition(|r| off(r) > 0.05).map_or(0.0, |k| after[k].t - sag);
    let worst_before = between(&t.records, sag - 0.1, sag).map(off).fold(0.0, f64::max);
    let speed = between(&t.records, sag + 0.05, f64::INFINITY).map(|r| r.speed_rpm).sum::<f64>()
        / between(&t.records, sag + 0.05, f64::INFINITY).count() as f64;
    let worst_angle = after.iter().map(|r| r.angle_error.abs()).fold(0.0, f64::max).to_degrees();
    println!(
        "dc sag: currents within 5 % again {:.1} ms after the sag (worst before it {:.1} %), speed after \
         {speed:.0} rpm, worst angle error after {worst_angle:.2}°",
        last_out * 1e3,
        worst_before * 100.0
    );
    // What the sensorless drive does today (measured: no fault, the angle within 1.2°, 3946 rpm): it
    // rides through the sag holding the rotor's angle and weakens the field enough to keep the speed
    // within 2 %. Its currents are not yet those of the sensored controller (within 5 % again 1.2 ms after
    // the same step, without dead time or sensor noise): here the field-weakening reference swings for
    // about 280 ms (`docs/control.md`, field weakening's limits), although the angle it is given is right to a degree.
    assert!(worst_angle < 3.0, "{worst_angle}°");
    assert!((speed - 4000.0).abs() < 80.0, "{speed} rpm");
}
