//! `detect`: the initial-position detector swept over rotor angle, current noise and magnetic model on
//! the simulated motor, and `tables`: the verified detection table.
//!
//! Each detection runs on a locked-rotor simulator behind the detector's probe trait, with the
//! configured current sensor (noise seeded per trial, so a sweep is reproducible); the tests at one
//! angle share one simulation of the plant, which their sensors read differently (see `Plant`).

use crate::config::{Config, Magnetics, Validated};
use crate::figures::detect::{DetectionFigure, Group};
use crate::figures::{png, svg};
use crate::output::{Progress, Staging, polarity_name};
use crate::source::ConfigError;
use crate::work::{self, Work};
use pmsm_model::frames::Abc;
use pmsm_model::magnetics::{CHBEB2009_B, Linear, MagneticModel, SATURATION_EXPONENT, SaturatingD};
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::{SimProbe, SimProbeError};
use pulse_position::{Detection, Detector, PhaseCurrents, Polarity, Probe, SwitchVector};
use sensorless_sim::sweep::parallel_map_on;
use serde::Serialize;

/// The files `detect` writes into its output directory.
pub(crate) const FILES: &[&str] =
    &["detection.csv", "detection_error.png", "detection_error.svg", "detection_summary.json"];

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

/// The work of the sweep, checked against the limits before anything is allocated: one plant
/// simulated per model and angle (see [`Plant`]), every noise level and trial there a test.
pub(crate) fn plan(cfg: &Validated, args: &SweepArgs) -> Result<Work, String> {
    let plants = args.models.len() as f64 * angle_count(args.step_deg);
    let tests = plants * args.noise_ma.len() as f64 * f64::from(args.trials);
    work::sweep(tests, plants, &cfg.drive.detector, cfg.drive.plant.max_substep)
}

/// A request of a pulse test, as the probe received it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Request {
    Pulse(SwitchVector, f64),
    Short(f64),
    Decay(f64),
}

/// The plant's answer to a [`Request`]: the exact phase currents after a pulse or short, the time a
/// decay took.
#[derive(Debug, Clone, Copy)]
enum Answer {
    Currents(PhaseCurrents<f64>),
    Waited(f64),
}

fn apply<M: MagneticModel<f64>>(
    probe: &mut SimProbe<f64, M>,
    request: Request,
) -> Result<Answer, SimProbeError> {
    match request {
        Request::Pulse(vector, duration) => probe.pulse(vector, duration).map(Answer::Currents),
        Request::Short(duration) => probe.short(duration).map(Answer::Currents),
        Request::Decay(timeout) => probe.decay(timeout).map(Answer::Waited),
    }
}

/// The locked motor at one angle, simulated once for all the tests there.
///
/// The simulated probe brings its currents back to zero on the true currents, never on the sensor's
/// readings, and every test asks for the same pulses in the same order (one that fails stops early; none
/// branches), so the plant answers every trial and noise level alike: only the readings differ. The
/// plant keeps its answers in order; a test replays them through its own sensor, which draws its noise
/// in the same order as on a live probe, so each row is bit for bit that of a fresh simulation
/// (`tests::replayed_rows_are_those_of_fresh_simulations`). A test that asks for more than the log
/// holds extends it on the simulator, which has applied exactly the logged requests; one that asks for
/// something else at some place gets a simulation of its own.
struct Plant<M> {
    /// The simulator as every test starts it.
    fresh: SimProbe<f64, M>,
    /// The simulator after the logged requests.
    probe: SimProbe<f64, M>,
    log: Vec<(Request, Result<Answer, SimProbeError>)>,
}

impl<M: MagneticModel<f64> + Clone> Plant<M> {
    fn new(cfg: &Validated, mag: M, theta: f64) -> Self {
        let d = &cfg.drive;
        let mut sim = Simulator::new(d.motor, mag, RotorMode::Locked);
        sim.set_max_substep(d.plant.max_substep);
        sim.set_angle(theta);
        let fresh = SimProbe::new(sim, d.inverter.dc_voltage());
        Self { probe: fresh.clone(), fresh, log: Vec::new() }
    }

