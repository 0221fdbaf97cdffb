//! The client bridge: a thread apart from the loop that owns the client-facing IPC ports (the
//! state publisher, the EStop, command and target subscribers) and talks to the loop through
//! fixed-size wait-free single-producer single-consumer rings (`rtrb`).
//!
//! iceoryx2 connects and disconnects ports inside `receive`, `loan` and `send` when a client
//! starts or exits (`shm_open`, `mmap`, `munmap`, allocations); here that happens on this
//! thread, never on the loop's. The loop's end ([`LoopEnd`]) is a pop and a push per message:
//! no lock, no system call, no allocation, and never a wait for the bridge (a ring's consumer
//! sees a message whole or not at all, whatever the producer is doing).
//!
//! Latency: the bridge polls every [`POLL`], so a client's message reaches the loop within
//! about that (plus one tick), and a state is published within about that of its tick. It runs
//! at a SCHED_FIFO priority below the loop's when the loop has one, and off the loop's CPUs.
//! Stops (the EStop topic's messages, and EStop commands on the command topic) have their own
//! ring, read first by the loop and never crowded out by commands or targets.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use rtrb::{Consumer, Producer, RingBuffer};
use sono_ipc::{Ipc, IpcSettings};
use sono_ipc_types::{CommandKind, ControlCommand, ProbeTarget, RobotState, topics};

/// How often the bridge looks at the ports.
pub const POLL: Duration = Duration::from_micros(500);
/// Commands, and targets, waiting for the loop at most (each its own ring; beyond, the newest
/// is dropped and counted).
pub const CLIENT_QUEUE: usize = 256;
/// Stops waiting for the loop at most (one is enough to stop; more are counted and dropped).
pub const STOP_QUEUE: usize = 64;
/// States waiting for the bridge at most (a quarter of a second at 1 kHz).
pub const STATE_QUEUE: usize = 256;

/// A client's message for the loop.
#[derive(Debug, Clone, Copy)]
pub enum ClientMessage {
    /// From the EStop topic.
    EStop(ControlCommand),
    /// From the command topic (an EStop command among them).
    Command(ControlCommand),
    /// From the target topic.
    Target(ProbeTarget),
}

/// What both ends count, and the bridge's stop flag.
#[derive(Debug, Default)]
struct Counters {
    states_dropped: AtomicU64,
    clients_dropped: AtomicU64,
    stop: AtomicBool,
}

/// The loop's end: client messages out, states in. RT-safe, wait-free.
pub struct LoopEnd {
    stops: Consumer<ClientMessage>,
    commands: Consumer<ControlCommand>,
    targets: Consumer<ProbeTarget>,
    states: Producer<RobotState>,
    counters: Arc<Counters>,
}

/// The bridge's end: client messages in, states out.
pub struct BridgeEnd {
    stops: Producer<ClientMessage>,
    commands: Producer<ControlCommand>,
    targets: Producer<ProbeTarget>,
    states: Consumer<RobotState>,
    counters: Arc<Counters>,
}

/// Tells the bridge to publish what is left and end.
#[derive(Clone)]
pub struct StopHandle(Arc<Counters>);

impl StopHandle {
    /// Asks the bridge to publish what is left and end.
    pub fn stop(&self) {
        self.0.stop.store(true, Ordering::Release);
    }
}

/// The rings between the loop and the bridge (allocated here, once).
pub fn channels() -> (LoopEnd, BridgeEnd, StopHandle) {
    let counters = Arc::new(Counters::default());
    let (stops_tx, stops_rx) = RingBuffer::new(STOP_QUEUE);
    let (commands_tx, commands_rx) = RingBuffer::new(CLIENT_QUEUE);
    let (targets_tx, targets_rx) = RingBuffer::new(CLIENT_QUEUE);
    let (states_tx, states_rx) = RingBuffer::new(STATE_QUEUE);
    (
        LoopEnd {
            stops: stops_rx,
            commands: commands_rx,
            targets: targets_rx,
            states: states_tx,
            counters: counters.clone(),
        },
        BridgeEnd {
            stops: stops_tx,
            commands: commands_tx,
            targets: targets_tx,
            states: states_rx,
            counters: counters.clone(),
        },
        StopHandle(counters),
    )
}

impl LoopEnd {
    /// The next client message for the loop: stops first, then commands, then targets (a
    /// client's Enable before its target, as it sent them). RT-safe, wait-free.
    pub fn pop_client(&mut self) -> Option<ClientMessage> {
        self.stops
            .pop()
            .ok()
            .or_else(|| self.commands.pop().ok().map(ClientMessage::Command))
            .or_else(|| self.targets.pop().ok().map(ClientMessage::Target))
    }

