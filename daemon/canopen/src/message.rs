//! The one classifier for received frames, and a typed layer for this system's node roles.
//!
//! [`decode`] sorts any frame by function code and decodes what CiA 301 fixes (NMT, SYNC, EMCY,
//! heartbeat); PDO and SDO frames are passed on whole, since their meaning depends on the node
//! (use [`crate::pdo`], [`crate::ft_sensor`] or an SDO client/server on them). [`NodeRoles`]
//! knows which node is which joint and which is the force/torque sensor, and decodes PDOs too.

use crate::emcy::Emcy;
use crate::error::DecodeError;
use crate::frame::{CanFrame, CobKind, NodeId, PdoNum};
use crate::ft_sensor::FtHalf;
use crate::heartbeat::Heartbeat;
use crate::nmt::{NmtRequest, Sync};
use crate::pdo::{Tpdo1, Tpdo2};

/// A received frame, classified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    /// NMT node control.
    Nmt(NmtRequest),
    /// SYNC.
    Sync(Sync),
    /// Emergency from `node`.
    Emcy {
        /// Sender.
        node: NodeId,
        /// Content.
        emcy: Emcy,
    },
    /// Transmit PDO of `node` (layout depends on the node).
    Tpdo {
        /// Sender.
        node: NodeId,
        /// Which PDO.
        pdo: PdoNum,
        /// The frame.
        frame: CanFrame,
    },
    /// Receive PDO of `node` (layout depends on the node).
    Rpdo {
        /// Receiver.
        node: NodeId,
        /// Which PDO.
        pdo: PdoNum,
        /// The frame.
        frame: CanFrame,
    },
    /// SDO response from server `node` (8 bytes).
    SdoResponse {
        /// Server.
        node: NodeId,
        /// The frame, for an [`SdoClient`](crate::sdo::SdoClient).
        frame: CanFrame,
    },
    /// SDO request to server `node` (8 bytes).
    SdoRequest {
        /// Server.
        node: NodeId,
        /// The frame, for an [`SdoServer`](crate::sdo::SdoServer).
        frame: CanFrame,
    },
    /// Heartbeat or boot-up.
    Heartbeat(Heartbeat),
    /// An identifier outside the predefined connection set.
    Unknown(CanFrame),
}

fn sdo_len(frame: &CanFrame) -> Result<(), DecodeError> {
    crate::frame::expect_len(frame, 8)
}

/// Classifies and decodes a frame by its COB-ID. RT-safe.
pub fn decode(frame: &CanFrame) -> Result<Message, DecodeError> {
    let frame = *frame;
    Ok(match frame.kind() {
        CobKind::Nmt => Message::Nmt(NmtRequest::decode(&frame)?),
        CobKind::Sync => Message::Sync(Sync::decode(&frame)?),
        CobKind::Emcy(_) => {
            let (node, emcy) = Emcy::decode(&frame)?;
            Message::Emcy { node, emcy }
        }
        CobKind::Tpdo(pdo, node) => Message::Tpdo { node, pdo, frame },
        CobKind::Rpdo(pdo, node) => Message::Rpdo { node, pdo, frame },
        CobKind::SdoTx(node) => {
            sdo_len(&frame)?;
            Message::SdoResponse { node, frame }
        }
        CobKind::SdoRx(node) => {
            sdo_len(&frame)?;
            Message::SdoRequest { node, frame }
        }
        CobKind::Heartbeat(_) => Message::Heartbeat(Heartbeat::decode(&frame)?),
        CobKind::Unknown(_) => Message::Unknown(frame),
    })
}

/// Which node is which: `N` joint drives (joint index = position in `drives`) and one
/// force/torque sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeRoles<const N: usize> {
    /// Node id of each joint's drive.
    pub drives: [NodeId; N],
    /// Node id of the force/torque sensor.
    pub ft_sensor: NodeId,
}

