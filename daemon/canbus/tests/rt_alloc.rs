//! What the RT path of the shared-memory bus allocates once the endpoints are connected, seen
//! by a counting global allocator: polls (full and empty) allocate nothing; `send` allocates
//! exactly what iceoryx2 0.10's `loan_uninit` does (one small `Rc` per sample, freed when it is
//! sent) and nothing more. If iceoryx2 drops that allocation, tighten the bound to zero.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use common::ShmRig;
use sono_canbus::CanBus;
use sono_canbus::conformance::{BusFactory, expect_frame, pattern_frame};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn polls_allocate_nothing_and_send_only_what_iceoryx2_loans() {
    let mut rig = ShmRig::new("alloc");
    let mut a = rig.endpoint();
    let mut b = rig.endpoint();
    // Warm-up: the first send/receive establish the connections (which may allocate).
    a.send(&pattern_frame(1)).unwrap();
    b.send(&pattern_frame(2)).unwrap();
    expect_frame(&mut b, "B");
    expect_frame(&mut a, "A");
    let frames: Vec<_> = (0..=0x7FFu16).map(pattern_frame).collect();

    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut in_send = 0;
    for chunk in frames.chunks(128) {
        let s0 = ALLOCATIONS.load(Ordering::Relaxed);
        for f in chunk {
            a.send(f).unwrap();
        }
        in_send += ALLOCATIONS.load(Ordering::Relaxed) - s0;
        for f in chunk {
            assert_eq!(b.recv_timeout(Duration::ZERO).unwrap().as_ref(), Some(f));
        }
        assert_eq!(b.recv_timeout(Duration::ZERO), Ok(None));
        assert_eq!(a.recv_timeout(Duration::ZERO), Ok(None));
    }
    let allocated = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!(allocated - in_send, 0, "allocations while polling");
    assert!(
        in_send <= frames.len() as u64,
        "more than iceoryx2's one allocation per send: {in_send} for {} sends",
        frames.len()
    );
}
