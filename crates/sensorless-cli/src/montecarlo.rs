//! `montecarlo`: one scenario run over many seeds of the sensor noise, and optionally over a grid of the
//! estimator's parameter errors (factors on its `Rs` and `ψf`, or on its `Ld` and `Lq`), on all cores;
//! written out as one CSV row per run, one CSV row per grid cell with the statistics over its seeds, a
//! figure (the seeds, or a heat map of the grid) and a JSON summary.
//!
//! The runs are independent, so they are the items of one parallel map over (cell, seed) pairs: a grid
//! of 30 cells of 20 seeds keeps every core busy to the end, where one item per cell would leave cores
//! idle behind the slowest cell. Each worker keeps one trace at a time and reduces it to its row at once,
//! so memory does not grow with the number of runs.

use crate::config::{Config, Preset, Validated};
use crate::figures::montecarlo::{CellView, HeatMap, SeedFigure, SeedPoint};
use crate::figures::{png, svg};
use crate::output::{Progress, Staging};
use crate::run::Outcome;
use crate::work::{self, Work};
use clap::ValueEnum;
use sensorless_drive::PhaseKind;
use sensorless_sim::sweep::{Statistics, parallel_map_on};
use sensorless_sim::{Mismatch, Trace};
use serde::Serialize;
use serde::ser::{SerializeMap, Serializer};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// The files `montecarlo` writes into its output directory.
pub(crate) const FILES: &[&str] =
    &["runs.csv", "cells.csv", "montecarlo.png", "montecarlo.svg", "montecarlo_summary.json"];

/// The grid's factors on the estimator's `Rs` unless `--rs` gives others.
pub(crate) const GRID_RS: &[f64] = &[0.7, 0.85, 1.0, 1.15, 1.3, 1.5];
/// The grid's factors on the estimator's `ψf` unless `--psi-f` gives others.
pub(crate) const GRID_PSI_F: &[f64] = &[0.9, 0.95, 1.0, 1.05, 1.1];
/// The grid's factors on the estimator's `Ld` unless `--ld` gives others.
pub(crate) const GRID_LD: &[f64] = &[0.9, 0.95, 1.0, 1.05, 1.1];
/// The grid's factors on the estimator's `Lq` unless `--lq` gives others.
pub(crate) const GRID_LQ: &[f64] = &[0.9, 0.95, 1.0, 1.05, 1.1];

/// What `--grid` sweeps besides the seeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum GridKind {
    /// The estimator's `Rs` and `ψf` factors (`--rs`, `--psi-f`).
    Mismatch,
    /// The estimator's `Ld` and `Lq` factors (`--ld`, `--lq`).
    Inductance,
}

/// One parameter of the estimator a grid axis scales.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Parameter {
    Rs,
    PsiF,
    Ld,
    Lq,
}

impl Parameter {
    /// The key of the parameter in the tables and the summary.
    fn key(self) -> &'static str {
        match self {
            Parameter::Rs => "rs",
            Parameter::PsiF => "psi_f",
            Parameter::Ld => "ld",
            Parameter::Lq => "lq",
        }
    }

    /// The command-line flag of the parameter's axis.
    fn flag(self) -> &'static str {
        match self {
            Parameter::Rs => "--rs",
            Parameter::PsiF => "--psi-f",
            Parameter::Ld => "--ld",
            Parameter::Lq => "--lq",
        }
    }

    /// The parameter's symbol, as figures and messages write it.
    fn symbol(self) -> &'static str {
        match self {
            Parameter::Rs => "Rs",
            Parameter::PsiF => "ψf",
            Parameter::Ld => "Ld",
            Parameter::Lq => "Lq",
        }
    }

    /// `m` with this parameter's factor set to `f`.
    fn set(self, m: Mismatch, f: f64) -> Mismatch {
        match self {
            Parameter::Rs => Mismatch { rs: f, ..m },
            Parameter::PsiF => Mismatch { psi_f: f, ..m },
            Parameter::Ld => Mismatch { ld: f, ..m },
            Parameter::Lq => Mismatch { lq: f, ..m },
        }
    }
}

