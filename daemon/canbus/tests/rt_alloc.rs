//! What the RT path of the shared-memory bus allocates once the endpoints are connected, seen
//! by a counting global allocator: polls (full and empty) allocate nothing; `send` allocates
//! exactly what iceoryx2 0.10's `loan_uninit` does (one small `Rc` per sample, freed when it is
//! sent) and nothing more; a batching plan endpoint allocates that one block per flush, whatever
//! the buses and frames in it. If iceoryx2 drops that allocation, tighten the bounds to zero.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use common::ShmRig;
use sono_canbus::conformance::{BusFactory, expect_frame, pattern_frame};
use sono_canbus::{CanBus, ShmBus, Side};

struct Counting;

thread_local! {
    /// This thread's allocations (the tests run in parallel; each counts its own).
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

/// The calling thread's allocations so far.
fn allocations() -> u64 {
    COUNT.with(Cell::get)
}

fn count() {
    // `try_with`: a thread being torn down has no counter any more.
    let _ = COUNT.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards to the system allocator unchanged; only counts calls (in a const-initialised
// thread-local cell, which never allocates).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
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

    let before = allocations();
    let mut in_send = 0;
    for chunk in frames.chunks(128) {
        let s0 = allocations();
        for f in chunk {
            a.send(f).unwrap();
        }
        in_send += allocations() - s0;
        for f in chunk {
            assert_eq!(b.recv_timeout(Duration::ZERO).unwrap().as_ref(), Some(f));
        }
        assert_eq!(b.recv_timeout(Duration::ZERO), Ok(None));
        assert_eq!(a.recv_timeout(Duration::ZERO), Ok(None));
    }
    let allocated = allocations() - before;
    assert_eq!(allocated - in_send, 0, "allocations while polling");
    assert!(
        in_send <= frames.len() as u64,
        "more than iceoryx2's one allocation per send: {in_send} for {} sends",
        frames.len()
    );
}

#[test]
fn a_plan_endpoints_cycle_allocates_one_block_per_flush_and_nothing_else() {
    let rig = ShmRig::new("alloc-plan");
    let ipc = sono_ipc::Ipc::open(&rig.settings, "alloc-plan").unwrap();
    let mut master = ShmBus::open_plan_endpoint(&ipc, 4, Side::Master)
        .unwrap()
        .batched();
    let mut device = ShmBus::open_plan_endpoint(&ipc, 4, Side::Device)
        .unwrap()
        .batched();
    let cycle = |master: &mut ShmBus, device: &mut ShmBus| {
        for bus in 0..4 {
            master.send_on(bus, &pattern_frame(0x080)).unwrap();
            master.send_on(bus, &pattern_frame(0x201)).unwrap();
        }
        master.flush().unwrap();
        let mut n = 0;
        device.drain(64, &mut |r| {
            r.unwrap();
            n += 1;
        });
        for bus in 0..4 {
            device.send_on(bus, &pattern_frame(0x181)).unwrap();
        }
        device.flush().unwrap();
        let mut m = 0;
        master.drain(64, &mut |r| {
            r.unwrap();
            m += 1;
        });
        (n, m)
    };
    // Warm-up: the first cycles connect the ports.
    for _ in 0..3 {
        cycle(&mut master, &mut device);
    }
    let before = allocations();
    for _ in 0..1000 {
        assert_eq!(cycle(&mut master, &mut device), (8, 4));
    }
    let allocated = allocations() - before;
    assert_eq!(
        allocated, 2000,
        "iceoryx2's one block per published sample (two a cycle), nothing else"
    );
    drop((master, device, ipc));
}
