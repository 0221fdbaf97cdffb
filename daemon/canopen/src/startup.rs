//! Start-up configuration of one CSP drive: the list of SDO writes and the driver that performs
//! them, then starts the node.
//!
//! The sequence (all expedited downloads, in this order):
//!
//! 1. NMT enter pre-operational for the node (PDOs stop; mapping may be changed).
//! 2. 0x6060:00 = 8 (i8): modes of operation = cyclic synchronous position.
//! 3. For RPDO1 (0x1400/0x1600), TPDO1 (0x1800/0x1A00) and TPDO2 (0x1801/0x1A01), as CiA 301
//!    requires: disable (comm :01 = 0x8000_0000 | COB-ID), clear the mapping (map :00 = 0), write
//!    the entries of [`crate::pdo::mapping`] (map :01..), set the count (map :00 = n), set the
//!    transmission type (comm :02 = 1, synchronous every SYNC; TPDO2, the velocity, every
//!    [`DriveConfig::velocity_every_syncs`]-th), enable (comm :01 = COB-ID).
//!    RPDO1 also gets its event timer (comm :05, u16 ms, before it is enabled) when
//!    [`DriveConfig::rpdo_timeout_ms`] is set: CiA 301's deadline monitoring of a received PDO, so that a drive whose set-points
//!    stop (a stalled or dead controller, a cut bus) signals EMCY 0x8250 and takes its 0x6007
//!    reaction by itself.
//! 4. If [`DriveConfig::disable_unused_pdos`]: RPDO2-4 and TPDO3-4 disabled (comm :01 = 0x8000_0000
//!    | default COB-ID), so that factory mappings do not load the bus.
//! 5. 0x1006:00 = communication cycle period (u32, µs).
//! 6. 0x1017:00 = heartbeat producer time (u16, ms).
//! 7. 0x1016:01 = consumer heartbeat entry (u32: producer node << 16 | timeout ms), if configured:
//!    the drive watches the controller's heartbeat.
//! 8. If [`DriveConfig::following_error`]: 0x6065:00 = following error window (u32, counts) and
//!    0x6066:00 = following error time out (u16, ms): the drive faults (CiA 402, EMCY 0x8611)
//!    when its position stays further than the window from its set-point for longer than the
//!    time out, instead of relying on whatever its factory setting is.
//! 9. 0x6007:00 = abort connection option code (i16). We choose 3 = quick stop: when the drive
//!    loses the controller (heartbeat consumer timeout, bus-off, ...) it stops on the quick-stop
//!    ramp rather than coasting (0, 2) or braking hard into fault (1), matching the system's
//!    "connection lost -> quick stop" policy.
//! 10. 0x605A:00 = quick stop option code (i16) = 6: stop on the quick-stop ramp and stay in
//!     Quick stop active, holding the position under torque (a braked hold), rather than
//!     falling to Switch on disabled, where what holds the arm is the drive's factory default
//!     (brake or none). 0x6085:00 = quick stop deceleration (u32, counts/s^2), when
//!     [`DriveConfig::quick_stop_decel_counts_s2`] is set.
//! 11. NMT start for the node.
//!
//! Any SDO abort or timeout stops the sequence with a [`StartupError`] naming the step and object;
//! nothing is retried (a drive that refuses its configuration needs a human).

use crate::frame::{CanFrame, NodeId, PdoNum, cob};
use crate::nmt::{NmtCommand, NmtRequest};
use crate::pdo::mapping;
use crate::sdo::{SdoClient, SdoError, SdoEvent};

/// Most writes a plan can hold.
pub const MAX_WRITES: usize = 40;

/// The quick stop option code written to 0x605A: 6, slow down on the quick-stop ramp and stay
/// in Quick stop active (the drive holds the joint where it stopped).
pub const QUICK_STOP_HOLD: i16 = 6;

/// Bit 31 of a PDO COB-ID entry: PDO not valid.
pub const PDO_DISABLED: u32 = 0x8000_0000;

/// A value to download, with its CANopen type (the length on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoValue {
    /// UNSIGNED8.
    U8(u8),
    /// UNSIGNED16.
    U16(u16),
    /// UNSIGNED32.
    U32(u32),
    /// INTEGER8.
    I8(i8),
    /// INTEGER16.
    I16(i16),
    /// INTEGER32.
    I32(i32),
}

