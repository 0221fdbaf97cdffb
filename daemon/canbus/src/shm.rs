//! The user-space shared-memory CAN bus over iceoryx2, for the HIL world.
//!
//! Every endpoint has one publisher and one subscriber on the namespace's
//! [`CAN_BUS`](sono_ipc_types::topics::CAN_BUS) topic, so every endpoint receives what every
//! other one sends. Each [`CanWireFrame`] carries the sender's `sender_id`; an endpoint skips its
//! own frames, like a CAN controller that does not receive what it transmits.
//!
//! A bus plan has up to four such buses per namespace ([`topics::CAN_BUSES`]: `can`, `can1`,
//! `can2`, `can3`). An endpoint opened with [`ShmBus::open_timed`] (what the controller, the
//! fake arm and the HIL world use) runs the [`crate::wire`] model: each frame is delivered when
//! a classic CAN wire at the configured bit rate would have carried it, after arbitration by
//! identifier and whatever queued before it, and its own sends fill a transmit queue of
//! [`TX_QUEUE_FRAMES`] (then `TxFull`). An untimed endpoint ([`ShmBus::open`], tools and the
//! bus's own tests) gets frames as soon as they are published.
//!
//! What it guarantees, and how it differs from a real bus:
//! - Per-sender order is kept. Untimed, there is no global order *across* senders: iceoryx2
//!   keeps one queue per publisher-subscriber pair and drains them connection by connection,
//!   where a real bus serialises all frames by arbitration (the timed model does).
//! - Each pair's queue holds [`RX_QUEUE_FRAMES`] unread frames. On overflow iceoryx2 ("safe
//!   overflow") drops the *oldest* unread frame; the receiver sees the gap in the sender's
//!   `header.seq` and reports [`BusError::Overrun`] with the number lost, then returns the frame
//!   that revealed the gap. A loss before the first frame this endpoint ever read from a sender
//!   cannot be seen (the first frame sets the baseline).
//! - Senders are tracked in a fixed table of [`TRACKED_SENDERS`]; beyond that the least recently
//!   heard one is forgotten (its next frame sets a new baseline).
//! - At most `CAN_BUS.qos.max_publishers` (8) endpoints can be open at once on one namespace.
//! - A receiver connects to a new sender on its next poll. Frames of a sender that closes (or
//!   dies) before a receiver polled even once since the sender opened are lost to that receiver:
//!   the sender's shared memory goes with it. Receivers that were connected still get everything
//!   it sent. Short-lived senders (tools) should stay open a moment after their last frame.
//! - A killed endpoint process leaves its queues behind until the next [`Ipc::open`] in the
//!   namespace cleans dead nodes; the others keep working meanwhile.
//!
//! Real-time: a poll (`recv_timeout(Duration::ZERO)`) allocates nothing, takes no lock and makes
//! no system call in steady state. [`CanBus::send`] takes no lock and makes no system call (a
//! loan, a copy, an atomic publish; the clock is the vDSO), but iceoryx2 0.10 heap-allocates one
//! small `Rc` per loaned sample (freed at send): a malloc fast path, not allocation-free
//! (`tests/rt_alloc.rs` pins it). iceoryx2 re-establishes connections inside send/receive when
//! an endpoint joins or leaves, which maps shared memory: on topology changes, not per frame.

use core::time::Duration;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use sono_ipc::{Ipc, IpcError, IpcSettings, PublishError, Publisher, Subscriber, now_ns};
use sono_ipc_types::{CanWireFrame, Header, topics};

use crate::wire::Wire;
use crate::{BusError, BusStats, CanBus, CanFrame};

/// Frames a timed endpoint's wire model holds, waiting or carried (every endpoint's).
pub const WIRE_FRAMES: usize = 1024;

/// A timed endpoint's transmit queue (a CAN controller's; SocketCAN's `txqueuelen`).
pub const TX_QUEUE_FRAMES: usize = 32;

