//! The C ABI's first steps, from Rust: the drive in caller-owned storage, the default settings, and the
//! commands of the first interrupts for a rotor at rest. Every start checks whether the rotor turns by
//! shorting the winding; the board answers each short (here: no current, a rotor at rest) in the next
//! sample, the drive asks for a longer one until it concludes, and then the pulse test's pulses follow.
//!
//! ```text
//! cargo run -p sensorless-ffi --example steps
//! ```

use sensorless_ffi::{
    SL_COMMAND_DUTIES, SL_COMMAND_PULSE, SL_COMMAND_SHORT, SL_PULSE_APPLIED, SL_PULSE_NONE, SlDrive,
    SlSample, SlSettings,
};

fn main() {
    let mut storage = SlDrive::new();
    storage.init(&SlSettings::chbeb2009()).expect("the defaults are valid");
    let mut sample = SlSample { dc_voltage: 316.0, dt: 500e-6, ..SlSample::default() };
    for step in 0..14 {
        let out = storage.step(&sample).expect("a valid sample");
        let command = match out.command {
            SL_COMMAND_SHORT => format!("short for {:.0} µs", out.pulse_duration * 1e6),
            SL_COMMAND_PULSE => {
                format!("pulse {:03b} for {:.0} µs", out.pulse_vector, out.pulse_duration * 1e6)
            }
            SL_COMMAND_DUTIES => "duties".to_string(),
            other => format!("command {other}"),
        };
        println!("step {step:2}: phase SL_PHASE_* = {}, {command}", out.phase);
        // The board's answer: the short or pulse was applied and no current flowed (a rotor at rest,
        // an unloaded winding in this sketch), decayed at once.
        let answered = matches!(out.command, SL_COMMAND_SHORT | SL_COMMAND_PULSE);
        sample.pulse_status = if answered { SL_PULSE_APPLIED } else { SL_PULSE_NONE };
        sample.pulse_decay_time = if answered { 20e-6 } else { 0.0 };
        sample.dt = if answered { out.pulse_duration + 20e-6 } else { 500e-6 };
    }
}
