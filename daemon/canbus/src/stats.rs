//! Counters every bus endpoint keeps.

/// What an endpoint has done since it was opened. Plain counters, read with `stats()`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames sent.
    pub sent: u64,
    /// Valid frames received (delivered to the caller).
    pub received: u64,
    /// Malformed frames counted and dropped.
    pub invalid: u64,
    /// The endpoint's own frames seen on the bus and skipped (shared-memory bus only).
    pub own_skipped: u64,
    /// Frames known to be lost before they were read (receive overrun).
    pub lost: u64,
    /// Overrun events reported (each `BusError::Overrun`).
    pub overruns: u64,
    /// Sends that failed (`TxFull` or `Undelivered`).
    pub send_failed: u64,
    /// Error frames of the CAN controller (SocketCAN only; each a `BusError::Controller`).
    pub error_frames: u64,
}
