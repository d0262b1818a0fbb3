//! The detector on the simulated Table III motor, noise-free: angle modulo 180°, polarity, symmetry,
//! inductance identification and the error paths.

mod common;

use common::{Model, MotorProbe, err_mod_pi_deg, truly_flipped};
use pmsm_model::params::MotorParams;
use proptest::prelude::*;
use pulse_position::{
    AngleMethod, Detector, DetectorConfig, Error, PhaseCurrents, Polarity, PolarityRule, Probe, ProbeError,
    ProbeErrorKind, SwitchVector, VectorSet,
};
use std::f64::consts::PI;

fn detect(model: Model, theta: f64, cfg: DetectorConfig<f64>) -> pulse_position::Detection<f64> {
    let det = Detector::new(cfg).expect("valid config");
    det.detect(&mut MotorProbe::locked(model, theta)).expect("detection succeeds")
}

fn with_vectors(vectors: VectorSet) -> DetectorConfig<f64> {
    DetectorConfig { vectors, short_repeats: 1, long_repeats: 1, ..DetectorConfig::default() }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    /// θ mod 180° within 0.5° on both models from all six vectors, and on the linear model from the three
    /// phase-axis vectors alone (on the saturating model those alias the magnet bias, see
    /// `sweep_every_degree`).
    #[test]
    fn angle_mod_pi_within_half_degree(deg in 0.0..360.0f64) {
        let th = deg.to_radians();
        for model in Model::ALL {
            let sets: &[VectorSet] =
                if model == Model::Linear { &[VectorSet::PhaseAxes, VectorSet::All] } else { &[VectorSet::All] };
            for &vectors in sets {
                let r = detect(model, th, with_vectors(vectors));
                let e = err_mod_pi_deg(r.angle_mod_pi, th);
                prop_assert!(e < 0.5, "{model:?} {vectors:?} at {deg}°: error {e}°");
            }
        }
    }

    /// The robust rule names the right pole at every angle of the saturating motor, with margin.
    #[test]
    fn opposite_pairs_polarity_is_right(deg in 0.0..360.0f64) {
        let th = deg.to_radians();
        let r = detect(Model::Saturating, th, DetectorConfig::default());
        prop_assert_ne!(r.polarity.polarity, Polarity::Ambiguous);
        let full = r.angle().expect("decided");
        prop_assert!(common::err_deg(full, th) < 0.5, "at {deg}° detected {}°", full.to_degrees());
        prop_assert!(r.polarity.margin.abs() > 4.0 * DetectorConfig::<f64>::default().ambiguity_margin);
    }

    /// Rotating the rotor by 120° rotates the estimate by 120°.
    #[test]
    fn estimate_rotates_with_the_rotor(deg in 0.0..360.0f64) {
        let th = deg.to_radians();
        for model in Model::ALL {
            let a = detect(model, th, with_vectors(VectorSet::All)).angle_mod_pi;
            let b = detect(model, th + 2.0 * PI / 3.0, with_vectors(VectorSet::All)).angle_mod_pi;
            let shift = err_mod_pi_deg(b - a, 2.0 * PI / 3.0);
            prop_assert!(shift < 0.05, "{model:?} at {deg}°: shift off by {shift}°");
        }
    }

    /// The table method lands in the right 15° sector: error at most 7.5° (plus the fit's own error).
    #[test]
    fn table_method_within_half_a_sector(deg in 0.0..360.0f64) {
        let th = deg.to_radians();
        let cfg = DetectorConfig { angle_method: AngleMethod::Table, ..with_vectors(VectorSet::PhaseAxes) };
        let r = detect(Model::Linear, th, cfg);
        prop_assert!(err_mod_pi_deg(r.angle_mod_pi, th) <= 7.5 + 0.01);
    }
}

/// Every whole degree, both models: the numbers the docs quote.
#[test]
fn sweep_every_degree() {
    let worst = |model, vectors| {
        common::par_map(360, |deg| {
            let th = (deg as f64).to_radians();
            err_mod_pi_deg(detect(model, th, with_vectors(vectors)).angle_mod_pi, th)
        })
        .into_iter()
        .fold(0.0, f64::max)
    };
    let lin3 = worst(Model::Linear, VectorSet::PhaseAxes);
    let sat3 = worst(Model::Saturating, VectorSet::PhaseAxes);
    let sat6 = worst(Model::Saturating, VectorSet::All);
    println!(
        "worst θ mod 180° error: linear {lin3:.4}°, saturating 3 vectors {sat3:.4}°, 6 vectors {sat6:.4}°"
    );
    // The closed form is exact on the linear machine: what is left is integration error.
    assert!(lin3 < 0.01, "linear {lin3}");
    // The magnet bias makes the +d and −d responses differ (a cos(θ − φ) term); over three axes 120° apart
    // it aliases onto 2θ and costs the three-vector fit almost 2°. Averaging opposite vectors cancels it.
    assert!(sat3 > 1.0 && sat3 < 3.0, "three vectors on the saturating model: {sat3}");
    assert!(sat6 < 0.1, "six vectors on the saturating model: {sat6}");
}

