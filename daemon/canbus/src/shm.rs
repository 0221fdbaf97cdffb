//! The user-space shared-memory CAN bus over iceoryx2, for the HIL world.
//!
//! A namespace's buses (a bus plan has up to four: `can`, `can1`, `can2`, `can3`) travel on two
//! services, one per direction, each frame naming its bus: [`topics::CAN_FROM_MASTER`] (the bus
//! master, the controller, publishes; devices listen) and [`topics::CAN_FROM_DEVICES`] (the
//! devices publish; everyone listens). A [`Side::Master`] endpoint publishes master-to-devices
//! and subscribes only devices-to-master, so it never reads back its own frames; a
//! [`Side::Device`] endpoint (the fake arm, tools, observers) publishes devices-to-master and
//! subscribes both, so it hears every frame but its own (skipped by `sender_id`, like a CAN
//! controller that does not receive what it transmits). An endpoint carries one bus
//! ([`ShmBus::open_side`]: it hears that bus's frames only) or every bus of the plan
//! ([`ShmBus::open_plan_endpoint`], behind a [`crate::Router`] from [`open_plan`]).
//!
//! One sample carries a [`CanWireBatch`]: the frames an endpoint sent since its last
//! [`CanBus::flush`], on all its buses (a batching endpoint, [`ShmBus::batched`]: the
//! controller flushes once a cycle, the fake arm once per step), or a single frame (the
//! default: each send is published at once). So the controller's cycle is one sample out and
//! one in. Every frame keeps its own header (its sender's sequence number on its bus, its send
//! stamp), so loss and timing are judged per frame.
//!
//! An endpoint opened timed ([`ShmBus::open_timed`], [`open_plan`] with a bit rate: the
//! controller, the fake arm and the HIL world) runs the [`crate::wire`] model for each bus: each
//! frame is delivered when a classic CAN wire at the configured bit rate would have carried it,
//! after arbitration by identifier and whatever queued before it, and its own sends fill a
//! transmit queue of [`TX_QUEUE_FRAMES`] per bus (then `TxFull`). An untimed endpoint gets
//! frames as soon as they are published.
//!
//! What it guarantees, and how it differs from a real bus:
//! - Per-sender order is kept. Untimed, there is no global order *across* senders: iceoryx2
//!   keeps one queue per publisher-subscriber pair and drains them connection by connection,
//!   where a real bus serialises all frames by arbitration (the timed model does).
//! - A master endpoint does not hear another master endpoint (CANopen has one master; a tool
//!   that plays a second one is heard by the devices only).
//! - Each pair's queue holds [`RX_QUEUE_BATCHES`] unread samples. On overflow iceoryx2 ("safe
//!   overflow") drops the *oldest* unread sample; the receiver sees the gap in the sender's
//!   per-frame `header.seq` and reports [`BusError::Overrun`] with the number of frames lost,
//!   then returns the frame that revealed the gap. A loss before the first frame this endpoint
//!   ever read from a sender cannot be seen (the first frame sets the baseline).
//! - Senders are tracked by (sender, bus) in a fixed table of [`TRACKED_SENDERS`] pairs; beyond
//!   that the least recently heard one is forgotten (its next frame sets a new baseline). A jump
//!   of more than [`MAX_GAP`] frames is a sender that restarted its count, not a loss.
//! - At most 8 endpoints can be open at once on one namespace, masters and devices together
//!   (every endpoint subscribes `can/devices`; a plan endpoint counts once, whatever its
//!   buses).
//! - A peer's send stamps are its own word: one from the future is taken as now, so that no
//!   peer can park frames on a wire model for ever.
//! - A receiver connects to a new sender on its next poll. Frames of a sender that closes (or
//!   dies) before a receiver polled even once since the sender opened are lost to that receiver:
//!   the sender's shared memory goes with it. Receivers that were connected still get everything
//!   it sent. Short-lived senders (tools) should stay open a moment after their last frame.
//! - A killed endpoint process leaves its queues behind until the next [`Ipc::open`] in the
//!   namespace cleans dead nodes; the others keep working meanwhile.
//!
//! Real-time: a poll (`recv_timeout(Duration::ZERO)`) allocates nothing, takes no lock and makes
//! no system call in steady state; nor does a batched [`CanBus::send`] (a copy into the batch,
//! but the send that finds the batch full publishes it). A publish (a flush, or an unbatched
//! send) takes no lock and makes no system call (a loan, a copy, an atomic publish; the clock
//! is the vDSO), but iceoryx2 0.10 heap-allocates one small `Rc` per loaned sample (freed at
//! send): once per flush (`tests/rt_alloc.rs` pins it; the controller's loop thread serves it
//! from its real-time pool, `sono_control::rt_alloc`). A drain reads at most
//! [`DRAIN_SAMPLES`] samples, so a peer that floods the bus cannot keep a loop in it.
//! iceoryx2 re-establishes connections inside send/receive when an endpoint joins or leaves,
//! which maps shared memory: on topology changes, not per frame.

