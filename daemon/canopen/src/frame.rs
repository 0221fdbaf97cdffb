//! The CAN frame value type, node ids and COB-ID arithmetic.
//!
//! This module owns the invariants every other module relies on: a [`CanFrame`] always has an
//! 11-bit identifier, a length of 0..=8 and zeroes beyond its length, so `frame.data()` never
//! needs a bounds check by its readers. [`classify`] maps an identifier to its CiA 301
//! predefined-connection-set meaning.

use core::fmt;

use crate::error::FrameError;

/// Largest 11-bit identifier.
pub const MAX_STD_ID: u16 = 0x7FF;

/// One classic CAN data frame with an 11-bit identifier.
///
/// Fields are private so that the invariants (id <= 0x7FF, len <= 8, bytes beyond len are zero)
/// hold for every value; two frames are equal when id, length and payload are equal.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u16,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// Builds a frame from an identifier and up to 8 data bytes. RT-safe.
    ///
    /// Takes `u32` so that raw identifiers from a socket can be passed as they are: anything
    /// above 0x7FF (an extended or flagged id) is rejected.
    pub fn new(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        if id > u32::from(MAX_STD_ID) {
            return Err(FrameError::IdOutOfRange { id });
        }
        let mut buf = [0u8; 8];
        match buf.get_mut(..data.len()) {
            Some(dst) => dst.copy_from_slice(data),
            None => return Err(FrameError::TooLong { len: data.len() }),
        }
        Ok(Self {
            id: id as u16,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// Builds a frame from an identifier, a DLC and an 8-byte buffer (as a bus driver delivers
    /// them). Bytes beyond `dlc` are zeroed. RT-safe.
    pub fn from_raw(id: u32, dlc: u8, data: [u8; 8]) -> Result<Self, FrameError> {
        if dlc > 8 {
            return Err(FrameError::TooLong {
                len: usize::from(dlc),
            });
        }
        Self::new(id, data.get(..usize::from(dlc)).unwrap_or(&[]))
    }

    /// Internal constructor for encoders whose identifier is correct by construction.
    pub(crate) fn build(id: u16, data: [u8; 8], len: u8) -> Self {
        let len = len.min(8);
        let mut out = [0u8; 8];
        for (i, (o, d)) in out.iter_mut().zip(data.iter()).enumerate() {
            if i < usize::from(len) {
                *o = *d;
            }
        }
        Self {
            id: id & MAX_STD_ID,
            len,
            data: out,
        }
    }

    /// The 11-bit identifier (COB-ID). RT-safe.
    pub fn id(&self) -> u16 {
        self.id
    }

    /// The data length code, 0..=8. RT-safe.
    pub fn dlc(&self) -> u8 {
        self.len
    }

    /// The data bytes, exactly `dlc()` of them. RT-safe.
    pub fn data(&self) -> &[u8] {
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// All 8 bytes of the buffer; bytes beyond `dlc()` are zero. RT-safe.
    pub fn padded(&self) -> [u8; 8] {
        self.data
    }

    /// What the identifier means in the predefined connection set. RT-safe.
    pub fn kind(&self) -> CobKind {
        classify(self.id)
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CanFrame({:#05x} [{}]", self.id, self.len)?;
        for b in self.data() {
            write!(f, " {b:02X}")?;
        }
        write!(f, ")")
    }
}

/// A CANopen node id, 1..=127.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(u8);

impl NodeId {
    /// Checks that `id` is in 1..=127.
    pub const fn new(id: u8) -> Result<Self, FrameError> {
        if id >= 1 && id <= 127 {
            Ok(Self(id))
        } else {
            Err(FrameError::BadNodeId { id })
        }
    }

    /// The raw node id.
    pub const fn get(self) -> u8 {
        self.0
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// One of the four default PDOs of a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PdoNum {
    /// PDO 1 (TPDO 0x180+id, RPDO 0x200+id).
    Pdo1,
    /// PDO 2 (TPDO 0x280+id, RPDO 0x300+id).
    Pdo2,
    /// PDO 3 (TPDO 0x380+id, RPDO 0x400+id).
    Pdo3,
    /// PDO 4 (TPDO 0x480+id, RPDO 0x500+id).
    Pdo4,
}

impl PdoNum {
    /// Zero-based offset, 0..=3: the offset from 0x1400/0x1600/0x1800/0x1A00 of this PDO's
    /// parameter objects.
    pub const fn offset(self) -> u16 {
        match self {
            PdoNum::Pdo1 => 0,
            PdoNum::Pdo2 => 1,
            PdoNum::Pdo3 => 2,
            PdoNum::Pdo4 => 3,
        }
    }

    /// All four, in order.
    pub const ALL: [PdoNum; 4] = [PdoNum::Pdo1, PdoNum::Pdo2, PdoNum::Pdo3, PdoNum::Pdo4];
}

/// The meaning of an 11-bit identifier in the CiA 301 predefined connection set.
///
/// The LSS identifiers 0x7E4/0x7E5 fall in the heartbeat range (nodes 100/101); LSS is not used
/// on this bus, so they classify as heartbeats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CobKind {
    /// 0x000: NMT node control.
    Nmt,
    /// 0x080: SYNC.
    Sync,
    /// 0x080 + id: emergency.
    Emcy(NodeId),
    /// 0x180/0x280/0x380/0x480 + id: transmit PDO of the node.
    Tpdo(PdoNum, NodeId),
    /// 0x200/0x300/0x400/0x500 + id: receive PDO of the node.
    Rpdo(PdoNum, NodeId),
    /// 0x580 + id: SDO response, server (node) to client.
    SdoTx(NodeId),
    /// 0x600 + id: SDO request, client to server (node).
    SdoRx(NodeId),
    /// 0x700 + id: heartbeat / boot-up of the node.
    Heartbeat(NodeId),
    /// Anything else (TIME 0x100, node id 0 outside NMT/SYNC, unused ranges).
    Unknown(u16),
}

/// Classifies an identifier by function code (bits 10..7) and node id (bits 6..0). RT-safe.
pub fn classify(id: u16) -> CobKind {
    let function = (id >> 7) & 0x0F;
    let raw_node = (id & 0x7F) as u8;
    if id > MAX_STD_ID {
        return CobKind::Unknown(id);
    }
    if id == 0x000 {
        return CobKind::Nmt;
    }
    if id == 0x080 {
        return CobKind::Sync;
    }
    let Ok(node) = NodeId::new(raw_node) else {
        return CobKind::Unknown(id);
    };
    match function {
        0x1 => CobKind::Emcy(node),
        0x3 => CobKind::Tpdo(PdoNum::Pdo1, node),
        0x4 => CobKind::Rpdo(PdoNum::Pdo1, node),
        0x5 => CobKind::Tpdo(PdoNum::Pdo2, node),
        0x6 => CobKind::Rpdo(PdoNum::Pdo2, node),
        0x7 => CobKind::Tpdo(PdoNum::Pdo3, node),
        0x8 => CobKind::Rpdo(PdoNum::Pdo3, node),
        0x9 => CobKind::Tpdo(PdoNum::Pdo4, node),
        0xA => CobKind::Rpdo(PdoNum::Pdo4, node),
        0xB => CobKind::SdoTx(node),
        0xC => CobKind::SdoRx(node),
        0xE => CobKind::Heartbeat(node),
        _ => CobKind::Unknown(id),
    }
}

/// COB-ID arithmetic for the predefined connection set.
pub mod cob {
    use super::{NodeId, PdoNum};

    /// NMT node control.
    pub const NMT: u16 = 0x000;
    /// SYNC.
    pub const SYNC: u16 = 0x080;

    /// EMCY of `node`: 0x080 + id.
    pub const fn emcy(node: NodeId) -> u16 {
        0x080 + node.get() as u16
    }

    /// Transmit PDO `pdo` of `node`: 0x180/0x280/0x380/0x480 + id.
    pub const fn tpdo(pdo: PdoNum, node: NodeId) -> u16 {
        0x180 + 0x100 * pdo.offset() + node.get() as u16
    }

    /// Receive PDO `pdo` of `node`: 0x200/0x300/0x400/0x500 + id.
    pub const fn rpdo(pdo: PdoNum, node: NodeId) -> u16 {
        0x200 + 0x100 * pdo.offset() + node.get() as u16
    }

    /// SDO server to client (response) of `node`: 0x580 + id.
    pub const fn sdo_tx(node: NodeId) -> u16 {
        0x580 + node.get() as u16
    }

    /// SDO client to server (request) of `node`: 0x600 + id.
    pub const fn sdo_rx(node: NodeId) -> u16 {
        0x600 + node.get() as u16
    }

    /// Heartbeat of `node`: 0x700 + id.
    pub const fn heartbeat(node: NodeId) -> u16 {
        0x700 + node.get() as u16
    }
}

/// Checks that a frame has exactly `expected` data bytes.
pub(crate) fn expect_len(frame: &CanFrame, expected: u8) -> Result<(), crate::DecodeError> {
    if frame.dlc() == expected {
        Ok(())
    } else {
        Err(crate::DecodeError::BadLength {
            cob_id: frame.id(),
            expected,
            got: frame.dlc(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_ids_above_eleven_bits() {
        assert_eq!(
            CanFrame::new(0x800, &[]),
            Err(FrameError::IdOutOfRange { id: 0x800 })
        );
        assert!(CanFrame::new(0x7FF, &[]).is_ok());
    }

    #[test]
    fn rejects_more_than_eight_bytes() {
        assert_eq!(
            CanFrame::new(0x100, &[0; 9]),
            Err(FrameError::TooLong { len: 9 })
        );
        assert_eq!(
            CanFrame::from_raw(0x100, 9, [0; 8]),
            Err(FrameError::TooLong { len: 9 })
        );
    }

    #[test]
    fn raw_frames_zero_the_bytes_beyond_dlc() {
        let f = CanFrame::from_raw(0x123, 2, [1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        assert_eq!(f.data(), &[1, 2]);
        assert_eq!(f.padded(), [1, 2, 0, 0, 0, 0, 0, 0]);
        assert_eq!(f, CanFrame::new(0x123, &[1, 2]).unwrap());
    }

    #[test]
    fn node_ids_outside_one_to_127_are_rejected() {
        assert!(NodeId::new(0).is_err());
        assert!(NodeId::new(128).is_err());
        assert_eq!(NodeId::new(127).map(NodeId::get), Ok(127));
    }

    #[test]
    fn classify_inverts_the_cob_id_helpers() {
        for raw in 1..=127u8 {
            let n = NodeId::new(raw).unwrap();
            assert_eq!(classify(cob::emcy(n)), CobKind::Emcy(n));
            for p in PdoNum::ALL {
                assert_eq!(classify(cob::tpdo(p, n)), CobKind::Tpdo(p, n));
                assert_eq!(classify(cob::rpdo(p, n)), CobKind::Rpdo(p, n));
            }
            assert_eq!(classify(cob::sdo_tx(n)), CobKind::SdoTx(n));
            assert_eq!(classify(cob::sdo_rx(n)), CobKind::SdoRx(n));
            assert_eq!(classify(cob::heartbeat(n)), CobKind::Heartbeat(n));
        }
        assert_eq!(classify(0), CobKind::Nmt);
        assert_eq!(classify(0x80), CobKind::Sync);
        assert_eq!(classify(0x100), CobKind::Unknown(0x100));
        assert_eq!(classify(0x180), CobKind::Unknown(0x180));
    }
}
