//! The drive in `f32`, as a microcontroller (and the C ABI) runs it, against the same drive in `f64`
//! on the same plant: the default (adaptive) estimator told `Rs` 30 % high and `ψf` 10 % low, and told
//! right, at rated load from 250 to 4000 rpm. The 7-state filter's covariance in single precision must
//! neither lose definiteness nor cost accuracy: both precisions give the same steady error, within
//! what one seed's noise allows, and learn the same parameters.
//!
//! The loop is the runner's in miniature (the runner is `f64`): service the drive once per period on
//! the simulated board, hold the plant over the period, compare the estimate with the plant's angle.

use std::thread;

use pmsm_model::frames::angle_diff;
use pmsm_model::magnetics::SaturatingD;
use pmsm_model::mechanics::{Load, rpm_to_electrical};
use pmsm_model::params::{MotorParams, MotorSpec};
use pmsm_model::sim::{RotorMode, Simulator};
use sensorless_drive::{Command, Drive, DriveSettings, Estimator, PhaseKind, PowerStage, Scalar};
use sensorless_sim::{SimBoard, SimConfig, SinglePrecision};

const TS: f64 = 500e-6;
/// The rated load comes on here (s), after the start.
const LOAD_ON: f64 = 0.5;
/// The steady window (s).
const WINDOW: (f64, f64) = (1.2, 1.6);

/// What one run gave over the steady window.
#[derive(Debug, Clone, Copy)]
struct Steady {
    mean_deg: f64,
    sigma_deg: f64,
    /// The learned `Rs` and `ψf` as factors of the plant's.
    learned: (f64, f64),
}

/// The drive's settings in `T` with the estimator told `rs` and `psi_f` as factors of the plant's.
fn settings<T: Scalar>(rs: f64, psi_f: f64) -> DriveSettings<T> {
    let mut s = DriveSettings::<T>::chbeb2009();
    let m = s.motor;
    s.motor =
        MotorParams::new(MotorSpec { rs: m.rs() * T::of(rs), psi_f: m.psi_f() * T::of(psi_f), ..m.spec() })
            .expect("a valid motor");
    s
}

/// Runs `drive` at `rpm` under rated load on the default plant; `board` wraps the simulated board.
fn run<T, B>(
    mut drive: Drive<T>,
    mut board: B,
    sim: impl Fn(&mut B) -> &mut SimBoard<SaturatingD<f64>>,
    rpm: f64,
) -> Steady
where
    T: Scalar,
    B: PowerStage<T> + pulse_position::Probe<T>,
{
    let motor = MotorParams::<f64>::chbeb2009();
    let speed_ref = T::of(rpm_to_electrical(&motor, rpm));
    let periods = (WINDOW.1 / TS).round() as usize;
    let mut errors = Vec::new();
    for k in 0..periods {
        let t = k as f64 * TS;
        if (t - LOAD_ON).abs() < TS / 2.0 {
            sim(&mut board).simulator_mut().set_load(Load::constant(sensorless_sim::scenario::RATED_TORQUE));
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
    let (rs, psi) = drive.estimator().learned_parameters().expect("the adaptive estimator");
    Steady {
        mean_deg: mean,
        sigma_deg: sigma,
        learned: (rs.to_f64() / motor.rs(), psi.to_f64() / motor.psi_f()),
    }
}

/// The default harness's plant and board (switching inverter with dead time, 20 mA 12-bit sensor).
fn board(seed: u64) -> SimBoard<SaturatingD<f64>> {
    let c = SimConfig::chbeb2009();
    let mut sim = Simulator::new(c.motor, SaturatingD::chbeb2009(), RotorMode::Free);
    sim.set_angle(2.0);
    SimBoard::new(sim, c.inverter, c.plant.pwm, c.sensor, seed, false).expect("a valid sensor")
}

#[test]
fn the_f32_drive_runs_as_the_f64_one() {
    let cases: Vec<(f64, (f64, f64))> =
        [250.0, 1000.0, 4000.0].into_iter().flat_map(|r| [(r, (1.0, 1.0)), (r, (1.3, 0.9))]).collect();
    let results: Vec<_> = thread::scope(|s| {
        let handles: Vec<_> = cases
            .iter()
            .map(|&(rpm, (rs, psi))| {
                s.spawn(move || {
                    let single = run(
                        Drive::new(settings::<f32>(rs, psi)).unwrap(),
                        SinglePrecision(board(7)),
                        |b| &mut b.0,
                        rpm,
                    );
                    let double = run(Drive::new(settings::<f64>(rs, psi)).unwrap(), board(7), |b| b, rpm);
                    (single, double)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (&(rpm, told), (single, double)) in cases.iter().zip(&results) {
        println!("{rpm:>5} rpm told {told:?}: f32 {single:?}\n{:>25}f64 {double:?}", "");
        // The bound, in single precision.
        assert!(single.mean_deg.abs() + 2.0 * single.sigma_deg <= 1.0, "{rpm} rpm {told:?}: {single:?}");
        // One seed, one noise path: rounding perturbs it, and the two runs measured within 0.004° in
        // the mean, 1 % in sigma and 0.2 % in the parameters.
        assert!(
            (single.mean_deg - double.mean_deg).abs() <= 0.02,
            "{rpm} rpm {told:?}: {single:?} {double:?}"
        );
        assert!((single.sigma_deg / double.sigma_deg - 1.0).abs() <= 0.05, "{rpm} rpm {told:?}");
        for (a, b) in [(single.learned.0, double.learned.0), (single.learned.1, double.learned.1)] {
            assert!((a - b).abs() <= 0.005, "{rpm} rpm {told:?}: learned {single:?} {double:?}");
        }
        // Told 30 % high and 10 % low, the estimates end within 3 % (Rs) and 2 % (ψf) of the plant's.
        assert!(
            (single.learned.0 - 1.0).abs() <= 0.03 && (single.learned.1 - 1.0).abs() <= 0.02,
            "{single:?}"
        );
    }
}