use core::time::Duration;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use sono_ipc::{Ipc, IpcError, IpcSettings, PublishError, Publisher, Subscriber, now_ns};
use sono_ipc_types::{CAN_BATCH_FRAMES, CAN_BUSES, CanWireBatch, CanWireFrame, Header, topics};

use crate::wire::Wire;
use crate::{BusError, BusStats, CanBus, CanFrame};

/// Frames a timed endpoint's wire model holds, waiting or carried (every endpoint's).
pub const WIRE_FRAMES: usize = 1024;

/// A timed endpoint's transmit queue (a CAN controller's; SocketCAN's `txqueuelen`).
pub const TX_QUEUE_FRAMES: usize = 32;

/// Unread samples (batches) each endpoint can hold per sender before the oldest is dropped.
pub const RX_QUEUE_BATCHES: usize = topics::CAN_FROM_MASTER.qos.subscriber_max_buffer_size;

/// Which direction of a bus an endpoint sends on (see the [module docs](crate::shm)).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The bus master (the controller): sends master-to-devices, hears the devices only.
    Master,
    /// A device, tool or observer: sends devices-to-master, hears both directions.
    Device,
}

/// A gap in a sender's sequence larger than this is a sender that restarted its count (or a
/// peer's nonsense), taken as a new baseline rather than a loss.
pub const MAX_GAP: u64 = 1 << 32;

/// Samples one [`CanBus::drain`] reads at most (the rest wait for the next).
pub const DRAIN_SAMPLES: usize = 64;

/// (sender, bus) pairs whose sequence numbers an endpoint tracks to detect lost frames.
pub const TRACKED_SENDERS: usize = 32;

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
            let gap = seq.saturating_sub(slot.next_seq);
            let lost = if gap > MAX_GAP { 0 } else { gap };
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

/// One endpoint of the shared-memory CAN buses of a namespace: one bus ([`ShmBus::open_side`])
/// or every bus of a plan ([`ShmBus::open_plan_endpoint`], what [`open_plan`] routes over).
/// See the [module docs](crate::shm) for sides, batching, ordering, overrun and real-time
/// behaviour.
///
/// ```no_run
/// use sono_canbus::{CanBus, CanFrame, ShmBus};
/// use sono_ipc::{Ipc, IpcSettings};
/// use sono_ipc_types::Namespace;
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// let ipc = Ipc::open(&IpcSettings::new(Namespace::new("rig")?), "tool")?;
/// let mut bus = ShmBus::open(&ipc)?;
/// bus.send(&CanFrame::new(0x701, &[0x05])?)?; // a heartbeat, as a device
/// while let Some(frame) = bus.recv_timeout(std::time::Duration::ZERO)? {
///     println!("{frame:?}");
/// }
/// # Ok(()) }
/// ```
pub struct ShmBus {
    // Ports first: fields drop in order, and an owned node must outlive its ports.
    publisher: Publisher<CanWireBatch>,
    /// Devices-to-master (both sides), then master-to-devices (devices only).
    subscribers: [Option<Subscriber<CanWireBatch>>; 2],
    side: Side,
    sender_id: u64,
    /// The buses this endpoint carries: `first_bus..first_bus + bus_count`.
    first_bus: usize,
    bus_count: usize,
    /// The sequence number of the next frame sent on each bus.
    next_seq: [u64; CAN_BUSES],
    /// Samples published so far (the batches' own sequence numbers).
    batches: u64,
    /// Whether sends wait in `outgoing` for the next flush (else each is published at once).
    batching: bool,
    outgoing: CanWireBatch,
    /// The sample being read: its frames from `inbox_next` on are still to be handed out.
    inbox: CanWireBatch,
    inbox_next: usize,
    /// The subscriber the next receive starts with (round robin).
    next_subscriber: usize,
    /// Samples the current pass may still read (a drain's bound; unbounded otherwise).
    sample_budget: usize,
    senders: SenderTable,
    /// What revealed an overrun (a valid frame with its bus, sender and stamp, or a malformed
    /// one's `Invalid`); handed out by the next receive.
    pending: Option<Result<Heard, BusError>>,
    /// The wire model of each bus carried, when timed (`None`: frames arrive as soon as they
    /// are published).
    wires: [Option<Wire>; CAN_BUSES],
    /// The bus whose wire delivers first at the next receive (round robin).
    next_wire: usize,
    stats: BusStats,
    ipc: Option<Ipc>,
}