impl SdoValue {
    /// Little-endian bytes and their count (1, 2 or 4).
    pub const fn to_le(self) -> ([u8; 4], usize) {
        match self {
            SdoValue::U8(v) => ([v, 0, 0, 0], 1),
            SdoValue::I8(v) => ([v as u8, 0, 0, 0], 1),
            SdoValue::U16(v) => {
                let b = v.to_le_bytes();
                ([b[0], b[1], 0, 0], 2)
            }
            SdoValue::I16(v) => {
                let b = v.to_le_bytes();
                ([b[0], b[1], 0, 0], 2)
            }
            SdoValue::U32(v) => (v.to_le_bytes(), 4),
            SdoValue::I32(v) => (v.to_le_bytes(), 4),
        }
    }
}

/// One SDO write of the start-up sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SdoWrite {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Value.
    pub value: SdoValue,
}

/// `0x6060:00 = 8 (i8)`: unsigned values in hex (COB-IDs, mapping entries), signed ones in
/// decimal, then the CANopen type.
impl core::fmt::Display for SdoWrite {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:#06x}:{:02x} = ", self.index, self.sub)?;
        match self.value {
            SdoValue::U8(v) => write!(f, "{v:#04x} (u8)"),
            SdoValue::U16(v) => write!(f, "{v:#06x} (u16)"),
            SdoValue::U32(v) => write!(f, "{v:#010x} (u32)"),
            SdoValue::I8(v) => write!(f, "{v} (i8)"),
            SdoValue::I16(v) => write!(f, "{v} (i16)"),
            SdoValue::I32(v) => write!(f, "{v} (i32)"),
        }
    }
}

/// The controller's heartbeat as a drive should consume it (object 0x1016:01).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ConsumerEntry {
    /// Node id of the heartbeat producer (the controller).
    pub producer: NodeId,
    /// Consumer timeout, ms; should be at least twice the producer's period.
    pub timeout_ms: u16,
}

impl ConsumerEntry {
    /// The 0x1016 sub-entry value: bits 23-16 producer node id, bits 15-0 timeout ms.
    pub const fn to_u32(self) -> u32 {
        ((self.producer.get() as u32) << 16) | self.timeout_ms as u32
    }

    /// Parses a 0x1016 sub-entry (device side); `None` when the node id is 0 or above 127
    /// (CiA 301: entry not used) or bits 31-24 are not zero.
    pub const fn from_u32(v: u32) -> Option<Self> {
        if v >> 24 != 0 {
            return None;
        }
        match NodeId::new((v >> 16) as u8) {
            Ok(producer) => Some(Self {
                producer,
                timeout_ms: v as u16,
            }),
            Err(_) => None,
        }
    }
}

/// What the drive does when the connection to the controller is lost (object 0x6007).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AbortConnectionOption {
    /// 0: no action.
    NoAction,
    /// 1: fault signal.
    Fault,
    /// 2: disable voltage.
    DisableVoltage,
    /// 3: quick stop (what this system uses).
    QuickStop,
}

impl AbortConnectionOption {
    /// The object value.
    pub const fn code(self) -> i16 {
        match self {
            AbortConnectionOption::NoAction => 0,
            AbortConnectionOption::Fault => 1,
            AbortConnectionOption::DisableVoltage => 2,
            AbortConnectionOption::QuickStop => 3,
        }
    }
}

/// Start-up parameters of one drive; units are in the field names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DriveConfig {
    /// The drive's node id.
    pub node: NodeId,
    /// Communication cycle period written to 0x1006, µs (1000 for a 1 kHz SYNC).
    pub cycle_period_us: u32,
    /// Heartbeat producer time written to 0x1017, ms.
    pub heartbeat_producer_ms: u16,
    /// Heartbeat consumer entry written to 0x1016:01; `None` leaves 0x1016 untouched.
    pub heartbeat_consumer: Option<ConsumerEntry>,
    /// Following error window and time out written to 0x6065 and 0x6066; `None` leaves the
    /// drive's own.
    pub following_error: Option<FollowingErrorLimit>,
    /// Abort connection option code written to 0x6007.
    pub abort_connection: AbortConnectionOption,
    /// RPDO1 deadline written to 0x1400:05 (event timer), ms; `None` leaves the drive's own.
    pub rpdo_timeout_ms: Option<u16>,
    /// Quick stop deceleration written to 0x6085, counts/s^2; `None` leaves the drive's own.
    pub quick_stop_decel_counts_s2: Option<u32>,
    /// TPDO2 (velocity) every this many SYNCs (its transmission type, 1..=240).
    pub velocity_every_syncs: u8,
    /// Whether to disable RPDO2-4 and TPDO3-4.
    pub disable_unused_pdos: bool,
    /// SDO response timeout, µs.
    pub sdo_timeout_us: u64,
}

