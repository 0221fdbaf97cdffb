//! Service data objects: confirmed access to a node's object dictionary.
//!
//! Owns the SDO wire protocol of CiA 301 (expedited and segmented upload/download, abort) on
//! both sides: [`SdoClient`] for the controller and [`SdoServer`] over an [`ObjectDictionary`]
//! for a device. Block transfer is not implemented; a server answers it with abort 0x05040001.
//!
//! Frame layouts (always 8 bytes; byte 0 is the command, bytes 1-2 index LE, byte 3 sub-index):
//!
//! | frame | byte 0 | bytes 4-7 / 1-7 |
//! |---|---|---|
//! | initiate download request | `001_ nn e s` (0x23/0x27/0x2B/0x2F expedited, 0x21 segmented) | data, or size (u32) |
//! | initiate download response | 0x60 | 0 |
//! | download segment request | `000 t nnn c` | 1-7: data, `nnn` bytes at the end unused |
//! | download segment response | `001 t 0000` | 0 |
//! | initiate upload request | 0x40 | 0 |
//! | initiate upload response | `010_ nn e s` (0x43/0x47/0x4B/0x4F expedited, 0x41 segmented) | data, or size |
//! | upload segment request | `011 t 0000` | 0 |
//! | upload segment response | `000 t nnn c` | 1-7: data |
//! | abort | 0x80 | abort code (u32) |
//!
//! `t` is the toggle bit (0 for the first segment, alternating), `c` marks the last segment,
//! `e` expedited, `s` size indicated. Both sides ignore frames on their COB-ID whose length is
//! not 8: they cannot be SDO frames, and the peer's timeout ends the transfer.

mod client;
mod server;

pub use client::{SdoClient, SdoEvent};
pub use server::{ObjectDictionary, SdoServer};

use crate::frame::CanFrame;

/// Default SDO timeout used by the start-up sequence, microseconds.
pub const DEFAULT_TIMEOUT_US: u64 = 100_000;

/// SDO abort codes (CiA 301 table "SDO abort codes"); anything else is kept as [`AbortCode::Other`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum AbortCode {
    /// 0x05030000 Toggle bit not alternated.
    #[error("toggle bit not alternated")]
    ToggleNotAlternated,
    /// 0x05040000 SDO protocol timed out.
    #[error("SDO protocol timed out")]
    Timeout,
    /// 0x05040001 Client/server command specifier not valid or unknown.
    #[error("command specifier not valid or unknown")]
    InvalidCommand,
    /// 0x05040002 Invalid block size (block mode only).
    #[error("invalid block size")]
    InvalidBlockSize,
    /// 0x05040003 Invalid sequence number (block mode only).
    #[error("invalid sequence number")]
    InvalidSequence,
    /// 0x05040004 CRC error (block mode only).
    #[error("CRC error")]
    CrcError,
    /// 0x05040005 Out of memory.
    #[error("out of memory")]
    OutOfMemory,
    /// 0x06010000 Unsupported access to an object.
    #[error("unsupported access to an object")]
    UnsupportedAccess,
    /// 0x06010001 Attempt to read a write only object.
    #[error("attempt to read a write-only object")]
    WriteOnly,
    /// 0x06010002 Attempt to write a read only object.
    #[error("attempt to write a read-only object")]
    ReadOnly,
    /// 0x06020000 Object does not exist in the object dictionary.
    #[error("object does not exist")]
    NoSuchObject,
    /// 0x06040041 Object cannot be mapped to the PDO.
    #[error("object cannot be mapped to the PDO")]
    NotMappable,
    /// 0x06040042 The number and length of the objects to be mapped would exceed PDO length.
    #[error("mapping would exceed the PDO length")]
    PdoTooLong,
    /// 0x06040043 General parameter incompatibility reason.
    #[error("general parameter incompatibility")]
    ParameterIncompatible,
    /// 0x06040047 General internal incompatibility in the device.
    #[error("general internal incompatibility in the device")]
    InternalIncompatible,
    /// 0x06060000 Access failed due to a hardware error.
    #[error("access failed due to a hardware error")]
    HardwareError,
    /// 0x06070010 Data type does not match, length of service parameter does not match.
    #[error("data type or length does not match")]
    LengthMismatch,
    /// 0x06070012 Data type does not match, length of service parameter too high.
    #[error("length of service parameter too high")]
    LengthTooHigh,
    /// 0x06070013 Data type does not match, length of service parameter too low.
    #[error("length of service parameter too low")]
    LengthTooLow,
    /// 0x06090011 Sub-index does not exist.
    #[error("sub-index does not exist")]
    NoSuchSubIndex,
    /// 0x06090030 Invalid value for parameter (download only).
    #[error("invalid value for parameter")]
    InvalidValue,
    /// 0x06090031 Value of parameter written too high.
    #[error("value written too high")]
    ValueTooHigh,
    /// 0x06090032 Value of parameter written too low.
    #[error("value written too low")]
    ValueTooLow,
    /// 0x06090036 Maximum value is less than minimum value.
    #[error("maximum value is less than minimum value")]
    MaxLessThanMin,
    /// 0x060A0023 Resource not available: SDO connection.
    #[error("resource not available: SDO connection")]
    ResourceNotAvailable,
    /// 0x08000000 General error.
    #[error("general error")]
    General,
    /// 0x08000020 Data cannot be transferred or stored to the application.
    #[error("data cannot be transferred or stored")]
    CannotStore,
    /// 0x08000021 ... because of local control.
    #[error("data cannot be stored because of local control")]
    CannotStoreLocalControl,
    /// 0x08000022 ... because of the present device state.
    #[error("data cannot be stored in the present device state")]
    CannotStoreDeviceState,
    /// 0x08000023 Object dictionary dynamic generation fails or no object dictionary is present.
    #[error("no object dictionary present")]
    NoObjectDictionary,
    /// 0x08000024 No data available.
    #[error("no data available")]
    NoData,
    /// Any other code.
    #[error("abort code {0:#010x}")]
    Other(u32),
}