/// A valid frame of another endpoint as read: the frame, its bus, its sender and send stamp.
#[derive(Debug, Clone, Copy)]
struct Heard {
    frame: CanFrame,
    bus: usize,
    sender: u64,
    stamp_ns: u64,
}

// SAFETY: the iceoryx2 ports inside are `!Send` only because their shared state is an `Rc`
// (iceoryx2's `SingleThreaded` policy for `ipc::Service`). Every clone of those `Rc`s lives
// inside this value: a loaned sample is sent (or dropped) before `send`/`flush` returns and a
// received sample is copied out and dropped before `recv_timeout` returns, so no clone
// escapes. Moving the whole `ShmBus` to another thread therefore moves all owners of each `Rc`
// together, and nothing touches them from two threads. The rest (port factories, the node
// state they share with the `Ipc` through `Arc`, the owned `Ipc` itself) is `Send` already.
// `ShmBus` is not `Sync`: `&ShmBus` must never be shared, which `CanBus`'s `&mut self` methods
// ensure.
unsafe impl Send for ShmBus {}

impl core::fmt::Debug for ShmBus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ShmBus")
            .field("side", &self.side)
            .field("buses", &(self.first_bus..self.first_bus + self.bus_count))
            .field("sender_id", &format_args!("{:#x}", self.sender_id))
            .field("stats", &self.stats)
            .finish()
    }
}

impl ShmBus {
    /// Opens a device-side endpoint on bus 0 of `ipc`'s namespace. Not RT-safe (creates ports,
    /// maps memory): call it at start-up. The node must stay open while the endpoint is used.
    pub fn open(ipc: &Ipc) -> Result<Self, IpcError> {
        Self::open_bus(ipc, 0)
    }

    /// As [`ShmBus::open_side`], timed as a classic CAN wire at `bitrate_bps` (see
    /// [`crate::wire`]): each frame arrives when the wire has carried it, after arbitration and
    /// whatever queued before it. Not RT-safe.
    pub fn open_timed(
        ipc: &Ipc,
        index: usize,
        side: Side,
        bitrate_bps: u32,
    ) -> Result<Self, IpcError> {
        let mut bus = Self::open_side(ipc, index, side)?;
        bus.time(bitrate_bps);
        Ok(bus)
    }

    /// A device-side endpoint on bus `index` of the namespace (0..4; an index beyond them is
    /// the last). Not RT-safe.
    pub fn open_bus(ipc: &Ipc, index: usize) -> Result<Self, IpcError> {
        Self::open_side(ipc, index, Side::Device)
    }

    /// An endpoint of `side` on bus `index` of the namespace (0..4; an index beyond them is the
    /// last). It hears the frames of that bus only. Not RT-safe.
    pub fn open_side(ipc: &Ipc, index: usize, side: Side) -> Result<Self, IpcError> {
        Self::open_range(ipc, index.min(CAN_BUSES - 1), 1, side)
    }

    /// One endpoint of `side` on the first `buses` buses of the namespace (1..=4), each frame
    /// sent on the bus [`ShmBus::send_on`] names and received with its bus
    /// ([`CanBus::recv_from`]): a whole bus plan in one pair of ports, so that a cycle's frames
    /// on every bus travel as one sample. Not RT-safe.
    pub fn open_plan_endpoint(ipc: &Ipc, buses: usize, side: Side) -> Result<Self, IpcError> {
        Self::open_range(ipc, 0, buses.clamp(1, CAN_BUSES), side)
    }