/// On the linear model nothing distinguishes the poles: the robust rule says so instead of guessing.
#[test]
fn linear_model_polarity_is_ambiguous() {
    for deg in (0..360).step_by(7) {
        let r = detect(Model::Linear, (deg as f64).to_radians(), DetectorConfig::default());
        assert_eq!(r.polarity.polarity, Polarity::Ambiguous, "at {deg}°");
        assert!(r.angle().is_none());
    }
}

/// The paper's Table 2 rule is right near the phase axes but wrong near the sector edges (±60°, 180°).
#[test]
fn table2_rule_right_on_axes_wrong_at_edges() {
    let cfg = DetectorConfig { polarity_rule: PolarityRule::PaperTable2, ..DetectorConfig::default() };
    for deg in [0.0, 120.0, 240.0, 20.0, 100.0, 340.0] {
        let th = f64::to_radians(deg);
        let r = detect(Model::Saturating, th, cfg);
        assert!(common::err_deg(r.angle().expect("decided near an axis"), th) < 0.5, "at {deg}°");
    }
    for deg in [60.0, 180.0, 300.0] {
        let th = f64::to_radians(deg);
        let r = detect(Model::Saturating, th, cfg);
        let wrong = if truly_flipped(th, r.angle_mod_pi) { Polarity::AsEstimated } else { Polarity::Flipped };
        assert_eq!(r.polarity.polarity, wrong, "Table 2 at {deg}°");
    }
}

/// Ld and Lq from the short pulses within 2 % noise-free, on both models, with the resistive correction.
#[test]
fn inductances_within_two_percent() {
    let p = MotorParams::<f64>::chbeb2009();
    let mut worst = 0.0f64;
    let mut worst_uncorrected = 0.0f64;
    for model in Model::ALL {
        for deg in (0..180).step_by(13) {
            let r = detect(model, (deg as f64).to_radians(), with_vectors(VectorSet::All));
            let l = r.inductances(common::VDC, p.rs()).expect("identified");
            let l0 = r.inductances(common::VDC, 0.0).expect("identified");
            let rel = |x: f64, y: f64| (x / y - 1.0).abs();
            worst = worst.max(rel(l.ld, p.ld())).max(rel(l.lq, p.lq()));
            worst_uncorrected = worst_uncorrected.max(rel(l0.ld, p.ld())).max(rel(l0.lq, p.lq()));
        }
    }
    println!(
        "Ld/Lq worst relative error: {worst:.5} corrected, {worst_uncorrected:.5} without the resistance"
    );
    assert!(worst < 0.02, "{worst}");
    // The correction is not cosmetic: it removes most of the error.
    assert!(worst < worst_uncorrected / 2.0);
}

/// A whole default test stays under 20 ms and reports its pulse count.
#[test]
fn test_time_and_pulse_count() {
    let r = detect(Model::Saturating, 1.0, DetectorConfig::default());
    let cfg = DetectorConfig::<f64>::default();
    let pulses = cfg.short_repeats as usize * 6 + cfg.long_repeats as usize * 6;
    assert_eq!(r.pulses as usize, pulses);
    assert!(r.test_time > 6.0 * (2.0 * 30e-6 + 3.0 * 300e-6) && r.test_time < 20e-3, "{}", r.test_time);
}

// ---- error paths -------------------------------------------------------------------------------------

/// A probe whose currents are scaled by `gain` and that can fail on demand.
struct Faulty {
    inner: MotorProbe,
    gain: f64,
    fail_on: Option<SwitchVector>,
}

#[derive(Debug, PartialEq)]
struct GateFault;
impl ProbeError for GateFault {
    fn kind(&self) -> ProbeErrorKind {
        ProbeErrorKind::Hardware
    }
}

impl Probe<f64> for Faulty {
    type Error = GateFault;
    fn pulse(&mut self, v: SwitchVector, t: f64) -> Result<PhaseCurrents<f64>, GateFault> {
        if self.fail_on == Some(v) {
            return Err(GateFault);
        }
        let i = self.inner.pulse(v, t).map_err(|_| GateFault)?;
        Ok(PhaseCurrents::new(i.a * self.gain, i.b * self.gain, i.c * self.gain))
    }
    fn decay(&mut self, timeout: f64) -> Result<f64, GateFault> {
        self.inner.decay(timeout).map_err(|_| GateFault)
    }
    fn short(&mut self, duration: f64) -> Result<PhaseCurrents<f64>, GateFault> {
        self.inner.short(duration).map_err(|_| GateFault)
    }
}

