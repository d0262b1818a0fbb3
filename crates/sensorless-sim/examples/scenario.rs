//! Runs named scenario presets on the built-in drive and prints their summaries.
//!
//! `cargo run -p sensorless-sim --example scenario -- paper fig6 steps` (no argument: every preset).

use sensorless_sim::trace::polarity_name;
use sensorless_sim::{Scenario, SimConfig, run};

fn opt(x: Option<f64>) -> String {
    x.map_or_else(|| "-".to_string(), |v| format!("{v:.3}"))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut names: Vec<String> = std::env::args().skip(1).collect();
    if names.is_empty() {
        names = Scenario::PRESETS.iter().map(|s| s.to_string()).collect();
    }
    let config = SimConfig::chbeb2009();
    for name in names {
        let scenario = Scenario::preset(&name)?;
        let s = run(&config, &scenario)?.summary;
        println!("{name}:");
        for d in &s.detections {
            println!(
                "  detection at {:.3} s: true {:.2}°, detected {}°, error {}°, polarity {} (margin {:.3})",
                d.t,
                d.true_angle.to_degrees(),
                opt(d.angle.map(f64::to_degrees)),
                opt(d.error_deg),
                polarity_name(d.polarity),
                d.margin
            );
        }
        println!(
            "  convergence {} s, steady angle error {}° ± {}°, speed {} rpm, estimate bias {} rpm, backwards {:.3}° mech",
            opt(s.convergence_time),
            opt(s.angle_error_mean_deg),
            opt(s.angle_error_std_deg),
            opt(s.speed_mean_rpm),
            opt(s.speed_estimate_bias_rpm),
            s.max_backward_mech_deg
        );
        for f in &s.faults {
            println!("  fault `{}` at {:.4} s: {}", f.reason.name(), f.t, f.reason);
        }
        for c in &s.catches {
            println!("  motion check at {:.4} s: {} ({:.0} rpm true)", c.t, c.verdict, c.speed_rpm);
        }
        println!("  final phase {}, speed {:.1} rpm", s.final_phase.name(), s.final_speed_rpm);
    }
    Ok(())
}
