//! The whole sequence on a free rotor (Table III inertia and friction, no load): the pulses must not move it.

mod common;

use common::{Model, MotorProbe};
use pmsm_model::sim::RotorMode;
use proptest::prelude::*;
use pulse_position::{Detector, DetectorConfig};

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn detection_moves_the_rotor_less_than_a_degree(deg in 0.0..360.0f64) {
        let th = deg.to_radians();
        let mut probe = MotorProbe::new(Model::Saturating, th, RotorMode::Free);
        let r = Detector::new(DetectorConfig::default()).unwrap().detect(&mut probe).unwrap();
        let (end, time) = probe.angle_and_time();
        let moved = (end - th).abs().to_degrees();
        prop_assert!(moved < 1.0, "moved {moved}° at {deg}°");
        prop_assert!(r.test_time < 20e-3, "took {} ms", r.test_time * 1e3);
        // The reported test time is the simulated time: pulses and decays are all accounted for.
        prop_assert!((r.test_time - time).abs() < 1e-9);
        // Moving that little, the rotor is still found where it started.
        prop_assert!(common::err_deg(r.angle().expect("decided"), th) < 1.0);
    }
}

/// The largest displacement over a 1° grid, for the docs.
#[test]
fn worst_displacement_over_the_turn() {
    let moved = common::par_map(360, |deg| {
        let th = (deg as f64).to_radians();
        let mut probe = MotorProbe::new(Model::Saturating, th, RotorMode::Free);
        let r = Detector::new(DetectorConfig::default()).unwrap().detect(&mut probe).unwrap();
        ((probe.angle_and_time().0 - th).abs().to_degrees(), r.test_time)
    });
    let worst = moved.iter().map(|m| m.0).fold(0.0, f64::max);
    let longest = moved.iter().map(|m| m.1).fold(0.0, f64::max);
    println!("free rotor: worst displacement {worst:.4}° electrical, longest test {:.2} ms", longest * 1e3);
    assert!(worst < 1.0 && longest < 20e-3);
    // The pulses do move it measurably: the simulated rotor is really free.
    assert!(worst > 1e-4, "{worst}");
}