/// Unread frames each endpoint can hold per sender before the oldest is dropped.
pub const RX_QUEUE_FRAMES: usize = topics::CAN_BUS.qos.subscriber_max_buffer_size;

/// Senders whose sequence numbers an endpoint tracks to detect lost frames.
pub const TRACKED_SENDERS: usize = 16;

/// How long `recv_timeout` spins before it starts sleeping in small steps.
const SPIN_FOR: Duration = Duration::from_micros(20);
/// Sleep step of `recv_timeout` after the spin phase.
const SLEEP_STEP: Duration = Duration::from_micros(50);

static NEXT_ENDPOINT: AtomicU64 = AtomicU64::new(0);

/// A process-unique, system-wide unique (while the process lives) endpoint id: pid << 16 |
/// counter. Never 0, which marks "no sender" in the tracking table.
fn new_sender_id() -> u64 {
    let counter = NEXT_ENDPOINT.fetch_add(1, Ordering::Relaxed) & 0xFFFF;
    (u64::from(std::process::id()) << 16) | counter
}

#[derive(Clone, Copy, Debug, Default)]
struct SenderSlot {
    /// 0: free.
    id: u64,
    next_seq: u64,
    last_heard: u64,
}

/// Per-sender expected sequence numbers, fixed size (no allocation on the receive path).
#[derive(Debug)]
struct SenderTable {
    slots: [SenderSlot; TRACKED_SENDERS],
    clock: u64,
}

impl SenderTable {
    fn new() -> Self {
        Self {
            slots: [SenderSlot::default(); TRACKED_SENDERS],
            clock: 0,
        }
    }

    /// Records `seq` from `sender` and returns how many frames were skipped since the last one
    /// (0 for the first frame heard from a sender, or for a sender that restarted its count).
    fn track(&mut self, sender: u64, seq: u64) -> u64 {
        if sender == 0 {
            return 0;
        }
        self.clock += 1;
        let clock = self.clock;
        if let Some(slot) = self.slots.iter_mut().find(|s| s.id == sender) {
            let lost = seq.saturating_sub(slot.next_seq);
            slot.next_seq = seq.wrapping_add(1);
            slot.last_heard = clock;
            return lost;
        }
        // New sender: take a free slot or forget the least recently heard one.
        let mut victim = 0;
        for (i, s) in self.slots.iter().enumerate() {
            if s.id == 0 {
                victim = i;
                break;
            }
            if s.last_heard < self.slots[victim].last_heard {
                victim = i;
            }
        }
        self.slots[victim] = SenderSlot {
            id: sender,
            next_seq: seq.wrapping_add(1),
            last_heard: clock,
        };
        0
    }
}

/// One endpoint of the shared-memory CAN bus of a namespace (see the [module docs](crate::shm) for
/// ordering, overrun and real-time behaviour).
///
/// ```no_run
/// use sono_canbus::{CanBus, CanFrame, ShmBus};
/// use sono_ipc::{Ipc, IpcSettings};
/// use sono_ipc_types::Namespace;
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// let ipc = Ipc::open(&IpcSettings::new(Namespace::new("rig")?), "controller")?;
/// let mut bus = ShmBus::open(&ipc)?;
/// bus.send(&CanFrame::new(0x080, &[])?)?; // SYNC
/// while let Some(frame) = bus.recv_timeout(std::time::Duration::ZERO)? {
///     println!("{frame:?}");
/// }
/// # Ok(()) }
/// ```
pub struct ShmBus {
    // Ports first: fields drop in order, and an owned node must outlive its ports.
    publisher: Publisher<CanWireFrame>,
    subscriber: Subscriber<CanWireFrame>,
    sender_id: u64,
    next_seq: u64,
    senders: SenderTable,
    /// What revealed an overrun (a valid frame with its sender and stamp, or a malformed one's
    /// `Invalid`); handed out by the next receive.
    pending: Option<Result<(CanFrame, u64, u64), BusError>>,
    /// The wire model of a timed bus (`None`: frames arrive as soon as they are published).
    wire: Option<Wire>,
    stats: BusStats,
    ipc: Option<Ipc>,
}

