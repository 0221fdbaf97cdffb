//! The one error type of the real-time path.

/// Why a send or receive failed. `Copy`, allocation-free, with structured fields.
///
/// Two kinds: *reports* ([`Overrun`](BusError::Overrun), [`Invalid`](BusError::Invalid),
/// [`TxFull`](BusError::TxFull), [`Undelivered`](BusError::Undelivered)) say that something was lost or dropped; the bus keeps
/// working and the next call continues. *Persistent* errors ([`Closed`](BusError::Closed),
/// [`Io`](BusError::Io)) mean the bus is unusable until it is reopened. See
/// [`BusError::is_report`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, thiserror::Error)]
pub enum BusError {
    /// The bus is gone (interface down, endpoint shut down).
    #[error("the CAN bus is closed")]
    Closed,
    /// Frames were lost before this endpoint read them (receive queue overflow). The frame
    /// that revealed the gap is not lost: the next receive returns it.
    #[error("receive overrun: {lost} frame(s) lost")]
    Overrun {
        /// How many frames were lost (as far as the bus can tell).
        lost: u64,
    },
    /// The transmit queue is full (socket buffer, or no free shared-memory chunk); the frame
    /// was not sent.
    #[error("transmit queue full: frame not sent")]
    TxFull,
    /// The shared-memory bus could not deliver the frame to every endpoint (a broken or
    /// corrupted connection, e.g. to a peer that died mid-write); others may have it.
    #[error("frame not delivered to every endpoint")]
    Undelivered,
    /// A malformed frame arrived (bad length, id above 0x7FF, wrong wire version, or a frame
    /// kind this bus does not carry: extended, remote, error, FD); it was counted and dropped.
    #[error("malformed CAN frame dropped")]
    Invalid,
    /// The operating system reported an error (`errno`).
    #[error("CAN I/O error (os error {errno})")]
    Io {
        /// The `errno` value.
        errno: i32,
    },
}

impl BusError {
    /// True for errors that only report a loss or a dropped frame: the bus still works, call
    /// again. False for [`Closed`](BusError::Closed) and [`Io`](BusError::Io). RT-safe.
    pub const fn is_report(&self) -> bool {
        matches!(
            self,
            BusError::Overrun { .. } | BusError::TxFull | BusError::Undelivered | BusError::Invalid
        )
    }
}
