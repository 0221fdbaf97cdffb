//! Emergency (EMCY) objects: 8 bytes on COB-ID 0x080 + node id.
//!
//! Layout (CiA 301): bytes 0-1 error code (LE u16), byte 2 error register (object 0x1001),
//! bytes 3-7 manufacturer-specific. Error code 0x0000 means "error reset / no error". The
//! controller treats any other EMCY of a drive as a fault (quick stop, fault latched).

use crate::error::DecodeError;
use crate::frame::{CanFrame, CobKind, NodeId, cob, expect_len};

/// Common CiA 301 / CiA 402 emergency error codes (upper byte = class).
pub mod codes {
    /// Error reset or no error.
    pub const NO_ERROR: u16 = 0x0000;
    /// Generic error.
    pub const GENERIC: u16 = 0x1000;
    /// Current (e.g. over-current).
    pub const CURRENT: u16 = 0x2000;
    /// Voltage (e.g. DC link under-voltage).
    pub const VOLTAGE: u16 = 0x3000;
    /// Temperature.
    pub const TEMPERATURE: u16 = 0x4000;
    /// Communication: CAN overrun.
    pub const CAN_OVERRUN: u16 = 0x8110;
    /// Communication: life guard or heartbeat error.
    pub const HEARTBEAT: u16 = 0x8130;
    /// PDO not processed due to length error.
    pub const PDO_LENGTH: u16 = 0x8210;
    /// CiA 402: following error.
    pub const FOLLOWING_ERROR: u16 = 0x8611;
}

/// One emergency message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Emcy {
    /// Emergency error code.
    pub error_code: u16,
    /// Error register (object 0x1001): bit 0 generic, 1 current, 2 voltage, 3 temperature,
    /// 4 communication, 5 device profile, 7 manufacturer.
    pub error_register: u8,
    /// Manufacturer-specific bytes.
    pub manufacturer: [u8; 5],
}

impl Emcy {
    /// Whether this is the "error reset / no error" message (code 0x0000).
    pub const fn is_reset(&self) -> bool {
        self.error_code == codes::NO_ERROR
    }

    /// Encodes (device side) on COB-ID 0x080 + `node`. RT-safe.
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let c = self.error_code.to_le_bytes();
        let m = self.manufacturer;
        CanFrame::build(
            cob::emcy(node),
            [
                c[0],
                c[1],
                self.error_register,
                m[0],
                m[1],
                m[2],
                m[3],
                m[4],
            ],
            8,
        )
    }

    /// Decodes (master side) an EMCY frame and returns the sending node with it. RT-safe.
    pub fn decode(frame: &CanFrame) -> Result<(NodeId, Self), DecodeError> {
        let CobKind::Emcy(node) = frame.kind() else {
            return Err(DecodeError::WrongCobId {
                cob_id: frame.id(),
                expected: "EMCY",
            });
        };
        expect_len(frame, 8)?;
        let d = frame.padded();
        Ok((
            node,
            Self {
                error_code: u16::from_le_bytes([d[0], d[1]]),
                error_register: d[2],
                manufacturer: [d[3], d[4], d[5], d[6], d[7]],
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn emcy_round_trips_with_its_node() {
        let n = NodeId::new(3).unwrap();
        let e = Emcy {
            error_code: codes::FOLLOWING_ERROR,
            error_register: 0x21,
            manufacturer: [1, 2, 3, 4, 5],
        };
        let f = e.encode(n);
        assert_eq!(f.id(), 0x83);
        assert_eq!(f.data(), &[0x11, 0x86, 0x21, 1, 2, 3, 4, 5]);
        assert_eq!(Emcy::decode(&f), Ok((n, e)));
        assert!(!e.is_reset());
    }

    #[test]
    fn short_emcy_is_a_length_error() {
        let f = CanFrame::new(0x83, &[0, 0]).unwrap();
        assert_eq!(
            Emcy::decode(&f),
            Err(DecodeError::BadLength {
                cob_id: 0x83,
                expected: 8,
                got: 2
            })
        );
    }
}
