//! `detect`: the initial-position detector swept over rotor angle, current noise and magnetic model on
//! the simulated motor, and `tables`: the verified detection table.
//!
//! Each detection runs on a fresh locked-rotor simulator behind the detector's probe trait, with the
//! configured current sensor (noise seeded per trial, so a sweep is reproducible).

use crate::config::{Config, Magnetics, Validated};
use crate::output::{Progress, Staging, polarity_name};
use crate::plot::{Series, line_chart};
use crate::source::ConfigError;
use crate::work::{self, Work};
use pmsm_model::magnetics::{CHBEB2009_B, Linear, MagneticModel, SATURATION_EXPONENT, SaturatingD};
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::SimProbe;
use pulse_position::{Detector, Polarity};
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The files `detect` writes into its output directory.
pub(crate) const FILES: &[&str] = &["detection.csv", "detection_error.svg", "detection_summary.json"];

/// Sweep settings from the command line.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct SweepArgs {
    pub(crate) step_deg: f64,
    pub(crate) noise_ma: Vec<f64>,
    pub(crate) trials: u32,
    pub(crate) models: Vec<Magnetics>,
    #[serde(skip)]
    pub(crate) threads: usize,
}

/// One detection of the sweep.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Row {
    theta_deg: f64,
    noise_ma: f64,
    model: &'static str,
    trial: u32,
    estimate_mod180_deg: f64,
    error_mod180_deg: f64,
    polarity: &'static str,
    polarity_correct: bool,
    margin: f64,
    test_time_ms: f64,
}

/// Figures per (model, noise level).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct SweepSummary {
    model: &'static str,
    noise_ma: f64,
    detections: usize,
    failed: usize,
    max_error_mod180_deg: f64,
    rms_error_mod180_deg: f64,
    fraction_error_above_15_deg: f64,
    wrong_polarity: usize,
    ambiguous: usize,
    max_test_time_ms: f64,
}

/// The rotor angles of the sweep (degrees), `[0, 360)` in steps of `step_deg`.
fn angle_count(step_deg: f64) -> f64 {
    (360.0 / step_deg - 1e-9).ceil()
}

/// The work of the sweep, checked against the limits before anything is allocated.
pub(crate) fn plan(cfg: &Validated, args: &SweepArgs) -> Result<Work, String> {
    let tests = args.models.len() as f64
        * args.noise_ma.len() as f64
        * angle_count(args.step_deg)
        * f64::from(args.trials);
    work::sweep(tests, &cfg.drive.detector, cfg.drive.plant.max_substep)
}

fn detect_once<M: MagneticModel<f64>>(
    cfg: &Validated,
    detector: &Detector<f64>,
    mag: M,
    theta: f64,
    sensor: CurrentSensorSpec<f64>,
    seed: u64,
) -> Option<(f64, Polarity, f64, f64)> {
    let d = &cfg.drive;
    let mut sim = Simulator::new(d.motor, mag, RotorMode::Locked);
    sim.set_max_substep(d.plant.max_substep);
    sim.set_angle(theta);
    let sensor = CurrentSensor::new(sensor, seed).ok()?;
    let mut probe = SimProbe::new(sim, d.inverter.dc_voltage()).with_sensor(sensor);
    let r = detector.detect(&mut probe).ok()?;
    Some((r.angle_mod_pi, r.polarity.polarity, r.polarity.margin, r.test_time))
}

/// The saturating plant of the configured motor, as the run's plant builds it.
fn saturating_plant(cfg: &Validated) -> Result<SaturatingD<f64>, ConfigError> {
    SaturatingD::with_ld_and_b(&cfg.drive.motor, CHBEB2009_B, SATURATION_EXPONENT).map_err(|e| {
        cfg.origins.locate(cfg.effective.rejected(e.within("motor").into()), |k| cfg.effective.shown(k))
    })
}