    /// One test on this plant, read through `sensor`.
    fn trial(&mut self, sensor: CurrentSensor<f64>) -> Trial<'_, M> {
        Trial { plant: self, next: 0, sensor, own: None }
    }
}

/// One test's view of a [`Plant`].
struct Trial<'a, M> {
    plant: &'a mut Plant<M>,
    /// This test's requests so far, all of them the log's first ones (while `own` is `None`).
    next: usize,
    sensor: CurrentSensor<f64>,
    /// The simulation of a test that left the log.
    own: Option<SimProbe<f64, M>>,
}

impl<M: MagneticModel<f64> + Clone> Trial<'_, M> {
    fn answer(&mut self, request: Request) -> Result<Answer, SimProbeError> {
        if let Some(own) = &mut self.own {
            return apply(own, request);
        }
        let plant = &mut *self.plant;
        match plant.log.get(self.next) {
            Some(&(logged, answer)) if logged == request => {
                self.next += 1;
                answer
            }
            Some(_) => {
                let mut own = plant.fresh.clone();
                for &(logged, _) in &plant.log[..self.next] {
                    // The same answers as logged: the same simulator, the same requests.
                    let _ = apply(&mut own, logged);
                }
                apply(self.own.insert(own), request)
            }
            None => {
                let answer = apply(&mut plant.probe, request);
                plant.log.push((request, answer));
                self.next += 1;
                answer
            }
        }
    }

    /// The currents answered to `request` as this test's sensor reads them.
    fn read(&mut self, request: Request) -> Result<PhaseCurrents<f64>, SimProbeError> {
        match self.answer(request)? {
            Answer::Currents(i) => {
                let m = self.sensor.measure(Abc::new(i.a, i.b, i.c));
                Ok(PhaseCurrents::new(m.a, m.b, m.c))
            }
            Answer::Waited(_) => unreachable!("pulses and shorts are answered with currents"),
        }
    }
}

impl<M: MagneticModel<f64> + Clone> Probe<f64> for Trial<'_, M> {
    type Error = SimProbeError;

    fn pulse(&mut self, vector: SwitchVector, duration: f64) -> Result<PhaseCurrents<f64>, SimProbeError> {
        self.read(Request::Pulse(vector, duration))
    }

    fn short(&mut self, duration: f64) -> Result<PhaseCurrents<f64>, SimProbeError> {
        self.read(Request::Short(duration))
    }

    fn decay(&mut self, timeout: f64) -> Result<f64, SimProbeError> {
        match self.answer(Request::Decay(timeout))? {
            Answer::Waited(t) => Ok(t),
            Answer::Currents(_) => unreachable!("decays are answered with the time they took"),
        }
    }
}

/// The saturating plant of the configured motor, as the run's plant builds it.
fn saturating_plant(cfg: &Validated) -> Result<SaturatingD<f64>, ConfigError> {
    SaturatingD::with_ld_and_b(&cfg.drive.motor, CHBEB2009_B, SATURATION_EXPONENT).map_err(|e| {
        cfg.origins.locate(cfg.effective.rejected(e.within("motor").into()), |k| cfg.effective.shown(k))
    })
}

/// Where one test of a sweep sits, and the seed of its sensor noise.
#[derive(Debug, Clone, Copy)]
struct Test {
    /// Its row's index among all of the sweep's rows.
    row: usize,
    noise_ma: f64,
    trial: u32,
    seed: u64,
}

/// The tests at angle `deg` of magnetic model `model` (plant `mag`), on one simulated plant.
fn tests_at<M: MagneticModel<f64> + Clone>(
    cfg: &Validated,
    detector: &Detector<f64>,
    (model, mag): (Magnetics, M),
    deg: f64,
    tests: &[Test],
    progress: &Progress,
) -> Vec<(usize, Option<Row>)> {
    let mut plant = Plant::new(cfg, mag, deg.to_radians());
    let mut rows = Vec::with_capacity(tests.len());
    for t in tests {
        let spec = CurrentSensorSpec { noise_rms: t.noise_ma * 1e-3, ..cfg.drive.sensor };
        let r = CurrentSensor::new(spec, t.seed).ok().and_then(|sensor| {
            let r = detector.detect(&mut plant.trial(sensor)).ok()?;
            Some(row(deg, model, t, &r))
        });
        rows.push((t.row, r));
        progress.tick();
    }
    rows
}

