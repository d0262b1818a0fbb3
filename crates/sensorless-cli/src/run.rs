//! `run`: one scenario of the sensorless drive on the simulated motor, written out as CSV time series
//! (one row per control period, one per pulse or short of the motion checks and pulse tests), the run's
//! figure (PNG and SVG) and a JSON summary.

use crate::config::{Config, Validated};
use crate::figures::run::{Limits, RunFigure};
use crate::figures::{png, svg};
use crate::output::{Staging, polarity_name};
use crate::work::Work;
use sensorless_drive::PhaseKind;
use sensorless_sim::{
    CatchSummary, CommissioningSummary, DetectionMethod, DetectionSummary, FaultRecord, PulseRecord, Record,
    Scenario, Summary, Trace,
};
use serde::Serialize;

/// The files `run` writes into its output directory.
pub(crate) const FILES: &[&str] = &["trace.csv", "pulses.csv", "figure.png", "figure.svg", "summary.json"];

/// How a run ended, for scripts: the exit code follows from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Outcome {
    /// The drive ends in closed-loop control (exit 0).
    Running,
    /// The drive ends in the fault phase (exit 2).
    Fault,
    /// The closed loop never started (exit 2).
    NotStarted,
    /// The drive ran, faulted and is starting again when the run ends (exit 2).
    Restarting,
}

impl Outcome {
    /// The name as the summary writes it.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Outcome::Running => "running",
            Outcome::Fault => "fault",
            Outcome::NotStarted => "not-started",
            Outcome::Restarting => "restarting",
        }
    }

    /// How the summary says how a run ended.
    pub(crate) fn of(s: &Summary) -> Self {
        match (s.final_phase, s.run_start) {
            (PhaseKind::Run, _) => Outcome::Running,
            (PhaseKind::Fault, _) => Outcome::Fault,
            (_, None) => Outcome::NotStarted,
            (_, Some(_)) => Outcome::Restarting,
        }
    }
}

/// What to say when a run ends before its steady window begins: the window counts from the closed
/// loop's start, and a start that takes longer than the preset's motor's (an alignment, a slow pulse
/// test) pushes it past `scenario.duration`, which leaves the summary without steady figures.
pub(crate) fn uncovered_window(scenario: &Scenario, s: &Summary) -> Option<String> {
    let ((from, to), start) = (scenario.steady_window?, s.run_start?);
    (start + from >= scenario.duration).then(|| {
        format!(
            "note: no steady figures: the steady window, {from} to {to} s after the closed loop's start \
             (at {start:.3} s), begins after the run's end at {} s; scenario.duration = {:.3} covers it",
            scenario.duration,
            start + to
        )
    })
}

