//! Wire messages between the sono processes (see `DESIGN.md`, "Message types").
//!
//! Every message is `#[repr(C)]`, fixed size and [`ZeroCopySend`], so iceoryx2 can place it in
//! shared memory and hand the same bytes to every subscriber without copying. Fields carry their
//! SI unit in the name (`force_n`, `pos_m`, `stamp_ns`); times are `CLOCK_MONOTONIC` nanoseconds.
//!
//! Whatever arrives over IPC is untrusted: enums travel as `u32` codes and flags as `u32`, never
//! as Rust `enum`/`bool` (an out-of-range byte pattern would be undefined behaviour), and each
//! incoming type has a `validate` function that returns a typed [`ValidationError`].
//!
//! This crate depends on nothing heavy; the transport lives in `sono-ipc`.

mod command;
mod fixed_str;
mod frame;
mod header;
pub mod layout;
mod quality;
mod robot_state;
mod scan;
pub mod topics;
mod validate;

pub use command::{CommandKind, ControlCommand, MIN_MOVE_SPEED_M_S, ProbeTarget, TargetLimits};
pub use fixed_str::FixedStr;
pub use frame::{
    CAN_BATCH_FRAMES, CAN_BUSES, CanWireBatch, CanWireFrame, FRAME_MAX_SIDE, FRAME_PIXEL_CAPACITY,
    FRAME_STATE_MAX_GAP_NS, FrameSource, UsFrame,
};
pub use header::{Header, WIRE_VERSION};
pub use quality::{QUALITY_CLASSES, QualityMethod, QualityScore};
pub use robot_state::{
    ContactPhase, ControlMode, FAULT_BITS, LoopStats, MAX_JOINTS, Percentiles, REJECT_REASONS,
    RejectReason, RobotState, SensorAxes,
};
pub use scan::{
    DEMOS_CSV_BYTES, PriorKind, ScanCommand, ScanCommandKind, ScanState, ScanStatus, SearchVars,
    capture_reply,
};
pub use topics::{Namespace, NamespaceError, Qos, Topic};
pub use validate::ValidationError;

/// Re-exported so that users of the messages need no direct dependency on iceoryx2's crates.
pub use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// A message that can travel over a sono IPC service.
pub trait Message: ZeroCopySend + core::fmt::Debug + Send + 'static {
    /// The common header (version, sequence number, stamp).
    fn header(&self) -> &Header;
}

/// Marker for messages made only of integers, floats and arrays of them (no `bool`, `enum`,
/// reference or implicit padding), so that any initialized bytes form a valid value.
///
/// # Safety
/// Implement only for `#[repr(C)]` types whose every field is itself `PlainData`-like (integers,
/// floats, arrays and structs of them) and that have no padding bytes. Publishers rely on it to
/// write large messages in place in shared memory that still holds an older sample.
pub unsafe trait PlainData: Message {}

// SAFETY: each listed type is repr(C), built only of u8/u32/u64/f64, arrays of them, and
// structs of them (Header, Percentiles, LoopStats, FixedStr, RobotState), with explicit
// `reserved` fields where alignment would otherwise insert padding (checked by a test).
unsafe impl PlainData for RobotState {}
// SAFETY: as above.
unsafe impl PlainData for ProbeTarget {}
// SAFETY: as above.
unsafe impl PlainData for ControlCommand {}
// SAFETY: as above.
unsafe impl PlainData for UsFrame {}
// SAFETY: as above.
unsafe impl PlainData for QualityScore {}
// SAFETY: as above.
unsafe impl PlainData for ScanCommand {}
// SAFETY: as above.
unsafe impl PlainData for ScanStatus {}
// SAFETY: as above.
unsafe impl PlainData for CanWireFrame {}
// SAFETY: as above.
unsafe impl PlainData for CanWireBatch {}

/// A `u32` code on the wire that maps to a Rust enum; decoding an unknown code is an error, never UB.
pub trait WireEnum: Sized + Copy {
    /// Decodes a wire code.
    fn from_code(code: u32) -> Option<Self>;
    /// The wire code of this value.
    fn code(self) -> u32;
}

/// Declares a `#[repr(u32)]` enum with explicit codes and its [`WireEnum`] impl.
macro_rules! wire_enum {
    ($(#[$meta:meta])* pub enum $name:ident { $($(#[$vmeta:meta])* $variant:ident = $code:expr),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum $name { $($(#[$vmeta])* $variant = $code),+ }

        impl $crate::WireEnum for $name {
            fn from_code(code: u32) -> Option<Self> {
                match code { $($code => Some(Self::$variant),)+ _ => None }
            }
            fn code(self) -> u32 { self as u32 }
        }

        impl $name {
            /// Every variant, in code order.
            pub const ALL: &'static [Self] = &[$(Self::$variant),+];
        }
    };
}
pub(crate) use wire_enum;

#[cfg(test)]
mod tests;