    fn open_range(ipc: &Ipc, first: usize, count: usize, side: Side) -> Result<Self, IpcError> {
        // Subscribers first: a frame published by another endpoint from now on reaches them.
        let subscribers = [
            Some(ipc.subscriber(topics::CAN_FROM_DEVICES)?),
            match side {
                Side::Master => None,
                Side::Device => Some(ipc.subscriber(topics::CAN_FROM_MASTER)?),
            },
        ];
        let publisher = ipc.publisher(match side {
            Side::Master => topics::CAN_FROM_MASTER,
            Side::Device => topics::CAN_FROM_DEVICES,
        })?;
        Ok(Self {
            publisher,
            subscribers,
            side,
            sender_id: new_sender_id(),
            first_bus: first,
            bus_count: count,
            next_seq: [0; CAN_BUSES],
            batches: 0,
            batching: false,
            outgoing: CanWireBatch::new(Header::new(0, 0)),
            inbox: CanWireBatch::new(Header::new(0, 0)),
            inbox_next: 0,
            next_subscriber: 0,
            sample_budget: usize::MAX,
            senders: SenderTable::new(),
            pending: None,
            wires: [const { None }; CAN_BUSES],
            next_wire: 0,
            stats: BusStats::default(),
            ipc: None,
        })
    }

    /// Times every bus this endpoint carries as a CAN wire at `bitrate_bps`.
    fn time(&mut self, bitrate_bps: u32) {
        for wire in self.carried_wires() {
            *wire = Some(Wire::new(bitrate_bps, WIRE_FRAMES, TX_QUEUE_FRAMES));
        }
    }

    fn carried_wires(&mut self) -> &mut [Option<Wire>] {
        &mut self.wires[self.first_bus..self.first_bus + self.bus_count]
    }

    fn carries(&self, bus: usize) -> bool {
        (self.first_bus..self.first_bus + self.bus_count).contains(&bus)
    }

    fn timed(&self) -> bool {
        self.wires[self.first_bus].is_some()
    }

    /// This endpoint, collecting its sends until [`CanBus::flush`] publishes them as one
    /// sample (a full batch of [`CAN_BATCH_FRAMES`] is published at once).
    pub fn batched(mut self) -> Self {
        self.batching = true;
        self
    }

    /// Opens a node named `node_name` in the settings' namespace (cleaning dead nodes first)
    /// and a device-side endpoint on bus 0, which owns the node. Not RT-safe.
    pub fn connect(settings: &IpcSettings, node_name: &str) -> Result<Self, IpcError> {
        Self::connect_bus(settings, node_name, 0, Side::Device)
    }