impl Serialize for Outcome {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

/// The JSON form of a pulse test.
#[derive(Serialize)]
struct DetectionJson {
    t: f64,
    true_angle_deg: f64,
    speed_rpm: f64,
    /// `pulse test`, or `alignment (no saliency)` on a motor the pulse test cannot read.
    method: &'static str,
    angle_mod_180_deg: f64,
    angle_deg: Option<f64>,
    error_deg: Option<f64>,
    polarity: &'static str,
    margin: f64,
    seed_sigma_deg: Option<f64>,
    pulses: u16,
    test_time_ms: f64,
    rotor_movement_mech_deg: f64,
    /// Errors of the `Ld` and `Lq` the drive believes after the test against the plant's (%).
    ld_error_pct: f64,
    lq_error_pct: f64,
}

impl From<&DetectionSummary> for DetectionJson {
    fn from(d: &DetectionSummary) -> Self {
        Self {
            t: d.t,
            true_angle_deg: d.true_angle.to_degrees(),
            speed_rpm: d.speed_rpm,
            method: d.method.name(),
            angle_mod_180_deg: d.angle_mod_pi.to_degrees(),
            angle_deg: d.angle.map(f64::to_degrees),
            error_deg: d.error_deg,
            polarity: match d.method {
                DetectionMethod::PulseTest => polarity_name(d.polarity),
                DetectionMethod::Alignment => "none (alignment)",
            },
            margin: d.margin,
            seed_sigma_deg: d.seed_sigma_deg,
            pulses: d.pulses,
            test_time_ms: d.test_time * 1e3,
            rotor_movement_mech_deg: d.rotor_movement_mech_deg,
            ld_error_pct: d.inductance_errors_pct.0,
            lq_error_pct: d.inductance_errors_pct.1,
        }
    }
}

/// The JSON form of a resistance measurement.
#[derive(Serialize)]
struct CommissioningJson {
    t: f64,
    rs_ohm: Option<f64>,
    model_rs_before_ohm: f64,
    duration_ms: f64,
    rotor_movement_mech_deg: f64,
}

impl From<&CommissioningSummary> for CommissioningJson {
    fn from(c: &CommissioningSummary) -> Self {
        Self {
            t: c.t,
            rs_ohm: c.rs,
            model_rs_before_ohm: c.model_rs,
            duration_ms: c.duration * 1e3,
            rotor_movement_mech_deg: c.rotor_movement_mech_deg,
        }
    }
}

#[derive(Serialize)]
struct CatchJson {
    t: f64,
    verdict: &'static str,
    speed_rpm: f64,
    speed_found_rpm: Option<f64>,
    angle_error_deg: Option<f64>,
}

impl From<&CatchSummary> for CatchJson {
    fn from(c: &CatchSummary) -> Self {
        Self {
            t: c.t,
            verdict: c.verdict,
            speed_rpm: c.speed_rpm,
            speed_found_rpm: c.speed_found_rpm,
            angle_error_deg: c.angle_error_deg,
        }
    }
}

#[derive(Serialize)]
struct FaultJson {
    t: f64,
    /// The drive's stable number of the fault kind.
    code: u8,
    kind: String,
    reason: String,
}

impl From<&FaultRecord> for FaultJson {
    fn from(f: &FaultRecord) -> Self {
        Self {
            t: f.t,
            code: f.reason.code(),
            kind: f.reason.name().to_string(),
            reason: f.reason.to_string(),
        }
    }
}

/// The JSON summary: the drive's figures, what the scenario was, and what produced them.
#[derive(Serialize)]
pub(crate) struct SummaryJson<'a> {
    program: &'static str,
    version: &'static str,
    outcome: Outcome,
    scenario: String,
    seed: u64,
    duration_s: f64,
    initial_angle_deg: f64,
    sample_time_s: f64,
    run_start_s: Option<f64>,
    convergence_time_s: Option<f64>,
    initial_max_error_deg: Option<f64>,
    angle_error_mean_deg: Option<f64>,
    angle_error_std_deg: Option<f64>,
    angle_error_mean_abs_plus_2sigma_deg: Option<f64>,
    speed_mean_rpm: Option<f64>,
    speed_error_rms_rpm: Option<f64>,
    speed_estimate_bias_rpm: Option<f64>,
    max_backward_mech_deg: f64,
    backward_travel_mech_deg: f64,
    backward_before_fault_mech_deg: f64,
    peak_phase_current_a: f64,
    final_speed_rpm: f64,
    final_speed_hat_rpm: f64,
    nis_mean: Option<f64>,
    /// The samples the adaptive estimator took again with a jump of the load; absent for the 4-state
    /// and 5-state EKFs.
    #[serde(skip_serializing_if = "Option::is_none")]
    load_jumps: Option<u32>,
    final_phase: String,
    catches: Vec<CatchJson>,
    detections: Vec<DetectionJson>,
    commissionings: Vec<CommissioningJson>,
    faults: Vec<FaultJson>,
    /// What commissioning identified before the run (`controller.commission`), as `commission.json`
    /// holds it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) identification: Option<serde_json::Value>,
    work: Work,
    configuration: &'a Config,
}

/// The summary of `trace`, a run of `v`.
pub(crate) fn summary<'a>(v: &'a Validated, trace: &Trace) -> SummaryJson<'a> {
    let (s, scenario, ts) = (&trace.summary, &v.scenario, trace.sample_time);
    SummaryJson {
        program: env!("CARGO_PKG_NAME"),
        version: env!("CARGO_PKG_VERSION"),
        outcome: Outcome::of(s),
        scenario: s.scenario.clone(),
        seed: v.drive.seed,
        duration_s: scenario.duration,
        initial_angle_deg: scenario.initial_angle.to_degrees(),
        sample_time_s: ts,
        run_start_s: s.run_start,
        convergence_time_s: s.convergence_time,
        initial_max_error_deg: s.initial_max_error_deg,
        angle_error_mean_deg: s.angle_error_mean_deg,
        angle_error_std_deg: s.angle_error_std_deg,
        angle_error_mean_abs_plus_2sigma_deg: s
            .angle_error_mean_deg
            .zip(s.angle_error_std_deg)
            .map(|(m, sd)| m.abs() + 2.0 * sd),
        speed_mean_rpm: s.speed_mean_rpm,
        speed_error_rms_rpm: s.speed_error_rms_rpm,
        speed_estimate_bias_rpm: s.speed_estimate_bias_rpm,
        max_backward_mech_deg: s.max_backward_mech_deg,
        backward_travel_mech_deg: s.backward_travel_mech_deg,
        backward_before_fault_mech_deg: s.backward_before_fault_mech_deg,
        peak_phase_current_a: s.peak_current,
        final_speed_rpm: s.final_speed_rpm,
        final_speed_hat_rpm: s.final_speed_hat_rpm,
        nis_mean: s.nis_mean,
        load_jumps: s.load_jumps,
        final_phase: s.final_phase.name().to_string(),
        catches: s.catches.iter().map(CatchJson::from).collect(),
        detections: s.detections.iter().map(DetectionJson::from).collect(),
        commissionings: s.commissionings.iter().map(CommissioningJson::from).collect(),
        faults: s.faults.iter().map(FaultJson::from).collect(),
        identification: None,
        work: v.work,
        configuration: &v.effective,
    }
}

