//! Zero speed under rated load on a cross-saturating plant: the saliency tracker locks on the
//! incremental inductance's turned axis, off the rotor by the shift the magnetic model predicts, until
//! `InjectionSettings::axis_shift` (fitted from that model) removes it. The drive of
//! `full_speed_range.rs`: switching inverter, 20 mA rms noise, 12-bit ADC, 1 µs dead time compensated,
//! the estimator's `Rs` 30 % high and `ψf` 10 % low, over 20 seeds of the sensor noise. Run with
//! `-- --nocapture` for the figures `docs/low-speed.md` reports.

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

/// Seeds of the sensor noise per plant.
const SEEDS: u64 = 20;

fn drive(magnetics: Magnetics, axis_shift: f64, seed: u64) -> SimConfig {
    let mut cfg = SimConfig { seed, ..SimConfig::chbeb2009().with_dead_time(1e-6).unwrap() };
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
    (stats(t, UNLOADED, error_deg), stats(t, LOADED, error_deg))
}

/// Prints `mean / worst / p95` of one figure over the seeds (`values`, one per run) and returns them.
fn over_seeds(name: &str, what: &str, values: &[f64]) -> Statistics {
    let s = Statistics::of(values).expect("finite figures");
    println!("{name}, {what} over {} seeds: {:+.2}° / {:.2}° / {:.2}°", values.len(), s.mean, s.worst, s.p95);
    s
}

/// The runs of `magnetics` with `axis_shift` over the seeds: each seed's unloaded and loaded errors.
fn runs(name: &str, magnetics: Magnetics, axis_shift: f64) -> (Vec<Trace>, Vec<(Statistics, Statistics)>) {
    let sc = scenario();
    let seeds: Vec<u64> = (1..=SEEDS).collect();
    let traces = parallel_map_on(2, &seeds, |&seed| run(&drive(magnetics, axis_shift, seed), &sc).unwrap());
    let errs: Vec<_> = traces.iter().map(|t| errors(name, t)).collect();
    let pick = |f: fn(&(Statistics, Statistics)) -> f64| errs.iter().map(f).collect::<Vec<_>>();
    over_seeds(name, "unloaded mean", &pick(|e| e.0.mean));
    over_seeds(name, "rated-load mean", &pick(|e| e.1.mean));
    over_seeds(name, "rated-load σ", &pick(|e| e.1.std));
    over_seeds(name, "rated-load worst", &pick(|e| e.1.worst));
    (traces, errs)
}

#[test]
fn the_axis_shift_from_the_magnetic_model_removes_the_cross_saturation_error() {
    let (_, plain) = runs("no cross-saturation", Magnetics::Saturating, 0.0);
    let (crossed, shifted) = runs("cross-saturation, no axis shift", Magnetics::CrossSaturating, 0.0);

    // The shift the plant's model predicts at the mean current each run carried under load (the truth),
    // against the error's mean over the plant without cross-saturation on the same seed.
    let model = Magnetics::cross_saturating(&SimConfig::chbeb2009().motor).unwrap();
    let mean = |t: &Trace, f: fn(&Record) -> f64| stats(t, LOADED, f).mean;
    let mut gaps = Vec::new();
    for (k, t) in crossed.iter().enumerate() {
        let current = Dq::new(mean(t, |r| r.i_d), mean(t, |r| r.i_q));
        let predicted = model.saliency_axis_shift(model.flux(current)).to_degrees();
        let measured = shifted[k].1.mean - plain[k].1.mean;
        // The tracker reads the incremental inductance averaged over its ±3 A ripple, a little below the
        // prediction at the mean current, and the noise moves the mean by a few hundredths of a degree:
        // within 0.3°, and with the model's sign (the estimate leads under motoring load).
        assert!(
            predicted > 4.5 && (measured - predicted).abs() < 0.3,
            "seed {}: {measured}° against {predicted}°",
            k + 1
        );
        assert!(shifted[k].0.mean.abs() < 0.5, "unloaded, nothing turns the axis: {}°", shifted[k].0.mean);
        assert!(shifted[k].1.worst > 3.0, "uncompensated, the spec's 3° is lost: {}°", shifted[k].1.worst);
        gaps.push(predicted - measured);
        if k == 0 {
            println!(
                "seed 1 at ({:.2} A, {:.2} A): shift predicted {predicted:.2}°, measured {measured:.2}°",
                current.d, current.q
            );
        }
    }
    over_seeds("cross-saturation", "prediction less the measured shift", &gaps);

    // The drive's compensation, fitted from the model at the operating point it commands under rated
    // load (what its own current reference reads, seed 1).
    let reference = Dq::new(mean(&crossed[0], |r| r.i_d_ref), mean(&crossed[0], |r| r.i_q_ref));
    let axis_shift = InjectionSettings::axis_shift_of(&model, reference).unwrap();
    println!(
        "axis shift {axis_shift:.5} rad/A ({:.2}° at {:.2} A of iq reference)",
        (axis_shift * reference.q).to_degrees(),
        reference.q
    );
    let (_, fixed) =
        runs("cross-saturation, axis shift from the model", Magnetics::CrossSaturating, axis_shift);
    let left: Vec<f64> = fixed.iter().zip(&plain).map(|(f, p)| f.1.mean - p.1.mean).collect();
    over_seeds(
        "cross-saturation, axis shift from the model",
        "rated-load mean less the plain plant's",
        &left,
    );
    for (k, (f, d)) in fixed.iter().zip(&left).enumerate() {
        assert!(f.1.worst <= 3.0, "seed {}: {}°", k + 1, f.1.worst);
        assert!(d.abs() < 0.25, "seed {}: {d}° against the plant without cross-saturation", k + 1);
    }
}
