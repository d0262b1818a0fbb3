//! What a port implements, on a plant instead of hardware: a board of a few lines around the simulated
//! motor (Table III of Chbeb et al. 2009, saturating, on the averaged inverter) behind the two seams,
//! `PowerStage` (measure, duties, gates off) and `Probe` (the test pulses, here the simulator's), and
//! the interrupt's one call, `Drive::service`, every 500 µs. Prints the phase and the event of each
//! step where one happens, then the speed every 20 ms up to 1000 rpm.
//!
//! ```text
//! cargo run -p sensorless-drive --example board
//! ```

use core::convert::Infallible;
use pmsm_model::frames::Abc;
use pmsm_model::inverter::PwmMode;
use pmsm_model::magnetics::SaturatingD;
use pmsm_model::mechanics::{electrical_to_rpm, rpm_to_electrical};
use pmsm_model::params::{InverterParams, MotorParams};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::motion::Motion;
use pulse_position::sim::{SimProbe, SimProbeError};
use pulse_position::{PhaseCurrents, Probe, SwitchVector};
use sensorless_drive::{Drive, DriveSettings, Event, Measurement, PowerStage};

/// The plant behind the seams: what it holds between two interrupts is the last command.
struct Board {
    plant: SimProbe<f64, SaturatingD<f64>>,
    inverter: InverterParams<f64>,
    duties: Option<Abc<f64>>,
}

impl PowerStage<f64> for Board {
    type Error = Infallible;

    fn measure(&mut self) -> Result<Measurement<f64>, Infallible> {
        let currents = self.plant.simulator().currents();
        Ok(Measurement { currents, dc_voltage: self.inverter.dc_voltage(), fault_input: false })
    }

    fn set_duties(&mut self, duties: Abc<f64>) -> Result<(), Infallible> {
        self.duties = Some(duties);
        Ok(())
    }

    fn disable(&mut self) -> Result<(), Infallible> {
        self.duties = None;
        Ok(())
    }
}

impl Probe<f64> for Board {
    type Error = SimProbeError;

    fn pulse(&mut self, vector: SwitchVector, duration: f64) -> Result<PhaseCurrents<f64>, SimProbeError> {
        self.plant.pulse(vector, duration)
    }

    fn decay(&mut self, timeout: f64) -> Result<f64, SimProbeError> {
        self.plant.decay(timeout)
    }

    fn short(&mut self, duration: f64) -> Result<PhaseCurrents<f64>, SimProbeError> {
        self.plant.short(duration)
    }
}

impl Board {
    /// The hardware between two interrupts: the duties held, or the gates off.
    fn hold(&mut self, ts: f64) {
        match self.duties {
            Some(d) => {
                let inverter = self.inverter;
                self.plant.simulator_mut().step_pwm(d, &inverter, PwmMode::Averaged, ts);
            }
            None => self.plant.hold_off(ts),
        }
    }
}

/// One line for what the drive reports.
fn describe(event: &Event<f64>) -> String {
    let deg = |a: f64| a.to_degrees().rem_euclid(360.0);
    match event {
        Event::Motion(Motion::AtRest) => "motion check: at rest".into(),
        Event::Motion(m) => format!("motion check: turning or unreadable ({m:?})"),
        Event::Detected(d) => match d.angle() {
            Some(a) => {
                format!("pulse test: θ = {:.1}° ({} pulses, {:.1} ms)", deg(a), d.pulses, d.test_time * 1e3)
            }
            None => "pulse test: polarity ambiguous".into(),
        },
        Event::Seeded(seed) => format!("estimator seeded at {:.1}°", deg(seed.angle)),
        Event::Commissioned(r) => format!("resistance measured: {:.3} Ω", r.rs),
        Event::Restarted => "restarted".into(),
        Event::Aligned(a) => format!("alignment (no saliency): rotor turned to {:.1}°", deg(a.angle)),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let motor = MotorParams::<f64>::chbeb2009();
    let mut sim = Simulator::new(motor, SaturatingD::chbeb2009(), RotorMode::Free);
    sim.set_angle(40f64.to_radians());
    let inverter = InverterParams::<f64>::chbeb2009();
    let mut board = Board { plant: SimProbe::new(sim, inverter.dc_voltage()), inverter, duties: None };
    let mut drive = Drive::new(DriveSettings::<f64>::chbeb2009())?;
    drive.set_speed_reference(rpm_to_electrical(&motor, 1000.0));
    let ts = 500e-6;
    println!("the rotor is at 40°");
    for k in 0..400 {
        let out = match drive.service(&mut board, ts) {
            Ok(out) => out,
            Err(e) => return Err(format!("{e:?}").into()),
        };
        let sim = board.plant.simulator();
        if let Some(event) = out.event {
            println!("{:7.2} ms  {:<6} {}", sim.time() * 1e3, out.phase.name(), describe(&event));
        }
        if let Some(fault) = out.fault {
            println!("{:7.2} ms  fault: {fault}", sim.time() * 1e3);
        }
        if k % 40 == 0 {
            let estimate = electrical_to_rpm(&motor, out.telemetry.estimate.omega);
            let rpm = electrical_to_rpm(&motor, sim.speed());
            println!(
                "{:7.2} ms  {:<6} {rpm:7.1} rpm (estimated {estimate:7.1})",
                sim.time() * 1e3,
                out.phase.name()
            );
        }
        board.hold(ts);
    }
    Ok(())
}
