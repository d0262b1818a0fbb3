//! The drive never allocates: a whole start-up (motion check, pulse test, seed, acceleration) and a
//! fault, stepped through the mock board, under a global allocator that counts what the test's own
//! thread allocates.
// A global allocator is an `unsafe impl`; it forwards to the system allocator unchanged.
#![allow(unsafe_code)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::{MockBoard, rpm};
use sensorless_drive::{Command, Drive, DriveSettings, PhaseKind};

/// The system allocator, counting the allocations of threads that asked to be counted (the test
/// harness's own threads allocate when they please).
struct Counting;

thread_local! {
    static COUNT: Cell<Option<usize>> = const { Cell::new(None) };
}

fn note_allocation() {
    // `try_with`: the allocator may run while thread-locals are torn down.
    let _ = COUNT.try_with(|c| c.set(c.get().map(|n| n + 1)));
}

// SAFETY: every call is forwarded to `System` with the same arguments, so `System`'s guarantees hold;
// the bookkeeping allocates nothing.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: as for `System::alloc`, the caller's layout is forwarded.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` through `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: `ptr` came from `System` with `layout`; the new size is the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `f` and returns how many allocations this thread made meanwhile.
fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(Some(0)));
    f();
    COUNT.with(|c| c.replace(None)).unwrap_or(0)
}

#[test]
fn a_start_up_and_a_fault_allocate_nothing() {
    // The counter is not blind.
    assert_eq!(allocations(|| drop(std::hint::black_box(vec![1u8; 16]))), 1);

    let mut board = MockBoard::new(1.2, 3);
    let mut drive = Drive::new(DriveSettings::<f32>::chbeb2009()).unwrap();
    drive.set_speed_reference(rpm(1000.0));
    let n = allocations(|| {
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
    });
    assert_eq!(drive.phase(), PhaseKind::Fault);
    assert_eq!(n, 0);
}
