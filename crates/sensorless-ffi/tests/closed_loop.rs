//! The drive in `f32`, as a microcontroller and this ABI run it, in closed loop on the simulated plant
//! (the plant in `f64`, the board's numbers rounded to `f32` at the seam: `SinglePrecision`).
//!
//! - Against the same drive in `f64` on the same plant: the default (adaptive) estimator told `Rs`
//!   30 % high and `ψf` 10 % low, and told right, at rated load from 250 to 4000 rpm. The 7-state
//!   filter's covariance in single precision must neither lose definiteness nor cost accuracy.
//! - A user's motor through `sl_settings_t`: the 48 V, 200 W motor of `data/motor-48v-lowl.toml`
//!   told wrong (`Rs` ×0.7, `ψf` ×1.08, `Ld` and `Lq` ×0.9) on a sensor 2.5 times noisier than the
//!   default, with the adaptive EKF and with the 4-state one.
//!
//! The loop is the harness's runner in miniature (the runner is `f64`): service the drive once per
//! period, hold the plant over the period, compare the estimate with the plant's angle.

use std::thread;

use pmsm_model::frames::angle_diff;
use pmsm_model::inverter::PwmMode;
use pmsm_model::magnetics::SaturatingD;
use pmsm_model::mechanics::{Load, rpm_to_electrical};
use pmsm_model::params::{InverterParams, MotorParams, MotorSpec};
use pmsm_model::sensor::CurrentSensorSpec;
use pmsm_model::sim::{RotorMode, Simulator};
use pulse_position::Probe;
use sensorless_drive::{Command, Drive, DriveSettings, Estimator, PhaseKind, PowerStage, Scalar};
use sensorless_ffi::SlSettings;
use sensorless_sim::scenario::RATED_TORQUE;
use sensorless_sim::{Magnetics, SimBoard, SimConfig, SinglePrecision};

const TS: f64 = 500e-6;
/// The load comes on here (s), after the start.
const LOAD_ON: f64 = 0.5;
/// The steady window (s).
const WINDOW: (f64, f64) = (1.2, 1.6);

/// What one run gave over the steady window.
#[derive(Debug, Clone, Copy)]
struct Steady {
    mean_deg: f64,
    sigma_deg: f64,
    /// The learned `Rs` and `ψf` as factors of the plant's (`None` for the 4-state EKF).
    learned: Option<(f64, f64)>,
}

impl Steady {
    fn bound_deg(&self) -> f64 {
        self.mean_deg.abs() + 2.0 * self.sigma_deg
    }
}

/// `motor` with `rs` and `psi_f` as factors of its own.
fn told(motor: &MotorParams<f64>, rs: f64, psi_f: f64, l: f64) -> MotorParams<f64> {
    let m = motor.spec();
    MotorParams::new(MotorSpec { rs: m.rs * rs, psi_f: m.psi_f * psi_f, ld: m.ld * l, lq: m.lq * l, ..m })
        .expect("a valid motor")
}

/// `DriveSettings::chbeb2009` in `T`, with the estimator told `motor`.
fn settings<T: Scalar>(motor: &MotorParams<f64>) -> DriveSettings<T> {
    DriveSettings { motor: motor.cast(), ..DriveSettings::chbeb2009() }
}

