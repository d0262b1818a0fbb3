//! The built-in motor (Table III of Chbeb et al. 2009) locked with its magnet north at 0°, 90° and 180°
//! from phase a, and a 300 µs voltage pulse on vector (100) from the 316 V link: the phase-a current
//! every 30 µs. Along the magnet (0°) the d axis saturates and the current rises fastest; against it
//! (180°) the magnet's bias is removed first; across it (90°) the current sees Lq, the largest inductance.
//!
//! ```text
//! cargo run -p pmsm-model --example pulse_response
//! ```

use pmsm_model::inverter::SwitchState;
use pmsm_model::magnetics::SaturatingD;
use pmsm_model::params::{MotorParams, chbeb2009::TABLE_III};
use pmsm_model::sim::{RotorMode, Simulator};

fn main() {
    let angles = [0.0, 90.0, 180.0];
    let mut sims = angles.map(|deg: f64| {
        let mut sim =
            Simulator::new(MotorParams::<f64>::chbeb2009(), SaturatingD::chbeb2009(), RotorMode::Locked);
        sim.set_angle(deg.to_radians());
        sim
    });
    println!("t_us,ia_at_0deg,ia_at_90deg,ia_at_180deg");
    let dt = 30e-6;
    for k in 1..=10 {
        let i: Vec<String> = sims
            .iter_mut()
            .map(|sim| {
                sim.step_switch_state(SwitchState::S100, TABLE_III.dc_voltage, dt);
                format!("{:.3}", sim.currents().a)
            })
            .collect();
        println!("{:.0},{}", f64::from(k) * dt * 1e6, i.join(","));
    }
}