impl GridKind {
    /// The name as the summary writes it.
    fn name(self) -> &'static str {
        match self {
            GridKind::Mismatch => "mismatch",
            GridKind::Inductance => "inductance",
        }
    }

    /// The parameters across and up the grid.
    fn axes(self) -> (Parameter, Parameter) {
        match self {
            GridKind::Mismatch => (Parameter::Rs, Parameter::PsiF),
            GridKind::Inductance => (Parameter::Ld, Parameter::Lq),
        }
    }
}

/// The command line of `montecarlo`.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct Args {
    /// Scenario preset; overrides `scenario.preset` of the configuration file (default: `paper`).
    #[arg(long, value_enum)]
    scenario: Option<Preset>,
    /// Number of seeds of the sensor noise, from `sensor.seed` on (seed, seed + 1, ...).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    seeds: u32,
    /// Worker threads (default: one per core). The results do not depend on it.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    threads: Option<u32>,
    /// Output directory (replaced whole by the new outputs).
    #[arg(long, default_value = "out/montecarlo")]
    out: PathBuf,
    /// Sweep a grid of the estimator's parameter errors as well: every cell over all the seeds.
    #[arg(long, value_enum)]
    grid: Option<GridKind>,
    /// The grid's factors on the estimator's Rs, comma separated (default 0.7,0.85,1,1.15,1.3,1.5);
    /// with `--grid mismatch`.
    #[arg(long, value_delimiter = ',', requires = "grid")]
    rs: Option<Vec<f64>>,
    /// The grid's factors on the estimator's ψf, comma separated (default 0.9,0.95,1,1.05,1.1); with
    /// `--grid mismatch`.
    #[arg(long = "psi-f", value_delimiter = ',', requires = "grid")]
    psi_f: Option<Vec<f64>>,
    /// The grid's factors on the estimator's Ld, comma separated (default 0.9,0.95,1,1.05,1.1); with
    /// `--grid inductance`.
    #[arg(long, value_delimiter = ',', requires = "grid")]
    ld: Option<Vec<f64>>,
    /// The grid's factors on the estimator's Lq, comma separated (default 0.9,0.95,1,1.05,1.1); with
    /// `--grid inductance`.
    #[arg(long, value_delimiter = ',', requires = "grid")]
    lq: Option<Vec<f64>>,
}

/// One cell of the campaign: the estimator's parameter errors its runs share.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cell {
    mismatch: Mismatch,
}

/// `m` as messages write it: every factor.
fn describe(m: &Mismatch) -> String {
    format!("Rs × {}, ψf × {}, Ld × {}, Lq × {}", m.rs, m.psi_f, m.ld, m.lq)
}

/// The figures reported per run, in the order of `runs.csv` and of each cell's statistics.
const FIGURES: [&str; 15] = [
    "angle_error_mean_deg",
    "angle_error_std_deg",
    "mean_abs_plus_2sigma_deg",
    "worst_angle_error_deg",
    "speed_error_rms_rpm",
    "speed_offset_rpm",
    "speed_estimate_bias_rpm",
    "nis_mean",
    "detection_error_deg",
    "max_backward_mech_deg",
    "convergence_time_s",
    "worst_through_zero_deg",
    "rs_error_end_pct",
    "psi_f_error_end_pct",
    "load_jumps",
];

/// The index of `mean_abs_plus_2sigma_deg` in [`FIGURES`].
const STEADY: usize = 2;
/// The index of `worst_angle_error_deg` in [`FIGURES`].
const WORST: usize = 3;

/// The figures of one run, as `runs.csv` writes them.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RunRow {
    cell: usize,
    mismatch: Mismatch,
    seed: u64,
    outcome: Outcome,
    started: bool,
    faults: usize,
    /// The first fault's kind (its stable kebab-case name).
    first_fault: Option<&'static str>,
    /// The values of [`FIGURES`], in order; `None` where the run has no such figure.
    figures: [Option<f64>; FIGURES.len()],
}

