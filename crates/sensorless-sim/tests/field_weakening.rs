//! Above base speed on the sensorless drive: 0 → 8000 rpm → 0 (twice base speed) and a DC-link sag at
//! 4000 rpm, at `Ts` = 100 µs with a 10 kHz carrier, 20 mA rms noise, a 12-bit ADC and 1 µs dead time
//! compensated, on the saturating plant. The EKF follows the motor's d-axis flux curve
//! (`EkfTuning::d_axis_flux`); with the constant `Ld` it loses the rotor on the way to 8000 rpm, which
//! the last test shows. Run with `-- --nocapture` for the figures `docs/control.md` reports.

use sensorless_drive::adaptive::AdaptiveSettings;
use sensorless_sim::{Mismatch, Record, Scenario, SimConfig, Trace, run};

fn drive(curve: bool) -> SimConfig {
    let cfg = SimConfig::chbeb2009().with_sample_time(100e-6, 10e3).unwrap().with_dead_time(1e-6).unwrap();
    if curve { cfg.with_d_axis_flux().unwrap() } else { cfg }
}

fn between(records: &[Record], t0: f64, t1: f64) -> impl Iterator<Item = &Record> {
    records.iter().filter(move |r| r.t >= t0 && r.t < t1)
}

/// The `field_weakening` preset with a load that takes `share` of the rated power at 8000 rpm.
fn to_twice_base_speed(share: f64) -> Scenario {
    let mut s = Scenario::field_weakening();
    s.load_profile[0].1.viscous *= share;
    s
}

/// `scenario` (a run to 8000 rpm) on `cfg`: no fault, 8000 rpm held with `|mean| + 2σ ≤ 2°`, the
/// current and the voltage within their limits, back to standstill.
fn holds_twice_base_speed(cfg: &SimConfig, scenario: &Scenario, label: &str) {
    let t = run(cfg, scenario).unwrap();
    let s = &t.summary;
    let t0 = s.run_start.unwrap();
    let im = cfg.foc.max_current;
    // The sampled current against the limit, and the plant's peak within the samples.
    let sampled = t.records.iter().map(|r| r.i_d_meas.hypot(r.i_q_meas)).fold(0.0, f64::max);
    let circle = cfg.inverter.dc_voltage() / 3f64.sqrt();
    let voltage = t.records.iter().map(|r| r.v_alpha.hypot(r.v_beta)).fold(0.0, f64::max);
    let (mean, sd) = (s.angle_error_mean_deg.unwrap(), s.angle_error_std_deg.unwrap());
    let (worst, worst_at) = between(&t.records, t0 + 0.05, f64::INFINITY)
        .map(|r| (r.angle_error.abs().to_degrees(), r.t - t0))
        .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a });
    let end = t.records.last().unwrap();
    println!(
        "{label}: {:.1} rpm held, angle {mean:.3}° ± {sd:.3}° (worst {worst:.2}° at {worst_at:.3} s of \
         closed loop), sampled |i| ≤ {sampled:.2} A, plant peak {:.2} A, voltage ≤ {voltage:.1} V of {circle:.1} V, \
         end {:.1} rpm, faults {:?}",
        s.speed_mean_rpm.unwrap_or(f64::NAN),
        s.peak_current,
        end.speed_rpm,
        s.faults
    );
    assert!(s.faults.is_empty(), "{label}: {:?}", s.faults);
    assert!((s.speed_mean_rpm.unwrap() - 8000.0).abs() < 5.0, "{label}");
    assert!(mean.abs() + 2.0 * sd <= 2.0, "{label}: {mean}° ± {sd}°");
    assert!(sampled <= im + 0.1 && s.peak_current <= im + 0.5, "{label}: {sampled} A, {} A", s.peak_current);
    assert!(voltage <= circle * (1.0 + 1e-9), "{label}: {voltage} V");
    assert!(end.speed_rpm.abs() < 20.0, "{label}: {} rpm", end.speed_rpm);
}

#[test]
fn reaches_twice_base_speed_at_rated_power_and_back() {
    holds_twice_base_speed(&drive(true), &to_twice_base_speed(1.0), "0 → 8000 → 0 rpm at rated power");
}

/// The estimator's `Rs` 30 % high and `ψf` 10 % low (the low-speed issue's mismatch).
const WRONG: Mismatch = Mismatch { rs: 1.3, psi_f: 0.9, ..Mismatch::NONE };

