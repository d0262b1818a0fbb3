//! Shared fixtures of the integration tests: the simulated Table III motor behind the probe trait.
#![allow(dead_code)]

use pmsm_model::magnetics::{Linear, SaturatingD};
use pmsm_model::params::MotorParams;
use pmsm_model::sensor::{CurrentSensor, CurrentSensorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::sim::{SimProbe, SimProbeError};
use pulse_position::{PhaseCurrents, Probe, SwitchVector};
use std::f64::consts::PI;

/// DC link of the paper's inverter (V).
pub(crate) const VDC: f64 = 316.0;

/// Which magnetic model the simulated motor uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Model {
    Linear,
    Saturating,
}

impl Model {
    pub(crate) const ALL: [Model; 2] = [Model::Linear, Model::Saturating];
}

/// The built-in motor behind the probe trait, with either magnetic model.
pub(crate) enum MotorProbe {
    Linear(SimProbe<f64, Linear<f64>>),
    Saturating(SimProbe<f64, SaturatingD<f64>>),
}

impl MotorProbe {
    /// A stopped motor at electrical angle `theta` (rad), exact current read-back.
    pub(crate) fn new(model: Model, theta: f64, mode: RotorMode) -> Self {
        let p = MotorParams::<f64>::chbeb2009();
        match model {
            Model::Linear => {
                let mut sim = Simulator::new(p, Linear::new(&p), mode);
                sim.set_angle(theta);
                MotorProbe::Linear(SimProbe::new(sim, VDC))
            }
            Model::Saturating => {
                let mut sim = Simulator::new(p, SaturatingD::chbeb2009(), mode);
                sim.set_angle(theta);
                MotorProbe::Saturating(SimProbe::new(sim, VDC))
            }
        }
    }

    pub(crate) fn locked(model: Model, theta: f64) -> Self {
        Self::new(model, theta, RotorMode::Locked)
    }

    /// Rotor angle unwrapped (rad) and simulated time (s).
    pub(crate) fn angle_and_time(&self) -> (f64, f64) {
        match self {
            MotorProbe::Linear(p) => (p.simulator().angle_unwrapped(), p.simulator().time()),
            MotorProbe::Saturating(p) => (p.simulator().angle_unwrapped(), p.simulator().time()),
        }
    }
}

impl Probe<f64> for MotorProbe {
    type Error = SimProbeError;
    fn pulse(&mut self, v: SwitchVector, t: f64) -> Result<PhaseCurrents<f64>, SimProbeError> {
        match self {
            MotorProbe::Linear(p) => p.pulse(v, t),
            MotorProbe::Saturating(p) => p.pulse(v, t),
        }
    }
    fn short(&mut self, duration: f64) -> Result<PhaseCurrents<f64>, SimProbeError> {
        match self {
            MotorProbe::Linear(p) => p.short(duration),
            MotorProbe::Saturating(p) => p.short(duration),
        }
    }
    fn decay(&mut self, timeout: f64) -> Result<f64, SimProbeError> {
        match self {
            MotorProbe::Linear(p) => p.decay(timeout),
            MotorProbe::Saturating(p) => p.decay(timeout),
        }
    }
}

/// The noise-free response of the locked motor at one angle, recorded once and replayed through a current
/// sensor. Every pulse starts from zero current (the decay leaves < 0.1 mA), so the locked-rotor response to
/// a vector and a duration does not depend on what came before: replaying it is exact, and makes the Monte
/// Carlo tests cheap.
#[derive(Clone)]
pub(crate) struct Recording {
    /// `(vector, duration, currents, decay time)` in the order first seen.
    entries: Vec<(SwitchVector, f64, PhaseCurrents<f64>, f64)>,
}

impl Recording {
    /// Records the response to every vector at each of `durations`.
    pub(crate) fn of(model: Model, theta: f64, durations: &[f64]) -> Self {
        let mut probe = MotorProbe::locked(model, theta);
        let mut entries = Vec::new();
        for &t in durations {
            for v in SwitchVector::ALL {
                let i = probe.pulse(v, t).expect("simulated pulse");
                let w = probe.decay(5e-3).expect("simulated decay");
                entries.push((v, t, i, w));
            }
        }
        Recording { entries }
    }

    /// A probe replaying this recording through a 12-bit ±20 A sensor with `noise_rms` amperes of noise.
    pub(crate) fn replay(&self, noise_rms: f64, seed: u64) -> Replay<'_> {
        let sensor = CurrentSensor::new(CurrentSensorSpec::adc12(noise_rms), seed).expect("valid sensor");
        Replay { rec: self, sensor, wait: 0.0 }
    }
}

pub(crate) struct Replay<'a> {
    rec: &'a Recording,
    sensor: CurrentSensor<f64>,
    wait: f64,
}

impl Probe<f64> for Replay<'_> {
    type Error = SimProbeError;
    fn pulse(&mut self, v: SwitchVector, t: f64) -> Result<PhaseCurrents<f64>, SimProbeError> {
        let (_, _, i, w) = self
            .rec
            .entries
            .iter()
            .find(|e| e.0 == v && (e.1 - t).abs() < 1e-12)
            .ok_or(SimProbeError::InvalidDuration { value: t })?;
        self.wait = *w;
        let m = self.sensor.measure(pmsm_model::frames::Abc::new(i.a, i.b, i.c));
        Ok(PhaseCurrents::new(m.a, m.b, m.c))
    }
    fn decay(&mut self, _timeout: f64) -> Result<f64, SimProbeError> {
        Ok(self.wait)
    }
    fn short(&mut self, _duration: f64) -> Result<PhaseCurrents<f64>, SimProbeError> {
        Ok(PhaseCurrents::new(0.0, 0.0, 0.0))
    }
}

/// Distance between two angles modulo π, in degrees, in [0, 90].
pub(crate) fn err_mod_pi_deg(a: f64, b: f64) -> f64 {
    let e = (a - b).rem_euclid(PI);
    e.min(PI - e).to_degrees()
}

/// Distance between two angles modulo 2π, in degrees, in [0, 180].
pub(crate) fn err_deg(a: f64, b: f64) -> f64 {
    let e = (a - b).rem_euclid(2.0 * PI);
    e.min(2.0 * PI - e).to_degrees()
}

/// `true` when the magnet north at `theta` is nearer `estimate_mod_pi + π` than `estimate_mod_pi`.
pub(crate) fn truly_flipped(theta: f64, estimate_mod_pi: f64) -> bool {
    (theta - estimate_mod_pi).cos() < 0.0
}

/// Runs `f(k)` for `k in 0..n` on two threads and collects the results in order.
pub(crate) fn par_map<R: Send>(n: usize, f: impl Fn(usize) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get()).clamp(1, 4);
    let mut out: Vec<Option<R>> = (0..n).map(|_| None).collect();
    std::thread::scope(|s| {
        let chunks: Vec<_> = out.chunks_mut(n.div_ceil(threads)).enumerate().collect();
        let chunk_len = n.div_ceil(threads);
        for (c, slot) in chunks {
            let f = &f;
            s.spawn(move || {
                for (j, r) in slot.iter_mut().enumerate() {
                    *r = Some(f(c * chunk_len + j));
                }
            });
        }
    });
    out.into_iter().map(|r| r.expect("every index computed")).collect()
}