/// Runs the sweep (planned by [`plan`]) on `threads` threads and returns the rows in a deterministic
/// order; `None` for a detection that failed.
pub(crate) fn sweep(cfg: &Validated, args: &SweepArgs) -> Result<Vec<Option<Row>>, String> {
    let detector = Detector::new(cfg.drive.detector).map_err(|e| e.to_string())?;
    let saturating = if args.models.contains(&Magnetics::Saturating) {
        Some(saturating_plant(cfg).map_err(|e| e.to_string())?)
    } else {
        None
    };
    let angles: Vec<f64> =
        (0..angle_count(args.step_deg) as usize).map(|k| k as f64 * args.step_deg).collect();
    let mut jobs = Vec::new();
    for &model in &args.models {
        for &noise in &args.noise_ma {
            for &a in &angles {
                for trial in 0..args.trials {
                    jobs.push((model, noise, a, trial));
                }
            }
        }
    }
    let next = AtomicUsize::new(0);
    let progress = Progress::new("detect", jobs.len());
    let mut results: Vec<Option<Row>> = vec![None; jobs.len()];
    let chunks: Vec<Vec<(usize, Option<Row>)>> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..args.threads.max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&(model, noise, deg, trial)) = jobs.get(k) else { break };
                        let theta = deg.to_radians();
                        let sensor = CurrentSensorSpec { noise_rms: noise * 1e-3, ..cfg.drive.sensor };
                        // The same noise for a test whichever models the sweep compares.
                        let same_test = k % (jobs.len() / args.models.len()).max(1);
                        let seed = cfg.drive.seed ^ (same_test as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
                        let r = match (model, saturating) {
                            (Magnetics::Saturating, Some(m)) => {
                                detect_once(cfg, &detector, m, theta, sensor, seed)
                            }
                            _ => detect_once(
                                cfg,
                                &detector,
                                Linear::new(&cfg.drive.motor),
                                theta,
                                sensor,
                                seed,
                            ),
                        };
                        out.push((
                            k,
                            r.map(|(est, pol, margin, time)| {
                                row(deg, noise, model, trial, est, pol, margin, time)
                            }),
                        ));
                        progress.tick();
                    }
                    out
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().unwrap_or_default()).collect()
    });
    progress.finish();
    for (k, r) in chunks.into_iter().flatten() {
        results[k] = r;
    }
    Ok(results)
}

#[allow(clippy::too_many_arguments)]
fn row(
    deg: f64,
    noise: f64,
    model: Magnetics,
    trial: u32,
    est: f64,
    pol: Polarity,
    margin: f64,
    time: f64,
) -> Row {
    let est_deg = est.to_degrees();
    // Error modulo 180°, in (−90°, 90°].
    let err = (est_deg - deg + 90.0).rem_euclid(180.0) - 90.0;
    // The true polarity: is the magnet north within 90° of the estimate θ̂ (mod 360)?
    let true_flipped = ((deg - est_deg).rem_euclid(360.0) - 180.0).abs() < 90.0;
    let correct = match pol {
        Polarity::AsEstimated => !true_flipped,
        Polarity::Flipped => true_flipped,
        Polarity::Ambiguous => false,
    };
    Row {
        theta_deg: deg,
        noise_ma: noise,
        model: model.name(),
        trial,
        estimate_mod180_deg: est_deg,
        error_mod180_deg: err,
        polarity: polarity_name(pol),
        polarity_correct: correct,
        margin,
        test_time_ms: time * 1e3,
    }
}

/// Figures per (model, noise) group.
fn summarise(args: &SweepArgs, rows: &[Option<Row>]) -> Vec<SweepSummary> {
    let mut out = Vec::new();
    let per_group = rows.len() / (args.models.len() * args.noise_ma.len()).max(1);
    for (g, chunk) in rows.chunks(per_group.max(1)).enumerate() {
        let model = args.models[g / args.noise_ma.len()];
        let noise = args.noise_ma[g % args.noise_ma.len()];
        let ok: Vec<&Row> = chunk.iter().flatten().collect();
        let n = ok.len().max(1) as f64;
        out.push(SweepSummary {
            model: model.name(),
            noise_ma: noise,
            detections: chunk.len(),
            failed: chunk.len() - ok.len(),
            max_error_mod180_deg: ok.iter().map(|r| r.error_mod180_deg.abs()).fold(0.0, f64::max),
            rms_error_mod180_deg: (ok.iter().map(|r| r.error_mod180_deg.powi(2)).sum::<f64>() / n).sqrt(),
            fraction_error_above_15_deg: ok.iter().filter(|r| r.error_mod180_deg.abs() > 15.0).count() as f64
                / n,
            wrong_polarity: ok.iter().filter(|r| r.polarity != "ambiguous" && !r.polarity_correct).count(),
            ambiguous: ok.iter().filter(|r| r.polarity == "ambiguous").count(),
            max_test_time_ms: ok.iter().map(|r| r.test_time_ms).fold(0.0, f64::max),
        });
    }
    out
}

/// The JSON summary of a sweep: the figures per group and what produced them.
#[derive(Serialize)]
pub(crate) struct DetectJson<'a> {
    program: &'static str,
    version: &'static str,
    seed: u64,
    /// Detections that found no angle: the drive could not have started from them.
    failed: usize,
    sweep: &'a SweepArgs,
    groups: Vec<SweepSummary>,
    work: Work,
    configuration: &'a Config,
}