/// Runs the sweep (planned by [`plan`]) on `threads` threads and returns the rows in a deterministic
/// order; `None` for a detection that failed.
///
/// The rows are ordered by model, noise level, angle and trial. The work is one item per model and
/// angle (every noise level and trial there share one simulated plant, see [`Plant`]), handed out one
/// at a time so that both cores stay busy to the end.
pub(crate) fn sweep(cfg: &Validated, args: &SweepArgs) -> Result<Vec<Option<Row>>, String> {
    let detector = Detector::new(cfg.drive.detector).map_err(|e| e.to_string())?;
    let saturating = if args.models.contains(&Magnetics::Saturating) {
        Some(saturating_plant(cfg).map_err(|e| e.to_string())?)
    } else {
        None
    };
    let (items, total) = tests_by_plant(cfg, args);
    let progress = Progress::new("detect", total);
    let done = parallel_map_on(args.threads, &items, |(model, deg, tests)| match (model, saturating) {
        (Magnetics::Saturating, Some(m)) => tests_at(cfg, &detector, (*model, m), *deg, tests, &progress),
        _ => tests_at(cfg, &detector, (*model, Linear::new(&cfg.drive.motor)), *deg, tests, &progress),
    });
    progress.finish();
    let mut results: Vec<Option<Row>> = vec![None; total];
    for (k, r) in done.into_iter().flatten() {
        results[k] = r;
    }
    Ok(results)
}

