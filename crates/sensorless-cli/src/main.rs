//! `sensorless`: runs the sensorless PMSM drive and its initial-position detector on the built-in motor
//! (Table III of Chbeb et al. 2009) or on a motor described in a TOML file, and writes CSV time series,
//! figures (PNG and SVG) and a JSON summary; `gallery` renders every scenario's figure for the docs.
//!
//! The contract scripts rely on (see `README.md`): standard output carries only the command's result
//! (the JSON summary of `run`, `detect` and `montecarlo`, the TOML of `config`, the table of `tables`);
//! everything else goes to standard error. Exit code 0: done, and for `run` the drive ends in closed-loop
//! control; 2: the results are written but the drive ends in a fault or never started (`run`, or one of
//! the runs of `montecarlo`), or a detection failed (`detect`); 1: bad input, configuration or I/O, and
//! nothing is written.

mod commission;
mod config;
mod detect;
mod figures;
mod gallery;
mod keys;
mod montecarlo;
mod output;
#[cfg(test)]
mod props;
mod run;
mod source;
mod work;

use clap::{Parser, Subcommand, ValueEnum};
use config::{Magnetics, Preset, Validated};
use output::Staging;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "sensorless",
    version,
    about = "Sensorless salient-PMSM drive: EKF speed/position and pulse-test initial position"
)]
struct Cli {
    /// TOML file overriding the built-in motor, inverter, controller, sensor, plant and scenario settings.
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModelArg {
    Linear,
    Saturating,
    Both,
}

#[derive(Subcommand)]
enum Command {
    /// Run a drive scenario on the simulated motor (default: the paper's experiment). Prints the JSON
    /// summary; exit code 2 when the drive does not end in closed-loop control.
    Run {
        /// Scenario preset; overrides `scenario.preset` of the configuration file.
        #[arg(long, value_enum)]
        scenario: Option<Preset>,
        /// Output directory (replaced whole by the new outputs).
        #[arg(long, default_value = "out/run")]
        out: PathBuf,
        /// Simulated time (s), overriding `scenario.duration`.
        #[arg(long)]
        duration: Option<f64>,
        /// Seed of the sensor noise, overriding `sensor.seed`.
        #[arg(long, value_parser = clap::value_parser!(u64).range(0..=i64::MAX as u64))]
        seed: Option<u64>,
    },
    /// Sweep the initial-position detector over rotor angle and current noise. Prints the JSON summary;
    /// exit code 2 when a detection found no angle.
    Detect {
        /// Output directory (replaced whole by the new outputs).
        #[arg(long, default_value = "out/detect")]
        out: PathBuf,
        /// Angle step (electrical degrees).
        #[arg(long, default_value_t = 5.0)]
        step_deg: f64,
        /// Current-noise levels (mA rms), comma separated.
        #[arg(long, value_delimiter = ',', default_value = "0,20,50")]
        noise_ma: Vec<f64>,
        /// Trials per angle and noise level.
        #[arg(long, default_value_t = 4)]
        trials: u32,
        /// Magnetic model of the simulated motor.
        #[arg(long, value_enum, default_value = "saturating")]
        model: ModelArg,
    },
    /// Run every scenario preset and the detector sweep, and write the gallery: a Markdown page with
    /// each figure and what to see in it, the figures in `figures/` beside it (replaced whole). Prints
    /// a JSON summary.
    Gallery {
        /// The page to write (its figures go into `figures/` in the same directory).
        #[arg(long, default_value = "docs/gallery.md")]
        out: PathBuf,
    },
    /// Run a scenario over many seeds of the sensor noise (and, with `--grid mismatch` or
    /// `--grid inductance`, over a grid of the estimator's Rs and ψf or Ld and Lq errors) on all cores. Prints the JSON summary; exit code 2 when some
    /// run does not end in closed-loop control.
    Montecarlo(montecarlo::Args),
    /// Commission the configured motor in simulation from its nameplate (pole pairs, current and speed
    /// limits, inverter, sensor): writes identified.toml, commission.json and figure.png. Prints the JSON
    /// summary; exit code 2 when the sequence does not finish.
    Commission {
        /// Output directory (replaced whole by the new outputs).
        #[arg(long, default_value = "out/commission")]
        out: PathBuf,
    },
    /// Print the verified detection table (θ modulo 180° in 15° sectors).
    Tables,
    /// Print the effective configuration as TOML: every key with the value in force, the `[derived]`
    /// values and the work estimate of `run`. Checks the file exactly as `run` does.
    Config,
}

fn threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// The configuration file (or the built-in one) with `set` applied, validated.
fn load(
    path: Option<&PathBuf>,
    set: impl FnOnce(&mut config::Config, &mut source::Origins),
) -> Result<Validated, String> {
    let text = path
        .map(|p| std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display())))
        .transpose()?;
    config::load(text.as_deref(), set).map_err(|e| match path {
        Some(p) => format!("configuration {}: {e}", p.display()),
        None => format!("configuration: {e}"),
    })
}

fn json<T: serde::Serialize>(value: &T) -> Result<String, String> {
    serde_json::to_string_pretty(value).map_err(|e| e.to_string())
}