/// The CSV time series, one row per control period, streamed to the staged `trace.csv`.
fn write_csv(staging: &Staging, records: &[Record]) -> Result<(), String> {
    let mut w = staging.create("trace.csv")?;
    w.write(
        "t,phase,theta_deg,theta_hat_deg,angle_error_deg,speed_rpm,speed_hat_rpm,speed_ref_rpm,\
         i_alpha,i_beta,i_peak,i_alpha_meas,i_beta_meas,i_d,i_q,i_d_meas,i_q_meas,i_d_ref,i_q_ref,\
         v_alpha,v_beta,duty_a,duty_b,duty_c,nis,torque,load_torque,dc_voltage,\
         rs,psi_f,rs_hat,psi_f_hat\n",
    )?;
    for r in records {
        w.write(&format!(
            "{:.6},{},{:.4},{:.4},{:.4},{:.3},{:.3},{:.3},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},\
             {:.4},{:.4},{:.5},{:.5},{:.5},{:.4},{:.5},{:.5},{:.3},{:.6},{:.7},{:.6},{:.7}\n",
            r.t,
            r.phase.name(),
            r.theta.to_degrees(),
            r.theta_hat.to_degrees(),
            r.angle_error.to_degrees(),
            r.speed_rpm,
            r.speed_hat_rpm,
            r.speed_ref_rpm,
            r.i_alpha,
            r.i_beta,
            r.i_peak,
            r.i_alpha_meas,
            r.i_beta_meas,
            r.i_d,
            r.i_q,
            r.i_d_meas,
            r.i_q_meas,
            r.i_d_ref,
            r.i_q_ref,
            r.v_alpha,
            r.v_beta,
            r.duty_a,
            r.duty_b,
            r.duty_c,
            r.nis,
            r.torque,
            r.load_torque,
            r.dc_voltage,
            r.rs,
            r.psi_f,
            r.rs_hat,
            r.psi_f_hat
        ))?;
    }
    w.finish()
}

/// The CSV of every pulse and short, streamed to the staged `pulses.csv`.
fn write_pulses(staging: &Staging, pulses: &[PulseRecord]) -> Result<(), String> {
    let mut w = staging.create("pulses.csv")?;
    w.write("t,kind,vector,duration,decay_time,i_a_meas,i_b_meas,i_c_meas,i_a,i_b,i_c\n")?;
    for p in pulses {
        let (m, i) = (p.measured, p.currents);
        let decay = p.decay_time.map_or_else(|| "NaN".to_string(), |d| format!("{d:.7}"));
        w.write(&format!(
            "{:.7},{},{},{:.7},{decay},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5}\n",
            p.t,
            p.kind.name(),
            p.kind.switches(),
            p.duration,
            m.a,
            m.b,
            m.c,
            i.a,
            i.b,
            i.c
        ))?;
    }
    w.finish()
}

/// The figure of `trace`, a run of `v`.
pub(crate) fn figure<'a>(v: &Validated, trace: &'a Trace) -> RunFigure<'a> {
    let outcome = Outcome::of(&trace.summary);
    RunFigure {
        trace,
        title: format!(
            "Scenario {}: {} (seed {}, {} s)",
            trace.summary.scenario,
            outcome.name(),
            v.drive.seed,
            v.scenario.duration
        ),
        limits: Limits {
            dc_voltage: v.drive.inverter.dc_voltage(),
            modulation_limit: v.drive.foc.modulation_limit,
            nis_limit: v.drive.monitor.nis_limit,
        },
    }
}

/// Stages the files of [`FILES`]: the time series, the figure and `json`, the summary.
pub(crate) fn write_outputs(
    staging: &Staging,
    v: &Validated,
    trace: &Trace,
    json: &str,
) -> Result<(), String> {
    write_data(staging, trace, json)?;
    let fig = figure(v, trace);
    staging.write_bytes("figure.png", &png(&fig)?)?;
    staging.write("figure.svg", &svg(&fig)?)
}

/// Stages the files of [`FILES`] but the figure: the time series and `json`, the summary.
pub(crate) fn write_data(staging: &Staging, trace: &Trace, json: &str) -> Result<(), String> {
    write_csv(staging, &trace.records)?;
    write_pulses(staging, &trace.pulses)?;
    staging.write("summary.json", json)
}