fn faulty(gain: f64, fail_on: Option<SwitchVector>) -> Faulty {
    Faulty { inner: MotorProbe::locked(Model::Saturating, 0.3), gain, fail_on }
}

#[test]
fn probe_fault_names_the_vector() {
    let det = Detector::new(DetectorConfig::default()).unwrap();
    let e = det.detect(&mut faulty(1.0, Some(SwitchVector::V101))).unwrap_err();
    assert_eq!(e, Error::Probe { vector: SwitchVector::V101, error: GateFault });
}

#[test]
fn open_winding_is_no_response() {
    let det = Detector::new(DetectorConfig::default()).unwrap();
    match det.detect(&mut faulty(0.0, None)).unwrap_err() {
        Error::NoResponse { mean, min } => assert!(mean == 0.0 && min > 0.0),
        e => panic!("unexpected {e:?}"),
    }
}

#[test]
fn overcurrent_is_reported_with_its_value() {
    // The long pulses peak near 14.3 A on this motor; a 10 A limit must stop them.
    let cfg = DetectorConfig { max_current: 10.0, ..DetectorConfig::default() };
    match Detector::new(cfg).unwrap().detect(&mut faulty(1.0, None)).unwrap_err() {
        Error::CurrentOutOfRange { current, limit, .. } => assert!(current > 10.0 && limit == 10.0),
        e => panic!("unexpected {e:?}"),
    }
    let e =
        Detector::new(DetectorConfig::default()).unwrap().detect(&mut faulty(f64::NAN, None)).unwrap_err();
    assert!(matches!(e, Error::NotFinite { .. }));
}

#[test]
fn round_rotor_has_insufficient_saliency() {
    use pmsm_model::magnetics::Linear;
    use pmsm_model::params::MotorSpec;
    use pmsm_model::sim::{RotorMode, Simulator};
    let spec =
        MotorSpec { lq: MotorParams::<f64>::chbeb2009().ld(), ..MotorParams::<f64>::chbeb2009().spec() };
    let p = MotorParams::new(spec).unwrap();
    let mut sim = Simulator::new(p, Linear::new(&p), RotorMode::Locked);
    sim.set_angle(0.7);
    let mut probe = pulse_position::sim::SimProbe::new(sim, common::VDC);
    let e = Detector::new(DetectorConfig::default()).unwrap().detect(&mut probe).unwrap_err();
    assert!(matches!(e, Error::InsufficientSaliency { ratio, .. } if ratio < 1e-3), "{e:?}");
}

#[test]
fn invalid_config_names_the_field() {
    let e = Detector::new(DetectorConfig { long_pulse: -1.0, ..DetectorConfig::default() }).unwrap_err();
    assert_eq!(e.field, "long_pulse");
    assert_eq!(e.value, -1.0);
    let e =
        Detector::new(DetectorConfig::<f64> { short_repeats: 0, ..DetectorConfig::default() }).unwrap_err();
    assert_eq!(e.field, "short_repeats");
}

#[test]
fn decay_timeout_surfaces_as_probe_error() {
    let cfg = DetectorConfig { decay_timeout: 10e-6, ..DetectorConfig::default() };
    let e = Detector::new(cfg).unwrap().detect(&mut MotorProbe::locked(Model::Linear, 0.0)).unwrap_err();
    match e {
        Error::Probe { vector, error } => {
            assert_eq!(vector, SwitchVector::V100);
            assert_eq!(error.kind(), ProbeErrorKind::DecayTimeout);
        }
        e => panic!("unexpected {e:?}"),
    }
}

/// f32 runs the same sequence to the same answer.
#[test]
fn f32_detects_too() {
    use pmsm_model::magnetics::SaturatingD;
    use pmsm_model::sim::{RotorMode, Simulator};
    let p = MotorParams::<f32>::chbeb2009();
    let mut sim = Simulator::new(p, SaturatingD::<f32>::chbeb2009(), RotorMode::Locked);
    sim.set_angle(4.0);
    let mut probe = pulse_position::sim::SimProbe::new(sim, 316.0f32);
    let r = Detector::new(DetectorConfig::<f32>::default()).unwrap().detect(&mut probe).unwrap();
    assert!((r.angle().expect("decided") - 4.0).abs() < 0.01, "{r:?}");
}
