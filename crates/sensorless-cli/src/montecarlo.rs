//! `montecarlo`: one scenario run over many seeds of the sensor noise, and optionally over a grid of the
//! estimator's parameter errors (factors on its `Rs` and `ψf`), on all cores; written out as one CSV row
//! per run, one CSV row per grid cell with the statistics over its seeds, a figure (the seeds, or a heat
//! map of the grid) and a JSON summary.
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

/// What `--grid` sweeps besides the seeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum GridKind {
    /// The estimator's `Rs` and `ψf` factors (`--rs`, `--psi-f`).
    Mismatch,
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
    /// The grid's factors on the estimator's Rs, comma separated (default 0.7,0.85,1,1.15,1.3,1.5).
    #[arg(long, value_delimiter = ',', requires = "grid")]
    rs: Option<Vec<f64>>,
    /// The grid's factors on the estimator's ψf, comma separated (default 0.9,0.95,1,1.05,1.1).
    #[arg(long = "psi-f", value_delimiter = ',', requires = "grid")]
    psi_f: Option<Vec<f64>>,
}

/// One cell of the campaign: the estimator's parameter errors its runs share.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cell {
    mismatch: Mismatch,
}

/// The figures of one run, as `runs.csv` writes them.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RunRow {
    cell: usize,
    rs: f64,
    psi_f: f64,
    seed: u64,
    outcome: Outcome,
    started: bool,
    faults: usize,
    /// The first fault's kind (its stable kebab-case name).
    first_fault: Option<&'static str>,
    angle_error_mean_deg: Option<f64>,
    angle_error_std_deg: Option<f64>,
    mean_abs_plus_2sigma_deg: Option<f64>,
    worst_angle_error_deg: Option<f64>,
    speed_error_rms_rpm: Option<f64>,
}

/// The figures reported per run, in the order of `runs.csv` and of each cell's statistics.
const FIGURES: [&str; 5] = [
    "angle_error_mean_deg",
    "angle_error_std_deg",
    "mean_abs_plus_2sigma_deg",
    "worst_angle_error_deg",
    "speed_error_rms_rpm",
];

impl RunRow {
    fn figures(&self) -> [Option<f64>; 5] {
        [
            self.angle_error_mean_deg,
            self.angle_error_std_deg,
            self.mean_abs_plus_2sigma_deg,
            self.worst_angle_error_deg,
            self.speed_error_rms_rpm,
        ]
    }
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

/// The statistics of one cell over its seeds.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct CellJson {
    cell: usize,
    rs: f64,
    psi_f: f64,
    runs: usize,
    /// Runs with at least one fault (whether or not the drive restarted and ran again).
    faulted: usize,
    /// Runs whose closed loop never started.
    not_started: usize,
    /// Runs that do not end in closed-loop control (the `run` outcome other than `running`).
    not_running: usize,
    angle_error_mean_deg: FigureStats,
    angle_error_std_deg: FigureStats,
    mean_abs_plus_2sigma_deg: FigureStats,
    worst_angle_error_deg: FigureStats,
    speed_error_rms_rpm: FigureStats,
}

impl CellJson {
    fn of(cell: usize, mismatch: Mismatch, rows: &[&RunRow]) -> Self {
        let column = |k: usize| -> Vec<f64> { rows.iter().filter_map(|r| r.figures()[k]).collect() };
        Self {
            cell,
            rs: mismatch.rs,
            psi_f: mismatch.psi_f,
            runs: rows.len(),
            faulted: rows.iter().filter(|r| r.faults > 0).count(),
            not_started: rows.iter().filter(|r| !r.started).count(),
            not_running: rows.iter().filter(|r| r.outcome != Outcome::Running).count(),
            angle_error_mean_deg: FigureStats::of(&column(0)),
            angle_error_std_deg: FigureStats::of(&column(1)),
            mean_abs_plus_2sigma_deg: FigureStats::of(&column(2)),
            worst_angle_error_deg: FigureStats::of(&column(3)),
            speed_error_rms_rpm: FigureStats::of(&column(4)),
        }
    }

    fn stats(&self) -> [&FigureStats; 5] {
        [
            &self.angle_error_mean_deg,
            &self.angle_error_std_deg,
            &self.mean_abs_plus_2sigma_deg,
            &self.worst_angle_error_deg,
            &self.speed_error_rms_rpm,
        ]
    }
}

/// The seeds of the campaign.
#[derive(Debug, Clone, Copy, Serialize)]
struct SeedsJson {
    first: u64,
    count: u32,
}