/// One figure's statistics over a cell's seeds that have it (a run that never reached the steady window
/// has no steady angle error): how many, their mean, the largest and the 95th percentile (nearest rank)
/// of their absolute values.
#[derive(Debug, Clone, Copy, Serialize)]
pub(crate) struct FigureStats {
    count: usize,
    mean: Option<f64>,
    worst: Option<f64>,
    p95: Option<f64>,
}

impl FigureStats {
    fn of(values: &[f64]) -> Self {
        let s = Statistics::of(values);
        Self {
            count: values.len(),
            mean: s.map(|s| s.mean),
            worst: s.map(|s| s.worst),
            p95: s.map(|s| s.p95),
        }
    }
}

/// The statistics of one cell over its seeds. Serialised with one key per figure of [`FIGURES`].
#[derive(Debug, Clone)]
pub(crate) struct CellJson {
    cell: usize,
    mismatch: Mismatch,
    runs: usize,
    /// Runs with at least one fault (whether or not the drive restarted and ran again).
    faulted: usize,
    /// Runs whose closed loop never started.
    not_started: usize,
    /// Runs that do not end in closed-loop control (the `run` outcome other than `running`).
    not_running: usize,
    /// The statistics of [`FIGURES`], in order.
    stats: [FigureStats; FIGURES.len()],
}

impl Serialize for CellJson {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let m = &self.mismatch;
        let mut map = serializer.serialize_map(Some(9 + FIGURES.len()))?;
        map.serialize_entry("cell", &self.cell)?;
        map.serialize_entry("rs", &m.rs)?;
        map.serialize_entry("psi_f", &m.psi_f)?;
        map.serialize_entry("ld", &m.ld)?;
        map.serialize_entry("lq", &m.lq)?;
        map.serialize_entry("runs", &self.runs)?;
        map.serialize_entry("faulted", &self.faulted)?;
        map.serialize_entry("not_started", &self.not_started)?;
        map.serialize_entry("not_running", &self.not_running)?;
        for (name, stats) in FIGURES.iter().zip(&self.stats) {
            map.serialize_entry(name, stats)?;
        }
        map.end()
    }
}

impl CellJson {
    fn of(cell: usize, mismatch: Mismatch, rows: &[&RunRow]) -> Self {
        let column = |k: usize| -> Vec<f64> { rows.iter().filter_map(|r| r.figures[k]).collect() };
        Self {
            cell,
            mismatch,
            runs: rows.len(),
            faulted: rows.iter().filter(|r| r.faults > 0).count(),
            not_started: rows.iter().filter(|r| !r.started).count(),
            not_running: rows.iter().filter(|r| r.outcome != Outcome::Running).count(),
            stats: std::array::from_fn(|k| FigureStats::of(&column(k))),
        }
    }
}

/// The seeds of the campaign.
#[derive(Debug, Clone, Copy, Serialize)]
struct SeedsJson {
    first: u64,
    count: u32,
}

/// The grid of the campaign (absent without `--grid`): its kind and the factors of its two axes,
/// serialised under the axes' parameter keys (`rs` and `psi_f`, or `ld` and `lq`).
#[derive(Debug, Clone)]
struct GridJson {
    kind: GridKind,
    across: Vec<f64>,
    up: Vec<f64>,
}

impl Serialize for GridJson {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let (x, y) = self.kind.axes();
        let mut map = serializer.serialize_map(Some(3))?;
        map.serialize_entry("kind", self.kind.name())?;
        map.serialize_entry(x.key(), &self.across)?;
        map.serialize_entry(y.key(), &self.up)?;
        map.end()
    }
}