/// A drive's following error monitoring (CiA 402 objects 0x6065 and 0x6066).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FollowingErrorLimit {
    /// Largest distance of the actual position from the set-point, encoder counts (0x6065).
    pub window_counts: u32,
    /// How long it may be exceeded before the drive faults, ms (0x6066).
    pub timeout_ms: u16,
}

/// A configuration value that cannot work.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// A zero period or timeout.
    #[error("node {node}: {field} must be positive")]
    Zero {
        /// The drive.
        node: NodeId,
        /// The field name.
        field: &'static str,
    },
    /// A value that switches a drive's monitoring off.
    #[error("node {node}: {field} = 0xFFFFFFFF switches the drive's monitoring off")]
    MonitoringOff {
        /// The drive.
        node: NodeId,
        /// The field name.
        field: &'static str,
    },
}

impl DriveConfig {
    /// Checks that periods and timeouts are positive (0 would silently disable monitoring).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let zero = |field| {
            Err(ConfigError::Zero {
                node: self.node,
                field,
            })
        };
        if self.cycle_period_us == 0 {
            return zero("cycle_period_us");
        }
        if self.heartbeat_producer_ms == 0 {
            return zero("heartbeat_producer_ms");
        }
        if self.heartbeat_consumer.is_some_and(|c| c.timeout_ms == 0) {
            return zero("heartbeat_consumer.timeout_ms");
        }
        if self.sdo_timeout_us == 0 {
            return zero("sdo_timeout_us");
        }
        // CiA 301: an event timer of 0 switches the deadline monitoring off.
        if self.rpdo_timeout_ms == Some(0) {
            return zero("rpdo_timeout_ms");
        }
        if !(1..=240).contains(&self.velocity_every_syncs) {
            return zero("velocity_every_syncs");
        }
        if self.quick_stop_decel_counts_s2 == Some(0) {
            return zero("quick_stop_decel_counts_s2");
        }
        if let Some(f) = self.following_error {
            // A zero window faults a drive at the first count of lag.
            if f.window_counts == 0 {
                return zero("following_error.window_counts");
            }
            if f.timeout_ms == 0 {
                return zero("following_error.timeout_ms");
            }
            // CiA 402: 0xFFFF_FFFF switches the monitoring off.
            if f.window_counts == u32::MAX {
                return Err(ConfigError::MonitoringOff {
                    node: self.node,
                    field: "following_error.window_counts",
                });
            }
        }
        Ok(())
    }

    /// The SDO writes of the sequence, in order.
    pub fn plan(&self) -> StartupPlan {
        let mut p = StartupPlan::default();
        let node = self.node;
        p.push(0x6060, 0, SdoValue::I8(8));
        p.pdo(
            0x1400,
            0x1600,
            u32::from(cob::rpdo(PdoNum::Pdo1, node)),
            &mapping::RPDO1,
            1,
            self.rpdo_timeout_ms,
        );
        p.pdo(
            0x1800,
            0x1A00,
            u32::from(cob::tpdo(PdoNum::Pdo1, node)),
            &mapping::TPDO1,
            1,
            None,
        );
        p.pdo(
            0x1801,
            0x1A01,
            u32::from(cob::tpdo(PdoNum::Pdo2, node)),
            &mapping::TPDO2,
            self.velocity_every_syncs.max(1),
            None,
        );
        if self.disable_unused_pdos {
            for pdo in [PdoNum::Pdo2, PdoNum::Pdo3, PdoNum::Pdo4] {
                let id = u32::from(cob::rpdo(pdo, node));
                p.push(0x1400 + pdo.offset(), 1, SdoValue::U32(PDO_DISABLED | id));
            }
            for pdo in [PdoNum::Pdo3, PdoNum::Pdo4] {
                let id = u32::from(cob::tpdo(pdo, node));
                p.push(0x1800 + pdo.offset(), 1, SdoValue::U32(PDO_DISABLED | id));
            }
        }
        p.push(0x1006, 0, SdoValue::U32(self.cycle_period_us));
        p.push(0x1017, 0, SdoValue::U16(self.heartbeat_producer_ms));
        if let Some(c) = self.heartbeat_consumer {
            p.push(0x1016, 1, SdoValue::U32(c.to_u32()));
        }
        if let Some(f) = self.following_error {
            p.push(0x6065, 0, SdoValue::U32(f.window_counts));
            p.push(0x6066, 0, SdoValue::U16(f.timeout_ms));
        }
        p.push(0x6007, 0, SdoValue::I16(self.abort_connection.code()));
        p.push(0x605A, 0, SdoValue::I16(QUICK_STOP_HOLD));
        if let Some(decel) = self.quick_stop_decel_counts_s2 {
            p.push(0x6085, 0, SdoValue::U32(decel));
        }
        p
    }
}