    /// As [`ShmBus::connect`], on bus `index` of the namespace, on `side`. Not RT-safe.
    pub fn connect_bus(
        settings: &IpcSettings,
        node_name: &str,
        index: usize,
        side: Side,
    ) -> Result<Self, IpcError> {
        let ipc = Ipc::open(settings, node_name)?;
        let mut bus = Self::open_side(&ipc, index, side)?;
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

    /// The side this endpoint sends on.
    pub fn side(&self) -> Side {
        self.side
    }

    /// The buses this endpoint carries.
    pub fn buses(&self) -> core::ops::Range<usize> {
        self.first_bus..self.first_bus + self.bus_count
    }

    /// What this endpoint has done so far. RT-safe.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// Publishes a wire frame as it is, alone in its sample, without any check: for tools and
    /// tests that play a misbehaving peer. Not for normal use; [`CanBus::send`] fills the frame
    /// correctly.
    pub fn publish_raw(&mut self, wire: &CanWireFrame) -> Result<(), BusError> {
        let mut batch = CanWireBatch::new(Header::new(self.batches, now_ns()));
        batch.frames[0] = *wire;
        batch.len = 1;
        self.publish_batch(&batch)
    }

    /// Publishes a whole sample as it is, without any check (a bad `len`, say): for tests that
    /// play a misbehaving peer.
    pub fn publish_raw_batch(&mut self, batch: &CanWireBatch) -> Result<(), BusError> {
        self.publish_batch(batch)
    }

    fn publish_batch(&mut self, batch: &CanWireBatch) -> Result<(), BusError> {
        let len = usize::try_from(batch.len)
            .unwrap_or(CAN_BATCH_FRAMES)
            .min(CAN_BATCH_FRAMES);
        self.publisher
            .publish_in_place(|sample| {
                // Only the frames in use are copied; the rest of the chunk is never read.
                sample.header = batch.header;
                sample.len = batch.len;
                sample.reserved = batch.reserved;
                sample.frames[..len].copy_from_slice(&batch.frames[..len]);
            })
            .map_err(|e| match e {
                PublishError::Loan => BusError::TxFull,
                PublishError::Send => BusError::Undelivered,
            })?;
        self.batches += 1;
        Ok(())
    }

    /// Publishes the frames waiting in the batch, if any.
    fn publish_outgoing(&mut self) -> Result<(), BusError> {
        if self.outgoing.len == 0 {
            return Ok(());
        }
        self.outgoing.header = Header::new(self.batches, now_ns());
        let batch = self.outgoing;
        self.outgoing.len = 0;
        let frames = batch.frames().unwrap_or(&[]);
        match self.publish_batch(&batch) {
            Ok(()) => {
                self.stats.sent += frames.len() as u64;
                Ok(())
            }
            Err(e) => {
                // The sequence numbers are given back: receivers must not count frames that
                // never left as lost.
                for frame in frames {
                    let bus = usize::from(frame.bus);
                    self.next_seq[bus] = self.next_seq[bus].saturating_sub(1);
                }
                self.stats.send_failed += frames.len() as u64;
                Err(e)
            }
        }
    }

    /// Sends `frame` on bus `bus` of the plan (or queues it, batching): as [`CanBus::send`] on
    /// that bus. A bus this endpoint does not carry is `Undelivered`.
    pub fn send_on(&mut self, bus: usize, frame: &CanFrame) -> Result<(), BusError> {
        if !self.carries(bus) {
            self.stats.send_failed += 1;
            return Err(BusError::Undelivered);
        }
        let now = now_ns();
        if let Some(model) = &mut self.wires[bus] {
            // A timed bus: the frame takes its place in this endpoint's transmit queue, which
            // is full when the wire cannot carry what this endpoint sends.
            model.advance(now);
            if model.offer(*frame, self.sender_id, now, true).is_err() {
                self.stats.send_failed += 1;
                return Err(BusError::TxFull);
            }
        }
        if self.outgoing.len as usize >= CAN_BATCH_FRAMES
            && let Err(e) = self.publish_outgoing()
        {
            // The batch's frames are counted as failed by the publish; this one never left.
            self.stats.send_failed += 1;
            return Err(e);
        }
        let slot = self.outgoing.len as usize;
        self.outgoing.frames[slot] = CanWireFrame {
            header: Header::new(self.next_seq[bus], now),
            sender_id: self.sender_id,
            can_id: u32::from(frame.id()),
            dlc: frame.dlc(),
            bus: bus as u8,
            reserved: [0; 2],
            data: frame.padded(),
        };
        self.outgoing.len += 1;
        self.next_seq[bus] += 1;
        if self.batching {
            Ok(())
        } else {
            self.publish_outgoing()
        }
    }

    /// The next frame of another endpoint with its bus: at once, or (timed) once the wire has
    /// carried it.
    fn poll(&mut self) -> Result<Option<(CanFrame, usize)>, BusError> {
        if !self.timed() {
            return Ok(self.poll_raw()?.map(|h| (h.frame, h.bus)));
        }
        // Everything published so far joins its wire's queue; errors are reported at once.
        let no_room = self.offer_all(&mut |e| Err(e))?;
        if no_room > 0 {
            return Err(self.overrun_of(no_room));
        }
        let now = now_ns();
        Ok(self.deliver(now))
    }

    /// Everything published so far (within the pass's sample budget) into the wires; each
    /// error of the queues goes to `on_error`, which may end the pass with it. Returns the
    /// frames the wire models had no room for (lost, see [`ShmBus::overrun_of`]).
    fn offer_all(
        &mut self,
        on_error: &mut dyn FnMut(BusError) -> Result<(), BusError>,
    ) -> Result<u64, BusError> {
        let now = now_ns();
        let mut no_room = 0;
        loop {
            match self.poll_raw() {
                Ok(Some(heard)) => {
                    // A stamp from the future is the peer's clock or its nonsense: now.
                    let stamp = heard.stamp_ns.min(now);
                    let offered = self.wires[heard.bus]
                        .as_mut()
                        .map(|wire| wire.offer(heard.frame, heard.sender, stamp, false));
                    if let Some(Err(_)) = offered {
                        no_room += 1;
                    }
                }
                Ok(None) => return Ok(no_room),
                Err(e) => on_error(e)?,
            }
        }
    }

    /// `lost` frames no wire model had room for, counted as one overrun.
    fn overrun_of(&mut self, lost: u64) -> BusError {
        self.stats.lost = self.stats.lost.saturating_add(lost);
        self.stats.overruns += 1;
        BusError::Overrun { lost }
    }

    /// The next frame some wire has carried by `now`, the buses taken in turn.
    fn deliver(&mut self, now: u64) -> Option<(CanFrame, usize)> {
        for wire in self.carried_wires().iter_mut().flatten() {
            wire.advance(now);
        }
        self.deliver_advanced(now)
    }

    /// As [`ShmBus::deliver`], the wires already advanced to `now`.
    fn deliver_advanced(&mut self, now: u64) -> Option<(CanFrame, usize)> {
        for k in 0..self.bus_count {
            let bus = self.first_bus + (self.next_wire + k) % self.bus_count;
            if let Some(wire) = &mut self.wires[bus]
                && let Some(frame) = wire.deliver(now)
            {
                self.next_wire = (self.next_wire + k + 1) % self.bus_count;
                return Some((frame, bus));
            }
        }
        None
    }

    /// The next wire frame of the sample being read, or of the next sample of any subscriber.
    fn next_wire_frame(&mut self) -> Result<Option<CanWireFrame>, BusError> {
        loop {
            if let Some(frames) = self.inbox.frames()
                && let Some(frame) = frames.get(self.inbox_next)
            {
                self.inbox_next += 1;
                return Ok(Some(*frame));
            }
            if self.sample_budget == 0 {
                return Ok(None);
            }
            let mut received = None;
            for k in 0..self.subscribers.len() {
                let i = (self.next_subscriber + k) % self.subscribers.len();
                let Some(subscriber) = &self.subscribers[i] else {
                    continue;
                };
                if let Some(sample) = subscriber.receive() {
                    // Copy out and release the chunk at once (see the `Send` impl's safety
                    // argument): the header and the frames in use only.
                    // The length is read once: the peer may change its sample meanwhile.
                    let len = sample.frames().map(<[_]>::len);
                    self.inbox.header = sample.header;
                    self.inbox.len = len.map_or(0, |n| n as u32);
                    if let Some(len) = len {
                        self.inbox.frames[..len].copy_from_slice(&sample.frames[..len]);
                    }
                    received = Some(len);
                    self.sample_budget -= 1;
                    self.next_subscriber = (i + 1) % self.subscribers.len();
                    break;
                }
            }
            match received {
                None => return Ok(None),
                Some(Some(_)) => self.inbox_next = 0,
                Some(None) => {
                    // A sample that claims more frames than it can hold: none of it is read.
                    self.inbox.len = 0;
                    self.stats.invalid += 1;
                    return Err(BusError::Invalid);
                }
            }
        }
    }

    /// One pass over the subscribers: the next valid frame of another endpoint on a bus this
    /// endpoint carries, if any.
    fn poll_raw(&mut self) -> Result<Option<Heard>, BusError> {
        match self.pending.take() {
            Some(Ok(heard)) => {
                self.stats.received += 1;
                return Ok(Some(heard));
            }
            Some(Err(e)) => {
                self.stats.invalid += 1;
                return Err(e);
            }
            None => {}
        }
        loop {
            let Some(wire) = self.next_wire_frame()? else {
                return Ok(None);
            };
            if wire.sender_id == self.sender_id {
                self.stats.own_skipped += 1;
                continue;
            }
            let bus = usize::from(wire.bus);
            // Another bus's frame (a valid bus number this endpoint does not carry) is not on
            // this endpoint's wire at all.
            if bus < CAN_BUSES && !self.carries(bus) {
                continue;
            }
            let frame = wire
                .validate()
                .ok()
                .and_then(|()| CanFrame::from_raw(wire.can_id, wire.dlc, wire.data).ok());
            // A malformed frame under a readable header still took its place in its sender's
            // sequence: not a loss at the sender's next frame as well as an invalid one.
            let tracked = bus < CAN_BUSES && (frame.is_some() || wire.header.validate().is_ok());
            let lost = if tracked {
                self.senders
                    .track(sender_key(wire.sender_id, bus), wire.header.seq)
            } else {
                0
            };
            let Some(frame) = frame else {
                if lost > 0 {
                    self.pending = Some(Err(BusError::Invalid));
                    self.stats.lost = self.stats.lost.saturating_add(lost);
                    self.stats.overruns += 1;
                    return Err(BusError::Overrun { lost });
                }
                self.stats.invalid += 1;
                return Err(BusError::Invalid);
            };
            let heard = Heard {
                frame,
                bus,
                sender: wire.sender_id,
                stamp_ns: wire.header.stamp_ns,
            };
            if lost > 0 {
                self.pending = Some(Ok(heard));
                self.stats.lost = self.stats.lost.saturating_add(lost);
                self.stats.overruns += 1;
                return Err(BusError::Overrun { lost });
            }
            self.stats.received += 1;
            return Ok(Some(heard));
        }
    }

    /// The bus index to report with a received frame: a plan endpoint's bus, `None` for a
    /// single-bus endpoint (it is one bus).
    fn reported(&self, bus: usize) -> Option<usize> {
        (self.bus_count > 1).then_some(bus)
    }
}

/// A sender's sequence on one bus: its key in the loss tracking table (never 0).
fn sender_key(sender_id: u64, bus: usize) -> u64 {
    (sender_id << 2) | bus as u64
}

impl CanBus for ShmBus {
    /// Adds the frame to the batch on this endpoint's first bus (published by
    /// [`CanBus::flush`], or at once when the endpoint does not batch). RT-safe but for one
    /// small heap allocation inside iceoryx2 0.10's loan per published sample (see the module
    /// docs); no lock, no system call.
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.send_on(self.first_bus, frame)
    }

