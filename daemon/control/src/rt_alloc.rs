//! The process's global allocator: the system allocator, except that small blocks asked for on
//! the real-time loop thread come from a fixed, lock-free pool, and every call the loop thread
//! still makes into the system allocator is counted.
//!
//! Why: the loop's own code allocates nothing after start-up, but iceoryx2 0.10 heap-allocates
//! one small reference-counted block per loaned sample (`ChunkMutSharedState`), and the loop
//! loans one sample per cycle to publish its frames (all buses in one). `malloc` may take a lock or call
//! `brk`/`mmap`; a slot of the pool is one compare-and-swap on a bitmap. The counters say
//! whether the loop ever reached the system allocator anyway (a larger block, a full pool):
//! `RobotState::loop_stats.heap_allocations`, which the tests hold at zero.
//!
//! Everything here is RT-safe: no lock, no system call, no allocation; the thread-local flag is
//! const-initialised and has no destructor, so touching it never allocates either.

use core::alloc::{GlobalAlloc, Layout};
use core::cell::{Cell, UnsafeCell};
use std::alloc::System;
use std::sync::atomic::{AtomicU64, Ordering};

/// Bytes of one pool slot (iceoryx2's block is well under this).
pub const SLOT_BYTES: usize = 256;
/// Slots in the pool: one bit each of the bitmap.
pub const SLOTS: usize = 64;
/// Alignment every slot has.
const SLOT_ALIGN: usize = 64;

#[repr(C, align(64))]
struct Slot([u8; SLOT_BYTES]);

struct Pool(UnsafeCell<[Slot; SLOTS]>);

// SAFETY: a slot is handed to one owner at a time (its bit in `TAKEN`, set and cleared by
// atomic read-modify-write operations); the pool's memory is never touched here otherwise.
unsafe impl Sync for Pool {}

static POOL: Pool = Pool(UnsafeCell::new([const { Slot([0; SLOT_BYTES]) }; SLOTS]));
/// Bit `i` set: slot `i` is in use.
static TAKEN: AtomicU64 = AtomicU64::new(0);
static POOL_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static HEAP_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static REAL_TIME: Cell<bool> = const { Cell::new(false) };
}

/// Marks the calling thread as the real-time loop: from now on its small allocations come from
/// the pool and its calls into the system allocator are counted. Touches the pool's pages
/// first, so that the first tick does not fault them in. Call it once, from the loop thread,
/// before it takes any block (the touch assumes no slot is in use).
pub fn enter_real_time() {
    // SAFETY: a volatile write of each slot's first byte of every page: only slots nobody
    // holds (this runs before the loop takes any), with the same value they hold (zero).
    let base = POOL.0.get().cast::<u8>();
    let bytes = SLOTS * SLOT_BYTES;
    let free = TAKEN.load(Ordering::Acquire) == 0;
    if free {
        for offset in (0..bytes).step_by(4096) {
            // SAFETY: in bounds of the pool; no slot is in use (checked above).
            unsafe { base.add(offset).write_volatile(0) };
        }
    }
    REAL_TIME.with(|f| f.set(true));
}

/// Ends [`enter_real_time`] for the calling thread.
pub fn leave_real_time() {
    REAL_TIME.with(|f| f.set(false));
}