// SAFETY: the iceoryx2 ports inside are `!Send` only because their shared state is an `Rc`
// (iceoryx2's `SingleThreaded` policy for `ipc::Service`). Every clone of those `Rc`s lives
// inside this value: a loaned sample is sent (or dropped) before `send` returns and a received
// sample is copied out and dropped before `recv_timeout` returns, so no clone escapes. Moving
// the whole `ShmBus` to another thread therefore moves all owners of each `Rc` together, and
// nothing touches them from two threads. The rest (port factories, the node state they share
// with the `Ipc` through `Arc`, the owned `Ipc` itself) is `Send` already. `ShmBus` is not
// `Sync`: `&ShmBus` must never be shared, which `CanBus`'s `&mut self` methods ensure.
unsafe impl Send for ShmBus {}

impl core::fmt::Debug for ShmBus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ShmBus")
            .field("sender_id", &format_args!("{:#x}", self.sender_id))
            .field("stats", &self.stats)
            .finish()
    }
}

impl ShmBus {
    /// Opens an endpoint on `ipc`'s namespace. Not RT-safe (creates ports, maps memory): call
    /// it at start-up. The node must stay open while the endpoint is used.
    pub fn open(ipc: &Ipc) -> Result<Self, IpcError> {
        Self::open_bus(ipc, 0)
    }

    /// As [`ShmBus::open_bus`], timed as a classic CAN wire at `bitrate_bps` (see
    /// [`crate::wire`]): each frame arrives when the wire has carried it, after arbitration and
    /// whatever queued before it. Not RT-safe.
    pub fn open_timed(ipc: &Ipc, index: usize, bitrate_bps: u32) -> Result<Self, IpcError> {
        let mut bus = Self::open_bus(ipc, index)?;
        bus.wire = Some(Wire::new(bitrate_bps, WIRE_FRAMES, TX_QUEUE_FRAMES));
        Ok(bus)
    }

    /// Opens an endpoint on bus `index` of the namespace ([`topics::CAN_BUSES`]; an index
    /// beyond them is the last). Not RT-safe.
    pub fn open_bus(ipc: &Ipc, index: usize) -> Result<Self, IpcError> {
        let topic = topics::CAN_BUSES[index.min(topics::CAN_BUSES.len() - 1)];
        // Subscriber first: a frame published by another endpoint from now on reaches it.
        let subscriber = ipc.subscriber(topic)?;
        let publisher = ipc.publisher(topic)?;
        Ok(Self {
            publisher,
            subscriber,
            sender_id: new_sender_id(),
            next_seq: 0,
            senders: SenderTable::new(),
            pending: None,
            wire: None,
            stats: BusStats::default(),
            ipc: None,
        })
    }

    /// Opens a node named `node_name` in the settings' namespace (cleaning dead nodes first)
    /// and an endpoint on it, which owns the node. Not RT-safe.
    pub fn connect(settings: &IpcSettings, node_name: &str) -> Result<Self, IpcError> {
        Self::connect_bus(settings, node_name, 0)
    }

    /// As [`ShmBus::connect`], on bus `index` of the namespace. Not RT-safe.
    pub fn connect_bus(
        settings: &IpcSettings,
        node_name: &str,
        index: usize,
    ) -> Result<Self, IpcError> {
        let ipc = Ipc::open(settings, node_name)?;
        let mut bus = Self::open_bus(&ipc, index)?;
        bus.ipc = Some(ipc);
        Ok(bus)
    }

    /// The node this endpoint owns, if it was made by [`ShmBus::connect`].
    pub fn ipc(&self) -> Option<&Ipc> {
        self.ipc.as_ref()
    }