/// A fixed-capacity list of SDO writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StartupPlan {
    writes: [SdoWrite; MAX_WRITES],
    len: usize,
}

impl Default for StartupPlan {
    fn default() -> Self {
        Self {
            writes: [SdoWrite {
                index: 0,
                sub: 0,
                value: SdoValue::U8(0),
            }; MAX_WRITES],
            len: 0,
        }
    }
}

impl StartupPlan {
    fn push(&mut self, index: u16, sub: u8, value: SdoValue) {
        // Built once at start-up from fixed lists: overflowing is a programming error, never
        // a silently shorter plan.
        assert!(
            self.len < MAX_WRITES,
            "MAX_WRITES is too small for the plan"
        );
        self.writes[self.len] = SdoWrite { index, sub, value };
        self.len += 1;
    }

    fn pdo(
        &mut self,
        comm: u16,
        map: u16,
        cob_id: u32,
        entries: &[u32],
        transmission_type: u8,
        event_timer_ms: Option<u16>,
    ) {
        self.push(comm, 1, SdoValue::U32(PDO_DISABLED | cob_id));
        self.push(map, 0, SdoValue::U8(0));
        for (i, e) in entries.iter().enumerate() {
            self.push(map, i as u8 + 1, SdoValue::U32(*e));
        }
        self.push(map, 0, SdoValue::U8(entries.len() as u8));
        self.push(comm, 2, SdoValue::U8(transmission_type));
        if let Some(ms) = event_timer_ms {
            self.push(comm, 5, SdoValue::U16(ms));
        }
        self.push(comm, 1, SdoValue::U32(cob_id));
    }

    /// The writes, in order.
    pub fn as_slice(&self) -> &[SdoWrite] {
        self.writes.get(..self.len).unwrap_or(&[])
    }
}

/// The start-up of a drive stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("start-up of node {node} failed at step {step} ({index:#06x}:{sub}): {error}")]
pub struct StartupError {
    /// The drive.
    pub node: NodeId,
    /// Zero-based position of the failed write in the plan.
    pub step: usize,
    /// Object index of the failed write.
    pub index: u16,
    /// Sub-index of the failed write.
    pub sub: u8,
    /// What went wrong.
    pub error: SdoError,
}

/// Where the start-up stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartupStatus {
    /// `poll` has not been called yet.
    NotStarted,
    /// Write `step` (zero-based) of `of` is in progress.
    InProgress {
        /// The current write.
        step: usize,
        /// Number of writes.
        of: usize,
    },
    /// All writes confirmed and NMT start sent.
    Done,
    /// Stopped on an error.
    Failed(StartupError),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    NotStarted,
    PreOpSent,
    Writing(usize),
    Done,
    Failed(StartupError),
}

/// Steps one drive through its [`StartupPlan`]; feed it received frames and poll it each tick.
/// One frame out per call at most. Does not allocate.
#[derive(Debug, Clone)]
pub struct StartupDriver {
    node: NodeId,
    plan: StartupPlan,
    client: SdoClient<8>,
    phase: Phase,
}