    /// Publishes the frames sent since the last flush as one sample.
    fn flush(&mut self) -> Result<(), BusError> {
        self.publish_outgoing()
    }

    /// The next frame of another endpoint. With `Duration::ZERO` a single RT-safe poll; with a
    /// timeout it spins briefly, then sleeps in steps of about 50 us until the deadline (for
    /// tools and tests; the 1 kHz loop drains).
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        Ok(self.recv_from(timeout)?.map(|(frame, _)| frame))
    }

    fn recv_from(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<(CanFrame, Option<usize>)>, BusError> {
        if let Some((frame, bus)) = self.poll()? {
            return Ok(Some((frame, self.reported(bus))));
        }
        if timeout.is_zero() {
            return Ok(None);
        }
        let start = Instant::now();
        loop {
            if let Some((frame, bus)) = self.poll()? {
                return Ok(Some((frame, self.reported(bus))));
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

    /// Looks at the queues once (every sample published so far, up to [`DRAIN_SAMPLES`], joins
    /// the wire models), then hands out every frame the wires have carried by now.
    fn drain(&mut self, max: usize, each: &mut crate::Drained<'_>) -> usize {
        self.sample_budget = DRAIN_SAMPLES;
        let n = self.drain_budgeted(max, each);
        self.sample_budget = usize::MAX;
        n
    }
}

impl ShmBus {
    fn drain_budgeted(&mut self, max: usize, each: &mut crate::Drained<'_>) -> usize {
        let mut n = 0;
        if !self.timed() {
            while n < max {
                match self.poll_raw() {
                    Ok(Some(heard)) => {
                        n += 1;
                        each(Ok((heard.frame, self.reported(heard.bus))));
                    }
                    Ok(None) => break,
                    Err(e) => each(Err(e)),
                }
            }
            return n;
        }
        let no_room = self.offer_all(&mut |e| {
            each(Err(e));
            Ok(())
        });
        if let Ok(lost) = no_room
            && lost > 0
        {
            each(Err(self.overrun_of(lost)));
        }
        let now = now_ns();
        for wire in self.carried_wires().iter_mut().flatten() {
            wire.advance(now);
        }
        while n < max {
            let Some((frame, bus)) = self.deliver_advanced(now) else {
                break;
            };
            n += 1;
            each(Ok((frame, self.reported(bus))));
        }
        n
    }
}

/// One endpoint of `side` carrying the namespace's first `buses` shared-memory buses, routed
/// by `table` (a bus plan): a cycle's frames on every bus travel as one sample. Not RT-safe.
/// `bitrate_bps`: each bus timed as a CAN wire at that rate (`None`: untimed, for observers).
/// `batched`: sends wait for [`CanBus::flush`] (one sample per flush).
pub fn open_plan(
    ipc: &Ipc,
    buses: usize,
    side: Side,
    table: crate::RouteTable,
    bitrate_bps: Option<u32>,
    batched: bool,
) -> Result<crate::Router, IpcError> {
    let mut bus = ShmBus::open_plan_endpoint(ipc, buses, side)?;
    if let Some(rate) = bitrate_bps {
        bus.time(rate);
    }
    bus.batching = batched;
    Ok(crate::Router::shared(bus, table))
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
