//! Error types shared by the codecs: building frames and decoding them.
//!
//! State machines have their own error enums next to them (`SdoError`, `StartupError`, ...);
//! everything here is `Copy` and carries the identifiers needed to act on it without a log line.

use thiserror::Error;

/// A [`CanFrame`](crate::CanFrame) or [`NodeId`](crate::NodeId) could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FrameError {
    /// The identifier does not fit in 11 bits (extended frames are not used on this bus).
    #[error("CAN id {id:#x} does not fit in 11 bits")]
    IdOutOfRange {
        /// The rejected identifier.
        id: u32,
    },
    /// More than 8 data bytes.
    #[error("CAN data length {len} exceeds 8 bytes")]
    TooLong {
        /// The rejected length.
        len: usize,
    },
    /// A CANopen node id must be 1..=127.
    #[error("node id {id} is outside 1..=127")]
    BadNodeId {
        /// The rejected node id.
        id: u8,
    },
}

/// A received frame could not be decoded as the message its COB-ID says it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// The data length does not match the layout.
    #[error("frame {cob_id:#05x}: expected {expected} data bytes, got {got}")]
    BadLength {
        /// COB-ID of the frame.
        cob_id: u16,
        /// Length the layout needs.
        expected: u8,
        /// Length received.
        got: u8,
    },
    /// The COB-ID is not the one this decoder handles.
    #[error("frame {cob_id:#05x} is not a {expected} frame")]
    WrongCobId {
        /// COB-ID of the frame.
        cob_id: u16,
        /// What the decoder expected, e.g. "TPDO1".
        expected: &'static str,
    },
    /// The NMT command specifier is none of the five CiA 301 commands.
    #[error("NMT command specifier {byte:#04x} is unknown")]
    UnknownNmtCommand {
        /// The command byte.
        byte: u8,
    },
    /// The NMT frame addresses a node id above 127.
    #[error("NMT frame addresses node {byte}, outside 0..=127")]
    BadNmtTarget {
        /// The node byte.
        byte: u8,
    },
    /// A heartbeat carried a state byte that is not boot-up, stopped, operational or pre-op.
    #[error("heartbeat of node {node}: state byte {byte:#04x} is unknown")]
    UnknownNmtState {
        /// Node that sent it.
        node: u8,
        /// The state byte (bit 7 masked off).
        byte: u8,
    },
    /// A field holds a value the layout does not define (e.g. an unknown sensor command).
    #[error("frame {cob_id:#05x}: byte {offset} holds undefined value {value:#04x}")]
    BadValue {
        /// COB-ID of the frame.
        cob_id: u16,
        /// Byte offset of the field.
        offset: u8,
        /// The value found.
        value: u8,
    },
}
