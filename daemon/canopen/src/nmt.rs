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
