//! A Linux SocketCAN raw socket as a [`CanBus`]: real hardware (`can0`) or a virtual bus
//! (`vcan0`).
//!
//! Classic frames with 11-bit identifiers only: extended, remote and FD frames that arrive are
//! counted and reported as [`BusError::Invalid`]. The socket subscribes to the controller's
//! error frames of [`ERROR_CLASSES`] (bus-off, error warning and passive, no acknowledgement,
//! transmit timeout, transceiver, restarted): each is reported as a [`BusError::Controller`]
//! saying what the controller saw, so that a stopped arm's log says "bus-off" rather than only
//! that feedback went stale. Protocol and bus errors, which a noisy bus raises on every frame,
//! and lost arbitration, normal on a shared bus, are not subscribed for themselves (a frame
//! that also carries a subscribed class, as many drivers send a missing ACK, still arrives). The kernel does not loop an
//! endpoint's own frames back to its own socket (`CAN_RAW_RECV_OWN_MSGS` off), while other
//! sockets on the same interface see them, which is the bus behaviour of the trait.
//!
//! Kernels without CAN support (no `AF_CAN`, as on the development VMs) make
//! [`SocketCanBus::open`] fail with a [`SocketCanOpenError`] naming the interface.

use core::time::Duration;
use std::io;
use std::os::fd::AsRawFd;
use std::time::Instant;

use socketcan::{CanDataFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions, StandardId};

use crate::{BusError, BusStats, CanBus, CanFrame, ControllerReport};

/// Error classes the socket subscribes to (`CAN_RAW_ERR_FILTER`, `linux/can/error.h`).
pub const ERROR_CLASSES: u32 = libc::CAN_ERR_TX_TIMEOUT
    | libc::CAN_ERR_CRTL
    | libc::CAN_ERR_TRX
    | libc::CAN_ERR_ACK
    | libc::CAN_ERR_BUSOFF
    | libc::CAN_ERR_RESTARTED;

/// What a received raw frame is: a data frame this bus carries, a controller's error report,
/// or a frame kind it does not carry (`None`). Pure, RT-safe.
pub fn classify(can_id: u32, dlc: u8, data: [u8; 8]) -> Result<CanFrame, Option<ControllerReport>> {
    if can_id & libc::CAN_ERR_FLAG != 0 {
        return Err(Some(ControllerReport {
            classes: can_id & libc::CAN_ERR_MASK,
            controller: data[1],
            counters: [data[6], data[7]],
        }));
    }
    if can_id & (libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG) != 0 {
        return Err(None);
    }
    CanFrame::from_raw(can_id, dlc, data).map_err(|_| None)
}

/// Why a SocketCAN interface could not be opened; names the interface.
#[derive(Debug, thiserror::Error)]
#[error("cannot open CAN interface {iface:?}: {source}{}", hint(.source))]
pub struct SocketCanOpenError {
    /// The interface name that was asked for.
    pub iface: String,
    /// What the kernel said.
    #[source]
    pub source: io::Error,
}

fn hint(e: &io::Error) -> &'static str {
    match e.raw_os_error() {
        Some(libc::EAFNOSUPPORT) => " (this kernel has no CAN support: AF_CAN is missing)",
        Some(libc::ENODEV) => {
            " (no such network interface; for a virtual bus: ip link add dev vcan0 type vcan && ip link set up vcan0)"
        }
        _ => "",
    }
}

impl SocketCanOpenError {
    /// The `errno` of the failure, if the kernel gave one (`EAFNOSUPPORT`, `ENODEV`, ...).
    pub fn errno(&self) -> Option<i32> {
        self.source.raw_os_error()
    }
}

/// One raw CAN socket bound to an interface.
#[derive(Debug)]
pub struct SocketCanBus {
    socket: CanSocket,
    iface: String,
    stats: BusStats,
}

fn io_error(e: &io::Error) -> BusError {
    match e.raw_os_error() {
        Some(libc::EAGAIN | libc::ENOBUFS) => BusError::TxFull,
        Some(libc::ENETDOWN | libc::ENODEV | libc::ENXIO) => BusError::Closed,
        Some(errno) => BusError::Io { errno },
        None if e.kind() == io::ErrorKind::UnexpectedEof => BusError::Closed,
        None => BusError::Io { errno: 0 },
    }
}

impl SocketCanBus {
    /// Opens a raw socket on `iface` (e.g. `"vcan0"`), non-blocking, all identifiers accepted,
    /// the error frames of [`ERROR_CLASSES`] subscribed. Not RT-safe (start-up).
    pub fn open(iface: &str) -> Result<Self, SocketCanOpenError> {
        let err = |source| SocketCanOpenError {
            iface: iface.to_owned(),
            source,
        };
        let socket = CanSocket::open(iface).map_err(err)?;
        socket.set_nonblocking(true).map_err(err)?;
        socket.set_error_filter(ERROR_CLASSES).map_err(err)?;
        Ok(Self {
            socket,
            iface: iface.to_owned(),
            stats: BusStats::default(),
        })
    }

    /// The interface this socket is bound to.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// What this endpoint has done so far. RT-safe.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// One non-blocking read: `Ok(None)` when the socket queue is empty.
    fn read_now(&mut self) -> Result<Option<CanFrame>, BusError> {
        let raw = match self.socket.read_raw_frame() {
            Ok(raw) => raw,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => return Ok(None),
            Err(e) => return Err(io_error(&e)),
        };
        match classify(raw.can_id, raw.can_dlc, raw.data) {
            Ok(frame) => {
                self.stats.received += 1;
                Ok(Some(frame))
            }
            Err(Some(report)) => {
                self.stats.error_frames += 1;
                Err(BusError::Controller(report))
            }
            Err(None) => {
                self.stats.invalid += 1;
                Err(BusError::Invalid)
            }
        }
    }

