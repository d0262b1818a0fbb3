//! Functions common to the scenario tests.
#![allow(dead_code)]

use sensorless_sim::{Scenario, SimConfig, Summary, Trace, run};

#[allow(unused_imports)] // not every test file sweeps
pub(crate) use sensorless_sim::sweep::parallel_map;

/// Runs a scenario on the paper's drive: the default one, the EKF at every speed (no saliency tracker).
pub(crate) fn run_default(s: &Scenario) -> Trace {
    run(&SimConfig::ekf_alone(), s).expect("valid scenario")
}

/// The worker threads of a sweep: one per core.
pub(crate) fn threads() -> usize {
    std::thread::available_parallelism().map_or(2, |n| n.get())
}

/// `|mean| + 2σ` of the steady angle error (°), infinite for a run without a steady window or with a
/// fault.
pub(crate) fn accuracy(t: &Trace) -> f64 {
    let s = &t.summary;
    match (s.angle_error_mean_deg, s.angle_error_std_deg) {
        (Some(m), Some(sd)) if s.faults.is_empty() => m.abs() + 2.0 * sd,
        _ => f64::INFINITY,
    }
}

/// `|mean| + 2σ` of the steady angle error (degrees electrical).
pub(crate) fn angle_bound(s: &Summary) -> f64 {
    s.angle_error_mean_deg.expect("steady window").abs() + 2.0 * s.angle_error_std_deg.expect("steady window")
}

/// The salient presets of `data/` (`motor-chbeb2009`, `motor-ipm-2200w`, `motor-48v-lowl`) as the CLI
/// reads them, with 1 µs of dead time: the drive scaled to each (current loop and speed loop tuned on
/// the motor, pulse test fitted, overcurrent trip and link limits in proportion to the built-in ones),
/// with its rated torque and speed limit (N m, rpm).
pub(crate) fn salient_presets() -> Vec<(&'static str, SimConfig, f64, f64)> {
    presets(&[
        ("motor-chbeb2009", 5, 1.4, 5.47e-3, 7.58e-3, 15.0, 3.3, 4000.0, 0.461, 2.9e-3, 8.6e-4, 316.0),
        ("motor-ipm-2200w", 3, 2.2, 0.027, 0.060, 16.0, 14.0, 3000.0, 1.55, 4.5e-3, 2.0e-3, 540.0),
        ("motor-48v-lowl", 4, 0.25, 1.2e-3, 1.9e-3, 16.0, 0.64, 3000.0, 0.083, 1.2e-4, 1.0e-4, 48.0),
    ])
}

/// The surface-magnet preset of `data/` (`motor-spm`, `Ld ≈ Lq`), set up as [`salient_presets`].
pub(crate) fn surface_preset() -> (&'static str, SimConfig, f64, f64) {
    presets(&[("motor-spm", 4, 1.6, 5.8e-3, 6.0e-3, 16.0, 2.39, 6000.0, 0.37, 1.2e-4, 1.0e-4, 310.0)])
        .remove(0)
}

/// Name, pole pairs, Rs, Ld, Lq, current limit, rated torque, speed limit, Kt, J, B, link voltage.
type Row = (&'static str, u32, f64, f64, f64, f64, f64, f64, f64, f64, f64, f64);

fn presets(rows: &[Row]) -> Vec<(&'static str, SimConfig, f64, f64)> {
    use foc_controller::{CurrentStrategy, FieldWeakening, FocConfig, LowSpeedCurrent, Machine, Tuning};
    use pmsm_model::params::{InverterParams, MotorParams, MotorSpec};
    use pulse_position::{DetectorConfig, PulseFit};
    use sensorless_drive::InjectionSettings;
    use sensorless_drive::adaptive::AdaptiveSettings;
    rows.iter()
        .map(|&(name, np, rs, ld, lq, imax, torque, rpm, kt, j, b, vdc)| {
            let motor = MotorParams::new(MotorSpec {
                pole_pairs: np,
                rs,
                ld,
                lq,
                psi_f: kt / (1.5 * f64::from(np)),
                inertia: j,
                friction: b,
                leakage: 0.0,
            })
            .unwrap();
            let built_in = SimConfig::chbeb2009();
            let mut cfg = SimConfig::chbeb2009();
            cfg.motor = motor;
            cfg.inverter = InverterParams::new(vdc, 5e3, 1e-6).unwrap();
            cfg.foc = FocConfig::tuned(Machine::from_params(&motor), vdc, 500e-6, imax, Tuning::chbeb2009())
                .unwrap()
                .with_strategy(CurrentStrategy::Mtpa)
                .with_low_speed_current(Some(LowSpeedCurrent::chbeb2009()))
                .with_field_weakening(Some(FieldWeakening::recommended()));
            cfg.detector = DetectorConfig::fitted(&PulseFit {
                ld,
                lq,
                rs,
                dc_voltage: vdc,
                max_current: imax,
                rated_current: torque / kt,
            });
            cfg.adaptive = Some(AdaptiveSettings::fitted(&motor, rpm, imax, torque));
            cfg.injection = Some(InjectionSettings::for_link(vdc));
            let m = built_in.monitor;
            cfg.monitor.overcurrent = m.overcurrent / built_in.foc.max_current * imax;
            cfg.monitor.min_dc_voltage = m.min_dc_voltage / 316.0 * vdc;
            cfg.monitor.max_dc_voltage = m.max_dc_voltage / 316.0 * vdc;
            (name, cfg, torque, rpm)
        })
        .collect()
}
