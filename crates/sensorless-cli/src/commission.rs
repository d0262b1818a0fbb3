//! `commission`: the configured motor commissioned in simulation from its nameplate.
//!
//! The configured `[motor]` and `[inverter]` are the simulated plant's truth; the sequence reads only
//! `motor.pole_pairs`, `motor.max_phase_current`, `motor.max_speed_rpm`, the carrier and sampling
//! periods and `[sensor]`. Written: `identified.toml` (the configuration with the identified `[motor]`
//! values and dead time, the pulse test left to be fitted to them, so that `run --config` uses them),
//! `commission.json` (each measurement with its uncertainty, the truth, the time of each stage and the
//! rotor's movement during the standstill tests) and `figure.png`.

use crate::config::{Config, DerivedSection, Validated};
use crate::figures::commission::CommissionFigure;
use crate::output::Staging;
use sensorless_sim::commission::{CommissionRun, commission};
use serde_json::{Value, json};

/// The files `commission` writes.
pub(crate) const FILES: &[&str] = &["identified.toml", "commission.json", "figure.png"];

/// Runs the sequence on `v`'s motor at rest at the scenario's initial angle.
pub(crate) fn run(v: &Validated) -> Result<CommissionRun, String> {
    commission(&v.drive, v.effective.motor.max_speed_rpm, v.scenario.initial_angle).map_err(|e| e.to_string())
}

/// Commissions `v`'s motor, then sets its drive to run on the identified values
/// (`SimConfig::with_identified`: the plant stays the configured motor). The scenario's EKF mismatch
/// stands for a wrong nameplate, which is what commissioning replaces: it is cleared. Returns the
/// commissioning's summary, for the run's.
///
/// # Errors
/// The commissioning's own, a sequence that did not finish (its failure named), or identified values
/// the drive refuses.
pub(crate) fn before_run(v: &mut Validated) -> Result<Value, String> {
    let run = run(v)?;
    let identified = run.identified().ok_or_else(|| format!("commissioning failed: {:?}", run.failure))?;
    v.drive = v
        .drive
        .clone()
        .with_identified(identified, v.effective.motor.rated_torque)
        .map_err(|e| format!("the drive refuses the identified motor: {e}"))?;
    v.scenario.mismatch = sensorless_sim::Mismatch::NONE;
    Ok(summary(&run))
}

/// One measurement: value, standard deviation, truth and relative error (%).
fn measured(value: f64, sigma: f64, truth: f64) -> Value {
    json!({ "value": value, "sigma": sigma, "truth": truth, "error_pct": 100.0 * (value / truth - 1.0) })
}

/// The summary `commission.json` holds (and standard output prints).
pub(crate) fn summary(run: &CommissionRun) -> Value {
    let stages: Vec<Value> =
        run.stage_times.iter().map(|(s, t)| json!({ "stage": s.name(), "time_s": t })).collect();
    let common = json!({
        "duration_s": run.duration,
        "standstill_movement_mech_deg": run.standstill_movement_mech_deg,
        "stages": stages,
    });
    let Some(r) = &run.report else {
        return json!({ "outcome": "failed", "failure": format!("{:?}", run.failure), "timing": common });
    };
    let t = &run.truth;
    let s = &r.staircase;
    let levels: Vec<Value> = s
        .levels
        .iter()
        .map(|l| json!({ "i_d": l.i_d, "v_d": l.v_d, "v_sigma": l.v_sigma, "voltage_error": l.v_d - s.rs * l.i_d }))
        .collect();
    json!({
        "outcome": "identified",
        "timing": common,
        "detection": match &r.alignment {
            // Without saliency the pulse test gave only the inductances; the rotor was aligned.
            Some(a) => json!({
                "method": "alignment (no saliency)",
                "saliency_ratio": r.detection.short.saliency_ratio(),
                "angle_deg": a.angle.to_degrees(),
                "alignment_current_a": a.current,
                "settled": a.settled,
                "test_time_s": r.detection.test_time,
                "alignment_time_s": a.duration,
            }),
            None => json!({
                "method": "pulse test",
                "saliency_ratio": r.detection.short.saliency_ratio(),
                "angle_deg": r.detection.angle().unwrap_or(f64::NAN).to_degrees(),
                "test_time_s": r.detection.test_time,
            }),
        },
        "stator_resistance": measured(s.rs, s.rs_sigma, t.rs()),
        "voltage_error": { "value": s.voltage_error, "sigma": s.voltage_error_sigma, "offset": s.offset,
                           "levels": levels },
        "dead_time": measured(r.dead_time.0, r.dead_time.1, run.dead_time),
        "ld": measured(r.ld.0, r.ld.1, t.ld()),
        "lq": measured(r.lq.0, r.lq.1, t.lq()),
        "magnet_flux": measured(r.flux.psi_f, r.flux.psi_f_sigma, t.psi_f()),
        "inertia": measured(r.mechanics.inertia, r.mechanics.inertia_sigma, t.inertia()),
        "friction": measured(r.mechanics.friction, r.mechanics.friction_sigma, t.friction()),
    })
}

/// The configuration of `v` with the identified motor: the `[motor]` keys `config` prints, the dead
/// time, and the pulse test and `[derived]` left to follow from them.
pub(crate) fn identified(v: &Validated, run: &CommissionRun) -> Option<Config> {
    let r = run.report.as_ref()?;
    let mut c = v.effective.clone();
    let np = f64::from(c.motor.pole_pairs);
    c.motor.stator_resistance = r.staircase.rs;
    c.motor.ld = r.ld.0;
    c.motor.lq = r.lq.0;
    c.motor.torque_constant = 1.5 * np * r.flux.psi_f;
    c.motor.inertia = r.mechanics.inertia;
    c.motor.friction = r.mechanics.friction;
    c.inverter.dead_time = r.dead_time.0;
    c.derived = DerivedSection::default();
    c.pulse_test.short_pulse = None;
    c.pulse_test.long_pulse = None;
    c.pulse_test.decay_timeout = None;
    Some(c)
}

/// Stages the files of [`FILES`].
pub(crate) fn write_outputs(
    staging: &Staging,
    v: &Validated,
    run: &CommissionRun,
    json: &str,
) -> Result<(), String> {
    if let Some(c) = identified(v, run) {
        let toml = toml::to_string(&c).map_err(|e| e.to_string())?;
        staging.write(
            "identified.toml",
            &format!("# The configuration with the motor as commissioning identified it.\n\n{toml}"),
        )?;
    }
    staging.write("commission.json", json)?;
    let title = match &run.report {
        Some(r) => format!(
            "Commissioning: Rs {:.4} Ω, Ld {:.3} mH, Lq {:.3} mH, ψf {:.4} Wb, J {:.3e} kg m², {:.2} s",
            r.staircase.rs,
            1e3 * r.ld.0,
            1e3 * r.lq.0,
            r.flux.psi_f,
            r.mechanics.inertia,
            run.duration
        ),
        None => format!("Commissioning failed: {:?}", run.failure),
    };
    staging.write_bytes("figure.png", &crate::figures::png(&CommissionFigure { title, run })?)
}
