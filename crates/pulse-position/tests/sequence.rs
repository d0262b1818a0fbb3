//! The non-blocking form of the test: a `DetectionSequence` stepped by hand, as an interrupt-driven drive
//! would, gives exactly what `Detector::detect` gives on an identical probe — the same pulses in the same
//! order, the same result to the bit, the same errors — and stays put once it has finished.

mod common;

use common::VDC;
use core::convert::Infallible;
use core::fmt::Debug;
use pmsm_model::magnetics::SaturatingD;
use pmsm_model::params::MotorParams;
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use proptest::prelude::*;
use pulse_position::sim::SimProbe;
use pulse_position::{
    AngleMethod, Detection, DetectionSequence, Detector, DetectorConfig, Error, PhaseCurrents, PolarityRule,
    Probe, PulseRequest, Scalar, SequenceStep, SwitchVector, VectorSet,
};

/// Configurations that exercise every branch of the sequence: both vector sets, both angle methods, both
/// polarity rules, one and several sets of each length.
fn configs() -> [DetectorConfig<f64>; 4] {
    let d = DetectorConfig::default();
    [
        d,
        DetectorConfig {
            vectors: VectorSet::PhaseAxes,
            angle_method: AngleMethod::Table,
            short_repeats: 1,
            long_repeats: 2,
            ..d
        },
        DetectorConfig { polarity_rule: PolarityRule::PaperTable2, short_repeats: 3, long_repeats: 1, ..d },
        DetectorConfig { short_repeats: 1, long_repeats: 4, ambiguity_margin: 0.0, ..d },
    ]
}

/// The saturating Table III motor, locked at `theta`, read through a seeded 12-bit sensor when `noise` is
/// given (A rms): two probes built alike see the same noise.
fn saturating<T: pmsm_model::Real>(theta: T, noise: Option<(T, u64)>) -> SimProbe<T, SaturatingD<T>> {
    let mut sim = Simulator::new(MotorParams::chbeb2009(), SaturatingD::chbeb2009(), RotorMode::Locked);
    sim.set_angle(theta);
    let probe = SimProbe::new(sim, T::of(VDC));
    match noise {
        Some((rms, seed)) => {
            probe.with_sensor(CurrentSensor::new(CurrentSensorSpec::adc12(rms), seed).expect("valid sensor"))
        }
        None => probe,
    }
}

/// The closed-form standstill response `i = V·P(θ)·diag(g_d, g_q)·P(θ)ᵀ·u(φ)` of a salient machine without
/// resistance (`g = T/L`), with a d axis that saturates on long pulses along +d. The decay time changes from
/// pulse to pulse so that the test time is a sum of distinct terms.
struct Analytic {
    theta: f64,
    ld: f64,
    lq: f64,
    pulses: u32,
}

impl Analytic {
    fn new(theta: f64) -> Self {
        Analytic { theta, ld: 5.47e-3, lq: 7.58e-3, pulses: 0 }
    }

    /// `Ld = Lq`: nothing to read the angle from.
    fn round(theta: f64) -> Self {
        Analytic { lq: 5.47e-3, ..Analytic::new(theta) }
    }
}

impl Probe<f64> for Analytic {
    type Error = Infallible;
    fn pulse(&mut self, v: SwitchVector, t: f64) -> Result<PhaseCurrents<f64>, Infallible> {
        self.pulses += 1;
        let e = v.angle::<f64>() - self.theta;
        let saturation = if t > 100e-6 { 1.0 + 0.2 * e.cos() } else { 1.0 };
        let volts = 2.0 / 3.0 * VDC;
        let (id, iq) = (volts * t * saturation / self.ld * e.cos(), volts * t / self.lq * e.sin());
        let (s, c) = self.theta.sin_cos();
        let (alpha, beta) = (id * c - iq * s, id * s + iq * c);
        let k = 0.5 * 3f64.sqrt();
        Ok(PhaseCurrents::new(alpha, -0.5 * alpha + k * beta, -0.5 * alpha - k * beta))
    }
    fn decay(&mut self, _timeout: f64) -> Result<f64, Infallible> {
        Ok(40e-6 + 1e-7 * f64::from(self.pulses % 7))
    }
    fn short(&mut self, _duration: f64) -> Result<PhaseCurrents<f64>, Infallible> {
        Ok(PhaseCurrents::new(0.0, 0.0, 0.0))
    }
}