/// The JSON summary of a campaign. Nothing in it depends on the threads or the machine, so the same
/// command gives the same text.
#[derive(Serialize)]
pub(crate) struct MonteCarloJson<'a> {
    program: &'static str,
    version: &'static str,
    scenario: String,
    seeds: SeedsJson,
    grid: Option<GridJson>,
    runs: usize,
    faulted: usize,
    not_started: usize,
    not_running: usize,
    cells: Vec<CellJson>,
    /// The work of the whole campaign.
    work: Work,
    configuration: &'a Config,
}

/// The factors of one grid axis from the command line, checked: finite, in (0, 10], no repeats.
fn axis(flag: &str, given: Option<Vec<f64>>, default: &[f64]) -> Result<Vec<f64>, String> {
    let values = given.unwrap_or_else(|| default.to_vec());
    if values.is_empty() || values.len() > 100 {
        return Err(format!("{flag}: needs 1 to 100 factors"));
    }
    for (k, &f) in values.iter().enumerate() {
        if !(f.is_finite() && f > 0.0 && f <= 10.0) {
            return Err(format!("{flag} = {f}: every factor must be in (0, 10]"));
        }
        if values[..k].contains(&f) {
            return Err(format!("{flag} = {f}: given twice"));
        }
    }
    Ok(values)
}

/// The cells of the campaign: the configured scenario's own mismatch without a grid; with one, every
/// factor across (outer) with every factor up (inner), the other two parameters' factors as configured.
fn cells(v: &Validated, grid: Option<&GridJson>) -> Vec<Cell> {
    let base = v.scenario.mismatch;
    match grid {
        None => vec![Cell { mismatch: base }],
        Some(g) => {
            let (x, y) = g.kind.axes();
            g.across
                .iter()
                .flat_map(|&a| g.up.iter().map(move |&u| Cell { mismatch: y.set(x.set(base, a), u) }))
                .collect()
        }
    }
}

/// The grid of `--grid kind` with the factors the command line gives, checked; the flags of the other
/// grid's axes are refused.
fn grid(kind: GridKind, args: &mut Args) -> Result<GridJson, String> {
    let (x, y) = kind.axes();
    let mut given = |p: Parameter| match p {
        Parameter::Rs => args.rs.take(),
        Parameter::PsiF => args.psi_f.take(),
        Parameter::Ld => args.ld.take(),
        Parameter::Lq => args.lq.take(),
    };
    let default = |p: Parameter| match p {
        Parameter::Rs => GRID_RS,
        Parameter::PsiF => GRID_PSI_F,
        Parameter::Ld => GRID_LD,
        Parameter::Lq => GRID_LQ,
    };
    let across = axis(x.flag(), given(x), default(x))?;
    let up = axis(y.flag(), given(y), default(y))?;
    for p in [Parameter::Rs, Parameter::PsiF, Parameter::Ld, Parameter::Lq] {
        if given(p).is_some() {
            return Err(format!(
                "{}: not an axis of --grid {} (its axes are {} and {})",
                p.flag(),
                kind.name(),
                x.flag(),
                y.flag()
            ));
        }
    }
    Ok(GridJson { kind, across, up })
}

/// The largest |angle error| in closed-loop control from the first start of the closed loop on (degrees
/// electrical): the transients of the start and of any restart included, the phases where the drive
/// does not control the motor on its estimate (fault, detection) left out.
fn worst_after_start(trace: &Trace) -> Option<f64> {
    let t0 = trace.summary.run_start?;
    Some(
        trace
            .records
            .iter()
            .filter(|r| r.phase == PhaseKind::Run && r.t >= t0)
            .map(|r| r.angle_error.abs().to_degrees())
            .fold(0.0, f64::max),
    )
}

/// The speed (rpm) below which the rotor counts as passing through zero.
const THROUGH_ZERO_RPM: f64 = 100.0;