const ABORT_TABLE: [(AbortCode, u32); 31] = [
    (AbortCode::ToggleNotAlternated, 0x0503_0000),
    (AbortCode::Timeout, 0x0504_0000),
    (AbortCode::InvalidCommand, 0x0504_0001),
    (AbortCode::InvalidBlockSize, 0x0504_0002),
    (AbortCode::InvalidSequence, 0x0504_0003),
    (AbortCode::CrcError, 0x0504_0004),
    (AbortCode::OutOfMemory, 0x0504_0005),
    (AbortCode::UnsupportedAccess, 0x0601_0000),
    (AbortCode::WriteOnly, 0x0601_0001),
    (AbortCode::ReadOnly, 0x0601_0002),
    (AbortCode::NoSuchObject, 0x0602_0000),
    (AbortCode::NotMappable, 0x0604_0041),
    (AbortCode::PdoTooLong, 0x0604_0042),
    (AbortCode::ParameterIncompatible, 0x0604_0043),
    (AbortCode::InternalIncompatible, 0x0604_0047),
    (AbortCode::HardwareError, 0x0606_0000),
    (AbortCode::LengthMismatch, 0x0607_0010),
    (AbortCode::LengthTooHigh, 0x0607_0012),
    (AbortCode::LengthTooLow, 0x0607_0013),
    (AbortCode::NoSuchSubIndex, 0x0609_0011),
    (AbortCode::InvalidValue, 0x0609_0030),
    (AbortCode::ValueTooHigh, 0x0609_0031),
    (AbortCode::ValueTooLow, 0x0609_0032),
    (AbortCode::MaxLessThanMin, 0x0609_0036),
    (AbortCode::ResourceNotAvailable, 0x060A_0023),
    (AbortCode::General, 0x0800_0000),
    (AbortCode::CannotStore, 0x0800_0020),
    (AbortCode::CannotStoreLocalControl, 0x0800_0021),
    (AbortCode::CannotStoreDeviceState, 0x0800_0022),
    (AbortCode::NoObjectDictionary, 0x0800_0023),
    (AbortCode::NoData, 0x0800_0024),
];

impl AbortCode {
    /// The 32-bit code as sent on the wire.
    pub fn code(self) -> u32 {
        if let AbortCode::Other(c) = self {
            return c;
        }
        ABORT_TABLE
            .iter()
            .find(|(a, _)| *a == self)
            .map_or(0x0800_0000, |(_, c)| *c)
    }

    /// The typed code for a wire value; unknown values become [`AbortCode::Other`] (a known
    /// value is never represented as `Other`).
    pub fn from_code(code: u32) -> Self {
        ABORT_TABLE
            .iter()
            .find(|(_, c)| *c == code)
            .map_or(AbortCode::Other(code), |(a, _)| *a)
    }
}

