//! How much a run or a sweep will compute and keep, estimated before anything is allocated, and the
//! limits beyond which the program refuses (stated in `README.md`).
//!
//! The estimates are upper bounds: every pulse held for the long pulse, every decay waiting out its
//! timeout, every carrier period cut into its seven switching segments. Counts are kept as `f64` until
//! they pass the limits, so absurd settings cannot overflow them.

use crate::source::ConfigError;
use pmsm_model::inverter::PwmMode;
use pulse_position::DetectorConfig;
use sensorless_sim::{Scenario, SimConfig};
use serde::Serialize;

/// Most control periods of a run (one record of about 220 bytes each is kept in memory).
pub(crate) const MAX_CONTROL_PERIODS: f64 = 1e6;
/// Most plant integration sub-steps of a run (about 0.15 µs each on one core: under a minute).
pub(crate) const MAX_RUN_SUBSTEPS: f64 = 2e8;
/// Most plant integration sub-steps of a sweep, spread over the cores; the bound counts every decay to
/// its timeout, which real decays end long before.
pub(crate) const MAX_SWEEP_SUBSTEPS: f64 = 1e9;
/// Most pulse tests of a detector sweep.
pub(crate) const MAX_DETECTOR_TESTS: f64 = 1e5;
/// Most runs of a Monte Carlo campaign (`montecarlo`): one row each is kept, and each is a whole run.
pub(crate) const MAX_CAMPAIGN_RUNS: f64 = 1e4;

/// The step of the simulated probe's decay regulator (`pulse_position::sim::SimProbe`, 1 µs).
const DECAY_STEP: f64 = 1e-6;
/// Switch-state segments of one carrier period (edges of three legs, on and off).
const SEGMENTS_PER_CARRIER: f64 = 7.0;

/// The size of a run, or of a sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct Work {
    /// Control periods (one record each).
    pub(crate) control_periods: u64,
    /// Records kept in memory and written to the CSV.
    pub(crate) records: u64,
    /// Pulse tests, at most (the first and one per restart; for a sweep, every test).
    pub(crate) detector_tests: u64,
    /// Plant integration sub-steps, at most.
    pub(crate) plant_substeps: u64,
}

/// Plant sub-steps of one pulse test at most: each pulse for the long pulse, each decay to its
/// timeout at the regulator's step.
fn pulse_test_substeps(d: &DetectorConfig<f64>, h: f64) -> f64 {
    let pulses = 6.0 * (f64::from(d.short_repeats) + f64::from(d.long_repeats));
    let decay = ((d.decay_timeout / DECAY_STEP).ceil() + 1.0) * (DECAY_STEP / h).ceil();
    pulses * ((d.long_pulse / h).ceil() + decay)
}

const PULSE_KEYS: &[&str] =
    &["pulse_test.short_repeats", "pulse_test.long_repeats", "protection.max_restarts", "plant.max_substep"];

/// The work of `run`, or the error naming the key to change when it exceeds a limit.
pub(crate) fn run(drive: &SimConfig, scenario: &Scenario) -> Result<Work, ConfigError> {
    let ts = drive.sample_time();
    let h = drive.plant.max_substep;
    let periods = (scenario.duration / ts).ceil();
    if !(periods <= MAX_CONTROL_PERIODS) {
        return Err(ConfigError::of(
            "scenario.duration",
            format!("{:?}", scenario.duration),
            format!(
                "the run needs {periods:.3e} control periods of {ts:?} s, more than the limit of \
                 {MAX_CONTROL_PERIODS:.0e}: shorten `scenario.duration` or lengthen `control.sampling_period`"
            ),
        )
        .also(&["control.sampling_period"]));
    }
    let hold = periods * (ts / h).ceil();
    let carriers = match drive.plant.pwm {
        PwmMode::Switching => {
            periods * SEGMENTS_PER_CARRIER * ((ts * drive.inverter.pwm_frequency()).ceil() + 1.0)
        }
        PwmMode::Averaged => 0.0,
    };
    let tests = 1.0 + f64::from(drive.max_restarts);
    let pulses = tests * pulse_test_substeps(&drive.detector, h);
    let total = hold + carriers + pulses;
    if !(total <= MAX_RUN_SUBSTEPS) {
        let over = format!(
            "the run needs up to {total:.3e} plant sub-steps, more than the limit of {MAX_RUN_SUBSTEPS:.0e}"
        );
        let e = if carriers >= hold && carriers >= pulses {
            ConfigError::of(
                "inverter.pwm_frequency",
                format!("{:?}", drive.inverter.pwm_frequency()),
                format!(
                    "{over}, most of them switching segments: lower `inverter.pwm_frequency`, shorten \
                     `scenario.duration` or set `plant.pwm = \"averaged\"`"
                ),
            )
            .also(&["plant.pwm", "scenario.duration"])
        } else if hold >= pulses {
            ConfigError::of(
                "plant.max_substep",
                format!("{h:?}"),
                format!("{over}: lengthen `plant.max_substep` or shorten `scenario.duration`"),
            )
            .also(&["scenario.duration", "control.sampling_period"])
        } else {
            ConfigError::of(
                "pulse_test.decay_timeout",
                format!("{:?}", drive.detector.decay_timeout),
                format!(
                    "{over}, most of them in pulse tests: shorten `pulse_test.decay_timeout` or use fewer \
                     repeats or restarts"
                ),
            )
            .also(PULSE_KEYS)
        };
        return Err(e);
    }
    Ok(Work {
        control_periods: periods as u64,
        records: periods as u64,
        detector_tests: tests as u64,
        plant_substeps: total as u64,
    })
}

