//! NMT node control and SYNC: the two broadcast services of the master.
//!
//! Owns the NMT command codec (`[cs, node]` on COB-ID 0x000, node 0 = all nodes), the NMT state
//! byte used by heartbeats, and the SYNC frame (empty, or one counter byte).

use crate::error::DecodeError;
use crate::frame::{CanFrame, NodeId, cob, expect_len};

/// The five NMT node-control commands of CiA 301.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtCommand {
    /// 0x01: start remote node (enter operational).
    Start,
    /// 0x02: stop remote node.
    Stop,
    /// 0x80: enter pre-operational.
    EnterPreOperational,
    /// 0x81: reset node (application and communication).
    ResetNode,
    /// 0x82: reset communication.
    ResetCommunication,
}

impl NmtCommand {
    /// The command specifier byte.
    pub const fn byte(self) -> u8 {
        match self {
            NmtCommand::Start => 0x01,
            NmtCommand::Stop => 0x02,
            NmtCommand::EnterPreOperational => 0x80,
            NmtCommand::ResetNode => 0x81,
            NmtCommand::ResetCommunication => 0x82,
        }
    }

    /// Parses a command specifier byte.
    pub const fn from_byte(byte: u8) -> Option<Self> {
        match byte {
            0x01 => Some(NmtCommand::Start),
            0x02 => Some(NmtCommand::Stop),
            0x80 => Some(NmtCommand::EnterPreOperational),
            0x81 => Some(NmtCommand::ResetNode),
            0x82 => Some(NmtCommand::ResetCommunication),
            _ => None,
        }
    }
}

/// Which nodes an NMT command addresses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtTarget {
    /// Node byte 0: every node on the bus.
    All,
    /// One node.
    Node(NodeId),
}

impl NmtTarget {
    /// Whether a node with id `node` must act on the command.
    pub fn addresses(self, node: NodeId) -> bool {
        match self {
            NmtTarget::All => true,
            NmtTarget::Node(n) => n == node,
        }
    }
}

/// One NMT node-control frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NmtRequest {
    /// What to do.
    pub command: NmtCommand,
    /// To whom.
    pub target: NmtTarget,
}

impl NmtRequest {
    /// A request for one node.
    pub const fn to_node(command: NmtCommand, node: NodeId) -> Self {
        Self {
            command,
            target: NmtTarget::Node(node),
        }
    }

    /// Encodes as `[cs, node]` on COB-ID 0x000. RT-safe.
    pub fn encode(&self) -> CanFrame {
        let node = match self.target {
            NmtTarget::All => 0,
            NmtTarget::Node(n) => n.get(),
        };
        CanFrame::build(cob::NMT, [self.command.byte(), node, 0, 0, 0, 0, 0, 0], 2)
    }

    /// Decodes an NMT frame. RT-safe.
    pub fn decode(frame: &CanFrame) -> Result<Self, DecodeError> {
        if frame.id() != cob::NMT {
            return Err(DecodeError::WrongCobId {
                cob_id: frame.id(),
                expected: "NMT",
            });
        }
        expect_len(frame, 2)?;
        let d = frame.padded();
        let command =
            NmtCommand::from_byte(d[0]).ok_or(DecodeError::UnknownNmtCommand { byte: d[0] })?;
        let target = match d[1] {
            0 => NmtTarget::All,
            b => {
                NmtTarget::Node(NodeId::new(b).map_err(|_| DecodeError::BadNmtTarget { byte: b })?)
            }
        };
        Ok(Self { command, target })
    }
}

/// NMT state of a node as carried by its heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtState {
    /// 0x00: boot-up message (sent once after reset).
    BootUp,
    /// 0x04: stopped.
    Stopped,
    /// 0x05: operational (PDOs run).
    Operational,
    /// 0x7F: pre-operational (SDO only).
    PreOperational,
}

impl NmtState {
    /// The heartbeat state byte.
    pub const fn byte(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }

