//! What a run leaves behind: one [`Record`] per control period (the plant's truth beside the drive's
//! telemetry), every pulse and short the board applied ([`PulseRecord`]), the pulse tests, resistance
//! measurements and faults, and the [`Summary`] of the figures the docs report.

use pmsm_model::frames::Abc;
use pulse_position::{Polarity, SwitchVector};
use sensorless_drive::{FaultReason, PhaseKind};

use crate::scenario::Scenario;

/// Angle-error band (degrees electrical) inside which the estimate counts as converged.
pub const CONVERGENCE_BAND_DEG: f64 = 2.0;

/// One control period, at its sampling instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Record {
    /// Simulated time (s), detection included.
    pub t: f64,
    /// The drive's phase.
    pub phase: PhaseKind,
    /// True electrical angle (rad, `[0, 2π)`).
    pub theta: f64,
    /// Estimated electrical angle (rad, `[0, 2π)`).
    pub theta_hat: f64,
    /// Estimation error `θ̂ − θ`, wrapped to `[−π, π)` (rad).
    pub angle_error: f64,
    /// True speed (rpm, mechanical).
    pub speed_rpm: f64,
    /// Estimated speed (rpm).
    pub speed_hat_rpm: f64,
    /// Speed reference (rpm).
    pub speed_ref_rpm: f64,
    /// Measured iα, iβ (A).
    pub i_alpha_meas: f64,
    /// Measured iβ (A).
    pub i_beta_meas: f64,
    /// True iα (A).
    pub i_alpha: f64,
    /// True iβ (A).
    pub i_beta: f64,
    /// Largest true phase current since the previous record (A): the PWM ripple's extremes and the
    /// peaks of any pulse or short the board applied in between included.
    pub i_peak: f64,
    /// True id, iq (rotor frame of the true angle, A).
    pub i_d: f64,
    /// True iq (A).
    pub i_q: f64,
    /// Measured current in the estimated rotor frame: id (A).
    pub i_d_meas: f64,
    /// Measured iq in the estimated frame (A).
    pub i_q_meas: f64,
    /// iq reference (A).
    pub i_q_ref: f64,
    /// id reference (A).
    pub i_d_ref: f64,
    /// Commanded αβ voltage held over the coming sample: vα (V).
    pub v_alpha: f64,
    /// vβ (V).
    pub v_beta: f64,
    /// Duty of leg a.
    pub duty_a: f64,
    /// Duty of leg b.
    pub duty_b: f64,
    /// Duty of leg c.
    pub duty_c: f64,
    /// NIS of this sample's innovation.
    pub nis: f64,
    /// Electromagnetic torque of the plant (N m).
    pub torque: f64,
    /// Load torque applied (N m).
    pub load_torque: f64,
    /// DC-link voltage the board measured this sample (V).
    pub dc_voltage: f64,
    /// The plant's stator resistance (Ω): the motor's, times the scenario's drift (a phase opened by
    /// a fault aside).
    pub rs: f64,
    /// The plant's magnet flux (Wb): the motor's, times the scenario's drift.
    pub psi_f: f64,
    /// The estimator's `Rs` (Ω), NaN for one that does not learn it.
    pub rs_hat: f64,
    /// The estimator's `ψf` (Wb), NaN for one that does not learn it.
    pub psi_f_hat: f64,
}

/// A polarity verdict as every output of the project spells it (kebab-case, like
/// [`PhaseKind::name`] and [`FaultReason::name`]).
///
/// ```
/// use pulse_position::Polarity;
/// assert_eq!(sensorless_sim::trace::polarity_name(Polarity::AsEstimated), "as-estimated");
/// ```
pub const fn polarity_name(p: Polarity) -> &'static str {
    match p {
        Polarity::AsEstimated => "as-estimated",
        Polarity::Flipped => "flipped",
        Polarity::Ambiguous => "ambiguous",
    }
}

/// What the board applied for one [`PulseRecord`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PulseKind {
    /// A voltage pulse of the pulse test on this switch state (the drive's `Command::Pulse`).
    Pulse(SwitchVector),
    /// A short of the motion check: all lower switches on, the winding shorted from zero current (the
    /// drive's `Command::Short`).
    Short,
}