/// Runs `drive` at `rpm` with `torque` (N m) from [`LOAD_ON`] on `board`'s plant, whose motor is
/// `plant` (`sim` reaches the simulated board inside `board`).
fn hold<T, B>(
    mut drive: Drive<T>,
    mut board: B,
    sim: impl Fn(&mut B) -> &mut SimBoard<SaturatingD<f64>>,
    rpm: f64,
    torque: f64,
) -> Steady
where
    T: Scalar,
    B: PowerStage<T> + Probe<T>,
{
    let plant = *sim(&mut board).simulator().params();
    let speed_ref = T::of(rpm_to_electrical(&plant, rpm));
    let mut errors = Vec::new();
    for k in 0..(WINDOW.1 / TS).round() as usize {
        let t = k as f64 * TS;
        if (t - LOAD_ON).abs() < TS / 2.0 {
            sim(&mut board).simulator_mut().set_load(Load::constant(torque));
        }
        drive.set_speed_reference(speed_ref);
        let Ok(out) = drive.service(&mut board, T::of(TS)) else {
            unreachable!("the simulated board cannot fail")
        };
        assert_ne!(out.phase, PhaseKind::Fault, "{rpm} rpm: {:?} at {t:.4} s", out.fault);
        let b = sim(&mut board);
        if t >= WINDOW.0 {
            errors
                .push(angle_diff(out.telemetry.estimate.theta.to_f64(), b.simulator().angle()).to_degrees());
        }
        if out.command != Command::Resync {
            b.hold(TS);
        }
    }
    assert_eq!(drive.restarts(), 0, "{rpm} rpm");
    let n = errors.len() as f64;
    let mean = errors.iter().sum::<f64>() / n;
    let sigma = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let learned = drive.estimator().learned_parameters();
    let learned = learned.map(|(rs, psi)| (rs.to_f64() / plant.rs(), psi.to_f64() / plant.psi_f()));
    Steady { mean_deg: mean, sigma_deg: sigma, learned }
}

/// A simulated board: `motor` on its saturating magnetics, at rest at 2 rad, the switching inverter of
/// `inverter`, `sensor`.
fn board(
    motor: &MotorParams<f64>,
    inverter: InverterParams<f64>,
    sensor: CurrentSensorSpec<f64>,
    seed: u64,
) -> SimBoard<SaturatingD<f64>> {
    let magnetics = Magnetics::saturating(motor).expect("a saturating map");
    let mut sim = Simulator::new(*motor, magnetics, RotorMode::Free);
    sim.set_angle(2.0);
    SimBoard::new(sim, inverter, PwmMode::Switching, sensor, seed, false).expect("a valid sensor")
}

