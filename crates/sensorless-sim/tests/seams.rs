//! Each seam of the drive core with a second implementation: the abc hysteresis current controller
//! (switch states decided at the plant's sub-step) and a sensored estimator (an encoder), run through
//! the same harness as the defaults.

use std::cell::Cell;
use std::rc::Rc;

use foc_controller::{FocController, HysteresisConfig, HysteresisController};
use sensorless_drive::{Drive, Estimate, Estimator, EstimatorInput, PhaseKind, Seed};
use sensorless_sim::{CurrentLoop, Runner, Scenario, SimConfig, Start};

fn hysteresis(band: f64) -> SimConfig {
    let mut cfg = SimConfig::chbeb2009();
    cfg.current_loop = CurrentLoop::Hysteresis(HysteresisConfig { band, max_current: cfg.foc.max_current });
    cfg
}

#[test]
fn the_paper_scenario_runs_on_the_hysteresis_controller() {
    let cfg = hysteresis(0.5);
    let scenario = Scenario::paper();
    let settings = cfg.drive_settings(&scenario.mismatch).unwrap();
    let estimator = sensorless_drive::EkfEstimator::pmsm(&settings.motor, settings.ekf).unwrap();
    let CurrentLoop::Hysteresis(h) = cfg.current_loop else { unreachable!() };
    let foc =
        FocController::with_current_controller(settings.foc, HysteresisController::new(h).unwrap()).unwrap();
    let drive = Drive::with_parts(settings, estimator, foc).unwrap();
    let magnetics = pmsm_model::magnetics::SaturatingD::chbeb2009();
    let mut runner = Runner::new(&cfg, &scenario, drive, magnetics).unwrap();
    let mut run_time = 0.0;
    while !runner.done() {
        runner.period();
        if runner.drive().phase() == PhaseKind::Run {
            run_time += cfg.sample_time();
        }
    }
    let transitions = runner.drive().controller().current_controller().transitions();
    let trace = runner.finish();
    let s = &trace.summary;
    let f_sw = transitions as f64 / 2.0 / 3.0 / run_time;
    println!(
        "hysteresis 0.5 A: detection error {:?}°, steady angle error {:?}° ± {:?}°, speed {:?} rpm, NIS {:?}, \
         mean switching frequency per leg {:.1} kHz, faults {:?}",
        s.detections[0].error_deg,
        s.angle_error_mean_deg,
        s.angle_error_std_deg,
        s.speed_mean_rpm,
        s.nis_mean,
        f_sw / 1e3,
        s.faults
    );
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    assert!(s.detections[0].error_deg.unwrap().abs() < 5.0);
    assert_eq!(s.final_phase, PhaseKind::Run);
    assert!((s.speed_mean_rpm.unwrap() - 1000.0).abs() < 10.0, "{:?}", s.speed_mean_rpm);
}

/// An incremental encoder read by the board: the plant's angle, quantised to `counts` per mechanical turn,
/// shared with the harness that writes it before each period. The speed is the angle's difference over
/// the period, smoothed.
struct Encoder {
    reading: Rc<Cell<f64>>,
    step: f64,
    theta: f64,
    omega: f64,
}

impl Encoder {
    fn new(counts: u32, pole_pairs: f64, reading: Rc<Cell<f64>>) -> Self {
        Self { reading, step: std::f64::consts::TAU / f64::from(counts) * pole_pairs, theta: 0.0, omega: 0.0 }
    }

    fn read(&self) -> f64 {
        (self.reading.get() / self.step).floor() * self.step
    }
}

impl Estimator<f64> for Encoder {
    type Error = core::convert::Infallible;

    fn seed(&mut self, _seed: Seed<f64>) -> Result<(), Self::Error> {
        // An encoder knows the angle: the seed is not needed.
        self.theta = self.read();
        self.omega = 0.0;
        Ok(())
    }

    fn update(&mut self, input: &EstimatorInput<f64>) -> Result<Estimate<f64>, Self::Error> {
        let theta = self.read();
        if input.v_ab.is_some() && input.dt > 0.0 {
            let d = pmsm_model::frames::angle_diff(theta, self.theta) / input.dt;
            self.omega += 0.2 * (d - self.omega);
        }
        self.theta = theta;
        Ok(self.estimate())
    }

    fn estimate(&self) -> Estimate<f64> {
        Estimate { theta: pmsm_model::frames::wrap_2pi(self.theta), omega: self.omega, nis: None }
    }
}

#[test]
fn the_drive_runs_sensored_with_an_encoder_behind_the_estimator_seam() {
    let cfg = SimConfig::chbeb2009();
    let mut scenario = Scenario::paper();
    scenario.start = Start::Seeded { offset: 0.0, sigma: 0.01 };
    let settings = cfg.drive_settings(&scenario.mismatch).unwrap();
    let reading = Rc::new(Cell::new(scenario.initial_angle));
    let encoder = Encoder::new(4096, cfg.motor.np(), Rc::clone(&reading));
    let foc = FocController::new(settings.foc).unwrap();
    let drive = Drive::with_parts(settings, encoder, foc).unwrap();
    let magnetics = pmsm_model::magnetics::SaturatingD::chbeb2009();
    let mut runner = Runner::new(&cfg, &scenario, drive, magnetics).unwrap();
    while !runner.done() {
        reading.set(runner.board().simulator().angle_unwrapped());
        runner.period();
    }
    let s = runner.finish().summary;
    let bound = s.angle_error_mean_deg.unwrap().abs() + 2.0 * s.angle_error_std_deg.unwrap();
    println!(
        "encoder, 4096 counts: steady angle error {bound:.3}° (|mean| + 2σ), speed {:?} rpm",
        s.speed_mean_rpm
    );
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    // Quantisation: one count is 360°·5/4096 = 0.44° electrical, read on the floor (a −0.22° mean).
    assert!(bound < 0.6, "{bound}");
    assert!((s.speed_mean_rpm.unwrap() - 1000.0).abs() < 5.0, "{:?}", s.speed_mean_rpm);
}