impl StartupDriver {
    /// A driver for `cfg` (call [`DriveConfig::validate`] first).
    pub fn new(cfg: &DriveConfig) -> Self {
        Self {
            node: cfg.node,
            plan: cfg.plan(),
            client: SdoClient::new(cfg.node, cfg.sdo_timeout_us),
            phase: Phase::NotStarted,
        }
    }

    /// The plan being executed.
    pub fn plan(&self) -> &StartupPlan {
        &self.plan
    }

    /// Where the start-up stands.
    pub fn status(&self) -> StartupStatus {
        match self.phase {
            Phase::NotStarted => StartupStatus::NotStarted,
            Phase::PreOpSent => StartupStatus::InProgress {
                step: 0,
                of: self.plan.len,
            },
            Phase::Writing(step) => StartupStatus::InProgress {
                step,
                of: self.plan.len,
            },
            Phase::Done => StartupStatus::Done,
            Phase::Failed(e) => StartupStatus::Failed(e),
        }
    }

    /// Starts over (e.g. after the drive sent a boot-up message).
    pub fn restart(&mut self) -> Option<CanFrame> {
        let abort = self.client.cancel(crate::sdo::AbortCode::General);
        self.phase = Phase::NotStarted;
        abort
    }

    /// Advances on time: sends NMT pre-operational, then the first write; reports SDO timeouts.
    pub fn poll(&mut self, now_us: u64) -> Option<CanFrame> {
        match self.phase {
            Phase::NotStarted => {
                self.phase = Phase::PreOpSent;
                Some(NmtRequest::to_node(NmtCommand::EnterPreOperational, self.node).encode())
            }
            Phase::PreOpSent => self.write(0, now_us),
            Phase::Writing(step) => match self.client.poll(now_us)? {
                SdoEvent::Failed { error, abort } => {
                    self.fail(step, error);
                    abort
                }
                _ => None,
            },
            Phase::Done | Phase::Failed(_) => None,
        }
    }

    /// Takes in any received frame; returns the next frame to send, if any.
    pub fn on_frame(&mut self, frame: &CanFrame, now_us: u64) -> Option<CanFrame> {
        let Phase::Writing(step) = self.phase else {
            return None;
        };
        match self.client.on_frame(frame, now_us)? {
            SdoEvent::Send(f) => Some(f),
            SdoEvent::Downloaded { .. } => self.write(step + 1, now_us),
            SdoEvent::Uploaded { .. } => None,
            SdoEvent::Failed { error, abort } => {
                self.fail(step, error);
                abort
            }
        }
    }

    fn write(&mut self, step: usize, now_us: u64) -> Option<CanFrame> {
        let Some(w) = self.plan.as_slice().get(step).copied() else {
            self.phase = Phase::Done;
            return Some(NmtRequest::to_node(NmtCommand::Start, self.node).encode());
        };
        let (bytes, n) = w.value.to_le();
        self.phase = Phase::Writing(step);
        match self
            .client
            .start_download(w.index, w.sub, bytes.get(..n).unwrap_or(&[]), now_us)
        {
            Ok(f) => Some(f),
            Err(error) => {
                self.fail(step, error);
                None
            }
        }
    }

