//! Sweeps the rotor of the built-in Table III motor through 0…359° electrical and writes, as CSV on
//! stdout, the peak phase currents of every short (30 µs) and long (300 µs) pulse of each of the six
//! voltage vectors, on the linear and on the saturating magnetic model — the data behind the paper's
//! Figs. 13–18.
//!
//! ```text
//! cargo run --release -p pulse-position --features sim --example pulse_sweep > pulses.csv
//! ```
//!
//! Columns: `theta_deg,pulse,vector,model,peak_a,peak_b,peak_c` (pulse: short|long; vector: the switch
//! state (C1 C2 C3); model: linear|saturating). Each pulse starts from rest on a locked rotor.

use pmsm_model::magnetics::{Linear, MagneticModel, SaturatingD};
use pmsm_model::params::{InverterParams, MotorParams, chbeb2009::TABLE_III};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::SimProbe;
use pulse_position::{Probe, SwitchVector};
use std::io::{self, BufWriter, Write};

fn sweep<M: MagneticModel<f64> + Clone>(name: &str, magnetics: M, out: &mut impl Write) -> io::Result<()> {
    let params = MotorParams::<f64>::chbeb2009();
    let vdc = InverterParams::<f64>::chbeb2009().dc_voltage();
    for deg in 0..360 {
        let mut sim = Simulator::new(params, magnetics.clone(), RotorMode::Locked);
        sim.set_angle(f64::from(deg).to_radians());
        let mut probe = SimProbe::new(sim, vdc);
        for (pulse, t) in [("short", TABLE_III.short_pulse), ("long", TABLE_III.long_pulse)] {
            for v in SwitchVector::ALL {
                let i = probe.pulse(v, t).map_err(io::Error::other)?;
                probe.decay(5e-3).map_err(io::Error::other)?;
                writeln!(out, "{deg},{pulse},{v},{name},{:.6},{:.6},{:.6}", i.a, i.b, i.c)?;
            }
        }
    }
    Ok(())
}

fn main() -> io::Result<()> {
    let params = MotorParams::<f64>::chbeb2009();
    let mut out = BufWriter::new(io::stdout().lock());
    writeln!(out, "theta_deg,pulse,vector,model,peak_a,peak_b,peak_c")?;
    sweep("linear", Linear::new(&params), &mut out)?;
    sweep("saturating", SaturatingD::chbeb2009(), &mut out)?;
    out.flush()
}
