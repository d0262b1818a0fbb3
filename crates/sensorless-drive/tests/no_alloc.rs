//! The drive never allocates: a whole start-up (pulse test, seed, acceleration) and a fault, stepped
//! through the mock board, under a counting global allocator.

mod common;

use common::{MockBoard, rpm};
use sensorless_drive::{Command, Drive, DriveSettings, PhaseKind};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use std::alloc::System;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// One test only: the counter is global, and another test's thread would be counted too.
#[test]
fn a_start_up_and_a_fault_allocate_nothing() {
    // The counter is not blind.
    let region = Region::new(GLOBAL);
    drop(std::hint::black_box(vec![1u8; 16]));
    assert_eq!(region.change().allocations, 1);

    let mut board = MockBoard::new(1.2, 3);
    let mut drive = Drive::new(DriveSettings::<f32>::chbeb2009()).unwrap();
    drive.set_speed_reference(rpm(1000.0));
    let region = Region::new(GLOBAL);
    let mut periods = 0;
    while periods < 400 {
        let out = drive.service(&mut board, 500e-6).unwrap();
        if out.command != Command::Resync {
            board.run_period(500e-6);
            periods += 1;
        }
    }
    board.regs.fault_pin = true;
    drive.service(&mut board, 500e-6).unwrap();
    let stats = region.change();
    assert_eq!(drive.phase(), PhaseKind::Fault);
    assert_eq!((stats.allocations, stats.reallocations), (0, 0), "{stats:?}");
}