    /// Waits until the socket is readable or `timeout` passes; true when readable.
    fn wait_readable(&self, timeout: Duration) -> Result<bool, BusError> {
        let mut pfd = libc::pollfd {
            fd: self.socket.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // Round up so that a sub-millisecond wait does not become a busy poll.
        let ms = timeout.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
        // SAFETY: `pfd` is a valid pollfd for the duration of the call; nfds = 1 matches it.
        let n = unsafe { libc::poll(&mut pfd, 1, ms) };
        if n < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                return Ok(false);
            }
            return Err(io_error(&e));
        }
        Ok(n > 0)
    }
}

impl CanBus for SocketCanBus {
    /// Writes the frame to the socket (one non-blocking system call, no allocation).
    /// A full transmit queue gives [`BusError::TxFull`].
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let out = StandardId::new(frame.id()).and_then(|id| CanDataFrame::new(id, frame.data()));
        let Some(out) = out else {
            // Unreachable: a CanFrame always has an 11-bit id and at most 8 bytes.
            return Err(BusError::Invalid);
        };
        match self.socket.write_frame(&out) {
            Ok(()) => {
                self.stats.sent += 1;
                Ok(())
            }
            Err(e) => {
                self.stats.send_failed += 1;
                Err(io_error(&e))
            }
        }
    }

    /// The next frame: with `Duration::ZERO` one non-blocking read; otherwise `poll(2)` until
    /// the deadline.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        if let Some(frame) = self.read_now()? {
            return Ok(Some(frame));
        }
        if timeout.is_zero() {
            return Ok(None);
        }
        let start = Instant::now();
        loop {
            let waited = start.elapsed();
            if waited >= timeout {
                return Ok(None);
            }
            if self.wait_readable(timeout - waited)?
                && let Some(frame) = self.read_now()?
            {
                return Ok(Some(frame));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_interface_is_a_clean_error_naming_it() {
        // On kernels without CAN: EAFNOSUPPORT or ENODEV; either way no panic, and the message
        // names the interface.
        let Err(e) = SocketCanBus::open("sono-no-such0") else {
            panic!("an interface that does not exist opened");
        };
        assert!(e.to_string().contains("\"sono-no-such0\""), "{e}");
        assert!(
            matches!(e.errno(), Some(libc::ENODEV | libc::EAFNOSUPPORT)),
            "{e} ({:?})",
            e.errno()
        );
    }

    #[test]
    fn error_frames_are_controller_reports_and_other_kinds_invalid() {
        // A bus-off as the kernel sends it (CAN_ERR_BUSOFF | CAN_ERR_CNT, counters in 6..8).
        let busoff = libc::CAN_ERR_FLAG | libc::CAN_ERR_BUSOFF | libc::CAN_ERR_CNT;
        let Err(Some(report)) = classify(busoff, 8, [0, 0, 0, 0, 0, 0, 255, 0]) else {
            panic!("not a report");
        };
        assert_eq!(report.classes, 0x240);
        assert!(report.bus_off());
        assert!(report.to_string().starts_with("bus-off"), "{report}");
        assert!(BusError::Controller(report).is_report());
        // Error passive on both sides, with the counters.
        let passive = libc::CAN_ERR_FLAG | libc::CAN_ERR_CRTL | libc::CAN_ERR_CNT;
        let Err(Some(report)) = classify(passive, 8, [0, 0x30, 0, 0, 0, 0, 128, 130]) else {
            panic!("not a report");
        };
        assert_eq!(
            BusError::Controller(report).to_string(),
            "CAN controller: transmit error passive, receive error passive (error counters: \
             transmit 128, receive 130)"
        );
        // A status byte of unknown bits still names the class.
        let Err(Some(report)) = classify(
            libc::CAN_ERR_FLAG | libc::CAN_ERR_CRTL,
            8,
            [0, 0x80, 0, 0, 0, 0, 0, 0],
        ) else {
            panic!("not a report");
        };
        assert_eq!(report.to_string(), "controller problem");
        let ack = libc::CAN_ERR_FLAG | libc::CAN_ERR_ACK;
        let Err(Some(report)) = classify(ack, 8, [0; 8]) else {
            panic!("not a report");
        };
        assert!(
            report.to_string().contains("no acknowledgement"),
            "{report}"
        );
        // Only the error counters: still says what it is.
        let Err(Some(report)) = classify(libc::CAN_ERR_FLAG | libc::CAN_ERR_CNT, 8, [0; 8]) else {
            panic!("not a report");
        };
        assert_eq!(
            report.to_string(),
            "error frame, classes 0x200 (error counters: transmit 0, receive 0)"
        );
        // Extended and remote frames are not carried; a data frame passes.
        assert_eq!(classify(libc::CAN_EFF_FLAG | 0x123, 0, [0; 8]), Err(None));
        assert_eq!(classify(libc::CAN_RTR_FLAG | 0x123, 0, [0; 8]), Err(None));
        assert_eq!(classify(0x123, 9, [0; 8]), Err(None));
        assert_eq!(
            classify(0x181, 2, [1, 2, 0, 0, 0, 0, 0, 0]),
            Ok(CanFrame::new(0x181, &[1, 2]).unwrap())
        );
    }

    #[test]
    fn os_errors_map_to_bus_errors() {
        assert_eq!(
            io_error(&io::Error::from_raw_os_error(libc::ENOBUFS)),
            BusError::TxFull
        );
        assert_eq!(
            io_error(&io::Error::from_raw_os_error(libc::ENETDOWN)),
            BusError::Closed
        );
        assert_eq!(
            io_error(&io::Error::from_raw_os_error(libc::EIO)),
            BusError::Io { errno: libc::EIO }
        );
    }
}