    fn fail(&mut self, step: usize, error: SdoError) {
        let (index, sub) = self
            .plan
            .as_slice()
            .get(step)
            .map_or((0, 0), |w| (w.index, w.sub));
        self.phase = Phase::Failed(StartupError {
            node: self.node,
            step,
            index,
            sub,
            error,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> DriveConfig {
        DriveConfig {
            node: NodeId::new(1).unwrap(),
            cycle_period_us: 1000,
            heartbeat_producer_ms: 20,
            heartbeat_consumer: Some(ConsumerEntry {
                producer: NodeId::new(0x7F).unwrap(),
                timeout_ms: 50,
            }),
            following_error: Some(FollowingErrorLimit {
                window_counts: 4172,
                timeout_ms: 10,
            }),
            abort_connection: AbortConnectionOption::QuickStop,
            rpdo_timeout_ms: Some(15),
            quick_stop_decel_counts_s2: Some(500_000),
            velocity_every_syncs: 10,
            disable_unused_pdos: true,
            sdo_timeout_us: 50_000,
        }
    }

    #[test]
    fn plan_starts_with_csp_mode_and_ends_with_the_stop_reactions() {
        let plan = cfg().plan();
        let w = plan.as_slice();
        assert_eq!(
            w.first(),
            Some(&SdoWrite {
                index: 0x6060,
                sub: 0,
                value: SdoValue::I8(8)
            })
        );
        let tail: Vec<_> = w[w.len() - 3..]
            .iter()
            .map(|w| (w.index, w.value))
            .collect();
        assert_eq!(
            tail,
            [
                (0x6007, SdoValue::I16(3)),
                (0x605A, SdoValue::I16(6)),
                (0x6085, SdoValue::U32(500_000)),
            ]
        );
        // The RPDO's deadline is set with its mapping, before it is enabled again.
        let timer = w
            .iter()
            .position(|w| (w.index, w.sub) == (0x1400, 5))
            .unwrap();
        assert_eq!(w[timer].value, SdoValue::U16(15));
        assert_eq!(
            (w[timer + 1].index, w[timer + 1].value),
            (0x1400, SdoValue::U32(0x201)),
            "then the PDO is enabled"
        );
        assert!(w.contains(&SdoWrite {
            index: 0x1016,
            sub: 1,
            value: SdoValue::U32(0x007F_0032)
        }));
        assert!(w.contains(&SdoWrite {
            index: 0x6065,
            sub: 0,
            value: SdoValue::U32(4172)
        }));
        assert!(w.contains(&SdoWrite {
            index: 0x6066,
            sub: 0,
            value: SdoValue::U16(10)
        }));
        assert_eq!(w.len(), 1 + 7 + 1 + 7 + 6 + 5 + 4 + 2 + 2);
        assert!(w.contains(&SdoWrite {
            index: 0x1801,
            sub: 2,
            value: SdoValue::U8(10)
        }));
        let without = DriveConfig {
            following_error: None,
            rpdo_timeout_ms: None,
            quick_stop_decel_counts_s2: None,
            ..cfg()
        };
        let plan = without.plan();
        assert!(!plan.as_slice().iter().any(|w| w.index == 0x6065));
        assert!(
            !plan
                .as_slice()
                .iter()
                .any(|w| (w.index, w.sub) == (0x1400, 5))
        );
        assert_eq!(plan.as_slice().last().map(|w| w.index), Some(0x605A));
    }

    #[test]
    fn a_following_error_window_that_cannot_work_is_refused() {
        for (window_counts, timeout_ms, says) in [
            (0, 10, "must be positive"),
            (100, 0, "must be positive"),
            (u32::MAX, 10, "switches the drive's monitoring off"),
        ] {
            let c = DriveConfig {
                following_error: Some(FollowingErrorLimit {
                    window_counts,
                    timeout_ms,
                }),
                ..cfg()
            };
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(says), "{window_counts} {timeout_ms}: {e}");
        }
        assert!(cfg().validate().is_ok());
    }

    #[test]
    fn each_pdo_is_disabled_before_and_enabled_after_its_mapping() {
        let plan = cfg().plan();
        let w = plan.as_slice();
        let rpdo: Vec<_> = w
            .iter()
            .filter(|w| w.index == 0x1400 || w.index == 0x1600)
            .collect();
        assert_eq!(
            rpdo.first().map(|w| w.value),
            Some(SdoValue::U32(0x8000_0201))
        );
        assert_eq!(rpdo.last().map(|w| w.value), Some(SdoValue::U32(0x201)));
    }

    #[test]
    fn consumer_entries_round_trip_through_their_u32() {
        let c = ConsumerEntry {
            producer: NodeId::new(0x7F).unwrap(),
            timeout_ms: 60,
        };
        assert_eq!(c.to_u32(), 0x007F_003C);
        assert_eq!(ConsumerEntry::from_u32(c.to_u32()), Some(c));
        assert_eq!(ConsumerEntry::from_u32(0x0000_003C), None);
        assert_eq!(ConsumerEntry::from_u32(0x0100_0000 | c.to_u32()), None);
    }

    #[test]
    fn zero_periods_are_rejected() {
        let mut c = cfg();
        assert_eq!(c.validate(), Ok(()));
        c.heartbeat_producer_ms = 0;
        assert!(matches!(
            c.validate(),
            Err(ConfigError::Zero {
                field: "heartbeat_producer_ms",
                ..
            })
        ));
    }
}