    /// Parses a heartbeat state byte; bit 7 (the node-guarding toggle, 0 in heartbeats) is
    /// ignored.
    pub const fn from_byte(byte: u8) -> Option<Self> {
        match byte & 0x7F {
            0x00 => Some(NmtState::BootUp),
            0x04 => Some(NmtState::Stopped),
            0x05 => Some(NmtState::Operational),
            0x7F => Some(NmtState::PreOperational),
            _ => None,
        }
    }
}

/// A SYNC frame: no data, or (CiA 301 with 0x1019 set) one counter byte 1..=240.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sync {
    /// The optional SYNC counter.
    pub counter: Option<u8>,
}

impl Sync {
    /// Encodes on COB-ID 0x080. RT-safe.
    pub fn encode(&self) -> CanFrame {
        match self.counter {
            None => CanFrame::build(cob::SYNC, [0; 8], 0),
            Some(c) => CanFrame::build(cob::SYNC, [c, 0, 0, 0, 0, 0, 0, 0], 1),
        }
    }

    /// Decodes a SYNC frame (length 0 or 1). RT-safe.
    pub fn decode(frame: &CanFrame) -> Result<Self, DecodeError> {
        if frame.id() != cob::SYNC {
            return Err(DecodeError::WrongCobId {
                cob_id: frame.id(),
                expected: "SYNC",
            });
        }
        match frame.data() {
            [] => Ok(Self { counter: None }),
            [c] => Ok(Self { counter: Some(*c) }),
            _ => Err(DecodeError::BadLength {
                cob_id: frame.id(),
                expected: 1,
                got: frame.dlc(),
            }),
        }
    }
}

/// What a device must do after an NMT command addressed to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtAction {
    /// The NMT state changed (start, stop, enter pre-operational).
    StateChanged(NmtState),
    /// Reset the application and communication parameters, then call [`NmtSlave::boot`].
    ResetNode,
    /// Reset the communication parameters (0x1000-0x1FFF), then call [`NmtSlave::boot`].
    ResetCommunication,
}

/// NMT state machine of a device (the fake arm's nodes).
///
/// Starts in [`NmtState::BootUp`] (initialising); [`boot`](Self::boot) returns the boot-up frame
/// and enters pre-operational, as CiA 301 does automatically after initialisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NmtSlave {
    node: NodeId,
    state: NmtState,
}

impl NmtSlave {
    /// A node that is initialising.
    pub const fn new(node: NodeId) -> Self {
        Self {
            node,
            state: NmtState::BootUp,
        }
    }

    /// The node id.
    pub const fn node(&self) -> NodeId {
        self.node
    }

    /// The current NMT state.
    pub const fn state(&self) -> NmtState {
        self.state
    }

    /// Ends initialisation: enters pre-operational and returns the boot-up frame to send.
    pub fn boot(&mut self) -> CanFrame {
        self.state = NmtState::PreOperational;
        CanFrame::build(cob::heartbeat(self.node), [0; 8], 1)
    }

    /// Whether PDOs may be sent and received (operational).
    pub const fn pdo_allowed(&self) -> bool {
        matches!(self.state, NmtState::Operational)
    }

    /// Whether SDOs, SYNC and EMCY are served (pre-operational or operational).
    pub const fn sdo_allowed(&self) -> bool {
        matches!(self.state, NmtState::Operational | NmtState::PreOperational)
    }

