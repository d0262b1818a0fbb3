//! Detection error of the pulse test against rotor angle and current-sensor noise on the built-in Table III
//! motor (saturating model, 12-bit ADC over ±20 A), for the closed form, the table method and both
//! polarity rules.
//!
//! ```text
//! cargo run --release -p pulse-position --features sim --example detection_error
//! ```
//!
//! Prints, per noise level, the rms and worst error of θ modulo 180° over 360 angles × 10 trials, the
//! share of errors above 15°, the tests refused for too little saliency above the noise, and the wrong and
//! ambiguous polarity calls of each rule; then the error
//! against angle (every 15°) at 20 mA.

use pmsm_model::magnetics::SaturatingD;
use pmsm_model::params::{InverterParams, MotorParams};
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::SimProbe;
use pulse_position::{AngleMethod, Detection, Detector, DetectorConfig, PolarityRule};
use std::f64::consts::PI;

const TRIALS: u64 = 10;

type Outcome = Result<Detection<f64>, pulse_position::Error<f64, pulse_position::sim::SimProbeError>>;

fn run(cfg: DetectorConfig<f64>, deg: u32, noise: f64, seed: u64) -> Outcome {
    let params = MotorParams::<f64>::chbeb2009();
    let vdc = InverterParams::<f64>::chbeb2009().dc_voltage();
    let mut sim = Simulator::new(params, SaturatingD::chbeb2009(), RotorMode::Locked);
    sim.set_angle(f64::from(deg).to_radians());
    let sensor = CurrentSensor::new(CurrentSensorSpec::adc12(noise), seed).expect("valid sensor");
    let mut probe = SimProbe::new(sim, vdc).with_sensor(sensor);
    Detector::new(cfg).expect("valid config").detect(&mut probe)
}

fn err_mod_pi(a: f64, deg: u32) -> f64 {
    let e = (a - f64::from(deg).to_radians()).rem_euclid(PI);
    e.min(PI - e).to_degrees()
}

fn main() {
    let base = DetectorConfig { short_repeats: 1, long_repeats: 3, ..DetectorConfig::default() };
    let table = DetectorConfig { angle_method: AngleMethod::Table, ..base };
    let paper = DetectorConfig { polarity_rule: PolarityRule::PaperTable2, ..base };
    println!(
        "noise_ma,method,rms_deg,worst_deg,over_15deg_pct,refused,robust_wrong,robust_ambiguous,table2_wrong,table2_ambiguous"
    );
    for noise_ma in [0.0, 10.0, 20.0, 50.0, 100.0] {
        let noise = noise_ma * 1e-3;
        for (name, cfg) in [("closed_form", base), ("table", table)] {
            let (mut sq, mut worst, mut over, mut n, mut refused) = (0.0, 0.0f64, 0u32, 0u32, 0u32);
            let mut pol = [0u32; 4];
            for deg in 0..360 {
                let th = f64::from(deg).to_radians();
                for t in 0..TRIALS {
                    let seed = (u64::from(deg) << 32) | t;
                    // Refusals (too little saliency left above the noise) are counted, not scored.
                    let Ok(r) = run(cfg, deg, noise, seed) else {
                        refused += 1;
                        continue;
                    };
                    let e = err_mod_pi(r.angle_mod_pi, deg);
                    sq += e * e;
                    worst = worst.max(e);
                    over += u32::from(e > 15.0);
                    n += 1;
                    if name == "closed_form" {
                        let Ok(p) = run(paper, deg, noise, seed) else { continue };
                        for (k, d) in [(0, &r), (2, &p)] {
                            match d.angle() {
                                None => pol[k + 1] += 1,
                                Some(a) => pol[k] += u32::from((a - th).cos() < 0.0),
                            }
                        }
                    }
                }
            }
            let rms = (sq / f64::from(n)).sqrt();
            let pct = 100.0 * f64::from(over) / f64::from(n);
            println!(
                "{noise_ma},{name},{rms:.3},{worst:.2},{pct:.2},{refused},{},{},{},{}",
                pol[0], pol[1], pol[2], pol[3]
            );
        }
    }
    println!();
    println!("theta_deg,mean_error_deg_20ma,worst_error_deg_20ma");
    for deg in (0..360).step_by(15) {
        let e: Vec<f64> = (0..TRIALS)
            .filter_map(|t| run(base, deg, 0.02, 1000 + t).ok())
            .map(|r| err_mod_pi(r.angle_mod_pi, deg))
            .collect();
        let mean = e.iter().sum::<f64>() / e.len() as f64;
        println!("{deg},{mean:.3},{:.3}", e.iter().fold(0.0f64, |a, &b| a.max(b)));
    }
}
