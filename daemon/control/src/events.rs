//! Log events of the real-time thread: small `Copy` values pushed into a lock-free bounded
//! queue and written out by a non-real-time thread, so the loop never formats or writes a log
//! line itself.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crossbeam_queue::ArrayQueue;

/// Something worth a log line, as plain numbers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// All drives took their SDO start-up configuration and were started.
    DrivesConfigured,
    /// A drive's SDO start-up failed: which node, which write, and the drive's abort code (or
    /// the time-out).
    StartupFailed(sono_canopen::startup::StartupError),
    /// The drives did not finish start-up in time.
    StartupTimedOut,
    /// A drive's heartbeat consumer timeout expired.
    HeartbeatLost {
        /// Node id.
        node: u8,
    },
    /// An EMCY message with a non-zero error code.
    Emcy {
        /// Node id.
        node: u8,
        /// CiA 301 error code.
        code: u16,
    },
    /// A drive reports the Fault state.
    DriveFault {
        /// Joint index.
        joint: u8,
    },
    /// A drive stopped following set-points by itself while in use (left Operation enabled or
    /// NMT Operational).
    DriveStopped {
        /// Node id.
        node: u8,
    },
    /// A joint did not follow its commands (see `faults::FOLLOWING_ERROR`).
    FollowingError {
        /// Joint index, 0 = base.
        joint: u8,
        /// How far it was from its nearest recent command, mrad (`u32::MAX`: not a number).
        error_mrad: u32,
    },
    /// The CAN bus reported an error: the first of a stretch of ticks with errors, and each
    /// new state the CAN controller reports within one (`Controller::on_bus_error`).
    BusError(sono_canbus::BusError),
    /// A frame on an EMCY COB-ID that does not decode (e.g. too short): taken as an EMCY.
    UnreadableEmcy {
        /// Node id.
        node: u8,
    },
    /// A drive sent a boot-up message while in use.
    DriveRebooted {
        /// COB-ID of its heartbeat.
        can_id: u16,
    },
    /// A frame that could not be decoded for its role.
    BadFrame {
        /// Its COB-ID.
        can_id: u16,
    },
    /// A command was accepted.
    Command {
        /// `CommandKind` code.
        kind: u8,
    },
    /// A target or command was rejected.
    Rejected {
        /// `RejectReason` code.
        reason: u8,
    },
    /// A fault was latched (bits as in `RobotState::fault_bits`).
    FaultLatched {
        /// Fault bits.
        bits: u32,
    },
    /// Faults were cleared.
    FaultsCleared,
    /// The force/torque sensor confirmed a tare.
    SensorTared,
    /// The tare SDO failed.
    SensorTareFailed,
    /// SIGTERM/SIGINT: retracting and disabling.
    ShutdownRequested,
    /// Shutdown finished.
    ShutdownComplete,
    /// The check of the F/T sensor's mounting reached a verdict, or changed it.
    SensorAxes {
        /// `SensorAxes` code (1 agrees, 2 disagrees).
        verdict: u8,
        /// Angle from the sliding motion to the friction read, degrees.
        angle_deg: i16,
        /// Friction fitted, 0.1 N.
        friction_dn: u16,
        /// Lateral bias fitted (drag that does not turn with the motion), 0.1 N.
        bias_dn: u16,
    },
    /// The loop woke longer after its last tick than `safety.stall_limit_ms` while the drives
    /// were enabled: lost control (`faults::LOOP_STALLED`).
    LoopStalled {
        /// Time since the tick before, ms.
        gap_ms: u32,
    },
    /// A tick finished after the next deadline.
    LateTick {
        /// How late, µs.
        late_us: u32,
    },
}

impl Event {
    /// How an operator reads it: what stops or endangers the arm is an error, what the loop
    /// refused or got late or damaged a warning, the rest information; a tick late by less
    /// than a millisecond is only worth a debug line (a VM stalls that often).
    pub fn level(&self) -> tracing::Level {
        use tracing::Level;
        match self {
            // An EStop alone is what an operator asked for.
            Self::FaultLatched { bits }
                if *bits == sono_motion::safety::FaultBits::ESTOP.bits() =>
            {
                Level::WARN
            }
            Self::StartupFailed(_)
            | Self::StartupTimedOut
            | Self::HeartbeatLost { .. }
            | Self::DriveFault { .. }
            | Self::DriveStopped { .. }
            | Self::FollowingError { .. }
            | Self::LoopStalled { .. }
            | Self::UnreadableEmcy { .. }
            | Self::FaultLatched { .. }
            | Self::SensorTareFailed => Level::ERROR,
            Self::SensorAxes { verdict: 2, .. } => Level::ERROR,
            Self::BusError(sono_canbus::BusError::Controller(r)) if r.bus_off() => Level::ERROR,
            Self::LateTick { late_us } if *late_us < 1000 => Level::DEBUG,
            Self::Emcy { .. }
            | Self::BusError(_)
            | Self::DriveRebooted { .. }
            | Self::BadFrame { .. }
            | Self::Rejected { .. }
            | Self::LateTick { .. } => Level::WARN,
            Self::DrivesConfigured
            | Self::Command { .. }
            | Self::FaultsCleared
            | Self::SensorTared
            | Self::SensorAxes { .. }
            | Self::ShutdownRequested
            | Self::ShutdownComplete => Level::INFO,
        }
    }
}

