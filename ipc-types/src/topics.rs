//! The services of the system: one [`Topic`] per message stream, named `<namespace>/<topic>`,
//! with the QoS every process must agree on (iceoryx2 rejects an open with other settings).

use core::marker::PhantomData;

use thiserror::Error;

use crate::{
    CanWireBatch, ControlCommand, ProbeTarget, QualityScore, RobotState, ScanCommand, ScanStatus,
    UsFrame,
};

/// Longest namespace, in bytes.
pub const NAMESPACE_MAX_LEN: usize = 32;

/// A deployment's (or a test's) private name space: `[a-z0-9_-]{1,32}`, starting with a letter
/// or digit. Two namespaces never see each other's services or shared memory.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Namespace(String);

/// Why a namespace is not acceptable.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
#[error(
    "namespace {value:?} must be 1..={NAMESPACE_MAX_LEN} characters of a-z, 0-9, '_' or '-', starting with a letter or digit"
)]
pub struct NamespaceError {
    /// The rejected text.
    pub value: String,
}

impl Namespace {
    /// Validates a namespace.
    pub fn new(value: &str) -> Result<Self, NamespaceError> {
        let ok_char =
            |c: char| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-';
        let ok = !value.is_empty()
            && value.len() <= NAMESPACE_MAX_LEN
            && value.chars().all(ok_char)
            && value.starts_with(|c: char| c.is_ascii_alphanumeric());
        if ok {
            Ok(Self(value.to_owned()))
        } else {
            Err(NamespaceError {
                value: value.to_owned(),
            })
        }
    }

    /// The namespace text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// `<namespace>/<topic>`: the iceoryx2 service name of a topic.
    pub fn service_name(&self, topic: &str) -> String {
        format!("{}/{}", self.0, topic)
    }

    /// The name of the event service that wakes the listeners of `topic`'s subscribers.
    pub fn event_name(&self, topic: &str) -> String {
        format!("{}/{}/event", self.0, topic)
    }

    /// Prefix of every shared-memory and lock file of this namespace (iceoryx2 `global.prefix`),
    /// so that deployments are isolated at the file level too and leftovers can be found.
    pub fn file_prefix(&self) -> String {
        format!("sono_{}_", self.0)
    }
}

impl core::fmt::Display for Namespace {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Quality of service of a topic; the shared-memory segment is about
/// `max_publishers x (max_subscribers x subscriber_max_buffer_size + history_size + loans) x payload`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Publishers allowed at once.
    pub max_publishers: usize,
    /// Subscribers allowed at once.
    pub max_subscribers: usize,
    /// Samples a subscriber can hold unread; older ones are overwritten (newest wins).
    pub subscriber_max_buffer_size: usize,
    /// Samples replayed to a newly connected subscriber (0: none).
    pub history_size: usize,
    /// Samples a publisher may hold loaned at once.
    pub max_loans: usize,
    /// Nodes that may open the service.
    pub max_nodes: usize,
}

/// A message stream: its topic name, message type and QoS.
#[derive(Debug)]
pub struct Topic<T> {
    /// Topic name inside the namespace.
    pub name: &'static str,
    /// QoS every process opens it with.
    pub qos: Qos,
    /// Whether publishers wake blocked subscribers through the topic's event service. Off for
    /// the 1 kHz streams, whose consumers poll: a notification per tick would cost a system call
    /// on the real-time path.
    pub wakeup: bool,
    message: PhantomData<fn() -> T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    /// Declares a topic whose subscribers can block until new data arrives.
    pub const fn new(name: &'static str, qos: Qos) -> Self {
        Self {
            name,
            qos,
            wakeup: true,
            message: PhantomData,
        }
    }

    /// Declares a topic whose subscribers poll (no event service).
    pub const fn polled(name: &'static str, qos: Qos) -> Self {
        Self {
            name,
            qos,
            wakeup: false,
            message: PhantomData,
        }
    }
}

const SMALL: Qos = Qos {
    max_publishers: 4,
    max_subscribers: 16,
    subscriber_max_buffer_size: 16,
    history_size: 0,
    max_loans: 2,
    max_nodes: 32,
};

/// `state`: the controller's [`RobotState`], every tick. History 1 so a new client sees the
/// latest state at once.
pub const STATE: Topic<RobotState> = Topic::polled(
    "state",
    Qos {
        max_publishers: 1,
        history_size: 1,
        subscriber_max_buffer_size: 8,
        ..SMALL
    },
);
/// `target`: [`ProbeTarget`]s for the controller. No history: a target is never replayed to a
/// restarted controller.
pub const TARGET: Topic<ProbeTarget> = Topic::new("target", SMALL);
/// `command`: [`ControlCommand`]s for the controller. No history, for the same reason.
pub const COMMAND: Topic<ControlCommand> = Topic::new("command", SMALL);
/// `estop`: EStops for the controller, apart from `command` so that the clients holding a
/// command publisher (the planner, every `sonoctl` sending one) can never leave an EStop
/// without one. Only an EStop client opens a publisher here, for as long as it takes to send
/// and see it taken; whatever arrives on it is taken as an EStop.
pub const ESTOP: Topic<ControlCommand> = Topic::new(
    "estop",
    Qos {
        max_publishers: 16,
        max_subscribers: 4,
        ..SMALL
    },
);
/// `frames`: [`UsFrame`]s (about 1 MiB each) from the frame source. Small buffers: consumers
/// want the newest frame, never a backlog.
pub const FRAMES: Topic<UsFrame> = Topic::new(
    "frames",
    Qos {
        max_publishers: 1,
        max_subscribers: 4,
        subscriber_max_buffer_size: 2,
        history_size: 0,
        max_loans: 1,
        max_nodes: 16,
    },
);
/// `quality`: [`QualityScore`]s from the scorer.
pub const QUALITY: Topic<QualityScore> = Topic::new(
    "quality",
    Qos {
        max_publishers: 2,
        subscriber_max_buffer_size: 64,
        ..SMALL
    },
);
/// `scan/status`: the planner's [`ScanStatus`]. History 1 so a new client sees the latest.
pub const SCAN_STATUS: Topic<ScanStatus> = Topic::new(
    "scan/status",
    Qos {
        max_publishers: 1,
        history_size: 1,
        ..SMALL
    },
);
/// `scan/command`: [`ScanCommand`]s for the planner.
pub const SCAN_COMMAND: Topic<ScanCommand> = Topic::new("scan/command", SMALL);
/// The QoS of each direction of the shared-memory CAN buses: polled, [`CanWireBatch`]es (one
/// per sender and cycle), buffers for a quarter of a second of a 1 kHz cycle.
const CAN_QOS: Qos = Qos {
    max_publishers: 8,
    max_subscribers: 8,
    subscriber_max_buffer_size: 256,
    history_size: 0,
    max_loans: 4,
    max_nodes: 32,
};
/// `can/master`: the shared-memory CAN buses of a bus plan (`[arm] interfaces`, each frame
/// naming its bus), master to devices. The bus master (the controller) publishes here;
/// devices and observers subscribe.
pub const CAN_FROM_MASTER: Topic<CanWireBatch> = Topic::polled("can/master", CAN_QOS);
/// `can/devices`: the same buses, devices to master. Devices publish here; the master, the
/// devices and observers subscribe.
pub const CAN_FROM_DEVICES: Topic<CanWireBatch> = Topic::polled("can/devices", CAN_QOS);
