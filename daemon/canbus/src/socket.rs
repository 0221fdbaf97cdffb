//! A Linux SocketCAN raw socket as a [`CanBus`]: real hardware (`can0`) or a virtual bus
//! (`vcan0`).
//!
//! Classic frames with 11-bit identifiers only: extended, remote, error and FD frames that
//! arrive are counted and reported as [`BusError::Invalid`]. The kernel does not loop an
//! endpoint's own frames back to its own socket (`CAN_RAW_RECV_OWN_MSGS` off), while other
//! sockets on the same interface see them, which is the bus behaviour of the trait.
//!
//! Kernels without CAN support (no `AF_CAN`, as on the development VMs) make
//! [`SocketCanBus::open`] fail with a [`SocketCanOpenError`] naming the interface.

use core::time::Duration;
use std::io;
use std::os::fd::AsRawFd;
use std::time::Instant;

use socketcan::{CanDataFrame, CanSocket, EmbeddedFrame, Socket, StandardId};

use crate::{BusError, BusStats, CanBus, CanFrame};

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
    /// no error frames. Not RT-safe (start-up).
    pub fn open(iface: &str) -> Result<Self, SocketCanOpenError> {
        let err = |source| SocketCanOpenError {
            iface: iface.to_owned(),
            source,
        };
        let socket = CanSocket::open(iface).map_err(err)?;
        socket.set_nonblocking(true).map_err(err)?;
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
        let flags = libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG | libc::CAN_ERR_FLAG;
        let frame = if raw.can_id & flags != 0 {
            None
        } else {
            CanFrame::from_raw(raw.can_id, raw.can_dlc, raw.data).ok()
        };
        match frame {
            Some(frame) => {
                self.stats.received += 1;
                Ok(Some(frame))
            }
            None => {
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
