//! The process allocator of `sono-control` (`sono_control::rt_alloc`), installed here as this
//! test binary's global allocator: on a thread marked real-time, small blocks come from the
//! pool and anything else reaches the system heap and is counted; other threads are not
//! counted at all.

use sono_control::rt_alloc::{self, RtAllocator};

#[global_allocator]
static ALLOCATOR: RtAllocator = RtAllocator;

#[test]
fn the_real_time_thread_takes_small_blocks_from_the_pool_and_counts_the_rest() {
    // One test only in this binary: the counters are the process's.
    let other = std::thread::spawn(|| {
        let v: Vec<u8> = Vec::with_capacity(4096);
        v.capacity()
    });
    assert_eq!(other.join().unwrap(), 4096);
    let (heap0, pool0) = (rt_alloc::heap_allocations(), rt_alloc::pool_allocations());
    assert_eq!(heap0, 0, "nothing counted off the real-time thread");

    rt_alloc::enter_real_time();
    let small: Vec<Box<[u64; 5]>> = {
        // The Vec's own buffer (64 x 8 bytes) is too large for a slot: the heap.
        let mut v = Vec::with_capacity(64);
        for i in 0..40 {
            v.push(Box::new([i; 5]));
        }
        v
    };
    let large = vec![7u8; 1000];
    rt_alloc::leave_real_time();

    assert_eq!(
        rt_alloc::pool_allocations() - pool0,
        40,
        "the 40-byte boxes"
    );
    assert_eq!(
        rt_alloc::heap_allocations() - heap0,
        2,
        "the Vec's buffer and the 1000 bytes"
    );
    assert!(small.iter().enumerate().all(|(i, b)| b[4] == i as u64));
    assert_eq!(large.iter().map(|b| u64::from(*b)).sum::<u64>(), 7000);
    drop(small);
    // Every slot is free again: the pool hands out all 64 once more.
    rt_alloc::enter_real_time();
    let again: Vec<Box<[u8; 200]>> = (0..rt_alloc::SLOTS).map(|_| Box::new([1; 200])).collect();
    let overflow = Box::new([2u8; 200]);
    rt_alloc::leave_real_time();
    assert_eq!(
        rt_alloc::pool_allocations() - pool0,
        40 + rt_alloc::SLOTS as u64
    );
    assert_eq!(
        rt_alloc::heap_allocations() - heap0,
        2 + 1 + 1,
        "the collect's buffer, and the block past a full pool"
    );
    assert_eq!(again.len() + overflow.len(), rt_alloc::SLOTS + 200);
}