/// The largest |angle error| (degrees) in closed-loop control while the rotor turns slower than
/// [`THROUGH_ZERO_RPM`], once it has turned faster: a reversal's or a catch's passage through zero,
/// not the start from standstill. `None` for a run that never comes back below that speed.
fn worst_through_zero(trace: &Trace) -> Option<f64> {
    let t0 = trace.summary.run_start?;
    let mut fast = false;
    let mut worst = None;
    for r in trace.records.iter().filter(|r| r.t >= t0) {
        let slow = r.speed_rpm.abs() < THROUGH_ZERO_RPM;
        fast |= !slow;
        if fast && slow && r.phase == PhaseKind::Run {
            worst = Some(f64::max(worst.unwrap_or(0.0), r.angle_error.abs().to_degrees()));
        }
    }
    worst
}

/// The estimator's last `Rs` and `ψf` against the plant's, in per cent: `(Rs, ψf)`; `None` for an
/// estimator that does not learn them.
fn learned_errors(trace: &Trace) -> (Option<f64>, Option<f64>) {
    let Some(r) = trace.records.last() else { return (None, None) };
    let pct = |hat: f64, truth: f64| (hat.is_finite() && truth > 0.0).then(|| 100.0 * (hat / truth - 1.0));
    (pct(r.rs_hat, r.rs), pct(r.psi_f_hat, r.psi_f))
}