/// A probe in front of another that records each request it serves and can corrupt one read-back: the
/// `nth` pulse (from 1), or every pulse when `nth` is `None`, has its currents multiplied by `gain`.
struct Bench<P, T> {
    inner: P,
    gain: T,
    nth: Option<usize>,
    log: Vec<PulseRequest<T>>,
}

impl<P, T: Scalar> Bench<P, T> {
    fn new(inner: P) -> Self {
        Bench { inner, gain: T::one(), nth: None, log: Vec::new() }
    }

    fn corrupt(inner: P, gain: T, nth: Option<usize>) -> Self {
        Bench { gain, nth, ..Bench::new(inner) }
    }
}

impl<T: Scalar, P: Probe<T>> Probe<T> for Bench<P, T> {
    type Error = P::Error;
    fn pulse(&mut self, vector: SwitchVector, duration: T) -> Result<PhaseCurrents<T>, P::Error> {
        // The timeout is filled in by the decay that must follow.
        self.log.push(PulseRequest { vector, duration, decay_timeout: T::nan() });
        let i = self.inner.pulse(vector, duration)?;
        let g = if self.nth.is_none_or(|n| n == self.log.len()) { self.gain } else { T::one() };
        Ok(PhaseCurrents::new(i.a * g, i.b * g, i.c * g))
    }
    fn decay(&mut self, timeout: T) -> Result<T, P::Error> {
        if let Some(last) = self.log.last_mut() {
            last.decay_timeout = timeout;
        }
        self.inner.decay(timeout)
    }
    fn short(&mut self, duration: T) -> Result<PhaseCurrents<T>, P::Error> {
        self.inner.short(duration)
    }
}

type Outcome<T> = Result<Detection<T>, Error<T, Infallible>>;

/// Runs `test` to its end as an interrupt-driven caller would — arm the pending pulse, come back with its
/// read-back and decay time — checking at every step what the sequence says about itself. Returns the
/// outcome and every request served.
fn step_by_hand<T: Scalar, P: Probe<T>>(det: Detector<T>, probe: &mut P) -> (Outcome<T>, Vec<PulseRequest<T>>)
where
    P::Error: Debug,
{
    let mut test = DetectionSequence::new(det);
    let mut served = Vec::new();
    let mut time = T::zero();
    let mut armed = test.pending();
    assert!(armed.is_some(), "a new test has a pulse pending");
    assert_eq!((test.pulses(), test.elapsed(), test.outcome()), (0, T::zero(), None));
    while let Some(request) = armed.take() {
        served.push(request);
        let i = probe.pulse(request.vector, request.duration).expect("test probes do not fail");
        let waited = probe.decay(request.decay_timeout).expect("test probes do not fail");
        let step = test.respond(i, waited);
        time = time + request.duration + waited;
        assert_eq!(usize::from(test.pulses()), served.len());
        assert_eq!(test.elapsed(), time);
        match step {
            Ok(SequenceStep::Pulse(next)) => {
                assert_eq!(test.pending(), Some(next));
                assert_eq!(test.outcome(), None);
                assert!(test.pulses() < test.total_pulses());
                armed = Some(next);
            }
            Ok(SequenceStep::Done(detection)) => {
                assert_eq!(test.pending(), None);
                assert_eq!(test.outcome(), Some(Ok(detection)));
                assert_eq!(detection.pulses, test.total_pulses());
                assert_eq!(detection.test_time, test.elapsed());
            }
            Err(e) => {
                assert_eq!(test.pending(), None);
                assert_eq!(test.outcome(), Some(Err(e)));
            }
        }
    }
    (test.outcome().expect("the loop ends when the test does"), served)
}