#[test]
fn the_f32_drive_runs_as_the_f64_one() {
    let c = SimConfig::chbeb2009();
    let cases: Vec<(f64, f64, f64)> =
        [250.0, 1000.0, 4000.0].into_iter().flat_map(|r| [(r, 1.0, 1.0), (r, 1.3, 0.9)]).collect();
    let results: Vec<_> = thread::scope(|s| {
        let handles: Vec<_> = cases
            .iter()
            .map(|&(rpm, rs, psi)| {
                s.spawn(move || {
                    let m = told(&c.motor, rs, psi, 1.0);
                    let plant = || board(&c.motor, c.inverter, c.sensor, 7);
                    let single = Drive::new(settings::<f32>(&m)).unwrap();
                    let single = hold(single, SinglePrecision(plant()), |b| &mut b.0, rpm, RATED_TORQUE);
                    let double =
                        hold(Drive::new(settings::<f64>(&m)).unwrap(), plant(), |b| b, rpm, RATED_TORQUE);
                    (single, double)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (&(rpm, rs, psi), (single, double)) in cases.iter().zip(&results) {
        println!("{rpm:>5} rpm told Rs x{rs} psi_f x{psi}: f32 {single:?}\n{:>30}f64 {double:?}", "");
        // The bound, in single precision.
        assert!(single.bound_deg() <= 1.0, "{rpm} rpm: {single:?}");
        // One seed, one noise path: rounding perturbs it, and the two runs measured within 0.004° in
        // the mean, 1 % in sigma and 0.2 % in the parameters.
        assert!((single.mean_deg - double.mean_deg).abs() <= 0.02, "{rpm} rpm: {single:?} {double:?}");
        assert!((single.sigma_deg / double.sigma_deg - 1.0).abs() <= 0.05, "{rpm} rpm");
        let (a, b) = (single.learned.unwrap(), double.learned.unwrap());
        assert!((a.0 - b.0).abs() <= 0.005 && (a.1 - b.1).abs() <= 0.005, "{rpm} rpm: {a:?} {b:?}");
        // Told 30 % high and 10 % low, the estimates end within 3 % (Rs) and 2 % (ψf) of the plant's.
        assert!((a.0 - 1.0).abs() <= 0.03 && (a.1 - 1.0).abs() <= 0.02, "{rpm} rpm: {a:?}");
    }
}

/// The 48 V, 200 W motor of `data/motor-48v-lowl.toml`: its nameplate, `ψf = Kt / (1.5 np)`.
fn motor_48v() -> MotorParams<f64> {
    let spec = MotorSpec {
        pole_pairs: 4,
        rs: 0.25,
        ld: 1.2e-3,
        lq: 1.9e-3,
        psi_f: 0.083 / 6.0,
        inertia: 1.2e-4,
        friction: 1e-4,
        leakage: 0.0,
    };
    MotorParams::new(spec).expect("a valid motor")
}

/// What a firmware engineer writes for that motor, told `motor`: the data sheet, the 48 V link and
/// its limits (−30 %/+30 % about the nominal link, overcurrent at 1.2 × the 16 A limit), the pulse
/// test fitted to the motor (`sensorless config` with the file: 60.4 µs and 472.5 µs pulses, a 3.04 ms
/// decay, the read-back limit at the motor's 16 A), the low-speed d current of 1 A to 300 rad/s, the
/// injection scaled to the link (60 V on 316 V: 9 V), a 50 mA sensor; `adaptive` on or off.
fn settings_48v(motor: &MotorParams<f64>, adaptive: bool) -> SlSettings {
    let m = motor.spec();
    SlSettings {
        pole_pairs: m.pole_pairs,
        rs: m.rs as f32,
        ld: m.ld as f32,
        lq: m.lq as f32,
        psi_f: m.psi_f as f32,
        inertia: m.inertia as f32,
        friction: m.friction as f32,
        dc_voltage: 48.0,
        max_current: 16.0,
        overcurrent: 19.2,
        min_dc_voltage: 28.8,
        max_dc_voltage: 62.4,
        short_pulse: 60.4e-6,
        long_pulse: 472.5e-6,
        decay_timeout: 3.04e-3,
        pulse_max_current: 16.0,
        current_noise_rms: 0.05,
        low_speed_current: 1.0,
        low_speed_limit: 300.0,
        injection_voltage: 9.0,
        adaptive: u32::from(adaptive),
        max_speed_rpm: 3000.0,
        rated_torque: 0.64,
        ..SlSettings::chbeb2009()
    }
}

#[test]
fn a_users_motor_told_wrong_runs_through_the_c_settings() {
    let truth = motor_48v();
    let wrong = told(&truth, 0.7, 1.08, 0.9);
    let cases: Vec<(f64, bool)> = [750.0, 2250.0].into_iter().flat_map(|r| [(r, true), (r, false)]).collect();
    let results: Vec<_> = thread::scope(|s| {
        let handles: Vec<_> = cases
            .iter()
            .map(|&(rpm, adaptive)| {
                s.spawn(move || {
                    let settings =
                        settings_48v(&wrong, adaptive).to_drive_settings().expect("valid settings");
                    let drive = Drive::new(settings).expect("a valid drive");
                    let inverter = InverterParams::new(48.0, 5000.0, 0.0).unwrap();
                    let plant = board(&truth, inverter, CurrentSensorSpec::adc12(0.05), 3);
                    hold(drive, SinglePrecision(plant), |b| &mut b.0, rpm, 0.64)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (&(rpm, adaptive), r) in cases.iter().zip(&results) {
        println!("{rpm:>5} rpm adaptive {adaptive}: {r:?}, |mean| + 2 sigma {:.3} deg", r.bound_deg());
        if adaptive {
            // Measured: 0.57° at 750 rpm (Rs learned to 1 %), 0.72° at 2250 rpm (ψf to 1.1 %).
            assert!(r.bound_deg() <= 1.0, "{rpm} rpm: {r:?}");
            let (rs, psi) = r.learned.unwrap();
            assert!((rs - 1.0).abs() <= 0.05 && (psi - 1.0).abs() <= 0.02, "{rpm} rpm: {r:?}");
        }
    }
    // Below the split speed the 4-state EKF keeps the told Rs 30 % low: measured 2.9° at 750 rpm. (At
    // 2250 rpm the errors of the told Rs and ψf happen to cancel: 0.57°.)
    assert!(results[1].bound_deg() >= 2.0, "{:?}", results[1]);
}