/// With `Rs` and `ψf` wrong the drive runs on the adaptive estimator, which learns the magnet at speed
/// (on the d-axis curve the learned magnet moves the curve); the 4-state EKF on the same run reaches
/// 8000 rpm but trips its divergence monitor on the way back down near standstill.
#[test]
fn reaches_twice_base_speed_with_wrong_rs_and_psi_f_on_the_adaptive_estimator() {
    let cfg = SimConfig { adaptive: Some(AdaptiveSettings::chbeb2009()), ..SimConfig::chbeb2009() };
    let cfg = cfg.with_sample_time(100e-6, 10e3).unwrap().with_dead_time(1e-6).unwrap();
    let cfg = cfg.with_d_axis_flux().unwrap();
    let s = Scenario { mismatch: WRONG, ..to_twice_base_speed(1.0) };
    holds_twice_base_speed(&cfg, &s, "0 → 8000 → 0 rpm, Rs ×1.3, ψf ×0.9, adaptive");
}

/// The largest relative error of the currents against their references, each averaged over `window`
/// seconds ending at record `k`: the references carry the speed estimate's noise (about ±0.4 A per
/// sample on id in field weakening, which the current loop follows a sample late), so the 5 % is a
/// statement about the currents, not about that noise.
fn averaged_error(records: &[&Record], k: usize, n: usize) -> f64 {
    let w = &records[k + 1 - n..=k];
    let mean = |f: fn(&Record) -> f64| w.iter().map(|r| f(r)).sum::<f64>() / n as f64;
    let (dr, qr) = (mean(|r| r.i_d_ref), mean(|r| r.i_q_ref));
    let (d, q) = (mean(|r| r.i_d_meas), mean(|r| r.i_q_meas));
    (d - dr).abs().max((q - qr).abs()) / dr.hypot(qr)
}

fn dc_sag(curve: bool) -> (Trace, f64) {
    sag_run(&drive(curve), Mismatch::NONE)
}

/// The `dc_sag` preset on `cfg` with the estimator's `mismatch`, and the time of the sag (s).
fn sag_run(cfg: &SimConfig, mismatch: Mismatch) -> (Trace, f64) {
    let s = Scenario { mismatch, ..Scenario::dc_sag() };
    let t = run(cfg, &s).unwrap();
    let sag = t.summary.run_start.unwrap() + s.dc_link_profile[2].0;
    (t, sag)
}

/// After the sag of `t` at `sag` (s): no fault, the currents' 5 ms means within 5 % of their references
/// 20 ms after it (and before it); returns the speed held and the worst angle error after it.
fn recovers_from_the_sag(t: &Trace, sag: f64, label: &str) -> (f64, f64) {
    let s = &t.summary;
    assert!(s.faults.is_empty(), "{label}: {:?}", s.faults);
    let records: Vec<&Record> = between(&t.records, sag - 0.1, f64::INFINITY).collect();
    // 5 ms means: a quarter of the 20 ms allowed for the recovery.
    let n = 50;
    let errors: Vec<(f64, f64)> =
        (n - 1..records.len()).map(|k| (records[k].t - sag, averaged_error(&records, k, n))).collect();
    let before = errors.iter().filter(|e| e.0 < 0.0).map(|e| e.1).fold(0.0, f64::max);
    let last_out = errors.iter().filter(|e| e.0 >= 0.0 && e.1 > 0.05).map(|e| e.0).fold(0.0, f64::max);
    let sampled = |r: &&Record| {
        let size = r.i_d_ref.hypot(r.i_q_ref);
        (r.i_d_meas - r.i_d_ref).abs().max((r.i_q_meas - r.i_q_ref).abs()) / size
    };
    let sampled_after = records.iter().filter(|r| r.t >= sag + 0.02).map(sampled).fold(0.0, f64::max);
    let after: Vec<&&Record> = records.iter().filter(|r| r.t >= sag + 0.05).collect();
    let speed = after.iter().map(|r| r.speed_rpm).sum::<f64>() / after.len() as f64;
    let angle =
        records.iter().filter(|r| r.t >= sag).map(|r| r.angle_error.abs().to_degrees()).fold(0.0, f64::max);
    println!(
        "{label}: 5 ms means within 5 % again {:.1} ms after the sag (worst before it {:.1} %), single \
         samples up to {:.0} % off from 20 ms on; speed after {speed:.1} rpm, worst angle error after {angle:.2}°",
        last_out * 1e3,
        before * 100.0,
        sampled_after * 100.0
    );
    assert!(before < 0.05, "{label}: {before}");
    assert!(last_out <= 0.02, "{label}: {} ms", last_out * 1e3);
    (speed, angle)
}