    /// This endpoint's `sender_id` on the wire. RT-safe.
    pub fn sender_id(&self) -> u64 {
        self.sender_id
    }

    /// What this endpoint has done so far. RT-safe.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// Publishes a wire frame as it is, without any check: for tools and tests that play a
    /// misbehaving peer. Not for normal use; [`CanBus::send`] fills the frame correctly.
    pub fn publish_raw(&mut self, wire: &CanWireFrame) -> Result<(), BusError> {
        self.publisher.publish(wire).map_err(|e| match e {
            PublishError::Loan => BusError::TxFull,
            PublishError::Send => BusError::Undelivered,
        })
    }

    /// The next frame of another endpoint: at once, or (timed) once the wire has carried it.
    fn poll(&mut self) -> Result<Option<CanFrame>, BusError> {
        if self.wire.is_none() {
            return Ok(self.poll_raw()?.map(|(frame, _, _)| frame));
        }
        // Everything published so far joins the wire's queue; errors are reported at once.
        while let Some((frame, sender, stamp)) = self.poll_raw()? {
            if let Some(wire) = &mut self.wire
                && wire.offer(frame, sender, stamp, false).is_err()
            {
                self.stats.lost += 1;
                self.stats.overruns += 1;
                return Err(BusError::Overrun { lost: 1 });
            }
        }
        let now = now_ns();
        Ok(self.wire.as_mut().and_then(|wire| {
            wire.advance(now);
            wire.deliver(now)
        }))
    }

    /// One pass over the subscriber: the next valid frame of another endpoint, if any, with
    /// its sender and send stamp.
    fn poll_raw(&mut self) -> Result<Option<(CanFrame, u64, u64)>, BusError> {
        match self.pending.take() {
            Some(Ok(frame)) => {
                self.stats.received += 1;
                return Ok(Some(frame));
            }
            Some(Err(e)) => {
                self.stats.invalid += 1;
                return Err(e);
            }
            None => {}
        }
        loop {
            let Some(sample) = self.subscriber.receive() else {
                return Ok(None);
            };
            // Copy out and release the chunk at once (see the `Send` impl's safety argument).
            let wire: CanWireFrame = *sample;
            drop(sample);
            if wire.sender_id == self.sender_id {
                self.stats.own_skipped += 1;
                continue;
            }
            let frame = wire
                .validate()
                .ok()
                .and_then(|()| CanFrame::from_raw(wire.can_id, wire.dlc, wire.data).ok());
            // A malformed frame under a readable header still took its place in its sender's
            // sequence: not a loss at the sender's next frame as well as an invalid one.
            let tracked = frame.is_some() || wire.header.validate().is_ok();
            let lost = if tracked {
                self.senders.track(wire.sender_id, wire.header.seq)
            } else {
                0
            };
            let Some(frame) = frame else {
                if lost > 0 {
                    self.pending = Some(Err(BusError::Invalid));
                    self.stats.lost += lost;
                    self.stats.overruns += 1;
                    return Err(BusError::Overrun { lost });
                }
                self.stats.invalid += 1;
                return Err(BusError::Invalid);
            };
            let meta = (frame, wire.sender_id, wire.header.stamp_ns);
            if lost > 0 {
                self.pending = Some(Ok(meta));
                self.stats.lost += lost;
                self.stats.overruns += 1;
                return Err(BusError::Overrun { lost });
            }
            self.stats.received += 1;
            return Ok(Some(meta));
        }
    }
}

