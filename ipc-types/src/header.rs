//! The header every message starts with.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::ValidationError;

/// Version of the wire layout. Bump it on any change to any message's layout or meaning; a
/// receiver rejects every message whose header carries another version.
pub const WIRE_VERSION: u32 = 3;

/// Common header of every message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::Header")]
pub struct Header {
    /// [`WIRE_VERSION`] of the sender.
    pub wire_version: u32,
    /// Reserved, zero. Keeps `seq` 8-byte aligned without implicit padding.
    pub reserved: u32,
    /// Sender's sequence number, incremented per message on this service.
    pub seq: u64,
    /// When the sender produced the message, `CLOCK_MONOTONIC` nanoseconds.
    pub stamp_ns: u64,
}

impl Header {
    /// A header of the current wire version.
    pub const fn new(seq: u64, stamp_ns: u64) -> Self {
        Self {
            wire_version: WIRE_VERSION,
            reserved: 0,
            seq,
            stamp_ns,
        }
    }

    /// Checks the wire version.
    pub fn validate(&self) -> Result<(), ValidationError> {
        if self.wire_version != WIRE_VERSION {
            return Err(ValidationError::WrongVersion {
                expected: WIRE_VERSION,
                got: self.wire_version,
            });
        }
        Ok(())
    }

    /// Checks that the message is at most `max_age_ns` old at `now_ns` (and not from the future
    /// by more than the same margin, which means a clock or sender bug).
    pub fn check_age(&self, now_ns: u64, max_age_ns: u64) -> Result<(), ValidationError> {
        let age_ns = now_ns as i128 - self.stamp_ns as i128;
        if age_ns > max_age_ns as i128 || age_ns < -(max_age_ns as i128) {
            return Err(ValidationError::Stale {
                age_ns: age_ns.clamp(i64::MIN as i128, i64::MAX as i128) as i64,
                max_age_ns,
            });
        }
        Ok(())
    }
}
