//! The alignment start on the surface-magnet motor of `data/motor-spm.toml` (`Ld ≈ Lq`: no saliency for
//! the pulse test): from every rotor angle the drive turns the rotor onto 0°, seeds the EKF there and
//! reaches the scaled paper speed with no fault. Run with `-- --nocapture` to see the figures
//! `docs/initial-position.md` reports.

mod common;

use common::parallel_map;
use foc_controller::{CurrentStrategy, FieldWeakening, FocConfig, Machine, Tuning};
use pmsm_model::params::{InverterParams, MotorParams, MotorSpec};
use sensorless_drive::adaptive::AdaptiveSettings;
use sensorless_drive::{AlignmentSettings, MonitorConfig, PhaseKind};
use sensorless_sim::{DetectionMethod, Scenario, SimConfig, SimError, run};

/// `data/motor-spm.toml`: 750 W, 8 poles, 310 V link, 16 A peak.
const MAX_CURRENT: f64 = 16.0;
const RATED_TORQUE: f64 = 2.39;
const MAX_SPEED_RPM: f64 = 6000.0;
const DC_VOLTAGE: f64 = 310.0;

/// The surface-magnet motor and its drive as the command-line tool builds them from the preset.
fn spm(alignment: bool) -> SimConfig {
    let mut cfg = SimConfig::chbeb2009();
    cfg.motor = MotorParams::new(MotorSpec {
        pole_pairs: 4,
        rs: 1.6,
        ld: 0.0058,
        lq: 0.0060,
        psi_f: 0.37 / (1.5 * 4.0),
        inertia: 1.2e-4,
        friction: 1.0e-4,
        leakage: 0.0,
    })
    .unwrap();
    cfg.inverter = InverterParams::new(DC_VOLTAGE, 5000.0, 0.0).unwrap();
    cfg.foc = FocConfig::tuned(
        Machine::from_params(&cfg.motor),
        DC_VOLTAGE,
        500e-6,
        MAX_CURRENT,
        Tuning::chbeb2009(),
    )
    .unwrap()
    .with_strategy(CurrentStrategy::Mtpa)
    .with_field_weakening(Some(FieldWeakening::recommended()));
    let built_in = MonitorConfig::<f64>::chbeb2009();
    cfg.monitor = MonitorConfig {
        overcurrent: 1.2 * MAX_CURRENT,
        min_dc_voltage: built_in.min_dc_voltage / 316.0 * DC_VOLTAGE,
        max_dc_voltage: built_in.max_dc_voltage / 316.0 * DC_VOLTAGE,
        ..built_in
    };
    cfg.alignment = alignment.then(|| AlignmentSettings::for_current_limit(MAX_CURRENT));
    cfg.adaptive = Some(AdaptiveSettings::fitted(&cfg.motor, MAX_SPEED_RPM, MAX_CURRENT, RATED_TORQUE));
    cfg
}

/// From standstill at `deg` electrical, against a load proportional to speed (rated torque at the
/// scaled 1500 rpm), for 0.8 s.
fn scenario(deg: f64) -> Scenario {
    let mut sc =
        Scenario::standstill(deg.to_radians(), true).for_motor(RATED_TORQUE, MAX_SPEED_RPM, MAX_CURRENT);
    sc.duration = 0.8;
    sc.steady_window = Some((0.7, 0.8));
    sc
}

#[test]
fn the_surface_magnet_motor_starts_by_alignment_from_every_angle() {
    let cfg = spm(true);
    let target = scenario(0.0).speed_profile.last().unwrap().1;
    assert_eq!(target, 1500.0);
    // Every 30°, 180° (the unstable point of a fixed current vector) included, and 0.1° off each.
    let angles: Vec<(u64, f64)> = (0..12).map(|k| (k + 1, f64::from(k as u32 * 30) + 0.1)).collect();
    let results = parallel_map(&angles, |&(seed, deg)| {
        let mut cfg = cfg.clone();
        cfg.seed = seed;
        (deg, run(&cfg, &scenario(deg)).unwrap().summary)
    });
    let (mut worst_error, mut worst_move, mut longest, mut worst_speed): (f64, f64, f64, f64) =
        (0.0, 0.0, 0.0, 0.0);
    for (deg, s) in &results {
        assert!(s.faults.is_empty(), "{deg}°: {:?}", s.faults);
        assert_eq!(s.final_phase, PhaseKind::Run, "{deg}°");
        let d = &s.detections[0];
        assert_eq!(s.detections.len(), 1, "{deg}°");
        assert_eq!(d.method, DetectionMethod::Alignment);
        assert_eq!(d.method.name(), "alignment (no saliency)");
        assert_eq!(d.alignment_settled, Some(true), "{deg}°");
        let error = d.error_deg.unwrap();
        println!(
            "{deg:6.1}°: rotor moved {:5.1}° mech ({:6.1}° el), seed error {error:+.3}° el, {:.0} ms, \
             seed sigma {:.1}°, {:.1} rpm at the end, {:.1} A peak",
            d.rotor_movement_mech_deg,
            d.rotor_movement_mech_deg * 4.0,
            d.test_time * 1e3,
            d.seed_sigma_deg.unwrap(),
            s.final_speed_rpm,
            s.peak_current,
        );
        worst_error = worst_error.max(error.abs());
        worst_move = worst_move.max(d.rotor_movement_mech_deg);
        longest = longest.max(d.test_time);
        worst_speed = worst_speed.max((s.final_speed_rpm - target).abs());
        assert!(error.abs() < 3.0, "{deg}°: {error}° at the seed");
        assert!((s.final_speed_rpm - target).abs() < 0.02 * target, "{deg}°: {} rpm", s.final_speed_rpm);
        assert!(s.peak_current < 1.2 * MAX_CURRENT, "{deg}°: {} A", s.peak_current);
    }
    println!(
        "12 alignment starts: worst seed error {worst_error:.3}° el, largest rotor movement \
         {worst_move:.1}° mech, longest alignment {:.0} ms, worst final speed error {worst_speed:.1} rpm",
        longest * 1e3
    );
}

#[test]
fn without_the_alignment_start_the_motor_is_refused() {
    let Err(SimError::Config(e)) = run(&spm(false), &scenario(40.0)) else { panic!("accepted") };
    assert_eq!(e.field, "motor.lq");
}

#[test]
fn alignment_settings_are_checked_by_field() {
    let mut cfg = spm(true);
    cfg.alignment = Some(AlignmentSettings {
        current: 2.0 * MAX_CURRENT,
        ..AlignmentSettings::for_current_limit(MAX_CURRENT)
    });
    let Err(SimError::Config(e)) = run(&cfg, &scenario(40.0)) else { panic!("accepted") };
    assert_eq!(e.field, "alignment.current");
    cfg.alignment =
        Some(AlignmentSettings { hold: f64::NAN, ..AlignmentSettings::for_current_limit(MAX_CURRENT) });
    let Err(SimError::Config(e)) = run(&cfg, &scenario(40.0)) else { panic!("accepted") };
    assert_eq!(e.field, "alignment.hold");
}
