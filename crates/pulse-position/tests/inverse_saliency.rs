//! A rotor with inverse saliency (`Ld > Lq`): the largest short-pulse peak lies on the q axis. Told so
//! (`Saliency::DAboveQ`), the detector finds the d axis and the polarity over the whole turn; not told,
//! it is 90° off — the case to reject or configure, never to guess.

use pmsm_model::frames::angle_diff;
use pmsm_model::magnetics::{CHBEB2009_B, SATURATION_EXPONENT, SaturatingD};
use pmsm_model::params::{MotorParams, MotorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::SimProbe;
use pulse_position::{Detector, DetectorConfig, Saliency};

/// The built-in motor with its inductances swapped: Ld = 7.58 mH, Lq = 5.47 mH, d axis saturating.
fn inverse(theta: f64) -> SimProbe<f64, SaturatingD<f64>> {
    let t = MotorParams::<f64>::chbeb2009().spec();
    let p = MotorParams::new(MotorSpec { ld: t.lq, lq: t.ld, ..t }).unwrap();
    let m = SaturatingD::with_ld_and_b(&p, CHBEB2009_B, SATURATION_EXPONENT).unwrap();
    let mut sim = Simulator::new(p, m, RotorMode::Locked);
    sim.set_angle(theta);
    SimProbe::new(sim, 316.0)
}

#[test]
fn told_the_saliency_is_inverse_the_detector_finds_the_d_axis_and_the_polarity() {
    let told =
        Detector::new(DetectorConfig { saliency: Saliency::DAboveQ, ..DetectorConfig::default() }).unwrap();
    let naive = Detector::new(DetectorConfig::default()).unwrap();
    let (mut worst, mut naive_best) = (0.0f64, f64::INFINITY);
    for k in 0..24 {
        let theta = f64::from(k) * 15f64.to_radians() + 0.05;
        let d = told.detect(&mut inverse(theta)).unwrap();
        let err = angle_diff(d.angle().expect("polarity decided"), theta).abs().to_degrees();
        worst = worst.max(err);
        // Untold, the modulo-180° angle is the q axis.
        let n = naive.detect(&mut inverse(theta)).unwrap();
        let off = angle_diff(2.0 * n.angle_mod_pi, 2.0 * theta).abs().to_degrees() / 2.0;
        naive_best = naive_best.min(off);
        // The identified inductances come out on their own axes.
        let l = d.inductances(316.0, 1.4).unwrap();
        assert!(l.ld > l.lq, "{l:?}");
    }
    println!(
        "inverse saliency: worst error {worst:.2}° when told, untold at least {naive_best:.1}° off (mod 180°)"
    );
    assert!(worst < 5.0, "{worst}°");
    assert!(naive_best > 80.0, "{naive_best}°");
}
