//! The client bridge: a thread apart from the loop that owns the client-facing IPC ports (the
//! state publisher, the EStop, command and target subscribers) and talks to the loop through
//! two fixed-size lock-free queues.
//!
//! iceoryx2 connects and disconnects ports inside `receive`, `loan` and `send` when a client
//! starts or exits (`shm_open`, `mmap`, `munmap`, allocations); here that happens on this
//! thread, never on the loop's. The loop's side ([`LoopPorts`]) is a pop and a push per
//! message: no lock, no system call, no allocation.
//!
//! Latency: the bridge polls every [`POLL`], so a client's message reaches the loop within
//! about that (plus one tick), and a state is published within about that of its tick. It runs
//! at a SCHED_FIFO priority below the loop's when the loop has one, so that an EStop is not
//! kept waiting by ordinary processes. EStops are read first, and the loop takes them first.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use crossbeam_queue::ArrayQueue;
use sono_ipc::{Ipc, IpcSettings};
use sono_ipc_types::{ControlCommand, ProbeTarget, RobotState, topics};

/// How often the bridge looks at the ports.
pub const POLL: Duration = Duration::from_micros(500);
/// Client messages waiting for the loop at most (beyond: the oldest command or target is
/// dropped and counted; an EStop is never dropped, see [`LoopPorts::push_client`]).
pub const CLIENT_QUEUE: usize = 256;
/// States waiting for the bridge at most (a quarter of a second at 1 kHz).
pub const STATE_QUEUE: usize = 256;

/// A client's message for the loop.
#[derive(Debug, Clone, Copy)]
pub enum ClientMessage {
    /// From the EStop topic.
    EStop(ControlCommand),
    /// From the command topic.
    Command(ControlCommand),
    /// From the target topic.
    Target(ProbeTarget),
}

/// What the loop and the bridge share.
pub struct LoopPorts {
    estops: ArrayQueue<ControlCommand>,
    clients: ArrayQueue<ClientMessage>,
    states: ArrayQueue<RobotState>,
    states_dropped: AtomicU64,
    clients_dropped: AtomicU64,
    stop: AtomicBool,
}

impl Default for LoopPorts {
    fn default() -> Self {
        Self::new()
    }
}

impl LoopPorts {
    /// The queues (allocated here, once).
    pub fn new() -> Self {
        Self {
            estops: ArrayQueue::new(16),
            clients: ArrayQueue::new(CLIENT_QUEUE),
            states: ArrayQueue::new(STATE_QUEUE),
            states_dropped: AtomicU64::new(0),
            clients_dropped: AtomicU64::new(0),
            stop: AtomicBool::new(false),
        }
    }

    /// The next client message for the loop, EStops first. RT-safe.
    pub fn pop_client(&self) -> Option<ClientMessage> {
        self.estops
            .pop()
            .map(ClientMessage::EStop)
            .or_else(|| self.clients.pop())
    }

    /// Hands the loop a client message. An EStop that finds its queue full is one EStop too
    /// many (the loop takes any as a stop); a command or target that finds its queue full
    /// pushes out the oldest one (counted), as a full subscriber buffer would.
    pub fn push_client(&self, message: ClientMessage) {
        match message {
            ClientMessage::EStop(command) => {
                let _ = self.estops.push(command);
            }
            other => {
                if self.clients.force_push(other).is_some() {
                    self.clients_dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }

    /// Hands the bridge a state to publish; a full queue drops it (counted). RT-safe.
    pub fn push_state(&self, state: &RobotState) {
        if self.states.push(*state).is_err() {
            self.states_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// States dropped so far for a full queue. RT-safe.
    pub fn states_dropped(&self) -> u64 {
        self.states_dropped.load(Ordering::Relaxed)
    }

    /// Client messages pushed out of a full queue so far.
    pub fn clients_dropped(&self) -> u64 {
        self.clients_dropped.load(Ordering::Relaxed)
    }

    /// The next state waiting for the bridge.
    pub fn pop_state(&self) -> Option<RobotState> {
        self.states.pop()
    }

    /// Asks the bridge to publish what is left and end.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Release);
    }

    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }
}

/// Runs the bridge on the calling thread until [`LoopPorts::stop`]: opens its own IPC node
/// and the client ports (not RT-safe, like everything on this thread), then moves messages
/// between them and the queues. `ready` is called once the ports are open.
pub fn run(
    settings: &IpcSettings,
    ports: &Arc<LoopPorts>,
    ready: impl FnOnce(),
) -> anyhow::Result<()> {
    let ipc = Ipc::open(settings, "sono-control-clients")?;
    let state_pub = ipc.publisher(topics::STATE)?;
    let estops = ipc.subscriber(topics::ESTOP)?;
    let commands = ipc.subscriber(topics::COMMAND)?;
    let targets = ipc.subscriber(topics::TARGET)?;
    ready();
    loop {
        let stopping = ports.stopping();
        while let Some(estop) = estops.receive() {
            ports.push_client(ClientMessage::EStop(*estop));
        }
        while let Some(command) = commands.receive() {
            ports.push_client(ClientMessage::Command(*command));
        }
        while let Some(target) = targets.receive() {
            ports.push_client(ClientMessage::Target(*target));
        }
        while let Some(state) = ports.pop_state() {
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
    use sono_ipc_types::{CommandKind, Header};

    fn command(seq: u64, kind: CommandKind) -> ControlCommand {
        ControlCommand::new(Header::new(seq, seq), kind)
    }

    #[test]
    fn estops_come_first_and_a_full_queue_drops_the_oldest_command() {
        let ports = LoopPorts::new();
        for seq in 0..CLIENT_QUEUE as u64 + 3 {
            ports.push_client(ClientMessage::Command(command(seq, CommandKind::Hold)));
        }
        ports.push_client(ClientMessage::EStop(command(999, CommandKind::EStop)));
        assert_eq!(ports.clients_dropped(), 3);
        match ports.pop_client() {
            Some(ClientMessage::EStop(c)) => assert_eq!(c.header.seq, 999),
            other => panic!("{other:?}"),
        }
        match ports.pop_client() {
            Some(ClientMessage::Command(c)) => assert_eq!(c.header.seq, 3, "the oldest went"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_full_state_queue_drops_and_counts() {
        let ports = LoopPorts::new();
        let state = RobotState::new(Header::new(1, 1));
        for _ in 0..STATE_QUEUE + 2 {
            ports.push_state(&state);
        }
        assert_eq!(ports.states_dropped(), 2);
        let mut n = 0;
        while ports.pop_state().is_some() {
            n += 1;
        }
        assert_eq!(n, STATE_QUEUE);
    }
}