impl CanBus for ShmBus {
    /// Publishes the frame to every other endpoint. RT-safe but for one small heap allocation
    /// inside iceoryx2 0.10's loan (see the module docs); no lock, no system call.
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let now = now_ns();
        if let Some(model) = &mut self.wire {
            // A timed bus: the frame takes its place in this endpoint's transmit queue, which
            // is full when the wire cannot carry what this endpoint sends.
            model.advance(now);
            if model.offer(*frame, self.sender_id, now, true).is_err() {
                self.stats.send_failed += 1;
                return Err(BusError::TxFull);
            }
        }
        let wire = CanWireFrame {
            header: Header::new(self.next_seq, now),
            sender_id: self.sender_id,
            can_id: u32::from(frame.id()),
            dlc: frame.dlc(),
            reserved: [0; 3],
            data: frame.padded(),
        };
        match self.publish_raw(&wire) {
            Ok(()) => {
                self.next_seq += 1;
                self.stats.sent += 1;
                Ok(())
            }
            Err(e) => {
                // The sequence number is not consumed: receivers must not count a frame that
                // never left as lost.
                self.stats.send_failed += 1;
                Err(e)
            }
        }
    }

    /// The next frame of another endpoint. With `Duration::ZERO` a single RT-safe poll; with a
    /// timeout it spins briefly, then sleeps in steps of about 50 us until the deadline (for
    /// tools and tests; the 1 kHz loop polls).
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        if let Some(frame) = self.poll()? {
            return Ok(Some(frame));
        }
        if timeout.is_zero() {
            return Ok(None);
        }
        let start = Instant::now();
        loop {
            if let Some(frame) = self.poll()? {
                return Ok(Some(frame));
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Ok(None);
            }
            if waited < SPIN_FOR {
                core::hint::spin_loop();
            } else {
                std::thread::sleep(SLEEP_STEP.min(timeout - waited));
            }
        }
    }
}

/// Opens an endpoint on each of the namespace's first `buses` shared-memory buses and routes
/// between them by `table` (a bus plan). Not RT-safe.
/// `bitrate_bps`: timed as a CAN wire at that rate (`None`: untimed, for observers).
pub fn open_plan(
    ipc: &Ipc,
    buses: usize,
    table: crate::RouteTable,
    bitrate_bps: Option<u32>,
) -> Result<crate::Router, IpcError> {
    let mut endpoints: Vec<Box<dyn CanBus>> = Vec::with_capacity(buses);
    for i in 0..buses {
        let bus = match bitrate_bps {
            Some(rate) => ShmBus::open_timed(ipc, i, rate)?,
            None => ShmBus::open_bus(ipc, i)?,
        };
        endpoints.push(Box::new(bus));
    }
    Ok(crate::Router::new(endpoints, table))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_frame_of_a_sender_sets_the_baseline() {
        let mut t = SenderTable::new();
        assert_eq!(t.track(7, 100), 0);
        assert_eq!(t.track(7, 101), 0);
        assert_eq!(t.track(7, 105), 3);
        assert_eq!(t.track(7, 106), 0);
    }

    #[test]
    fn a_sender_that_restarts_its_count_is_not_a_loss() {
        let mut t = SenderTable::new();
        t.track(7, 50);
        assert_eq!(t.track(7, 0), 0);
        assert_eq!(t.track(7, 2), 1);
    }

    #[test]
    fn the_least_recently_heard_sender_is_forgotten_when_the_table_is_full() {
        let mut t = SenderTable::new();
        for id in 1..=TRACKED_SENDERS as u64 {
            t.track(id, 0);
        }
        t.track(1, 1); // 1 is fresh now; 2 is the oldest
        t.track(99, 0);
        assert_eq!(t.track(1, 3), 1, "still tracked");
        assert_eq!(t.track(2, 10), 0, "forgotten: new baseline");
    }

    #[test]
    fn sender_zero_is_never_tracked() {
        let mut t = SenderTable::new();
        t.track(0, 0);
        assert_eq!(t.track(0, 10), 0);
    }

    #[test]
    fn sender_ids_are_unique_and_never_zero() {
        let a = new_sender_id();
        let b = new_sender_id();
        assert_ne!(a, b);
        assert_ne!(a, 0);
        assert_eq!(a >> 16, u64::from(std::process::id()));
    }
}