/// Why an SDO transfer (client side) did not complete.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SdoError {
    /// The server aborted the transfer.
    #[error("SDO abort {:#010x} on {index:#06x}:{sub}: {code}", .code.code())]
    Abort {
        /// Object index of the transfer.
        index: u16,
        /// Sub-index of the transfer.
        sub: u8,
        /// The server's reason.
        code: AbortCode,
    },
    /// No response within the timeout; the client sent abort 0x05040000.
    #[error("SDO timeout on {index:#06x}:{sub}")]
    Timeout {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// A segment response carried the wrong toggle bit; the client sent abort 0x05030000.
    #[error("SDO toggle bit error on {index:#06x}:{sub}")]
    ToggleMismatch {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// The server answered with a command that does not fit the transfer (or for another object);
    /// the client sent abort 0x05040001.
    #[error("unexpected SDO response {command:#04x} on {index:#06x}:{sub}")]
    UnexpectedResponse {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Byte 0 of the response.
        command: u8,
    },
    /// The uploaded data do not fit the client's buffer; the client sent abort 0x05040005.
    #[error("SDO upload of {index:#06x}:{sub} exceeds the {capacity}-byte buffer")]
    BufferTooSmall {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Capacity of the client's buffer.
        capacity: usize,
    },
    /// The upload ended with fewer or more bytes than its indicated size; the client sent abort
    /// 0x06070010.
    #[error("SDO upload of {index:#06x}:{sub}: size {indicated} indicated, {received} received")]
    SizeMismatch {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Size the server announced.
        indicated: usize,
        /// Bytes received.
        received: usize,
    },
    /// A transfer was requested while another one is in progress.
    #[error("SDO client busy")]
    Busy,
    /// A download with no data, or with more than the client's buffer holds.
    #[error("SDO download of {len} bytes not possible (1..={capacity})")]
    BadDownloadLength {
        /// Requested length.
        len: usize,
        /// Capacity of the client's buffer.
        capacity: usize,
    },
}

/// Command bytes and field helpers shared by client and server.
pub(crate) mod wire {
    use crate::frame::CanFrame;

    pub const CCS_DOWNLOAD_SEGMENT: u8 = 0;
    pub const CCS_INITIATE_DOWNLOAD: u8 = 1;
    pub const CCS_INITIATE_UPLOAD: u8 = 2;
    pub const CCS_UPLOAD_SEGMENT: u8 = 3;
    pub const CS_ABORT: u8 = 4;

    pub const SCS_UPLOAD_SEGMENT: u8 = 0;
    pub const SCS_DOWNLOAD_SEGMENT: u8 = 1;
    pub const SCS_INITIATE_UPLOAD: u8 = 2;
    pub const SCS_INITIATE_DOWNLOAD: u8 = 3;

    /// Bit 4: toggle.
    pub const TOGGLE: u8 = 0x10;

    /// The 8 bytes of an SDO frame, or `None` when the length is not 8.
    pub fn payload(frame: &CanFrame) -> Option<[u8; 8]> {
        (frame.dlc() == 8).then(|| frame.padded())
    }

    pub fn mux(d: &[u8; 8]) -> (u16, u8) {
        (u16::from_le_bytes([d[1], d[2]]), d[3])
    }

    pub fn with_mux(command: u8, index: u16, sub: u8, tail: [u8; 4]) -> [u8; 8] {
        let i = index.to_le_bytes();
        [command, i[0], i[1], sub, tail[0], tail[1], tail[2], tail[3]]
    }

    pub fn u32_tail(d: &[u8; 8]) -> u32 {
        u32::from_le_bytes([d[4], d[5], d[6], d[7]])
    }

    /// Copies up to 7 segment bytes starting at `from` of `src` into a segment frame payload
    /// with the given toggle and last flag; returns the payload and the bytes taken.
    pub fn segment(toggle: bool, src: &[u8], from: usize, base: u8) -> ([u8; 8], usize) {
        let rest = src.get(from..).unwrap_or(&[]);
        let n = rest.len().min(7);
        let last = n == rest.len();
        let mut d = [0u8; 8];
        for (dst, s) in d.iter_mut().skip(1).zip(rest.iter().take(n)) {
            *dst = *s;
        }
        d[0] = base | if toggle { TOGGLE } else { 0 } | (((7 - n) as u8) << 1) | u8::from(last);
        (d, n)
    }
}

/// Builds an abort frame on COB-ID `id`.
pub(crate) fn abort_frame(id: u16, index: u16, sub: u8, code: AbortCode) -> CanFrame {
    CanFrame::build(
        id,
        wire::with_mux(0x80, index, sub, code.code().to_le_bytes()),
        8,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn abort_codes_round_trip_through_their_wire_value() {
        for (a, c) in ABORT_TABLE {
            assert_eq!(a.code(), c);
            assert_eq!(AbortCode::from_code(c), a);
        }
        assert_eq!(
            AbortCode::from_code(0x1234_5678),
            AbortCode::Other(0x1234_5678)
        );
        assert_eq!(AbortCode::Other(0x1234_5678).code(), 0x1234_5678);
    }

    #[test]
    fn abort_frame_layout_is_80_index_sub_code() {
        let f = abort_frame(0x605, 0x6060, 0, AbortCode::NoSuchObject);
        assert_eq!(f.data(), &[0x80, 0x60, 0x60, 0x00, 0x00, 0x00, 0x02, 0x06]);
    }
}