    /// Hands the bridge a state to publish; a full ring drops it (counted). RT-safe,
    /// wait-free.
    pub fn push_state(&mut self, state: &RobotState) {
        if self.states.push(*state).is_err() {
            self.counters.states_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// States dropped so far for a full ring. RT-safe.
    pub fn states_dropped(&self) -> u64 {
        self.counters.states_dropped.load(Ordering::Relaxed)
    }
}

impl BridgeEnd {
    /// Hands the loop a client message; a full ring drops it (counted). An EStop command on
    /// the command topic travels with the stops.
    pub fn push_client(&mut self, message: ClientMessage) {
        let pushed = match message {
            ClientMessage::Command(c) if c.kind == CommandKind::EStop as u32 => {
                self.stops.push(message).is_ok()
            }
            ClientMessage::EStop(_) => self.stops.push(message).is_ok(),
            ClientMessage::Command(c) => self.commands.push(c).is_ok(),
            ClientMessage::Target(t) => self.targets.push(t).is_ok(),
        };
        if !pushed {
            self.counters
                .clients_dropped
                .fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Client messages dropped so far for a full ring.
    pub fn clients_dropped(&self) -> u64 {
        self.counters.clients_dropped.load(Ordering::Relaxed)
    }

    /// The next state waiting to be published.
    pub fn pop_state(&mut self) -> Option<RobotState> {
        self.states.pop().ok()
    }

    fn stopping(&self) -> bool {
        self.counters.stop.load(Ordering::Acquire)
    }
}

/// Runs the bridge on the calling thread until its [`StopHandle::stop`]: opens its own IPC
/// node and the client ports (not RT-safe, like everything on this thread), then moves
/// messages between them and the rings. `ready` is called once the ports are open.
pub fn run(settings: &IpcSettings, mut end: BridgeEnd, ready: impl FnOnce()) -> anyhow::Result<()> {
    let ipc = Ipc::open(settings, "sono-control-clients")?;
    let state_pub = ipc.publisher(topics::STATE)?;
    let estops = ipc.subscriber(topics::ESTOP)?;
    let commands = ipc.subscriber(topics::COMMAND)?;
    let targets = ipc.subscriber(topics::TARGET)?;
    ready();
    loop {
        let stopping = end.stopping();
        while let Some(estop) = estops.receive() {
            end.push_client(ClientMessage::EStop(*estop));
        }
        while let Some(command) = commands.receive() {
            end.push_client(ClientMessage::Command(*command));
        }
        while let Some(target) = targets.receive() {
            end.push_client(ClientMessage::Target(*target));
        }
        while let Some(state) = end.pop_state() {
            // A full subscriber queue is the subscriber's loss (safe overflow), not ours.
            let _ = state_pub.publish(&state);
        }
        if stopping {
            return Ok(());
        }
        std::thread::sleep(POLL);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sono_ipc_types::Header;

    fn command(seq: u64, kind: CommandKind) -> ControlCommand {
        ControlCommand::new(Header::new(seq, seq), kind)
    }

    fn target(seq: u64) -> ProbeTarget {
        ProbeTarget::new(Header::new(seq, seq), 0.05, 0.05, 12.0)
    }

    #[test]
    fn stops_come_first_and_no_flood_of_commands_or_targets_crowds_them_out() {
        let (mut looped, mut bridge, _stop) = channels();
        for seq in 0..CLIENT_QUEUE as u64 + 3 {
            bridge.push_client(ClientMessage::Command(command(seq, CommandKind::Hold)));
            bridge.push_client(ClientMessage::Target(target(seq)));
        }
        assert_eq!(bridge.clients_dropped(), 6, "the newest 3 of each");
        bridge.push_client(ClientMessage::Command(command(900, CommandKind::EStop)));
        bridge.push_client(ClientMessage::EStop(command(901, CommandKind::EStop)));
        assert_eq!(bridge.clients_dropped(), 6, "the stops have their own ring");
        match looped.pop_client() {
            Some(ClientMessage::Command(c)) => assert_eq!(c.header.seq, 900),
            other => panic!("{other:?}"),
        }
        match looped.pop_client() {
            Some(ClientMessage::EStop(c)) => assert_eq!(c.header.seq, 901),
            other => panic!("{other:?}"),
        }
        // Then the commands, in order, then the targets.
        for seq in 0..CLIENT_QUEUE as u64 {
            match looped.pop_client() {
                Some(ClientMessage::Command(c)) => assert_eq!(c.header.seq, seq),
                other => panic!("{other:?}"),
            }
        }
        match looped.pop_client() {
            Some(ClientMessage::Target(t)) => assert_eq!(t.header.seq, 0),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_full_state_ring_drops_and_counts() {
        let (mut looped, mut bridge, _stop) = channels();
        let state = RobotState::new(Header::new(1, 1));
        for _ in 0..STATE_QUEUE + 2 {
            looped.push_state(&state);
        }
        assert_eq!(looped.states_dropped(), 2);
        let mut n = 0;
        while bridge.pop_state().is_some() {
            n += 1;
        }
        assert_eq!(n, STATE_QUEUE);
    }
}