/// The grid of the campaign (absent without `--grid`).
#[derive(Debug, Clone, Serialize)]
struct GridJson {
    kind: &'static str,
    rs: Vec<f64>,
    psi_f: Vec<f64>,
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
/// `Rs` factor (outer) with every `ψf` factor (inner), the configured `Ld` and `Lq` factors kept.
fn cells(v: &Validated, grid: Option<&GridJson>) -> Vec<Cell> {
    let base = v.scenario.mismatch;
    match grid {
        None => vec![Cell { mismatch: base }],
        Some(g) => {
            g.rs.iter()
                .flat_map(|&rs| {
                    g.psi_f.iter().map(move |&psi_f| Cell { mismatch: Mismatch { rs, psi_f, ..base } })
                })
                .collect()
        }
    }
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

/// The row of `trace`, the run of `seed` in cell `cell`.
fn row(cell: usize, mismatch: Mismatch, seed: u64, trace: &Trace) -> RunRow {
    let s = &trace.summary;
    RunRow {
        cell,
        rs: mismatch.rs,
        psi_f: mismatch.psi_f,
        seed,
        outcome: Outcome::of(s),
        started: s.run_start.is_some(),
        faults: s.faults.len(),
        first_fault: s.faults.first().map(|f| f.reason.name()),
        angle_error_mean_deg: s.angle_error_mean_deg,
        angle_error_std_deg: s.angle_error_std_deg,
        mean_abs_plus_2sigma_deg: s
            .angle_error_mean_deg
            .zip(s.angle_error_std_deg)
            .map(|(m, sd)| m.abs() + 2.0 * sd),
        worst_angle_error_deg: worst_after_start(trace),
        speed_error_rms_rpm: s.speed_error_rms_rpm,
    }
}

/// `montecarlo`: checks the command line and the work, runs the campaign, writes the outputs and
/// prints the summary. Exit code 2 when some run does not end in closed-loop control.
pub(crate) fn main(path: Option<&PathBuf>, args: Args) -> Result<ExitCode, String> {
    let grid = match args.grid {
        None => None,
        Some(GridKind::Mismatch) => Some(GridJson {
            kind: "mismatch",
            rs: axis("--rs", args.rs, GRID_RS)?,
            psi_f: axis("--psi-f", args.psi_f, GRID_PSI_F)?,
        }),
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
    let cells = cells(&v, grid.as_ref());
    // Every cell's estimator is checked before the first run, so that a factor the motor model refuses
    // costs nothing.
    for c in &cells {
        v.drive.drive_settings(&c.mismatch).map_err(|e| {
            format!(
                "the grid cell Rs × {}, ψf × {}: the estimator's motor is invalid: {e}",
                c.mismatch.rs, c.mismatch.psi_f
            )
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
    let done = parallel_map_on(threads, &items, |&(c, seed)| {
        let mismatch = cells[c].mismatch;
        let mut drive = v.drive.clone();
        drive.seed = seed;
        let mut scenario = v.scenario.clone();
        scenario.mismatch = mismatch;
        let r =
            sensorless_sim::run(&drive, &scenario).map(|trace| row(c, mismatch, seed, &trace)).map_err(|e| {
                format!("the run of seed {seed} (Rs × {}, ψf × {}): {e}", mismatch.rs, mismatch.psi_f)
            });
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

/// `runs.csv`: one row per run.
fn runs_csv(rows: &[RunRow]) -> String {
    let mut s = format!("cell,rs,psi_f,seed,outcome,started,faults,first_fault,{}\n", FIGURES.join(","));
    for r in rows {
        let figures: Vec<String> = r.figures().iter().map(|x| num(*x)).collect();
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}\n",
            r.cell,
            r.rs,
            r.psi_f,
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
    let mut s = String::from("cell,rs,psi_f,runs,faulted,not_started,not_running");
    for f in FIGURES {
        s.push_str(&format!(",{f}_count,{f}_mean,{f}_worst,{f}_p95"));
    }
    s.push('\n');
    for c in cells {
        s.push_str(&format!(
            "{},{},{},{},{},{},{}",
            c.cell, c.rs, c.psi_f, c.runs, c.faulted, c.not_started, c.not_running
        ));
        for f in c.stats() {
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
    HeatMap {
        title: format!(
            "Scenario {}: the estimator's Rs and ψf wrong, {} seeds per cell from seed {}",
            summary.scenario, summary.seeds.count, summary.seeds.first
        ),
        rs: g.rs.clone(),
        psi_f: g.psi_f.clone(),
        steady: summary.cells.iter().map(|c| view(c, &c.mean_abs_plus_2sigma_deg)).collect(),
        worst: summary.cells.iter().map(|c| view(c, &c.worst_angle_error_deg)).collect(),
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
                steady: r.mean_abs_plus_2sigma_deg,
                worst: r.worst_angle_error_deg,
                failed: r.faults > 0 || !r.started,
            })
            .collect(),
        steady_p95: cell.mean_abs_plus_2sigma_deg.p95,
        worst_p95: cell.worst_angle_error_deg.p95,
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
    fn statistics_skip_missing_figures_and_count_outcomes() {
        let r = |seed: u64, m: Option<f64>, faults: usize, started: bool| RunRow {
            cell: 0,
            rs: 1.0,
            psi_f: 1.0,
            seed,
            outcome: if faults > 0 { Outcome::Fault } else { Outcome::Running },
            started,
            faults,
            first_fault: None,
            angle_error_mean_deg: m,
            angle_error_std_deg: m,
            mean_abs_plus_2sigma_deg: m.map(|m| 3.0 * m.abs()),
            worst_angle_error_deg: m,
            speed_error_rms_rpm: m,
        };
        let rows = [r(1, Some(1.0), 0, true), r(2, Some(-3.0), 0, true), r(3, None, 1, false)];
        let c = CellJson::of(0, Mismatch::NONE, &rows.iter().collect::<Vec<_>>());
        assert_eq!((c.runs, c.faulted, c.not_started, c.not_running), (3, 1, 1, 1));
        assert_eq!(c.angle_error_mean_deg.count, 2);
        assert_eq!(c.angle_error_mean_deg.mean, Some(-1.0));
        assert_eq!(c.angle_error_mean_deg.worst, Some(3.0));
        assert_eq!(c.mean_abs_plus_2sigma_deg.p95, Some(9.0));
        let none = FigureStats::of(&[]);
        assert_eq!((none.count, none.mean), (0, None));
    }
}
