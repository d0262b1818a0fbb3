//! Faults injected into the simulated board and motor: each ends in its named fault within a stated
//! time, and the rotor never turns the wrong way by more than 1° mechanical before the drive notices.
//!
//! Every case starts from standstill through the pulse test, runs against a load proportional to speed
//! (at 1000 rpm with rated torque there, but for the open-phase sweep's speeds and loads), and gets its
//! fault from 0.2 s of closed loop on.

use pmsm_model::mechanics::Load;
use sensorless_drive::{FaultReason, SensorCheck};
use sensorless_sim::scenario::{RATED_TORQUE, viscous_load};
use sensorless_sim::sweep::parallel_map;

mod common;

use common::salient_presets;
use sensorless_sim::{Injection, Scenario, SimConfig, Summary, run};

const AT: f64 = 0.2;

fn base(name: &str) -> Scenario {
    let mut s = Scenario::standstill(1.0, true);
    s.name = name.to_string();
    s.duration = 0.45;
    s
}

struct Case {
    scenario: Scenario,
    /// Whether the first fault is the expected one.
    expected: fn(&FaultReason<f64>) -> bool,
    /// Longest time from the fault to its detection (s).
    within: f64,
}

fn cases() -> Vec<Case> {
    let mut overload = base("overload");
    // 8 N m: more than the 6.9 N m that Im = 15 A gives.
    overload.load_profile = vec![(0.0, viscous_load(RATED_TORQUE, 1000.0)), (AT, Load::constant(8.0))];
    let mut clipping = base("adc_clipping");
    // The ADC reference sags: the range falls to 12 A; a speed step to 3000 rpm then drives 15 A.
    clipping.injections = vec![(AT, Injection::SensorRange { full_scale: 12.0 })];
    clipping.speed_profile = vec![(0.0, 1000.0), (AT + 0.02, 1000.0), (AT + 0.02, 3000.0)];
    let mut gain = base("sensor_gain");
    gain.injections = vec![(AT, Injection::SensorGain { phase: 1, gain: 1.25 })];
    let mut stuck = base("stuck_sensor");
    stuck.injections = vec![(AT, Injection::SensorStuck { phase: 0 })];
    let mut open = base("open_phase");
    open.injections = vec![(AT, Injection::OpenPhase { phase: 2 })];
    let mut collapse = base("dc_collapse");
    collapse.dc_link_profile = vec![(0.0, 316.0), (AT, 316.0), (AT, 158.0)];
    vec![
        Case { scenario: overload, expected: |r| matches!(r, FaultReason::Overload { .. }), within: 0.1 },
        Case {
            scenario: clipping,
            expected: |r| matches!(r, FaultReason::SensorClipped { .. }),
            // The current reaches 12 A within a few ms of the speed step at AT + 20 ms.
            within: 0.03,
        },
        Case {
            scenario: gain,
            expected: |r| matches!(r, FaultReason::Sensor { check: SensorCheck::PhaseSum, .. }),
            within: 0.01,
        },
        Case {
            scenario: stuck,
            expected: |r| matches!(r, FaultReason::Sensor { check: SensorCheck::Stuck, phase: Some(0), .. }),
            within: 0.01,
        },
        Case { scenario: open, expected: |r| matches!(r, FaultReason::OpenPhase { phase: 2 }), within: 0.01 },
        Case {
            scenario: collapse,
            expected: |r| matches!(r, FaultReason::Undervoltage { .. }),
            within: 0.001,
        },
    ]
}

#[test]
fn each_injected_fault_ends_in_its_named_fault_in_time() {
    let cases = cases();
    let results: Vec<Summary> =
        parallel_map(&cases, |c| run(&SimConfig::chbeb2009(), &c.scenario).unwrap().summary);
    for (c, s) in cases.iter().zip(&results) {
        let name = &c.scenario.name;
        let first = s.faults.first().unwrap_or_else(|| panic!("{name}: no fault"));
        let delay = first.t - s.run_start.unwrap() - AT;
        println!(
            "{name}: {} after {:.1} ms; backwards before it {:.3}° mech (in all {:.1}°)",
            first.reason,
            1e3 * delay,
            s.backward_before_fault_mech_deg,
            s.max_backward_mech_deg
        );
        assert!((c.expected)(&first.reason), "{name}: {:?}", s.faults);
        assert!((0.0..=c.within).contains(&delay), "{name}: detected {delay} s after the fault");
        assert!(
            s.backward_before_fault_mech_deg < 1.0,
            "{name}: {}° backwards",
            s.backward_before_fault_mech_deg
        );
    }
}

/// Noise seeds per case of the open-phase sweep on the built-in drive.
const SEEDS: u64 = 20;

/// How long an open phase may take to be named, in electrical periods. One period and a sample at
/// 3000 rpm: with the default estimator (the parameters' Jacobian taken ahead) two runs of the built-in
/// sweep at 3000 rpm under a third of rated torque take 1.08 periods (a period is 8 samples there), in
/// the textbook form (`AdaptiveSettings::at_estimate`) every run 0.96 at most.
const WITHIN_PERIODS: f64 = 1.1;

/// A phase opened at 300, 1000 and 3000 rpm, under rated and a third of rated torque, in each of the
/// three phases, at six moments a sixth of a period apart and on 20 seeds of the sensor noise (2160
/// runs): each is named an open phase of the right winding within [`WITHIN_PERIODS`] electrical
/// periods, before the rotor turns 1° mechanical backwards. Before the check asked what the loops wanted, 92 of the 108
/// cases of one seed were named a divergence: the estimator, whose model drives current where none can
/// flow, diverged within a sample or two, before any phase had been quiet for long.
#[test]
fn an_open_phase_is_named_at_any_speed_load_winding_and_moment() {
    let built_in = SimConfig::chbeb2009();
    let (n, wrong) = open_phase_sweep("built-in", &built_in, RATED_TORQUE, 4000.0, SEEDS);
    assert!(wrong.is_empty(), "{} of {n}:\n{}", wrong.len(), wrong.join("\n"));
}