/// The mean of speed minus reference over the steady window `window` (s from the start of the closed
/// loop), on the records the summary's steady figures use: the speed held, whatever the reference.
fn speed_offset(trace: &Trace, window: Option<(f64, f64)>) -> Option<f64> {
    let ((a, b), t0) = window.zip(trace.summary.run_start)?;
    let (sum, n) = trace
        .records
        .iter()
        .filter(|r| r.phase == PhaseKind::Run && r.t - t0 >= a && r.t - t0 <= b)
        .fold((0.0, 0usize), |(sum, n), r| (sum + (r.speed_rpm - r.speed_ref_rpm), n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// The row of `trace`, the run of `seed` in cell `cell` of a scenario with steady window `window`.
fn row(cell: usize, mismatch: Mismatch, seed: u64, window: Option<(f64, f64)>, trace: &Trace) -> RunRow {
    let s = &trace.summary;
    let steady = s.angle_error_mean_deg.zip(s.angle_error_std_deg);
    let (rs, psi_f) = learned_errors(trace);
    RunRow {
        cell,
        mismatch,
        seed,
        outcome: Outcome::of(s),
        started: s.run_start.is_some(),
        faults: s.faults.len(),
        first_fault: s.faults.first().map(|f| f.reason.name()),
        figures: [
            s.angle_error_mean_deg,
            s.angle_error_std_deg,
            steady.map(|(m, sd)| m.abs() + 2.0 * sd),
            worst_after_start(trace),
            s.speed_error_rms_rpm,
            speed_offset(trace, window),
            s.speed_estimate_bias_rpm,
            s.nis_mean,
            s.detections.first().and_then(|d| d.error_deg),
            Some(s.max_backward_mech_deg),
            s.convergence_time,
            worst_through_zero(trace),
            rs,
            psi_f,
            s.load_jumps.map(f64::from),
        ],
    }
}

/// `montecarlo`: checks the command line and the work, runs the campaign, writes the outputs and
/// prints the summary. Exit code 2 when some run does not end in closed-loop control.
pub(crate) fn main(path: Option<&PathBuf>, mut args: Args) -> Result<ExitCode, String> {
    let grid = match args.grid {
        None => None,
        Some(kind) => Some(grid(kind, &mut args)?),
    };
    let scenario = args.scenario;
    let v = crate::load(path, |c, origins| {
        if let Some(p) = scenario {
            c.scenario.preset = p;
            origins.set_by_flag("scenario.preset", "--scenario");
        }
    })?;
    let first = v.drive.seed;
    let count = args.seeds;
    // Seeds are written as TOML integers (i64) wherever a run records its configuration.
    if first.checked_add(u64::from(count) - 1).is_none_or(|last| last > i64::MAX as u64) {
        return Err(format!(
            "--seeds {count} from `sensor.seed` = {first}: the last seed would pass {}; lower `sensor.seed`",
            i64::MAX
        ));
    }
    if v.effective.controller.commission && grid.is_some() {
        return Err(
            "`controller.commission` with `--grid`: commissioning replaces the told values the grid \
                    makes wrong, so every cell would be the same; drop one of the two"
                .to_string(),
        );
    }
    let cells = cells(&v, grid.as_ref());
    // Every cell's estimator is checked before the first run, so that a factor the motor model refuses
    // costs nothing.
    for c in &cells {
        v.drive.drive_settings(&c.mismatch).map_err(|e| {
            format!("the grid cell {}: the estimator's motor is invalid: {e}", describe(&c.mismatch))
        })?;
    }
    let runs = cells.len() * count as usize;
    let work = work::campaign(runs as f64, &v.work)?;
    let staging = Staging::new(&args.out, FILES)?;
    let threads = args.threads.map_or_else(crate::threads, |t| t as usize);
    let started = Instant::now();
    let rows = campaign(&v, &cells, first, count, threads)?;
    let elapsed = started.elapsed().as_secs_f64();
    let summary = summary(&v, grid, SeedsJson { first, count }, &cells, work, &rows);
    let text = crate::json(&summary)?;
    write_outputs(&staging, &summary, &rows, &text)?;
    staging.commit()?;
    println!("{text}");
    eprintln!(
        "{runs} runs in {elapsed:.2} s on {} threads; wrote {} into {}",
        threads.min(runs),
        FILES.join(", "),
        args.out.display()
    );
    let uncovered = rows.iter().filter(|r| r.outcome == Outcome::Running && r.figures[0].is_none()).count();
    if uncovered > 0 {
        eprintln!(
            "note: {uncovered} of {runs} runs in control have no steady figures: they ended before their \
             steady window began (see `sensorless run` for the scenario.duration that covers it)"
        );
    }
    if summary.not_running == 0 {
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!(
        "{} of {runs} runs do not end in closed-loop control ({} faulted, {} never started)",
        summary.not_running, summary.faulted, summary.not_started
    );
    Ok(ExitCode::from(2))
}

/// Every (cell, seed) run on `threads` threads, its rows in cell then seed order.
fn campaign(
    v: &Validated,
    cells: &[Cell],
    first: u64,
    count: u32,
    threads: usize,
) -> Result<Vec<RunRow>, String> {
    let items: Vec<(usize, u64)> =
        (0..cells.len()).flat_map(|c| (0..u64::from(count)).map(move |k| (c, first + k))).collect();
    let progress = Progress::new("montecarlo", items.len());
    let window = v.scenario.steady_window;
    let done = parallel_map_on(threads, &items, |&(c, seed)| {
        let mismatch = cells[c].mismatch;
        let mut run = v.clone();
        run.drive.seed = seed;
        run.scenario.mismatch = mismatch;
        // Each seed commissions the motor with its own noise, as each start of a drive would.
        let commissioned = if v.effective.controller.commission {
            crate::commission::before_run(&mut run).map(|_| ())
        } else {
            Ok(())
        };
        let r = commissioned
            .and_then(|()| sensorless_sim::run(&run.drive, &run.scenario).map_err(|e| e.to_string()))
            .map(|trace| row(c, mismatch, seed, window, &trace))
            .map_err(|e| format!("the run of seed {seed} ({}): {e}", describe(&mismatch)));
        progress.tick();
        r
    });
    progress.finish();
    done.into_iter().collect()
}

/// The summary of the campaign's `rows`.
fn summary<'a>(
    v: &'a Validated,
    grid: Option<GridJson>,
    seeds: SeedsJson,
    cells: &[Cell],
    work: Work,
    rows: &[RunRow],
) -> MonteCarloJson<'a> {
    let cells: Vec<CellJson> = cells
        .iter()
        .enumerate()
        .map(|(k, c)| CellJson::of(k, c.mismatch, &rows.iter().filter(|r| r.cell == k).collect::<Vec<_>>()))
        .collect();
    MonteCarloJson {
        program: env!("CARGO_PKG_NAME"),
        version: env!("CARGO_PKG_VERSION"),
        scenario: v.scenario.name.clone(),
        seeds,
        grid,
        runs: rows.len(),
        faulted: cells.iter().map(|c| c.faulted).sum(),
        not_started: cells.iter().map(|c| c.not_started).sum(),
        not_running: cells.iter().map(|c| c.not_running).sum(),
        cells,
        work,
        configuration: &v.effective,
    }
}

/// A value of a CSV row: the shortest text that reads back to the same `f64` (so that figures computed
/// from the CSV are those of the summary), empty when the run has no such figure.
fn num(x: Option<f64>) -> String {
    x.map_or_else(String::new, |x| format!("{x}"))
}

/// The four factors of `m` as CSV fields.
fn factors(m: &Mismatch) -> String {
    format!("{},{},{},{}", m.rs, m.psi_f, m.ld, m.lq)
}

/// `runs.csv`: one row per run.
fn runs_csv(rows: &[RunRow]) -> String {
    let mut s =
        format!("cell,rs,psi_f,ld,lq,seed,outcome,started,faults,first_fault,{}\n", FIGURES.join(","));
    for r in rows {
        let figures: Vec<String> = r.figures.iter().map(|x| num(*x)).collect();
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            r.cell,
            factors(&r.mismatch),
            r.seed,
            r.outcome.name(),
            r.started,
            r.faults,
            r.first_fault.unwrap_or(""),
            figures.join(",")
        ));
    }
    s
}