/// The summary of the sweep `rows` of `cfg` with `args`.
pub(crate) fn summary<'a>(
    cfg: &'a Validated,
    args: &'a SweepArgs,
    work: Work,
    rows: &[Option<Row>],
) -> DetectJson<'a> {
    DetectJson {
        program: env!("CARGO_PKG_NAME"),
        version: env!("CARGO_PKG_VERSION"),
        seed: cfg.drive.seed,
        failed: rows.iter().filter(|r| r.is_none()).count(),
        sweep: args,
        groups: summarise(args, rows),
        work,
        configuration: &cfg.effective,
    }
}

impl DetectJson<'_> {
    /// Whether every detection found an angle.
    pub(crate) fn all_detected(&self) -> bool {
        self.failed == 0
    }
}

/// Stages the files of [`FILES`]: the rows, the error plot and `json`, the summary.
pub(crate) fn write_outputs(
    staging: &Staging,
    args: &SweepArgs,
    rows: &[Option<Row>],
    json: &str,
) -> Result<(), String> {
    let mut csv = String::from(
        "theta_deg,noise_ma,model,trial,estimate_mod180_deg,error_mod180_deg,polarity,polarity_correct,margin,test_time_ms\n",
    );
    for r in rows.iter().flatten() {
        csv.push_str(&format!(
            "{},{},{},{},{:.4},{:.4},{},{},{:.5},{:.4}\n",
            r.theta_deg,
            r.noise_ma,
            r.model,
            r.trial,
            r.estimate_mod180_deg,
            r.error_mod180_deg,
            r.polarity,
            r.polarity_correct,
            r.margin,
            r.test_time_ms
        ));
    }
    staging.write("detection.csv", &csv)?;
    let mut series = Vec::new();
    let names: Vec<String> = args
        .models
        .iter()
        .flat_map(|m| args.noise_ma.iter().map(move |n| format!("{} {n} mA", m.name())))
        .collect();
    for (g, name) in names.iter().enumerate() {
        let model = args.models[g / args.noise_ma.len()].name();
        let noise = args.noise_ma[g % args.noise_ma.len()];
        // Worst error over the trials at each angle.
        let mut worst: std::collections::BTreeMap<i64, f64> = std::collections::BTreeMap::new();
        for r in rows.iter().flatten().filter(|r| r.model == model && r.noise_ma == noise) {
            let e = worst.entry((r.theta_deg * 1000.0).round() as i64).or_insert(0.0);
            *e = e.max(r.error_mod180_deg.abs());
        }
        series
            .push(Series { name, points: worst.into_iter().map(|(k, v)| (k as f64 / 1000.0, v)).collect() });
    }
    let svg = line_chart(
        "Initial position: worst error (mod 180°) over the trials",
        "rotor angle θ (electrical degrees)",
        "|error| (electrical degrees)",
        &series,
    );
    staging.write("detection_error.svg", &svg)?;
    staging.write("detection_summary.json", json)
}

/// The verified table as Markdown.
pub(crate) fn table_markdown() -> String {
    use pulse_position::Phase;
    use pulse_position::table::{Condition, SECTOR_TABLE};
    let ph = |p: &Phase| match p {
        Phase::A => "a",
        Phase::B => "b",
        Phase::C => "c",
    };
    let cond = |c: &Condition| match c {
        Condition::Greater(x, y) => format!("ΔI{} > ΔI{}", ph(x), ph(y)),
        Condition::Positive(x) => format!("ΔI{} > 0", ph(x)),
        Condition::Negative(x) => format!("ΔI{} < 0", ph(x)),
    };
    let mut s = String::from(
        "Verified detection table: θ modulo 180° from the short-pulse peak deviations\n\
         ΔIk = Ik − I0 (I0 = mean of the three phase-axis peaks). Exactly one row holds inside each sector.\n\n\
         | θ (degrees)        | condition 1 | condition 2 | condition 3 |\n\
         |--------------------|-------------|-------------|-------------|\n",
    );
    for r in &SECTOR_TABLE {
        let label = format!("{}-{} or {}-{}", r.from_deg, r.to_deg, r.from_deg + 180, r.to_deg + 180);
        s.push_str(&format!(
            "| {label:<18} | {:<11} | {:<11} | {:<11} |\n",
            cond(&r.conditions[0]),
            cond(&r.conditions[1]),
            cond(&r.conditions[2])
        ));
    }
    s
}
