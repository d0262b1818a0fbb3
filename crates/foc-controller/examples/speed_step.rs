//! The controller alone, with an encoder's angle: the built-in motor (Table III of Chbeb et al. 2009)
//! on the averaged inverter, a speed step from rest to 1000 rpm, and the rated load (3.3 N m) from
//! 0.15 s. Prints every 10 ms the speed, the dq current references and the currents, and the
//! modulation index: the current limit during the acceleration, MTPA's negative id under load.
//!
//! ```text
//! cargo run -p foc-controller --example speed_step
//! ```

use foc_controller::{CurrentStrategy, FocConfig, FocController, FocInput};
use pmsm_model::inverter::PwmMode;
use pmsm_model::magnetics::Linear;
use pmsm_model::mechanics::{Load, electrical_to_rpm, rpm_to_electrical};
use pmsm_model::params::{InverterParams, MotorParams};
use pmsm_model::sim::{RotorMode, Simulator};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let motor = MotorParams::<f64>::chbeb2009();
    let inverter = InverterParams::<f64>::chbeb2009();
    let config = FocConfig::<f64>::chbeb2009().with_strategy(CurrentStrategy::Mtpa);
    let ts = config.sample_time;
    let mut foc = FocController::new(config)?;
    let mut sim = Simulator::new(motor, Linear::new(&motor), RotorMode::Free);
    let speed_ref = rpm_to_electrical(&motor, 1000.0);
    println!("t_s,rpm,id_ref,iq_ref,id,iq,modulation_index");
    for k in 0..600 {
        let t = f64::from(k) * ts;
        if k == 300 {
            sim.set_load(Load::constant(3.3));
        }
        let i_ab = sim.currents().to_alpha_beta();
        let input = FocInput {
            i_ab,
            theta: sim.angle(),
            omega: sim.speed(),
            speed_ref,
            dc_voltage: inverter.dc_voltage(),
            ..FocInput::default()
        };
        let out = foc.step(input)?;
        if k % 20 == 0 {
            let (i, v) = (sim.currents_dq(), out.v_ab.unwrap_or_default());
            let m = v.alpha.hypot(v.beta) * 3f64.sqrt() / inverter.dc_voltage();
            let r = out.i_dq_ref;
            println!(
                "{t:.3},{:.1},{:.2},{:.2},{:.2},{:.2},{m:.3}",
                electrical_to_rpm(&motor, sim.speed()),
                r.d,
                r.q,
                i.d,
                i.q
            );
        }
        let duties = out.duties().ok_or("the dq PI drives by duties")?;
        sim.step_pwm(duties, &inverter, PwmMode::Averaged, ts);
    }
    Ok(())
}