impl PulseKind {
    /// `pulse` or `short`, as every output writes it.
    pub const fn name(self) -> &'static str {
        match self {
            PulseKind::Pulse(_) => "pulse",
            PulseKind::Short => "short",
        }
    }

    /// The switch state applied: the pulse's vector, (000) for a short.
    ///
    /// ```
    /// use pulse_position::SwitchVector;
    /// use sensorless_sim::trace::PulseKind;
    /// assert_eq!(PulseKind::Pulse(SwitchVector::V100).switches(), "100");
    /// assert_eq!(PulseKind::Short.switches(), "000");
    /// ```
    pub fn switches(self) -> String {
        match self {
            PulseKind::Pulse(v) => v.to_string(),
            PulseKind::Short => "000".to_string(),
        }
    }
}

/// One pulse of a pulse test or one short of a motion check, as the board applied it: the runs of the
/// drive that no [`Record`] shows, since a whole test happens within one control period's service call.
///
/// ```
/// use sensorless_sim::{PulseKind, Scenario, SimConfig, run};
/// let mut s = Scenario::paper();
/// s.duration = 0.03;
/// let trace = run(&SimConfig::chbeb2009(), &s)?;
/// let detection = &trace.summary.detections[0];
/// let pulses: Vec<_> = trace.pulses.iter().filter(|p| matches!(p.kind, PulseKind::Pulse(_))).collect();
/// // Every pulse of the test is there, inside its time, after the motion check's shorts.
/// assert_eq!(pulses.len(), usize::from(detection.pulses));
/// assert!(pulses.iter().all(|p| p.t >= detection.t && p.t < detection.t + detection.test_time));
/// assert!(trace.pulses.iter().take_while(|p| p.kind == PulseKind::Short).count() > 0);
/// // The long (300 µs) pulses drive several times the current of the short (30 µs) ones.
/// let peak = |p: &&sensorless_sim::PulseRecord| p.currents.to_array().iter().fold(0.0f64, |m, i| m.max(i.abs()));
/// let (short, long): (Vec<_>, Vec<_>) = pulses.iter().partition(|p| p.duration < 1e-4);
/// assert!(long.iter().map(peak).fold(f64::MAX, f64::min) > 3.0 * short.iter().map(peak).fold(0.0, f64::max));
/// # Ok::<(), sensorless_sim::SimError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PulseRecord {
    /// When it started (s, plant time).
    pub t: f64,
    /// A pulse on a vector, or a short.
    pub kind: PulseKind,
    /// How long it was applied (s).
    pub duration: f64,
    /// The phase currents the drive was handed at its end (A): read through the test's sensor stream.
    pub measured: Abc<f64>,
    /// The true phase currents at its end (A).
    pub currents: Abc<f64>,
    /// How long the current then took to decay (s); `None` when the decay failed.
    pub decay_time: Option<f64>,
}

/// How a start found the rotor angle at standstill.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DetectionMethod {
    /// The pulse test read it from the saliency.
    PulseTest,
    /// The alignment start set it: the motor has no saliency to read it from
    /// ([`sensorless_drive::align`]).
    Alignment,
}

impl DetectionMethod {
    /// What every output of the project writes for it.
    pub const fn name(self) -> &'static str {
        match self {
            DetectionMethod::PulseTest => "pulse test",
            DetectionMethod::Alignment => "alignment (no saliency)",
        }
    }
}

/// The outcome of one pulse test, or of one alignment start in its place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionSummary {
    /// When it started (s).
    pub t: f64,
    /// True rotor angle during the test (rad, at its start).
    pub true_angle: f64,
    /// True rotor speed at its start (rpm).
    pub speed_rpm: f64,
    /// How the angle was found.
    pub method: DetectionMethod,
    /// θ modulo π (rad).
    pub angle_mod_pi: f64,
    /// Full angle (rad), `None` when the polarity was ambiguous.
    pub angle: Option<f64>,
    /// Error of the full angle, wrapped (degrees electrical).
    pub error_deg: Option<f64>,
    /// The polarity verdict.
    pub polarity: Polarity,
    /// Mean polarity margin.
    pub margin: f64,
    /// Standard deviation used to seed the EKF (degrees).
    pub seed_sigma_deg: Option<f64>,
    /// Pulses applied.
    pub pulses: u16,
    /// Test duration, decays included (s).
    pub test_time: f64,
    /// Largest rotor movement during the test (degrees mechanical); an alignment turns the rotor by
    /// design.
    pub rotor_movement_mech_deg: f64,
    /// For an alignment, whether the rotor was still at the end of its hold; `None` for a pulse test.
    pub alignment_settled: Option<bool>,
    /// Errors of the `Ld` and `Lq` the drive believes after the test against the plant's (%): the
    /// told ones, or the blend with those the pulse test measured (`DriveSettings::inductances`).
    pub inductance_errors_pct: (f64, f64),
}