fn real_main(cli: Cli) -> Result<ExitCode, String> {
    let path = cli.config.as_ref();
    match cli.command {
        Command::Run { scenario, out, duration, seed } => {
            let mut v = load(path, |c, origins| {
                if let Some(p) = scenario {
                    c.scenario.preset = p;
                    origins.set_by_flag("scenario.preset", "--scenario");
                }
                if duration.is_some() {
                    c.scenario.duration = duration;
                    origins.set_by_flag("scenario.duration", "--duration");
                }
                if let Some(s) = seed {
                    c.sensor.seed = s;
                    origins.set_by_flag("sensor.seed", "--seed");
                }
            })?;
            // Before the simulation, so that a bad --out costs nothing.
            let staging = Staging::new(&out, run::FILES)?;
            let identification =
                if v.effective.controller.commission { Some(commission::before_run(&mut v)?) } else { None };
            if v.drive.alignment.is_some() {
                eprintln!(
                    "motor.ld and motor.lq are too close for the pulse test to read the rotor angle (no \
                     saliency): the drive starts by alignment, turning the rotor onto a known angle"
                );
            }
            let trace = sensorless_sim::run(&v.drive, &v.scenario).map_err(|e| e.to_string())?;
            let mut summary = run::summary(&v, &trace);
            summary.identification = identification;
            let text = json(&summary)?;
            run::write_outputs(&staging, &v, &trace, &text)?;
            staging.commit()?;
            println!("{text}");
            eprintln!("wrote {} into {}", run::FILES.join(", "), out.display());
            if let Some(note) = run::uncovered_window(&v.scenario, &trace.summary) {
                eprintln!("{note}");
            }
            let outcome = run::Outcome::of(&trace.summary);
            if outcome == run::Outcome::Running {
                return Ok(ExitCode::SUCCESS);
            }
            let last = trace
                .summary
                .faults
                .last()
                .map(|f| format!(" (last fault: {})", f.reason))
                .unwrap_or_default();
            eprintln!("the drive ends in phase {}{last}", trace.summary.final_phase);
            Ok(ExitCode::from(2))
        }
        Command::Detect { out, step_deg, noise_ma, trials, model } => {
            if !(step_deg > 0.0 && step_deg <= 90.0) {
                return Err(format!("--step-deg = {step_deg}: must be in (0, 90]"));
            }
            if let Some(n) = noise_ma.iter().find(|n| !(n.is_finite() && **n >= 0.0 && **n <= 1000.0)) {
                return Err(format!("--noise-ma = {n}: must be in [0, 1000]"));
            }
            if trials == 0 {
                return Err("--trials = 0: must be at least 1".into());
            }
            let v = load(path, |_, _| {})?;
            let models = match model {
                ModelArg::Linear => vec![Magnetics::Linear],
                ModelArg::Saturating => vec![Magnetics::Saturating],
                ModelArg::Both => vec![Magnetics::Linear, Magnetics::Saturating],
            };
            let args = detect::SweepArgs { step_deg, noise_ma, trials, models, threads: threads() };
            let work = detect::plan(&v, &args)?;
            let staging = Staging::new(&out, detect::FILES)?;
            let rows = detect::sweep(&v, &args)?;
            let summary = detect::summary(&v, &args, work, &rows);
            let text = json(&summary)?;
            detect::write_outputs(&staging, &args, &rows, &text)?;
            staging.commit()?;
            println!("{text}");
            eprintln!("wrote {} into {}", detect::FILES.join(", "), out.display());
            if summary.all_detected() {
                return Ok(ExitCode::SUCCESS);
            }
            eprintln!(
                "{} of {} detections found no angle",
                rows.iter().filter(|r| r.is_none()).count(),
                rows.len()
            );
            Ok(ExitCode::from(2))
        }
        Command::Gallery { out } => {
            let summary = gallery::gallery(path, &out)?;
            println!("{}", json(&summary)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Montecarlo(args) => montecarlo::main(path, args),
        Command::Commission { out } => {
            let v = load(path, |_, _| {})?;
            let staging = Staging::new(&out, commission::FILES)?;
            let run = commission::run(&v)?;
            let text = json(&commission::summary(&run))?;
            commission::write_outputs(&staging, &v, &run, &text)?;
            staging.commit()?;
            println!("{text}");
            eprintln!("wrote {} into {}", commission::FILES.join(", "), out.display());
            if run.report.is_some() {
                return Ok(ExitCode::SUCCESS);
            }
            eprintln!("commissioning failed: {:?}", run.failure);
            Ok(ExitCode::from(2))
        }
        Command::Tables => {
            print!("{}", detect::table_markdown());
            Ok(ExitCode::SUCCESS)
        }
        Command::Config => {
            let v = load(path, |_, _| {})?;
            let toml = toml::to_string(&v.effective).map_err(|e| e.to_string())?;
            print!(
                "# The effective configuration of {} {}: every key with the value in force. Read back as a\n\
                 # configuration file, it validates to the same values.\n\n{toml}\n{}",
                env!("CARGO_PKG_NAME"),
                env!("CARGO_PKG_VERSION"),
                v.work.comment()
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // Help and version go to standard output with 0; a usage error is bad input (1), not clap's 2,
        // which this program keeps for a drive that did not start.
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { ExitCode::FAILURE } else { ExitCode::SUCCESS };
        }
    };
    match real_main(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