/// `cells.csv`: one row per cell, each figure's count, mean, worst and 95th percentile.
fn cells_csv(cells: &[CellJson]) -> String {
    let mut s = String::from("cell,rs,psi_f,ld,lq,runs,faulted,not_started,not_running");
    for f in FIGURES {
        s.push_str(&format!(",{f}_count,{f}_mean,{f}_worst,{f}_p95"));
    }
    s.push('\n');
    for c in cells {
        s.push_str(&format!(
            "{},{},{},{},{},{}",
            c.cell,
            factors(&c.mismatch),
            c.runs,
            c.faulted,
            c.not_started,
            c.not_running
        ));
        for f in &c.stats {
            s.push_str(&format!(",{},{},{},{}", f.count, num(f.mean), num(f.worst), num(f.p95)));
        }
        s.push('\n');
    }
    s
}

/// Stages the files of [`FILES`]: both tables, the figure and `json`, the summary.
fn write_outputs(
    staging: &Staging,
    summary: &MonteCarloJson<'_>,
    rows: &[RunRow],
    json: &str,
) -> Result<(), String> {
    staging.write("runs.csv", &runs_csv(rows))?;
    staging.write("cells.csv", &cells_csv(&summary.cells))?;
    match &summary.grid {
        Some(g) => {
            let fig = heat_map(summary, g);
            staging.write_bytes("montecarlo.png", &png(&fig)?)?;
            staging.write("montecarlo.svg", &svg(&fig)?)?;
        }
        None => {
            let fig = seed_figure(summary, rows);
            staging.write_bytes("montecarlo.png", &png(&fig)?)?;
            staging.write("montecarlo.svg", &svg(&fig)?)?;
        }
    }
    staging.write("montecarlo_summary.json", json)
}

/// The grid's figure: per cell, the 95th percentile over the seeds of |mean| + 2σ and of the worst
/// error after the start, the cells with faulted runs marked.
fn heat_map(summary: &MonteCarloJson<'_>, g: &GridJson) -> HeatMap {
    let view = |c: &CellJson, f: &FigureStats| CellView {
        value: f.p95,
        faulted: c.faulted,
        not_started: c.not_started,
    };
    let (x, y) = g.kind.axes();
    HeatMap {
        title: format!(
            "Scenario {}: the estimator's {} and {} wrong, {} seeds per cell from seed {}",
            summary.scenario,
            x.symbol(),
            y.symbol(),
            summary.seeds.count,
            summary.seeds.first
        ),
        x: g.across.clone(),
        y: g.up.clone(),
        x_name: x.symbol(),
        y_name: y.symbol(),
        steady: summary.cells.iter().map(|c| view(c, &c.stats[STEADY])).collect(),
        worst: summary.cells.iter().map(|c| view(c, &c.stats[WORST])).collect(),
    }
}

