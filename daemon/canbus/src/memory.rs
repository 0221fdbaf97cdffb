//! An in-process bus: endpoints in one process (threads), connected through a hub.
//!
//! For unit tests of other crates and for in-process simulation only: it locks a mutex on every
//! call and allocates its queues at endpoint creation. The real-time loop talks to
//! [`ShmBus`](crate::ShmBus) or [`SocketCanBus`](crate::SocketCanBus).

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, Weak};
use std::time::{Duration, Instant};

use crate::{BusError, BusStats, CanBus, CanFrame};

/// Receive queue depth of each endpoint by default, in frames (about as many as the
/// shared-memory bus holds for a sender sending a frame or two per sample).
pub const DEFAULT_CAPACITY: usize = 512;

#[derive(Debug, Default)]
struct Queue {
    frames: VecDeque<CanFrame>,
    /// Frames dropped (oldest first) since the last overrun report.
    lost: u64,
}

#[derive(Debug, Default)]
struct Slot {
    queue: Mutex<Queue>,
    ready: Condvar,
}

#[derive(Debug)]
struct Hub {
    endpoints: Mutex<Vec<(u64, Weak<Slot>)>>,
    capacity: usize,
    next_id: Mutex<u64>,
}

/// Locks ignoring poisoning: a panicking test thread must not take the other endpoints down.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The bus itself; hands out connected [`MemoryBus`] endpoints. Cheap to clone (shared).
///
/// ```
/// use sono_canbus::{CanBus, CanFrame, MemoryHub};
/// use std::time::Duration;
/// let hub = MemoryHub::new();
/// let mut a = hub.endpoint();
/// let mut b = hub.endpoint();
/// a.send(&CanFrame::new(0x181, &[1, 2]).unwrap()).unwrap();
/// assert_eq!(b.recv_timeout(Duration::ZERO).unwrap().unwrap().data(), &[1, 2]);
/// assert_eq!(a.recv_timeout(Duration::ZERO), Ok(None)); // never its own frames
/// ```
#[derive(Clone, Debug)]
pub struct MemoryHub {
    hub: Arc<Hub>,
}

impl Default for MemoryHub {
    fn default() -> Self {
        Self::new()
    }
}

impl MemoryHub {
    /// A bus whose endpoints queue up to [`DEFAULT_CAPACITY`] unread frames each.
    pub fn new() -> Self {
        Self::with_capacity(DEFAULT_CAPACITY)
    }

    /// A bus whose endpoints queue up to `capacity` (at least 1) unread frames each; beyond
    /// that the oldest unread frame is dropped and reported as [`BusError::Overrun`].
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            hub: Arc::new(Hub {
                endpoints: Mutex::new(Vec::new()),
                capacity: capacity.max(1),
                next_id: Mutex::new(0),
            }),
        }
    }

    /// A new endpoint on this bus. It sees frames sent from now on by the other endpoints.
    pub fn endpoint(&self) -> MemoryBus {
        let id = {
            let mut next = lock(&self.hub.next_id);
            *next += 1;
            *next
        };
        let slot = Arc::new(Slot {
            queue: Mutex::new(Queue {
                frames: VecDeque::with_capacity(self.hub.capacity),
                lost: 0,
            }),
            ready: Condvar::new(),
        });
        let mut endpoints = lock(&self.hub.endpoints);
        endpoints.retain(|(_, weak)| weak.strong_count() > 0);
        endpoints.push((id, Arc::downgrade(&slot)));
        MemoryBus {
            id,
            slot,
            hub: Arc::clone(&self.hub),
            stats: BusStats::default(),
        }
    }
}

/// One endpoint of a [`MemoryHub`]. Not RT-safe (locks a mutex); for tests and simulation.
#[derive(Debug)]
pub struct MemoryBus {
    id: u64,
    slot: Arc<Slot>,
    hub: Arc<Hub>,
    stats: BusStats,
}

impl MemoryBus {
    /// What this endpoint has done so far.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// Another endpoint on the same bus.
    pub fn hub(&self) -> MemoryHub {
        MemoryHub {
            hub: Arc::clone(&self.hub),
        }
    }
}

impl CanBus for MemoryBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let endpoints = lock(&self.hub.endpoints);
        for (id, weak) in endpoints.iter() {
            if *id == self.id {
                continue;
            }
            let Some(slot) = weak.upgrade() else { continue };
            let mut queue = lock(&slot.queue);
            if queue.frames.len() >= self.hub.capacity {
                queue.frames.pop_front();
                queue.lost += 1;
            }
            queue.frames.push_back(*frame);
            drop(queue);
            slot.ready.notify_all();
        }
        self.stats.sent += 1;
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let deadline = Instant::now().checked_add(timeout);
        let mut queue = lock(&self.slot.queue);
        loop {
            if queue.lost > 0 {
                let lost = core::mem::take(&mut queue.lost);
                self.stats.lost += lost;
                self.stats.overruns += 1;
                return Err(BusError::Overrun { lost });
            }
            if let Some(frame) = queue.frames.pop_front() {
                self.stats.received += 1;
                return Ok(Some(frame));
            }
            let left = match deadline {
                Some(deadline) => deadline.saturating_duration_since(Instant::now()),
                None => Duration::MAX,
            };
            if left.is_zero() {
                return Ok(None);
            }
            queue = self
                .slot
                .ready
                .wait_timeout(queue, left)
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .0;
        }
    }
}