#[test]
fn dc_link_sag_at_4000_rpm_under_rated_load() {
    let (t, sag) = dc_sag(true);
    let (speed, angle) = recovers_from_the_sag(&t, sag, "dc sag");
    assert!((speed - 4000.0).abs() < 5.0, "{speed} rpm");
    assert!(angle < 1.0, "{angle}°");
}

/// With `Rs` and `ψf` wrong, on the adaptive estimator: the currents recover as with the right
/// parameters. On the 4-state EKF the wrong magnet, which the d-axis curve then carries, keeps the d
/// reference swinging after the sag (the currents are 5 % off for 270 ms) and biases the speed held by
/// 26 rpm; with the steeper start of 0 → 4000 rpm in 0.3 s the adaptive estimator trips its divergence
/// monitor at the hand-over from the injection (a limit of this estimator, `docs/control.md`).
#[test]
fn dc_link_sag_with_wrong_rs_and_psi_f_on_the_adaptive_estimator() {
    let cfg = SimConfig { adaptive: Some(AdaptiveSettings::chbeb2009()), ..SimConfig::chbeb2009() };
    let cfg = cfg.with_sample_time(100e-6, 10e3).unwrap().with_dead_time(1e-6).unwrap();
    let (t, sag) = sag_run(&cfg.with_d_axis_flux().unwrap(), WRONG);
    let (speed, angle) = recovers_from_the_sag(&t, sag, "dc sag, Rs ×1.3, ψf ×0.9, adaptive");
    let (mean, sd) = (t.summary.angle_error_mean_deg.unwrap(), t.summary.angle_error_std_deg.unwrap());
    println!("dc sag, Rs ×1.3, ψf ×0.9, adaptive: steady {mean:.3}° ± {sd:.3}°");
    assert!((speed - 4000.0).abs() < 5.0, "{speed} rpm");
    assert!(angle < 1.0 && mean.abs() + 2.0 * sd <= 2.0, "{angle}°, {mean}° ± {sd}°");
    let (t, sag) = sag_run(&SimConfig { adaptive: None, ..drive(true) }, WRONG);
    let late: Vec<&Record> = between(&t.records, sag + 0.02, sag + 0.3).collect();
    let swing = late.iter().map(|r| r.i_d_ref).fold(f64::NEG_INFINITY, f64::max)
        - late.iter().map(|r| r.i_d_ref).fold(f64::INFINITY, f64::min);
    println!("dc sag, Rs ×1.3, ψf ×0.9, 4-state: the d reference swings over {swing:.2} A 20–300 ms after");
}

/// The same runs with the constant `Ld` of the nameplate: the estimator reads the rise of the
/// incremental inductance under the demagnetising current as a speed error, the speed loop answers with
/// more field weakening, and the drive never settles after the sag; on the way to 8000 rpm it loses the
/// rotor (the divergence monitor stops it). On the 4-state EKF, whose model is nothing but the
/// nameplate's (the adaptive estimator's learned magnet absorbs part of the error: after the sag its d
/// reference swings over 2.8 A rather than 5).
#[test]
fn with_the_constant_ld_the_estimate_and_the_field_weakening_feed_each_other() {
    let four_state = SimConfig { adaptive: None, ..drive(false) };
    let (t, sag) = sag_run(&four_state, Mismatch::NONE);
    let late: Vec<&Record> = between(&t.records, sag + 0.1, sag + 0.3).collect();
    let (lo, hi) = late
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), r| (l.min(r.i_d_ref), h.max(r.i_d_ref)));
    let speed_error = late.iter().map(|r| (r.speed_hat_rpm - r.speed_rpm).abs()).fold(0.0, f64::max);
    println!(
        "constant Ld, dc sag: id reference between {lo:.2} and {hi:.2} A 0.1–0.3 s after, speed estimate off by up to {speed_error:.1} rpm"
    );
    assert!(hi - lo > 5.0 && speed_error > 30.0);

    let t = run(&four_state, &to_twice_base_speed(0.9)).unwrap();
    println!("constant Ld, 0 → 8000 rpm at 90 % of rated power: faults {:?}", t.summary.faults);
    assert!(!t.summary.faults.is_empty());
}