/// Calls the real-time thread made into the system allocator (allocations and reallocations,
/// a full pool or a block too large for it included) since the process started.
pub fn heap_allocations() -> u64 {
    HEAP_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Blocks the real-time thread took from the pool since the process started.
pub fn pool_allocations() -> u64 {
    POOL_ALLOCATIONS.load(Ordering::Relaxed)
}

fn on_real_time_thread() -> bool {
    // `try_with`: during thread teardown the slot may be gone; then it is not the loop.
    REAL_TIME.try_with(Cell::get).unwrap_or(false)
}

fn fits(layout: Layout) -> bool {
    layout.size() <= SLOT_BYTES && layout.align() <= SLOT_ALIGN && layout.size() > 0
}

/// A free slot, marked taken, or `None` when all are in use.
fn take_slot() -> Option<*mut u8> {
    let mut taken = TAKEN.load(Ordering::Relaxed);
    loop {
        let free = (!taken).trailing_zeros() as usize;
        if free >= SLOTS {
            return None;
        }
        match TAKEN.compare_exchange_weak(
            taken,
            taken | (1 << free),
            Ordering::Acquire,
            Ordering::Relaxed,
        ) {
            // SAFETY: `free < SLOTS`: in bounds of the pool array.
            Ok(_) => return Some(unsafe { POOL.0.get().cast::<Slot>().add(free).cast() }),
            Err(now) => taken = now,
        }
    }
}

/// The slot `ptr` points at, if it is one of the pool's.
fn slot_of(ptr: *mut u8) -> Option<usize> {
    let base = POOL.0.get() as usize;
    let offset = (ptr as usize).checked_sub(base)?;
    (offset < SLOTS * SLOT_BYTES).then_some(offset / SLOT_BYTES)
}

/// The allocator (install it with `#[global_allocator]` in the binary).
pub struct RtAllocator;

// SAFETY: pool slots are 64-byte aligned blocks of 256 bytes handed to one owner at a time
// (see `take_slot`); everything else is forwarded to the system allocator unchanged.
unsafe impl GlobalAlloc for RtAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if on_real_time_thread() {
            if fits(layout)
                && let Some(slot) = take_slot()
            {
                POOL_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
                return slot;
            }
            HEAP_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        match slot_of(ptr) {
            Some(slot) => {
                TAKEN.fetch_and(!(1 << slot), Ordering::Release);
            }
            // SAFETY: not a pool block, so the system allocator's, with the caller's layout.
            None => unsafe { System.dealloc(ptr, layout) },
        }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if slot_of(ptr).is_some() {
            // SAFETY: the caller's contract: `new_size` is valid with the old alignment.
            let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
            // SAFETY: as `alloc`.
            let new = unsafe { self.alloc(new_layout) };
            if !new.is_null() {
                // SAFETY: both blocks hold at least the smaller size; they never overlap.
                unsafe { core::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size)) };
                // SAFETY: `ptr` is a live pool block of `layout`.
                unsafe { self.dealloc(ptr, layout) };
            }
            return new;
        }
        if on_real_time_thread() {
            HEAP_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: a system block, forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_are_handed_out_once_and_come_back() {
        // Only this test touches the bitmap in the unit-test binary (its allocator is the
        // system's): slots taken and released directly.
        let a = take_slot().unwrap();
        let b = take_slot().unwrap();
        assert_ne!(a, b);
        assert_eq!(a as usize % SLOT_ALIGN, 0);
        assert_eq!(slot_of(a).map(|s| s + 1), slot_of(b));
        let layout = Layout::from_size_align(64, 8).unwrap();
        // SAFETY: `a` and `b` are live pool blocks.
        unsafe {
            RtAllocator.dealloc(a, layout);
            RtAllocator.dealloc(b, layout);
        }
        assert_eq!(TAKEN.load(Ordering::Relaxed), 0);
        let mut all = Vec::new();
        while let Some(s) = take_slot() {
            all.push(s);
        }
        assert_eq!(all.len(), SLOTS, "then the pool is full");
        for s in all {
            // SAFETY: live pool blocks.
            unsafe { RtAllocator.dealloc(s, layout) };
        }
        assert!(slot_of(core::ptr::null_mut()).is_none());
    }

    #[test]
    fn only_small_blocks_of_modest_alignment_fit() {
        assert!(fits(Layout::from_size_align(40, 8).unwrap()));
        assert!(fits(Layout::from_size_align(SLOT_BYTES, 64).unwrap()));
        assert!(!fits(Layout::from_size_align(SLOT_BYTES + 1, 8).unwrap()));
        assert!(!fits(Layout::from_size_align(64, 128).unwrap()));
        assert!(!fits(Layout::from_size_align(0, 1).unwrap()));
    }
}