/// The figure without a grid: each seed's |mean| + 2σ and worst error after the start, with their 95th
/// percentiles.
fn seed_figure(summary: &MonteCarloJson<'_>, rows: &[RunRow]) -> SeedFigure {
    let cell = &summary.cells[0];
    SeedFigure {
        title: format!(
            "Scenario {}: {} seeds from seed {} ({} faulted, {} never started)",
            summary.scenario, summary.seeds.count, summary.seeds.first, cell.faulted, cell.not_started
        ),
        points: rows
            .iter()
            .map(|r| SeedPoint {
                seed: r.seed as f64,
                steady: r.figures[STEADY],
                worst: r.figures[WORST],
                failed: r.faults > 0 || !r.started,
            })
            .collect(),
        steady_p95: cell.stats[STEADY].p95,
        worst_p95: cell.stats[WORST].p95,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_refuse_bad_factors_and_default_to_the_grid() {
        assert_eq!(axis("--rs", None, GRID_RS).unwrap(), GRID_RS);
        assert!(axis("--rs", Some(vec![0.0]), GRID_RS).unwrap_err().contains("(0, 10]"));
        assert!(axis("--rs", Some(vec![f64::NAN]), GRID_RS).is_err());
        assert!(axis("--rs", Some(vec![1.0, 1.0]), GRID_RS).unwrap_err().contains("twice"));
        assert!(axis("--psi-f", Some(vec![]), GRID_PSI_F).is_err());
    }

    #[test]
    fn figure_indices_name_the_figures_the_plots_draw() {
        assert_eq!(FIGURES[STEADY], "mean_abs_plus_2sigma_deg");
        assert_eq!(FIGURES[WORST], "worst_angle_error_deg");
    }

    #[test]
    fn statistics_skip_missing_figures_and_count_outcomes() {
        let r = |seed: u64, m: Option<f64>, faults: usize, started: bool| RunRow {
            cell: 0,
            mismatch: Mismatch::NONE,
            seed,
            outcome: if faults > 0 { Outcome::Fault } else { Outcome::Running },
            started,
            faults,
            first_fault: None,
            figures: std::array::from_fn(|k| if k == STEADY { m.map(|m| 3.0 * m.abs()) } else { m }),
        };
        let rows = [r(1, Some(1.0), 0, true), r(2, Some(-3.0), 0, true), r(3, None, 1, false)];
        let c = CellJson::of(0, Mismatch::NONE, &rows.iter().collect::<Vec<_>>());
        assert_eq!((c.runs, c.faulted, c.not_started, c.not_running), (3, 1, 1, 1));
        assert_eq!(c.stats[0].count, 2);
        assert_eq!(c.stats[0].mean, Some(-1.0));
        assert_eq!(c.stats[0].worst, Some(3.0));
        assert_eq!(c.stats[STEADY].p95, Some(9.0));
        let none = FigureStats::of(&[]);
        assert_eq!((none.count, none.mean), (0, None));
    }

    #[test]
    fn an_inductance_grid_scales_ld_across_and_lq_up_and_keeps_rs_and_psi_f() {
        let base = Mismatch { rs: 1.2, ..Mismatch::NONE };
        let (x, y) = GridKind::Inductance.axes();
        let m = y.set(x.set(base, 0.9), 1.1);
        assert_eq!(m, Mismatch { rs: 1.2, psi_f: 1.0, ld: 0.9, lq: 1.1 });
        assert_eq!((x.key(), y.key()), ("ld", "lq"));
    }
}
