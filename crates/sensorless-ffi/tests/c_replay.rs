//! A start-up recorded in Rust and replayed through the C ABI by a C program: every output must match
//! the core's bit for bit.
//!
//! The recording: an f32 drive serviced by [`Drive::service`] on the simulated board (the saturating
//! plant with a free rotor, the switching inverter, a noisy 12-bit current sensor, the pulse test
//! answered by the plant's probe), at 1000 rpm for 0.4 s: the pulse test, the start and the
//! acceleration. The board records every sample the drive is given; a second drive replays them in
//! Rust for the outputs, and must end each service call exactly as `service` did. The C program
//! (`tests/c/replay.c`), compiled against the header and linked with this build's static library,
//! replays the same samples through `sl_drive_step`; it also measures its stack by painting.

mod common;

use std::convert::Infallible;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use pmsm_model::frames::Abc;
use pmsm_model::inverter::PwmMode;
use pmsm_model::magnetics::SaturatingD;
use pmsm_model::mechanics::rpm_to_electrical;
use pmsm_model::params::{InverterParams, MotorParams};
use pmsm_model::sensor::CurrentSensorSpec;
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::SimProbeError;
use pulse_position::{PhaseCurrents, Probe, ProbeError, SwitchVector};
use sensorless_drive::{
    Command as DriveCommand, Drive, DriveSettings, Event, Measurement, Output, PhaseKind, PowerStage,
    PulseResponse, Sample,
};
use sensorless_ffi::{CStruct, SL_OK, SlOutput, SlSample};
use sensorless_sim::{SimBoard, SinglePrecision};

const TS: f32 = 500e-6;
const RPM: f64 = 1000.0;
const DURATION: f64 = 0.4;
/// The stack one step may take, at most (bytes): far above what it needs, low enough to show a
/// regression.
const STACK_BOUND: usize = 16 * 1024;

/// The simulated board seen in f32, recording each sample `service` builds from what it measures.
struct Recorder {
    board: SinglePrecision<SaturatingD<f64>>,
    /// The last pulse asked for (its duration) and how far it got, until the next measurement.
    pulse: Option<(f32, Pulse)>,
    samples: Vec<Sample<f32>>,
}

enum Pulse {
    /// Applied, its decay not yet done.
    Peak(Abc<f32>),
    Answered(PulseResponse<f32>),
}

impl Recorder {
    /// The sample `service` makes of measurement `m`: `Ts` and no answer, or after a pulse its answer,
    /// with the pulse and its decay as `dt`.
    fn sample_of(&mut self, m: Measurement<f32>) -> Sample<f32> {
        let (dt, pulse) = match self.pulse.take() {
            None => (TS, None),
            Some((duration, Pulse::Answered(r @ PulseResponse::Applied { decay_time, .. }))) => {
                (duration + decay_time, Some(r))
            }
            Some((duration, Pulse::Answered(r @ PulseResponse::Failed(_)))) => (duration, Some(r)),
            Some((duration, Pulse::Peak(_))) => panic!("a pulse of {duration} s measured before its decay"),
        };
        Sample { currents: m.currents, dc_voltage: m.dc_voltage, dt, pulse, fault_input: m.fault_input }
    }

    /// Notes a pulse or short of `duration` and how it went, until its decay.
    fn applied(&mut self, duration: f32, peak: &Result<PhaseCurrents<f32>, SimProbeError>) {
        let state = match peak {
            Ok(i) => Pulse::Peak(Abc::new(i.a, i.b, i.c)),
            Err(e) => Pulse::Answered(PulseResponse::Failed(e.kind())),
        };
        self.pulse = Some((duration, state));
    }
}

impl PowerStage<f32> for Recorder {
    type Error = Infallible;

    fn measure(&mut self) -> Result<Measurement<f32>, Infallible> {
        let m = self.board.measure()?;
        let sample = self.sample_of(m);
        self.samples.push(sample);
        Ok(m)
    }

    fn set_duties(&mut self, d: Abc<f32>) -> Result<(), Infallible> {
        self.board.set_duties(d)
    }

    fn disable(&mut self) -> Result<(), Infallible> {
        self.board.disable()
    }