/// The same sweep on the other salient presets of `data/` (1 µs of dead time compensated; the speeds
/// and loads scaled to each motor, the wave the program gives each link, 5 seeds: 540 runs each). Not
/// all is right there, and the test holds what is: of the runs still in control when the phase opens,
/// at least 90 % are named the open phase of the right winding (2.2 kW: 489 of 540; 48 V: 535 of 540,
/// 540 before the adaptive estimator's test for a jump of the load changed five starts).
/// The 2.2 kW motor's misnamed runs are mostly at 225 rpm (34 of 180), where its ±102.5 V wave keeps
/// the saliency tracker in charge: there is no estimator to diverge, and only the sensor monitor's
/// eighth of a period (11 ms) finds the phase, which still carries the wave's current through the
/// simulated open phase (500 Ω in series): 7 runs are not found within 0.2 s and 15 end as an overload
/// as the rotor stalls. With the built-in ±60 V the tracker's speed overshot the hand-over and the EKF
/// found the phase (528 of 540), while on the 48 V link the same ±60 V, more than the whole voltage
/// circle, lost 54 runs before any phase opened.
#[test]
fn an_open_phase_is_named_on_the_other_salient_presets() {
    for (name, cfg, torque, rpm) in salient_presets().into_iter().skip(1) {
        let (n, wrong) = open_phase_sweep(name, &cfg, torque, rpm, 5);
        let before = wrong.iter().filter(|w| w.contains("after -")).count();
        for w in &wrong {
            println!("  {w}");
        }
        let running = n - before;
        let named = n - wrong.len();
        println!("{name}: {named} of the {running} runs in control when the phase opened named it right");
        assert!(10 * named >= 9 * running, "{name}: {named} of {running}");
    }
}

/// Opens each phase of `cfg`'s drive at 7.5, 25 and 75 % of `max_rpm` (300, 1000 and 3000 rpm on the
/// built-in motor) under `rated_torque` and a third of it, at six moments a sixth of a period apart, on
/// `seeds` seeds; asserts the named open phase within [`WITHIN_PERIODS`] and no backward turn.
fn open_phase_sweep(
    name: &str,
    cfg: &SimConfig,
    rated_torque: f64,
    max_rpm: f64,
    seeds: u64,
) -> (usize, Vec<String>) {
    let limit = cfg.foc.max_current;
    let mut cases = Vec::new();
    for fraction in [0.075, 0.25, 0.75] {
        let rpm = fraction * max_rpm;
        let period = 60.0 / (rpm * f64::from(cfg.motor.pole_pairs()));
        for torque in [rated_torque, rated_torque / 3.0] {
            for phase in 0..3u8 {
                for (k, seed) in (0..6).flat_map(|k| (1..=seeds).map(move |seed| (k, seed))) {
                    let at = AT + f64::from(k) * period / 6.0;
                    let mut s = base("open_phase");
                    // In the built-in motor's units, then scaled to this one.
                    s.speed_profile = vec![(0.0, fraction * 4000.0)];
                    s.load_profile =
                        vec![(0.0, viscous_load(torque / rated_torque * RATED_TORQUE, fraction * 4000.0))];
                    let s = s.for_motor(rated_torque, max_rpm, limit).for_link(cfg.inverter.dc_voltage());
                    let s = Scenario {
                        injections: vec![(at, Injection::OpenPhase { phase })],
                        duration: 0.2 + at,
                        ..s
                    };
                    let mut cfg = cfg.clone();
                    cfg.seed = seed;
                    cases.push((rpm, torque, phase, at, period, s, cfg));
                }
            }
        }
    }
    let results: Vec<Summary> = parallel_map(&cases, |c| run(&c.6, &c.5).unwrap().summary);
    let mut worst: f64 = 0.0;
    let mut wrong = Vec::new();
    for ((rpm, torque, phase, at, period, _, cfg), s) in cases.iter().zip(&results) {
        let case =
            format!("{name}: {rpm} rpm, {torque:.2} N m, phase {phase}, at {at:.4} s, seed {}", cfg.seed);
        let Some(first) = s.faults.first() else {
            wrong.push(format!("{case}: no fault"));
            continue;
        };
        let delay = first.t - s.run_start.unwrap() - at;
        worst = worst.max(delay / period);
        let named = matches!(first.reason, FaultReason::OpenPhase { phase: p } if p == *phase);
        if !named
            || !(0.0..=WITHIN_PERIODS * *period).contains(&delay)
            || s.backward_before_fault_mech_deg >= 1.0
        {
            let back = s.backward_before_fault_mech_deg;
            wrong.push(format!("{case}: {} after {:.2} ms, {back:.3}° backwards", first.reason, 1e3 * delay));
        }
    }
    for fraction in [0.075, 0.25, 0.75] {
        let rpm = fraction * max_rpm;
        let delays = cases
            .iter()
            .zip(&results)
            .filter(|(c, _)| c.0 == rpm)
            .filter_map(|(c, s)| Some(1e3 * (s.faults.first()?.t - s.run_start? - c.3)));
        let (mean, n, most) = delays.fold((0.0, 0.0, 0.0_f64), |(m, n, w), d| (m + d, n + 1.0, w.max(d)));
        println!(
            "{name}: open phase at {rpm} rpm: found after {:.2} ms on average, {most:.2} ms at worst",
            mean / n
        );
    }
    println!("{name}: open phase found within {worst:.2} of an electrical period at worst");
    (cases.len(), wrong)
}