/// The blocking and the stepped form on two probes built by `make`: the same requests, the same outcome.
fn assert_same<T: Scalar, P: Probe<T>>(det: Detector<T>, make: impl Fn() -> P) -> Outcome<T>
where
    P::Error: Debug + PartialEq,
{
    let mut blocking_probe = Bench::new(make());
    let blocking = det.detect(&mut blocking_probe);
    let (stepped, served) = step_by_hand(det, &mut make());
    assert_eq!(stepped.map_err(Error::widen), blocking);
    assert_eq!(served, blocking_probe.log);
    stepped
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Simulated saturating motor, noise-free and through a noisy sensor, and the analytic machine: stepped
    /// by hand and blocking agree exactly, under every configuration.
    #[test]
    fn stepped_equals_blocking(deg in 0.0..360.0f64, k in 0..4usize, seed in any::<u64>()) {
        let th = deg.to_radians();
        let det = Detector::new(configs()[k]).unwrap();
        let exact = assert_same(det, || saturating(th, None));
        prop_assert!(exact.is_ok(), "{exact:?}");
        // At 50 mA an occasional test may stop on low saliency: then both forms must stop alike.
        let _ = assert_same(det, || saturating(th, Some((0.05, seed))));
        let analytic = assert_same(det, || Analytic::new(th));
        prop_assert!(analytic.is_ok(), "{analytic:?}");
    }
}

/// Every 3° of the turn with the defaults, noise-free and noisy, and `f32` on a coarser grid.
#[test]
fn stepped_equals_blocking_over_the_turn() {
    let det = Detector::new(DetectorConfig::default()).unwrap();
    common::par_map(120, |k| {
        let th = (3.0 * k as f64).to_radians();
        let exact = assert_same(det, || saturating(th, None)).expect("noise-free detection succeeds");
        let noisy = assert_same(det, || saturating(th, Some((0.02, k as u64)))).expect("20 mA is harmless");
        assert_ne!(noisy.short, exact.short, "the sensor noise must reach the detector");
        let analytic = assert_same(det, || Analytic::new(th)).expect("analytic detection succeeds");
        let found = analytic.angle().expect("the analytic d axis saturates");
        assert!(common::err_deg(found, th) < 1e-6, "analytic at {}°: {}°", 3 * k, found.to_degrees());
    });
    let det = Detector::new(DetectorConfig::<f32>::default()).unwrap();
    common::par_map(24, |k| {
        let th = (15.0 * k as f32).to_radians();
        assert_same(det, || saturating(th, None)).expect("f32 detection succeeds");
    });
}

/// `total_pulses` is what a finished test reports, for every configuration.
#[test]
fn total_pulses_is_the_pulse_count() {
    for (cfg, expected) in configs().into_iter().zip([30, 15, 21, 30]) {
        let det = Detector::new(cfg).unwrap();
        let test = DetectionSequence::new(det);
        assert_eq!(test.total_pulses(), expected, "{cfg:?}");
        assert_eq!(det.detect(&mut Analytic::new(0.4)).unwrap().pulses, expected);
    }
    // Absurd repeat counts saturate instead of wrapping.
    let cfg = DetectorConfig::<f64> { short_repeats: u16::MAX, ..DetectorConfig::default() };
    assert_eq!(DetectionSequence::new(Detector::new(cfg).unwrap()).total_pulses(), u16::MAX);
}

// ---- errors and the end of the test ------------------------------------------------------------------

