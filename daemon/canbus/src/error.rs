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
    /// kind this bus does not carry: extended, remote, FD); it was counted and dropped.
    #[error("malformed CAN frame dropped")]
    Invalid,
    /// The CAN controller reported a problem in an error frame (SocketCAN: bus-off, error
    /// passive, no acknowledgement, ...; see [`ControllerReport`]). The bus may recover by
    /// itself (the interface's `restart-ms`); what it cost shows as missing frames.
    #[error("CAN controller: {0}")]
    Controller(ControllerReport),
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
            BusError::Overrun { .. }
                | BusError::TxFull
                | BusError::Undelivered
                | BusError::Invalid
                | BusError::Controller(_)
        )
    }
}

/// What a Linux CAN error frame says (`linux/can/error.h`): its error classes (the identifier's
/// low bits) and, for a controller problem, the controller's status byte (`data[1]`). Plain
/// numbers, decoded into words only when displayed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ControllerReport {
    /// Error classes (`CAN_ERR_TX_TIMEOUT` 0x001 ... `CAN_ERR_CNT` 0x200).
    pub classes: u32,
    /// Controller status (`CAN_ERR_CRTL_*`), meaningful with class `CAN_ERR_CRTL` (0x004).
    pub controller: u8,
    /// Transmit and receive error counters (`data[6]`, `data[7]`), meaningful with class
    /// `CAN_ERR_CNT` (0x200).
    pub counters: [u8; 2],
}

impl ControllerReport {
    /// The controller left the bus (bus-off): nothing is sent or received until it restarts.
    pub const fn bus_off(&self) -> bool {
        self.classes & libc::CAN_ERR_BUSOFF != 0
    }
}

/// `linux/can/error.h` error classes (the identifier's bits) and their meaning, most severe first.
const CLASSES: [(u32, &str); 9] = [
    (
        libc::CAN_ERR_BUSOFF,
        "bus-off (too many errors: the controller left the bus)",
    ),
    (
        libc::CAN_ERR_ACK,
        "no acknowledgement (no other node took the frame: cable, termination, or every node off)",
    ),
    (libc::CAN_ERR_TX_TIMEOUT, "transmit timeout"),
    (libc::CAN_ERR_TRX, "transceiver problem"),
    (libc::CAN_ERR_PROT, "protocol violation"),
    (libc::CAN_ERR_BUSERROR, "bus error"),
    (libc::CAN_ERR_LOSTARB, "lost arbitration"),
    (libc::CAN_ERR_RESTARTED, "restarted after bus-off"),
    (libc::CAN_ERR_CRTL, "controller problem"),
];

/// `CAN_ERR_CRTL_*` status bits.
const CONTROLLER: [(u8, &str); 7] = [
    (
        libc::CAN_ERR_CRTL_TX_PASSIVE as u8,
        "transmit error passive",
    ),
    (libc::CAN_ERR_CRTL_RX_PASSIVE as u8, "receive error passive"),
    (
        libc::CAN_ERR_CRTL_TX_WARNING as u8,
        "transmit error warning",
    ),
    (libc::CAN_ERR_CRTL_RX_WARNING as u8, "receive error warning"),
    (
        libc::CAN_ERR_CRTL_TX_OVERFLOW as u8,
        "transmit buffer overflow",
    ),
    (
        libc::CAN_ERR_CRTL_RX_OVERFLOW as u8,
        "receive buffer overflow",
    ),
    (libc::CAN_ERR_CRTL_ACTIVE as u8, "back to error active"),
];

impl core::fmt::Display for ControllerReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let mut first = true;
        let mut item = |f: &mut core::fmt::Formatter<'_>, text: &str| {
            let sep = if first { "" } else { ", " };
            first = false;
            write!(f, "{sep}{text}")
        };
        for (bit, text) in CLASSES {
            if self.classes & bit == 0 {
                continue;
            }
            let known = CONTROLLER
                .iter()
                .any(|(cbit, _)| self.controller & cbit != 0);
            if bit == libc::CAN_ERR_CRTL && known {
                for (cbit, ctext) in CONTROLLER {
                    if self.controller & cbit != 0 {
                        item(f, ctext)?;
                    }
                }
            } else {
                item(f, text)?;
            }
        }
        if first {
            write!(f, "error frame, classes {:#05x}", self.classes)?;
        }
        if self.classes & libc::CAN_ERR_CNT != 0 {
            let [tx, rx] = self.counters;
            write!(f, " (error counters: transmit {tx}, receive {rx})")?;
        }
        Ok(())
    }
}