/// The work of a detector sweep of `tests` pulse tests on `plants` simulated plants (tests that share
/// a plant replay its answers) with `detector` at plant sub-step `h`, or why it is refused.
pub(crate) fn sweep(tests: f64, plants: f64, detector: &DetectorConfig<f64>, h: f64) -> Result<Work, String> {
    if !(tests <= MAX_DETECTOR_TESTS) {
        return Err(format!(
            "the sweep needs {tests:.3e} pulse tests, more than the limit of {MAX_DETECTOR_TESTS:.0e}; \
             raise --step-deg, or lower --trials or the number of --noise-ma levels"
        ));
    }
    let total = plants * pulse_test_substeps(detector, h);
    if !(total <= MAX_SWEEP_SUBSTEPS) {
        return Err(format!(
            "the sweep needs up to {total:.3e} plant sub-steps, more than the limit of {MAX_SWEEP_SUBSTEPS:.0e}; \
             simulate fewer plants (one per angle and model: --step-deg, --model) or shorten \
             `pulse_test.decay_timeout`"
        ));
    }
    Ok(Work {
        control_periods: 0,
        records: tests as u64,
        detector_tests: tests as u64,
        plant_substeps: total as u64,
    })
}

/// The work of a Monte Carlo campaign of `runs` runs of the work `per_run` each (`run`'s estimate of
/// the scenario, which neither the seed nor the estimator's parameter errors change), or why it is
/// refused. Its sub-steps are bounded as a sweep's: they are spread over the cores alike.
pub(crate) fn campaign(runs: f64, per_run: &Work) -> Result<Work, String> {
    if !(runs <= MAX_CAMPAIGN_RUNS) {
        return Err(format!(
            "the campaign needs {runs:.0} runs, more than the limit of {MAX_CAMPAIGN_RUNS:.0e}; lower --seeds \
             or give fewer --rs or --psi-f factors"
        ));
    }
    let total = runs * per_run.plant_substeps as f64;
    if !(total <= MAX_SWEEP_SUBSTEPS) {
        return Err(format!(
            "the campaign needs up to {total:.3e} plant sub-steps ({runs:.0} runs of up to {:.3e}), more than \
             the limit of {MAX_SWEEP_SUBSTEPS:.0e}; lower --seeds, give fewer --rs or --psi-f factors, or \
             shorten `scenario.duration`",
            per_run.plant_substeps as f64
        ));
    }
    let times = |n: u64| (n as f64 * runs) as u64;
    Ok(Work {
        control_periods: times(per_run.control_periods),
        records: runs as u64,
        detector_tests: times(per_run.detector_tests),
        plant_substeps: total as u64,
    })
}

impl Work {
    /// The estimate as `config` prints it, in TOML comments.
    pub(crate) fn comment(&self) -> String {
        format!(
            "# Work of `sensorless run` with this file, at most (limits: {MAX_CONTROL_PERIODS:.0e} control periods, \
             {MAX_RUN_SUBSTEPS:.0e} plant sub-steps):\n\
             #   control periods {}, records {}, pulse tests {}, plant sub-steps {}\n",
            self.control_periods, self.records, self.detector_tests, self.plant_substeps
        )
    }
}