/// The sweep's tests grouped by plant (model and angle, in degrees), and their number.
fn tests_by_plant(cfg: &Validated, args: &SweepArgs) -> (Vec<(Magnetics, f64, Vec<Test>)>, usize) {
    let angles: Vec<f64> =
        (0..angle_count(args.step_deg) as usize).map(|k| k as f64 * args.step_deg).collect();
    let trials = args.trials as usize;
    let per_model = args.noise_ma.len() * angles.len() * trials;
    let mut items = Vec::with_capacity(args.models.len() * angles.len());
    for (m, &model) in args.models.iter().enumerate() {
        for (a, &deg) in angles.iter().enumerate() {
            let mut tests = Vec::with_capacity(args.noise_ma.len() * trials);
            for (n, &noise_ma) in args.noise_ma.iter().enumerate() {
                for trial in 0..args.trials {
                    // The same noise for a test whichever models the sweep compares.
                    let same_test = (n * angles.len() + a) * trials + trial as usize;
                    let seed = cfg.drive.seed ^ (same_test as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
                    tests.push(Test { row: m * per_model + same_test, noise_ma, trial, seed });
                }
            }
            items.push((model, deg, tests));
        }
    }
    (items, args.models.len() * per_model)
}

#[allow(clippy::too_many_arguments)]
/// The row of test `t` at angle `deg` (model `model`) that gave detection `r`.
fn row(deg: f64, model: Magnetics, t: &Test, r: &Detection<f64>) -> Row {
    let (noise, trial, est, pol, margin, time) =
        (t.noise_ma, t.trial, r.angle_mod_pi, r.polarity.polarity, r.polarity.margin, r.test_time);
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
    let fig = figure(args, rows);
    staging.write_bytes("detection_error.png", &png(&fig)?)?;
    staging.write("detection_error.svg", &svg(&fig)?)?;
    staging.write("detection_summary.json", json)
}

/// The sweep's figure: per model and noise level, the worst error over the trials at each angle.
pub(crate) fn figure(args: &SweepArgs, rows: &[Option<Row>]) -> DetectionFigure {
    let mut groups = Vec::new();
    for &model in &args.models {
        for &noise in &args.noise_ma {
            let mut worst: std::collections::BTreeMap<i64, f64> = std::collections::BTreeMap::new();
            for r in rows.iter().flatten().filter(|r| r.model == model.name() && r.noise_ma == noise) {
                let e = worst.entry((r.theta_deg * 1000.0).round() as i64).or_insert(0.0);
                *e = e.max(r.error_mod180_deg.abs());
            }
            groups.push(Group {
                name: format!("{} {noise} mA", model.name()),
                points: worst.into_iter().map(|(k, v)| (k as f64 / 1000.0, v)).collect(),
            });
        }
    }
    let step = args.step_deg;
    DetectionFigure {
        title: format!(
            "Initial position: worst error (mod 180°) over {} trials per angle, every {step}°",
            args.trials
        ),
        groups,
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> Validated {
        crate::config::load(None, |_, _| {}).expect("the built-in configuration")
    }

    /// Every row of a sweep, each test replayed on its angle's shared plant, is bit for bit the row of a
    /// fresh simulation of that test with its sensor on the probe.
    #[test]
    fn replayed_rows_are_those_of_fresh_simulations() {
        let cfg = config();
        let args = SweepArgs {
            step_deg: 50.0,
            noise_ma: vec![0.0, 20.0, 50.0],
            trials: 3,
            models: vec![Magnetics::Saturating, Magnetics::Linear],
            threads: 2,
        };
        let rows = sweep(&cfg, &args).unwrap();
        let detector = Detector::new(cfg.drive.detector).unwrap();
        let (items, total) = tests_by_plant(&cfg, &args);
        assert_eq!(total, rows.len());
        let fresh = |model: Magnetics, deg: f64, t: &Test| {
            let theta = deg.to_radians();
            let sensor = CurrentSensor::new(
                CurrentSensorSpec { noise_rms: t.noise_ma * 1e-3, ..cfg.drive.sensor },
                t.seed,
            )
            .unwrap();
            let r = match model {
                Magnetics::Saturating => {
                    let mut probe =
                        Plant::new(&cfg, saturating_plant(&cfg).unwrap(), theta).fresh.with_sensor(sensor);
                    detector.detect(&mut probe)
                }
                _ => {
                    let mut probe =
                        Plant::new(&cfg, Linear::new(&cfg.drive.motor), theta).fresh.with_sensor(sensor);
                    detector.detect(&mut probe)
                }
            }
            .unwrap();
            row(deg, model, t, &r)
        };
        for (model, deg, tests) in &items {
            for t in tests {
                let replayed = rows[t.row].as_ref().expect("detected");
                assert_eq!(format!("{replayed:?}"), format!("{:?}", fresh(*model, *deg, t)));
            }
        }
    }

    /// A test that asks for what the log holds gets the logged answers, one that asks for more extends
    /// it, and one that asks for something else gets a simulation of its own: all three answer as a
    /// fresh simulator would.
    #[test]
    fn a_trial_answers_as_a_fresh_simulator_whatever_it_asks() {
        let cfg = config();
        let mut plant = Plant::new(&cfg, saturating_plant(&cfg).unwrap(), 1.0);
        let sequences = [
            vec![Request::Pulse(SwitchVector::V100, 30e-6), Request::Decay(2e-3)],
            vec![
                Request::Pulse(SwitchVector::V100, 30e-6),
                Request::Decay(2e-3),
                Request::Pulse(SwitchVector::V010, 300e-6),
                Request::Decay(2e-3),
            ],
            vec![Request::Pulse(SwitchVector::V100, 30e-6), Request::Short(50e-6), Request::Decay(2e-3)],
            vec![Request::Pulse(SwitchVector::V100, 30e-6), Request::Decay(1e-6)],
        ];
        for requests in &sequences {
            let sensor = CurrentSensor::new(CurrentSensorSpec::ideal(), 1).unwrap();
            let mut fresh = plant.fresh.clone();
            let mut trial = plant.trial(sensor);
            for &r in requests {
                let got = trial.answer(r).map(|a| format!("{a:?}"));
                assert_eq!(got, apply(&mut fresh, r).map(|a| format!("{a:?}")), "{r:?} of {requests:?}");
            }
        }
    }
}