/// Each failure, stepped and blocking, on the analytic machine and the simulated motor.
#[test]
fn errors_propagate_identically() {
    let det = Detector::new(DetectorConfig::default()).unwrap();
    let sim = || saturating(0.3, None);

    // Open winding: no current at all, caught by the fit after the twelve short pulses.
    for e in [
        assert_same(det, || Bench::corrupt(Analytic::new(0.3), 0.0, None)),
        assert_same(det, || Bench::corrupt(sim(), 0.0, None)),
    ] {
        assert_eq!(e, Err(Error::NoResponse { mean: 0.0, min: 0.1 }));
    }
    // A huge current on the first pulse, and on a long pulse (the 20th) after the angle is known.
    let e = assert_same(det, || Bench::corrupt(sim(), 40.0, None)).unwrap_err();
    assert!(matches!(e, Error::CurrentOutOfRange { vector: SwitchVector::V100, limit: 15.0, .. }), "{e:?}");
    let e = assert_same(det, || Bench::corrupt(Analytic::new(2.0), 40.0, Some(20))).unwrap_err();
    let long = DetectorConfig::<f64>::default().polarity_rule.vectors()[(20 - 12 - 1) % 6];
    assert!(matches!(e, Error::CurrentOutOfRange { vector, .. } if vector == long), "{e:?}");
    // A lower limit stops the 300 µs pulses of the simulated motor (≈ 14.3 A) by themselves.
    let low = Detector::new(DetectorConfig { max_current: 10.0, ..DetectorConfig::default() }).unwrap();
    let e = assert_same(low, sim).unwrap_err();
    assert!(matches!(e, Error::CurrentOutOfRange { current, .. } if current > 10.0), "{e:?}");
    // NaN on the first pulse and on the fifth.
    let e = assert_same(det, || Bench::corrupt(sim(), f64::NAN, None));
    assert_eq!(e, Err(Error::NotFinite { vector: SwitchVector::V100 }));
    let e = assert_same(det, || Bench::corrupt(Analytic::new(1.0), f64::NAN, Some(5)));
    assert_eq!(e, Err(Error::NotFinite { vector: VectorSet::All.vectors()[4] }));
    // No saliency.
    let e = assert_same(det, || Analytic::round(0.7)).unwrap_err();
    assert!(matches!(e, Error::InsufficientSaliency { ratio, .. } if ratio < 1e-12), "{e:?}");
}

/// Once finished, successfully or not, the test refuses further responses, whatever they carry, and keeps
/// its result, count and time.
#[test]
fn respond_after_the_end_changes_nothing() {
    let det = Detector::new(DetectorConfig::default()).unwrap();
    let junk = [
        (PhaseCurrents::new(1.0, -0.5, -0.5), 50e-6),
        (PhaseCurrents::new(f64::NAN, 0.0, 0.0), f64::NAN),
        (PhaseCurrents::new(1e9, 0.0, -1e9), -1.0),
    ];
    let probes: [Box<dyn Fn() -> Bench<Analytic, f64>>; 3] = [
        Box::new(|| Bench::new(Analytic::new(1.2))),
        Box::new(|| Bench::corrupt(Analytic::new(1.2), 0.0, None)),
        Box::new(|| Bench::corrupt(Analytic::new(1.2), f64::INFINITY, Some(17))),
    ];
    for make in probes {
        let mut test = DetectionSequence::new(det);
        let mut probe = make();
        while let Some(r) = test.pending() {
            let i = probe.pulse(r.vector, r.duration).unwrap();
            let w = probe.decay(r.decay_timeout).unwrap();
            let _ = test.respond(i, w);
        }
        let end = test;
        assert!(end.outcome().is_some());
        for _ in 0..3 {
            for (i, w) in junk {
                let e = test.respond(i, w).unwrap_err();
                assert_eq!(e, Error::Finished);
                assert!(e.to_string().contains("finished"), "{e}");
                assert_eq!(test, end);
            }
        }
        assert_eq!(test.outcome().map(|r| r.map_err(Error::widen)), Some(det.detect(&mut make())));
    }
}

/// The state is a plain value: a copy taken part-way and fed the rest of the responses ends exactly where
/// the original does.
#[test]
fn a_copy_resumes_where_it_was_taken() {
    fn assert_plain<S: Copy + Debug + Send + Sync + 'static>() {}
    assert_plain::<DetectionSequence<f32>>();
    assert_plain::<DetectionSequence<f64>>();

    let det = Detector::new(DetectorConfig::default()).unwrap();
    let mut probe = Analytic::new(5.0);
    let mut test = DetectionSequence::new(det);
    let mut responses = Vec::new();
    while let Some(r) = test.pending() {
        let read_back = (probe.pulse(r.vector, r.duration).unwrap(), probe.decay(r.decay_timeout).unwrap());
        responses.push(read_back);
        test.respond(read_back.0, read_back.1).unwrap();
    }
    for split in [0, 1, 11, 12, 13, 29] {
        let mut copy = DetectionSequence::new(det);
        for &(i, w) in &responses[..split] {
            copy.respond(i, w).unwrap();
        }
        let mut resumed = copy;
        for &(i, w) in &responses[split..] {
            resumed.respond(i, w).unwrap();
        }
        assert_eq!(resumed, test, "resumed after {split} pulses");
        assert_eq!(copy.pulses(), u16::try_from(split).unwrap());
    }
}