/// A received frame, decoded for its role on this bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BusEvent {
    /// TPDO1 of joint `joint`.
    DriveStatus {
        /// Joint index.
        joint: usize,
        /// Statusword and position.
        tpdo1: Tpdo1,
    },
    /// TPDO2 of joint `joint`.
    DriveVelocity {
        /// Joint index.
        joint: usize,
        /// Velocity.
        tpdo2: Tpdo2,
    },
    /// Half a sample of the force/torque sensor (pair them with an
    /// [`FtReceiver`](crate::ft_sensor::FtReceiver)).
    Ft(FtHalf),
    /// Anything else, as [`decode`] classifies it.
    Other(Message),
}

impl<const N: usize> NodeRoles<N> {
    /// The joint index of `node`, if it is a drive.
    pub fn joint_of(&self, node: NodeId) -> Option<usize> {
        self.drives.iter().position(|d| *d == node)
    }

    /// Decodes a frame for its role. RT-safe.
    pub fn decode(&self, frame: &CanFrame) -> Result<BusEvent, DecodeError> {
        let msg = decode(frame)?;
        let Message::Tpdo { node, pdo, frame } = msg else {
            return Ok(BusEvent::Other(msg));
        };
        if node == self.ft_sensor && matches!(pdo, PdoNum::Pdo1 | PdoNum::Pdo2) {
            return Ok(BusEvent::Ft(FtHalf::decode(&frame)?));
        }
        Ok(match (self.joint_of(node), pdo) {
            (Some(joint), PdoNum::Pdo1) => BusEvent::DriveStatus {
                joint,
                tpdo1: Tpdo1::decode(&frame)?,
            },
            (Some(joint), PdoNum::Pdo2) => BusEvent::DriveVelocity {
                joint,
                tpdo2: Tpdo2::decode(&frame)?,
            },
            _ => BusEvent::Other(msg),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nmt::NmtState;

    fn n(id: u8) -> NodeId {
        NodeId::new(id).unwrap()
    }

    #[test]
    fn decode_sorts_frames_by_function_code() {
        let hb = Heartbeat {
            node: n(3),
            state: NmtState::Operational,
        }
        .encode();
        assert_eq!(
            decode(&hb),
            Ok(Message::Heartbeat(Heartbeat {
                node: n(3),
                state: NmtState::Operational
            }))
        );
        let sync = CanFrame::new(0x80, &[]).unwrap();
        assert_eq!(decode(&sync), Ok(Message::Sync(Sync { counter: None })));
        let t = CanFrame::new(0x283, &[0; 4]).unwrap();
        assert_eq!(
            decode(&t),
            Ok(Message::Tpdo {
                node: n(3),
                pdo: PdoNum::Pdo2,
                frame: t
            })
        );
        let sdo = CanFrame::new(0x583, &[0; 8]).unwrap();
        assert_eq!(
            decode(&sdo),
            Ok(Message::SdoResponse {
                node: n(3),
                frame: sdo
            })
        );
        let short_sdo = CanFrame::new(0x603, &[0; 3]).unwrap();
        assert!(matches!(
            decode(&short_sdo),
            Err(DecodeError::BadLength { .. })
        ));
        let time = CanFrame::new(0x100, &[0; 6]).unwrap();
        assert_eq!(decode(&time), Ok(Message::Unknown(time)));
    }

    #[test]
    fn roles_map_drive_pdos_to_joints_and_sensor_pdos_to_halves() {
        let roles = NodeRoles {
            drives: [n(1), n(2)],
            ft_sensor: n(0x10),
        };
        let f = Tpdo1 {
            statusword: 0x237,
            position_actual: 5,
        }
        .encode(n(2));
        assert_eq!(
            roles.decode(&f),
            Ok(BusEvent::DriveStatus {
                joint: 1,
                tpdo1: Tpdo1 {
                    statusword: 0x237,
                    position_actual: 5
                }
            })
        );
        let ft = CanFrame::new(0x190, &[0; 8]).unwrap();
        assert!(matches!(roles.decode(&ft), Ok(BusEvent::Ft(_))));
        let other = Tpdo1 {
            statusword: 0,
            position_actual: 0,
        }
        .encode(n(9));
        assert!(matches!(
            roles.decode(&other),
            Ok(BusEvent::Other(Message::Tpdo { .. }))
        ));
    }
}