    /// Takes in any frame; acts on valid NMT commands that address this node. RT-safe.
    pub fn on_frame(&mut self, frame: &CanFrame) -> Option<NmtAction> {
        let req = NmtRequest::decode(frame).ok()?;
        if !req.target.addresses(self.node) || self.state == NmtState::BootUp {
            return None;
        }
        let new = match req.command {
            NmtCommand::Start => NmtState::Operational,
            NmtCommand::Stop => NmtState::Stopped,
            NmtCommand::EnterPreOperational => NmtState::PreOperational,
            NmtCommand::ResetNode => {
                self.state = NmtState::BootUp;
                return Some(NmtAction::ResetNode);
            }
            NmtCommand::ResetCommunication => {
                self.state = NmtState::BootUp;
                return Some(NmtAction::ResetCommunication);
            }
        };
        (core::mem::replace(&mut self.state, new) != new).then_some(NmtAction::StateChanged(new))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nmt_requests_round_trip() {
        let n = NodeId::new(5).unwrap();
        for command in [
            NmtCommand::Start,
            NmtCommand::Stop,
            NmtCommand::EnterPreOperational,
            NmtCommand::ResetNode,
            NmtCommand::ResetCommunication,
        ] {
            for target in [NmtTarget::All, NmtTarget::Node(n)] {
                let r = NmtRequest { command, target };
                assert_eq!(NmtRequest::decode(&r.encode()), Ok(r));
            }
        }
    }

    #[test]
    fn nmt_start_of_node_five_is_01_05() {
        let f = NmtRequest::to_node(NmtCommand::Start, NodeId::new(5).unwrap()).encode();
        assert_eq!((f.id(), f.data()), (0, &[0x01, 0x05][..]));
    }

    #[test]
    fn nmt_with_unknown_command_or_node_is_rejected() {
        let f = CanFrame::new(0, &[0x03, 1]).unwrap();
        assert_eq!(
            NmtRequest::decode(&f),
            Err(DecodeError::UnknownNmtCommand { byte: 3 })
        );
        let f = CanFrame::new(0, &[0x01, 200]).unwrap();
        assert_eq!(
            NmtRequest::decode(&f),
            Err(DecodeError::BadNmtTarget { byte: 200 })
        );
    }

    #[test]
    fn sync_round_trips_with_and_without_counter() {
        for s in [Sync { counter: None }, Sync { counter: Some(7) }] {
            assert_eq!(Sync::decode(&s.encode()), Ok(s));
        }
    }

    #[test]
    fn a_device_boots_pre_operational_and_follows_nmt_commands() {
        let me = NodeId::new(4).unwrap();
        let other = NodeId::new(5).unwrap();
        let mut n = NmtSlave::new(me);
        let start_me = NmtRequest::to_node(NmtCommand::Start, me).encode();
        assert_eq!(n.on_frame(&start_me), None, "initialising nodes ignore NMT");
        assert_eq!(n.boot().data(), &[0x00]);
        assert!(n.sdo_allowed() && !n.pdo_allowed());
        assert_eq!(
            n.on_frame(&NmtRequest::to_node(NmtCommand::Start, other).encode()),
            None
        );
        assert_eq!(
            n.on_frame(&start_me),
            Some(NmtAction::StateChanged(NmtState::Operational))
        );
        assert_eq!(n.on_frame(&start_me), None);
        assert!(n.pdo_allowed());
        let stop_all = NmtRequest {
            command: NmtCommand::Stop,
            target: NmtTarget::All,
        }
        .encode();
        assert_eq!(
            n.on_frame(&stop_all),
            Some(NmtAction::StateChanged(NmtState::Stopped))
        );
        assert!(!n.sdo_allowed());
        let reset = NmtRequest::to_node(NmtCommand::ResetCommunication, me).encode();
        assert_eq!(n.on_frame(&reset), Some(NmtAction::ResetCommunication));
        assert_eq!(n.state(), NmtState::BootUp);
    }

    #[test]
    fn nmt_state_bytes_round_trip() {
        for s in [
            NmtState::BootUp,
            NmtState::Stopped,
            NmtState::Operational,
            NmtState::PreOperational,
        ] {
            assert_eq!(NmtState::from_byte(s.byte()), Some(s));
        }
        assert_eq!(NmtState::from_byte(0x85), Some(NmtState::Operational));
        assert_eq!(NmtState::from_byte(0x01), None);
    }
}