/// The outcome of one standstill resistance measurement ([`sensorless_drive::commission`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommissioningSummary {
    /// When it started (s).
    pub t: f64,
    /// The measured resistance (Ω), `None` if the measurement faulted.
    pub rs: Option<f64>,
    /// The EKF's resistance before the measurement (Ω): the motor's, scaled by the scenario's mismatch.
    pub model_rs: f64,
    /// Time it took, discharge included (s).
    pub duration: f64,
    /// Largest rotor movement from the angle at its start (degrees mechanical).
    pub rotor_movement_mech_deg: f64,
}

/// The outcome of one motion check (before every start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CatchSummary {
    /// When it ended (s).
    pub t: f64,
    /// What it found: `at-rest`, `turning` or `unreadable`.
    pub verdict: &'static str,
    /// True speed then (rpm).
    pub speed_rpm: f64,
    /// The speed it found (rpm; for `unreadable` the size of the current's suggestion, unsigned).
    pub speed_found_rpm: Option<f64>,
    /// For a caught rotor: the error of the seed (the angle found, advanced to the seed's instant)
    /// against the truth then (degrees electrical).
    pub angle_error_deg: Option<f64>,
}

/// A fault during the run.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultRecord {
    /// When (s).
    pub t: f64,
    /// Why.
    pub reason: FaultReason<f64>,
}

/// The figures of a run (plain fields).
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// When the closed loop started (s), if it did.
    pub run_start: Option<f64>,
    /// Time from the last seed (after a restart: the re-seed) until the angle error stays within
    /// [`CONVERGENCE_BAND_DEG`] to the end (s); `None` if it is outside at the end.
    pub convergence_time: Option<f64>,
    /// Largest |angle error| in the first 20 ms after the last seed (degrees electrical).
    pub initial_max_error_deg: Option<f64>,
    /// Mean angle error over the steady window (degrees electrical).
    pub angle_error_mean_deg: Option<f64>,
    /// Standard deviation of the angle error over the steady window (degrees electrical).
    pub angle_error_std_deg: Option<f64>,
    /// Mean speed over the steady window (rpm).
    pub speed_mean_rpm: Option<f64>,
    /// RMS of speed minus reference over the steady window (rpm).
    pub speed_error_rms_rpm: Option<f64>,
    /// Mean of estimated minus true speed over the steady window (rpm).
    pub speed_estimate_bias_rpm: Option<f64>,
    /// Largest excursion against the commanded direction (the sign of the speed reference): how far the
    /// rotor fell behind the furthest point it had reached that way (degrees mechanical).
    pub max_backward_mech_deg: f64,
    /// Every movement against the commanded direction added up (degrees mechanical).
    pub backward_travel_mech_deg: f64,
    /// [`max_backward_mech_deg`](Self::max_backward_mech_deg) up to the first fault: how far the rotor
    /// turned the wrong way before the drive noticed (degrees mechanical).
    pub backward_before_fault_mech_deg: f64,
    /// Largest true phase current of the whole run, probe pulses and PWM ripple included (A).
    pub peak_current: f64,
    /// Speed at the end (rpm).
    pub final_speed_rpm: f64,
    /// Estimated speed at the end (rpm).
    pub final_speed_hat_rpm: f64,
    /// Mean NIS over the steady window.
    pub nis_mean: Option<f64>,
    /// Every motion check.
    pub catches: Vec<CatchSummary>,
    /// Every pulse test.
    pub detections: Vec<DetectionSummary>,
    /// Every resistance measurement (none unless [`SimConfig::commission_resistance`](crate::SimConfig::commission_resistance) is set).
    pub commissionings: Vec<CommissioningSummary>,
    /// Every fault.
    pub faults: Vec<FaultRecord>,
    /// Phase at the end.
    pub final_phase: PhaseKind,
    /// The samples the estimator took again with a jump of the load (`sensorless_drive::adaptive`,
    /// *A load that jumps*); `None` for an estimator that does not test for them.
    pub load_jumps: Option<u32>,
}

