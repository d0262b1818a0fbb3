//! Zero speed under rated load on a cross-saturating plant: the saliency tracker locks on the
//! incremental inductance's turned axis, off the rotor by the shift the magnetic model predicts, until
//! `InjectionSettings::axis_shift` (fitted from that model) removes it. The drive of
//! `full_speed_range.rs`: switching inverter, 20 mA rms noise, 12-bit ADC, 1 µs dead time compensated,
//! the estimator's `Rs` 30 % high and `ψf` 10 % low, seed 1. Run with `-- --nocapture` for the figures
//! `docs/low-speed.md` reports.

use pmsm_model::frames::Dq;
use pmsm_model::magnetics::MagneticModel;
use sensorless_drive::{InjectionSettings, PhaseKind};
use sensorless_sim::sweep::{Statistics, parallel_map_on};
use sensorless_sim::{Magnetics, Record, Scenario, SimConfig, Trace, run};

/// Seconds after the start of the closed loop: unloaded, then held at rated load once the load step's
/// transient (0.4 s, `full_speed_range.rs`) and the speed loop (1 s) have settled.
const UNLOADED: (f64, f64) = (0.3, 1.0);
const LOADED: (f64, f64) = (2.0, 3.5);

/// `Scenario::zero_speed` cut to one load step: rated load from 1 s to the end at 3.5 s.
fn scenario() -> Scenario {
    let mut s = Scenario::zero_speed();
    s.load_profile.truncate(1);
    s.duration = 3.6;
    s.steady_window = Some(LOADED);
    s
}

fn drive(magnetics: Magnetics, axis_shift: f64) -> SimConfig {
    let mut cfg = SimConfig::chbeb2009().with_dead_time(1e-6).unwrap();
    cfg.plant.magnetics = magnetics;
    cfg.injection = cfg.injection.map(|i| InjectionSettings { axis_shift, ..i });
    cfg
}

/// The records of a window, seconds after the closed loop started.
fn window(t: &Trace, (a, b): (f64, f64)) -> Vec<&Record> {
    let t0 = t.summary.run_start.expect("the drive reached the closed loop");
    t.records.iter().filter(|r| r.t >= t0 + a && r.t < t0 + b).collect()
}

/// Statistics of a figure over a window.
fn stats(t: &Trace, w: (f64, f64), f: impl Fn(&Record) -> f64) -> Statistics {
    Statistics::of(&window(t, w).into_iter().map(f).collect::<Vec<_>>()).expect("finite figures")
}

fn error_deg(r: &Record) -> f64 {
    r.angle_error.to_degrees()
}

/// The run's angle error unloaded and loaded (degrees), checked to have run without a fault.
fn errors(name: &str, t: &Trace) -> (Statistics, Statistics) {
    let s = &t.summary;
    assert!(s.faults.is_empty(), "{name}: {:?}", s.faults);
    assert_eq!(s.final_phase, PhaseKind::Run, "{name}");
    let (idle, held) = (stats(t, UNLOADED, error_deg), stats(t, LOADED, error_deg));
    println!(
        "{name}: unloaded {:+.2}° ± {:.2}°, rated load {:+.2}° ± {:.2}° (worst {:.2}°)",
        idle.mean, idle.std, held.mean, held.std, held.worst
    );
    (idle, held)
}

#[test]
fn the_axis_shift_from_the_magnetic_model_removes_the_cross_saturation_error() {
    let sc = scenario();
    let runs = parallel_map_on(2, &[Magnetics::Saturating, Magnetics::CrossSaturating], |&m| {
        run(&drive(m, 0.0), &sc).unwrap()
    });
    let (_, plain) = errors("no cross-saturation", &runs[0]);
    let (idle, shifted) = errors("cross-saturation, no axis shift", &runs[1]);

    // The shift the plant's model predicts at the mean current it carried under load (the truth).
    let model = Magnetics::cross_saturating(&SimConfig::chbeb2009().motor).unwrap();
    let mean = |f: fn(&Record) -> f64| stats(&runs[1], LOADED, f).mean;
    let current = Dq::new(mean(|r| r.i_d), mean(|r| r.i_q));
    let predicted = model.saliency_axis_shift(model.flux(current)).to_degrees();
    let measured = shifted.mean - plain.mean;
    println!(
        "at ({:.2} A, {:.2} A): shift predicted {predicted:.2}°, measured {measured:.2}° (the error's mean \
         against the plant without cross-saturation); unloaded {:+.2}°",
        current.d, current.q, idle.mean
    );
    // The tracker reads the incremental inductance averaged over its ±3 A ripple (seeds 1–8: 0.06° to
    // 0.18° below the prediction at the mean current), and the noise moves the mean by a few hundredths
    // of a degree: within 0.3°, and with the model's sign (the estimate leads under motoring load).
    assert!(predicted > 4.5 && (measured - predicted).abs() < 0.3, "{measured}° against {predicted}°");
    assert!(idle.mean.abs() < 0.5, "unloaded, nothing turns the axis: {}°", idle.mean);
    assert!(shifted.worst > 3.0, "uncompensated, the spec's 3° is lost: {}°", shifted.worst);

    // The drive's compensation, fitted from the model at the operating point it commands under rated
    // load (what its own current reference reads).
    let reference = Dq::new(mean(|r| r.i_d_ref), mean(|r| r.i_q_ref));
    let axis_shift = InjectionSettings::axis_shift_of(&model, reference).unwrap();
    let fixed = run(&drive(Magnetics::CrossSaturating, axis_shift), &sc).unwrap();
    let (_, held) = errors("cross-saturation, axis shift from the model", &fixed);
    println!(
        "axis shift {:.5} rad/A ({:.2}° at {:.2} A of iq reference): rated-load error {:+.2}° (worst {:.2}°) \
         against {:+.2}° (worst {:.2}°) without cross-saturation",
        axis_shift,
        (axis_shift * reference.q).to_degrees(),
        reference.q,
        held.mean,
        held.worst,
        plain.mean,
        plain.worst
    );
    // Seeds 1–8: worst 1.89° to 2.28°, the mean within 0.09° of the plant without cross-saturation.
    assert!(held.worst <= 3.0, "{}°", held.worst);
    assert!((held.mean - plain.mean).abs() < 0.25, "{}° against {}°", held.mean, plain.mean);
}