    fn resync(&mut self) -> Result<(), Infallible> {
        self.board.resync()
    }
}

impl Probe<f32> for Recorder {
    type Error = SimProbeError;

    fn pulse(&mut self, vector: SwitchVector, duration: f32) -> Result<PhaseCurrents<f32>, SimProbeError> {
        let peak = self.board.pulse(vector, duration);
        self.applied(duration, &peak);
        peak
    }

    fn short(&mut self, duration: f32) -> Result<PhaseCurrents<f32>, SimProbeError> {
        let peak = self.board.short(duration);
        self.applied(duration, &peak);
        peak
    }

    fn decay(&mut self, timeout: f32) -> Result<f32, SimProbeError> {
        let decay = self.board.decay(timeout);
        if let Some((_, state @ Pulse::Peak(_))) = self.pulse.as_mut() {
            let Pulse::Peak(peak) = *state else { unreachable!() };
            *state = Pulse::Answered(match &decay {
                Ok(t) => PulseResponse::Applied { peak, decay_time: *t },
                Err(e) => PulseResponse::Failed(e.kind()),
            });
        }
        decay
    }
}

/// One recorded step: the speed reference in effect, the sample, and the core's output with the
/// drive's fault after it, in C form.
struct Step {
    speed_ref: f32,
    sample: Sample<f32>,
    output: Output<f32>,
    expected: SlOutput,
}

/// Runs the scenario; returns every step and the final mechanical speed (rpm).
fn record() -> (Vec<Step>, f64) {
    let motor = MotorParams::<f64>::chbeb2009();
    let mut sim = Simulator::new(motor, SaturatingD::chbeb2009(), RotorMode::Free);
    sim.set_angle(2.0);
    let board = SimBoard::new(
        sim,
        InverterParams::chbeb2009(),
        PwmMode::Switching,
        CurrentSensorSpec::adc12(0.02),
        0x5eed,
        false,
    )
    .expect("a valid sensor");
    let mut rec = Recorder { board: SinglePrecision(board), pulse: None, samples: Vec::new() };
    let speed_ref = rpm_to_electrical(&motor, RPM) as f32;
    let mut drive = Drive::new(DriveSettings::<f32>::chbeb2009()).expect("the preset is valid");
    // Per service call: the index of its last sample and what it returned.
    let mut serviced = Vec::new();
    let periods = (DURATION / f64::from(TS)).round() as usize;
    for _ in 0..periods {
        drive.set_speed_reference(speed_ref);
        let out = match drive.service(&mut rec, TS) {
            Ok(out) => out,
            Err(e) => match e {},
        };
        serviced.push((rec.samples.len() - 1, out));
        // After the carrier restart the board is already at the next sampling instant.
        if out.command != DriveCommand::Resync {
            rec.board.0.hold(f64::from(TS));
        }
    }
    let rpm = rec.board.0.simulator().speed_mech() * 30.0 / std::f64::consts::PI;

    // The same samples through a fresh drive, one step each.
    let mut replay = Drive::new(DriveSettings::<f32>::chbeb2009()).expect("the preset is valid");
    let steps: Vec<Step> = rec
        .samples
        .iter()
        .map(|sample| {
            replay.set_speed_reference(speed_ref);
            let output = replay.step(sample);
            let expected = SlOutput::new(&output, replay.fault());
            Step { speed_ref, sample: *sample, output, expected }
        })
        .collect();
    for (k, out) in serviced {
        assert_eq!(steps[k].output, out, "step {k}: the recorded samples are not those `service` gave");
    }
    (steps, rpm)
}

fn words<S: CStruct>(s: &S) -> Vec<(&'static str, u32)> {
    let mut w = Vec::new();
    s.for_each_word(&mut |name, word| w.push((name, word)));
    w
}

fn write_samples(path: &Path, steps: &[Step]) {
    let mut text = String::new();
    for s in steps {
        write!(text, "{:08x}", s.speed_ref.to_bits()).unwrap();
        for (_, w) in words(&SlSample::from(&s.sample)) {
            write!(text, " {w:08x}").unwrap();
        }
        text.push('\n');
    }
    fs::write(path, text).expect("write the samples");
}