/// Everything a run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Control period (s).
    pub sample_time: f64,
    /// One record per control period.
    pub records: Vec<Record>,
    /// Every pulse and short the board applied, in order (motion checks and pulse tests).
    pub pulses: Vec<PulseRecord>,
    /// The figures.
    pub summary: Summary,
}

/// What happened besides the control periods.
#[derive(Debug, Default)]
pub(crate) struct Events {
    pub(crate) catches: Vec<CatchSummary>,
    pub(crate) detections: Vec<DetectionSummary>,
    pub(crate) commissionings: Vec<CommissioningSummary>,
    pub(crate) faults: Vec<FaultRecord>,
}

pub(crate) fn summarise(
    scenario: &Scenario,
    records: &[Record],
    run_start: Option<f64>,
    seed_time: Option<f64>,
    (max_backward_mech_deg, backward_travel_mech_deg, backward_before_fault_mech_deg): (f64, f64, f64),
    events: Events,
    phase: PhaseKind,
) -> Summary {
    let band = CONVERGENCE_BAND_DEG.to_radians();
    let running = |r: &&Record| r.phase == PhaseKind::Run;
    let convergence_time = seed_time.and_then(|t0| {
        // Only the run since the last seed: an earlier run (before a fault) says nothing of this one.
        let run: Vec<&Record> = records.iter().filter(running).filter(|r| r.t >= t0).collect();
        let last_out = run.iter().rposition(|r| r.angle_error.abs() >= band);
        match last_out {
            None => run.first().map(|r| r.t - t0),
            Some(k) if k + 1 < run.len() => Some(run[k + 1].t - t0),
            Some(_) => None,
        }
    });
    let initial_max_error_deg = seed_time.map(|t0| {
        records
            .iter()
            .filter(|r| r.t >= t0 && r.t < t0 + 0.02)
            .map(|r| r.angle_error.abs().to_degrees())
            .fold(0.0, f64::max)
    });
    let window: Vec<&Record> = match (scenario.steady_window, run_start) {
        (Some((a, b)), Some(t0)) => {
            records.iter().filter(running).filter(|r| r.t - t0 >= a && r.t - t0 <= b).collect()
        }
        _ => Vec::new(),
    };
    let stat = |f: &dyn Fn(&Record) -> f64| -> Option<(f64, f64)> {
        if window.is_empty() {
            return None;
        }
        let n = window.len() as f64;
        let mean = window.iter().map(|r| f(r)).sum::<f64>() / n;
        let var = window.iter().map(|r| (f(r) - mean).powi(2)).sum::<f64>() / n;
        Some((mean, var.sqrt()))
    };
    let angle = stat(&|r| r.angle_error.to_degrees());
    let last = records.last();
    Summary {
        scenario: scenario.name.clone(),
        run_start,
        convergence_time,
        initial_max_error_deg,
        angle_error_mean_deg: angle.map(|a| a.0),
        angle_error_std_deg: angle.map(|a| a.1),
        speed_mean_rpm: stat(&|r| r.speed_rpm).map(|s| s.0),
        speed_error_rms_rpm: stat(&|r| (r.speed_rpm - r.speed_ref_rpm).powi(2)).map(|s| s.0.sqrt()),
        speed_estimate_bias_rpm: stat(&|r| r.speed_hat_rpm - r.speed_rpm).map(|s| s.0),
        max_backward_mech_deg,
        backward_travel_mech_deg,
        backward_before_fault_mech_deg,
        peak_current: records.iter().map(|r| r.i_peak).fold(0.0, f64::max),
        final_speed_rpm: last.map_or(0.0, |r| r.speed_rpm),
        final_speed_hat_rpm: last.map_or(0.0, |r| r.speed_hat_rpm),
        nis_mean: stat(&|r| r.nis).map(|s| s.0),
        catches: events.catches,
        detections: events.detections,
        commissionings: events.commissionings,
        faults: events.faults,
        final_phase: phase,
        load_jumps: None,
    }
}

impl Trace {
    /// Records in [`PhaseKind::Run`] whose time since the closed-loop start is in `[from, to]`.
    pub fn window(&self, from: f64, to: f64) -> impl Iterator<Item = &Record> {
        let t0 = self.summary.run_start.unwrap_or(0.0);
        self.records.iter().filter(move |r| r.phase == PhaseKind::Run && r.t - t0 >= from && r.t - t0 <= to)
    }
}
