//! The board seam with a register-level mock board (timer compare registers, raw ADC counts, a fault
//! pin; `tests/common`): the f32 drive starts from standstill through `Drive::service`, the call a PWM
//! interrupt makes, with nothing but the registers between it and the motor.

mod common;

use common::{ARR, MockBoard, rpm};
use pmsm_model::frames::angle_diff;
use sensorless_drive::{Command, Drive, DriveSettings, Event, PhaseKind};

const TS: f32 = 500e-6;

#[test]
fn the_drive_starts_the_motor_through_the_registers() {
    let theta0 = 2.5;
    let mut board = MockBoard::new(theta0, 7);
    let mut drive = Drive::new(DriveSettings::<f32>::chbeb2009()).unwrap();
    drive.set_speed_reference(rpm(1000.0));
    let mut detected = None;
    let mut periods = 0;
    while periods < 800 {
        let out = drive.service(&mut board, TS).unwrap();
        if let Some(Event::Detected(d)) = out.event {
            detected = Some(d);
        }
        if out.command != Command::Resync {
            board.run_period(f64::from(TS));
            periods += 1;
        }
    }
    let d = detected.expect("a pulse test ran");
    let error = angle_diff(f64::from(d.angle().unwrap()), theta0).to_degrees();
    assert!(error.abs() < 5.0, "detection error {error}°");
    assert_eq!(drive.phase(), PhaseKind::Run, "{:?}", drive.fault());
    let speed = board.plant().speed() * 30.0 / std::f64::consts::PI / 5.0;
    assert!((speed - 1000.0).abs() < 20.0, "{speed} rpm after 0.4 s");
    // The compare registers hold the last duties, within the timer's range.
    assert!(board.regs.moe && board.regs.ccr.iter().all(|&c| c <= ARR));
    assert!(board.writes >= 790);
}

#[test]
fn the_fault_pin_turns_the_gates_off() {
    let mut board = MockBoard::new(0.3, 1);
    let mut drive = Drive::new(DriveSettings::<f32>::chbeb2009()).unwrap();
    drive.seed(0.3, 0.05).unwrap();
    drive.set_speed_reference(rpm(300.0));
    for _ in 0..20 {
        drive.service(&mut board, TS).unwrap();
        board.run_period(f64::from(TS));
    }
    assert!(board.regs.moe);
    board.regs.fault_pin = true;
    let out = drive.service(&mut board, TS).unwrap();
    assert_eq!(out.command, Command::Disable);
    assert_eq!(out.fault, Some(sensorless_drive::FaultReason::HardwareTrip));
    assert!(!board.regs.moe);
}