/// The C program's outputs: per step its status and the output's words.
fn read_outputs(path: &Path) -> Vec<(i32, Vec<u32>)> {
    let text = fs::read_to_string(path).expect("read the outputs");
    text.lines()
        .map(|line| {
            let mut fields = line.split_whitespace();
            let status = fields.next().and_then(|s| s.parse().ok()).expect("a status");
            let words = fields.map(|w| u32::from_str_radix(w, 16).expect("a hex word")).collect();
            (status, words)
        })
        .collect()
}

/// Builds the C replay program against the header and this build's static library.
fn build_replay(dir: &Path) -> PathBuf {
    let lib = common::static_library();
    println!("static library: {}", lib.display());
    let exe = dir.join("replay");
    let source = common::crate_dir().join("tests/c/replay.c");
    let flags = ["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-I"].map(PathBuf::from);
    let mut args = [&flags[..], &[common::include_dir(), source, lib]].concat();
    // Bind every symbol at load time: a lazy binding inside the first step would run the dynamic
    // linker's resolver on the painted stack.
    args.extend(["-Wl,-z,now", "-o"].map(PathBuf::from));
    args.push(exe.clone());
    args.extend(common::NATIVE_LIBS.iter().map(PathBuf::from));
    common::compile(&args);
    exe
}

/// `key value` pairs of the replay's summary line.
fn summary_value(summary: &str, key: &str) -> usize {
    let mut words = summary.split_whitespace();
    while let Some(w) = words.next() {
        if w == key {
            return words.next().and_then(|v| v.parse().ok()).expect("a number");
        }
    }
    panic!("no `{key}` in the replay's summary {summary:?}")
}

#[test]
fn the_c_abi_replays_a_start_up_bit_for_bit() {
    let (steps, rpm) = record();

    // The scenario is the one intended: the motion check (at rest), detection, seed, run without a
    // fault, at speed.
    let events: Vec<_> = steps.iter().filter_map(|s| s.output.event).collect();
    assert!(
        matches!(
            events.as_slice(),
            [Event::Motion(pulse_position::motion::Motion::AtRest), Event::Detected(_), Event::Seeded(_)]
        ),
        "{events:?}"
    );
    assert!(steps.iter().all(|s| s.output.fault.is_none()));
    assert_eq!(steps.last().map(|s| s.output.phase), Some(PhaseKind::Run));
    assert!((rpm - RPM).abs() < 0.05 * RPM, "{rpm} rpm");
    let pulses = steps.iter().filter(|s| s.sample.pulse.is_some()).count();
    assert!(pulses > 20, "{pulses} pulse answers");

    let dir = common::scratch("c-replay");
    let (samples, outputs) = (dir.join("samples.hex"), dir.join("outputs.hex"));
    write_samples(&samples, &steps);
    let exe = build_replay(&dir);
    let run = Command::new(&exe).arg(&samples).arg(&outputs).output().expect("run the C replay");
    let summary = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(run.status.success(), "the C replay failed: {summary}{}", String::from_utf8_lossy(&run.stderr));
    println!("C replay: {summary}");

    let c = read_outputs(&outputs);
    assert_eq!(c.len(), steps.len());
    for (k, (step, (status, got))) in steps.iter().zip(&c).enumerate() {
        assert_eq!(*status, SL_OK, "step {k}");
        let expected = words(&step.expected);
        assert_eq!(got.len(), expected.len(), "step {k}: words of sl_output_t");
        for ((name, want), have) in expected.iter().zip(got) {
            assert_eq!(
                have,
                want,
                "step {k}, field {name}: C {} ({have:#010x}), Rust {} ({want:#010x})",
                f32::from_bits(*have),
                f32::from_bits(*want)
            );
        }
    }

    assert_eq!(summary_value(&summary, "steps"), steps.len());
    let run_steps = steps.windows(2).filter(|w| w[0].output.phase == PhaseKind::Run).count();
    assert_eq!(summary_value(&summary, "run_steps"), run_steps);
    let stack = summary_value(&summary, "stack_step_bytes");
    assert!(stack > 0 && stack <= STACK_BOUND, "one step took {stack} bytes of stack");
}
