//! `sensorless`: runs the sensorless PMSM drive and its initial-position detector on the built-in motor
//! (Table III of Chbeb et al. 2009) or on a motor described in a TOML file, and writes CSV time series,
//! SVG plots and a JSON summary.

mod config;
mod detect;
mod output;
mod plot;
mod run;

use clap::{Parser, Subcommand, ValueEnum};
use config::{Config, Magnetics};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "sensorless",
    version,
    about = "Sensorless salient-PMSM drive: EKF speed/position and pulse-test initial position"
)]
struct Cli {
    /// TOML file overriding the built-in motor, inverter, controller, sensor and plant settings.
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
    /// Run a drive scenario on the simulated motor (default: the paper's experiment).
    Run {
        /// Scenario preset: paper, fig5, fig6, standstill, wrong_polarity, steps, load_step, reversal,
        /// mismatch, low_speed. Overrides `scenario.preset` of the configuration file.
        #[arg(long)]
        scenario: Option<String>,
        /// Output directory.
        #[arg(long, default_value = "out/run")]
        out: PathBuf,
        /// Simulated time (s), overriding the scenario's.
        #[arg(long)]
        duration: Option<f64>,
        /// Seed of the sensor noise, overriding `sensor.seed`.
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Sweep the initial-position detector over rotor angle and current noise.
    Detect {
        /// Output directory.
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
    /// Print the verified detection table (θ modulo 180° in 15° sectors).
    Tables,
    /// Print the effective configuration (the built-in motor unless --config overrides it).
    Config,
}

fn threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

fn load_config(path: Option<&PathBuf>) -> Result<Config, String> {
    match path {
        None => Ok(Config::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
            Config::from_toml(&text).map_err(|e| e.to_string())
        }
    }
}

fn real_main() -> Result<(), String> {
    let cli = Cli::parse();
    let mut config = load_config(cli.config.as_ref())?;
    if let Command::Run { scenario, duration, seed, .. } = &cli.command {
        if let Some(name) = scenario {
            config.scenario.preset = name.clone();
        }
        if duration.is_some() {
            config.scenario.duration = *duration;
        }
        if let Some(seed) = seed {
            config.sensor.seed = *seed;
        }
    }
    let validated = config.validate().map_err(|e| e.to_string())?;
    match cli.command {
        Command::Run { out, .. } => {
            let trace =
                sensorless_sim::run(&validated.drive, &validated.scenario).map_err(|e| e.to_string())?;
            let json = run::write_outputs(&out, &validated.scenario, &trace)?;
            println!("{json}");
            println!(
                "wrote {}/trace.csv, angle_startup.svg, angle.svg, angle_error.svg, speed.svg, currents.svg, summary.json",
                out.display()
            );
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
            let models = match model {
                ModelArg::Linear => vec![Magnetics::Linear],
                ModelArg::Saturating => vec![Magnetics::Saturating],
                ModelArg::Both => vec![Magnetics::Linear, Magnetics::Saturating],
            };
            let args = detect::SweepArgs { step_deg, noise_ma, trials, models, threads: threads() };
            let rows = detect::sweep(&validated, &args)?;
            let summary = detect::summarise(&args, &rows);
            detect::write_outputs(&out, &args, &rows, &summary)?;
            println!("{}", serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?);
            println!("wrote {}/detection.csv, detection_error.svg, detection_summary.json", out.display());
        }
        Command::Tables => print!("{}", detect::table_markdown()),
        Command::Config => {
            print!("{}", toml::to_string(&config).map_err(|e| e.to_string())?);
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match real_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