/// A log line's text: codes by their wire names.
impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use sono_ipc_types::{CommandKind, RejectReason, WireEnum};
        match *self {
            Self::Command { kind } => match CommandKind::from_code(u32::from(kind)) {
                Some(k) => write!(f, "command {k:?}"),
                None => write!(f, "command of unknown kind {kind}"),
            },
            Self::Rejected { reason } => match RejectReason::from_code(u32::from(reason)) {
                Some(r) => write!(f, "rejected a target or command: {r:?}"),
                None => write!(f, "rejected a target or command (reason {reason})"),
            },
            Self::FaultLatched { bits } => {
                write!(f, "fault latched:")?;
                for (bit, name) in sono_ipc_types::FAULT_BITS {
                    if bits & bit != 0 {
                        write!(f, " {name}")?;
                    }
                }
                write!(f, " ({bits:#x})")
            }
            Self::SensorAxes {
                verdict: 2,
                angle_deg,
                friction_dn,
                bias_dn,
            } => write!(
                f,
                "the F/T sensor is turned from what [kinematics] ft_sensor_rpy_deg says: \
                 sliding friction ({:.1} N) reads {angle_deg} degrees off the motion (about 0 \
                 expected; lateral bias {:.1} N); hand guiding is refused until the config is \
                 fixed and the controller restarted",
                f64::from(friction_dn) / 10.0,
                f64::from(bias_dn) / 10.0
            ),
            Self::SensorAxes {
                angle_deg,
                friction_dn,
                bias_dn,
                ..
            } => write!(
                f,
                "F/T sensor mounting checked: sliding friction ({:.1} N) reads {angle_deg} \
                 degrees off the motion, as configured (lateral bias {:.1} N)",
                f64::from(friction_dn) / 10.0,
                f64::from(bias_dn) / 10.0
            ),
            Self::LateTick { late_us } => write!(f, "tick late by {late_us} us"),
            Self::LoopStalled { gap_ms } => write!(
                f,
                "the control loop stalled: {gap_ms} ms since its last tick, beyond \
                 safety.stall_limit_ms; quick stop, held until ClearFault"
            ),
            Self::Emcy { node, code } => write!(f, "EMCY from node {node}: error code {code:#06x}"),
            Self::DriveStopped { node } => write!(
                f,
                "drive node {node} stopped following set-points by itself (left Operation \
                 enabled or NMT Operational): quick stop"
            ),
            Self::FollowingError { joint, error_mrad } => write!(
                f,
                "joint {joint} is not following its commands ({error_mrad} mrad from the nearest \
                 recent one): blocked, overloaded, or its position reading is wrong; quick stop"
            ),
            Self::BusError(e) => write!(f, "{e}"),
            Self::UnreadableEmcy { node } => {
                write!(f, "unreadable EMCY from node {node}: taken as an emergency")
            }
            Self::StartupFailed(e) => write!(
                f,
                "start-up of drive node {} failed at write {} ({:#06x}:{:02x}): {}; the \
                 drive refused its configuration (check its object dictionary or EDS against \
                 [arm]); nothing was retried, restart the controller once it is fixed",
                e.node.get(),
                e.step,
                e.index,
                e.sub,
                e.error
            ),
            Self::BadFrame { can_id } => write!(f, "undecodable frame, COB-ID {can_id:#05x}"),
            other => write!(f, "{other:?}"),
        }
    }
}

/// The producer side of the event queue (cheap to clone). Pushing never blocks: when the queue
/// is full the event is counted as dropped.
#[derive(Clone, Debug)]
pub struct EventSink {
    queue: Arc<ArrayQueue<Event>>,
    dropped: Arc<AtomicU64>,
}

impl EventSink {
    /// A queue for `capacity` events.
    pub fn new(capacity: usize) -> Self {
        Self {
            queue: Arc::new(ArrayQueue::new(capacity)),
            dropped: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Queues an event. RT-safe (lock-free, no allocation).
    pub fn push(&self, event: Event) {
        if self.queue.push(event).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Takes the oldest queued event (the non-real-time side).
    pub fn pop(&self) -> Option<Event> {
        self.queue.pop()
    }

    /// Events lost to a full queue so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_lines_name_codes_and_an_estop_alone_is_a_warning() {
        assert_eq!(Event::Command { kind: 7 }.to_string(), "command Goto");
        assert_eq!(
            Event::Rejected { reason: 2 }.to_string(),
            "rejected a target or command: OutsideWorkspace"
        );
        let estop = Event::FaultLatched { bits: 1 << 4 };
        assert_eq!(estop.to_string(), "fault latched: EStop (0x10)");
        assert_eq!(estop.level(), tracing::Level::WARN);
        let trip = Event::FaultLatched { bits: 0x11 };
        assert_eq!(trip.to_string(), "fault latched: ForceTrip EStop (0x11)");
        assert_eq!(trip.level(), tracing::Level::ERROR);
        assert_eq!(
            Event::LateTick { late_us: 400 }.level(),
            tracing::Level::DEBUG
        );
        let turned = Event::SensorAxes {
            verdict: 2,
            angle_deg: 178,
            friction_dn: 14,
            bias_dn: 2,
        };
        assert_eq!(turned.level(), tracing::Level::ERROR);
        assert!(turned.to_string().contains("178 degrees off"), "{turned}");
        let fine = Event::SensorAxes {
            verdict: 1,
            angle_deg: -3,
            friction_dn: 14,
            bias_dn: 2,
        };
        assert_eq!(fine.level(), tracing::Level::INFO);
    }
}
