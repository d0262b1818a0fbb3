//! The pulse test on the built-in motor (Table III of Chbeb et al. 2009, saturating, locked) at a few
//! rotor angles, through the simulator behind the probe trait with a 20 mA rms, 12-bit current sensor:
//! the angle found, its error, the polarity verdict with its margin, the pulses and the test's time.
//!
//! ```text
//! cargo run -p pulse-position --features sim --example detect
//! ```

use pmsm_model::magnetics::SaturatingD;
use pmsm_model::params::{InverterParams, MotorParams};
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::SimProbe;
use pulse_position::{Detector, DetectorConfig, Polarity};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let detector = Detector::new(DetectorConfig::default())?;
    println!("true_deg,found_deg,error_deg,polarity,margin,pulses,test_ms");
    for (k, deg) in [0.0f64, 40.0, 95.0, 200.0, 333.0].into_iter().enumerate() {
        let mut sim =
            Simulator::new(MotorParams::<f64>::chbeb2009(), SaturatingD::chbeb2009(), RotorMode::Locked);
        sim.set_angle(deg.to_radians());
        let sensor = CurrentSensor::new(CurrentSensorSpec::adc12(0.02), k as u64)?;
        let mut probe =
            SimProbe::new(sim, InverterParams::<f64>::chbeb2009().dc_voltage()).with_sensor(sensor);
        let d = detector.detect(&mut probe)?;
        let verdict = match d.polarity.polarity {
            Polarity::AsEstimated => "as-estimated",
            Polarity::Flipped => "flipped",
            Polarity::Ambiguous => "ambiguous",
        };
        let (found, error) = match d.angle() {
            Some(a) => {
                let a = a.to_degrees().rem_euclid(360.0);
                (format!("{a:.2}"), format!("{:+.2}", (a - deg + 180.0).rem_euclid(360.0) - 180.0))
            }
            None => ("-".into(), "-".into()),
        };
        println!(
            "{deg},{found},{error},{verdict},{:.3},{},{:.2}",
            d.polarity.margin,
            d.pulses,
            d.test_time * 1e3
        );
    }
    Ok(())
}
