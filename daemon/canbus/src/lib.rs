//! The narrow CAN bus trait of the controller and its implementations.
//!
//! - [`CanBus`]: send one frame, receive the next one with a timeout. Everything that talks CAN
//!   (the controller, the HIL drives, tools) codes against this trait only.
//! - [`ShmBus`]: the user-space shared-memory buses over iceoryx2, for the HIL world: one
//!   service per direction for every bus of the plan, one sample per sender and cycle (the
//!   master's frames to the devices, the devices' frames to everyone). Polls and batched sends are RT-safe after
//!   open; a flush too, except for one small allocation inside iceoryx2 0.10's loan (see
//!   [`shm`]).
//! - [`SocketCanBus`]: a Linux SocketCAN raw socket (real hardware or vcan), 11-bit frames only.
//! - [`Router`]: several buses (a bus plan) behind one [`CanBus`], each frame on its node's bus.
//! - [`MemoryHub`] / [`MemoryBus`]: an in-process bus for unit tests and in-process simulation
//!   (uses a mutex; not for the real-time loop).
//! - [`conformance`]: the one test suite every implementation passes (STYLE.md #6).
//!
//! All buses behave like a classic CAN bus seen from one controller: an endpoint receives the
//! frames of every other endpoint, never its own, in send order per sender, and nothing that was
//! sent before it joined.

#![cfg_attr(not(test), deny(clippy::unwrap_used))]

use core::time::Duration;

pub mod capture;
pub mod conformance;
mod error;
mod memory;
mod router;
pub mod shm;
mod socket;
mod stats;
pub mod wire;

pub use error::{BusError, ControllerReport};
pub use memory::{DEFAULT_CAPACITY, MemoryBus, MemoryHub};
pub use router::{Route, RouteTable, Router};
pub use shm::{RX_QUEUE_BATCHES, ShmBus, Side, TRACKED_SENDERS};
pub use socket::{SocketCanBus, SocketCanOpenError};
pub use sono_canopen::CanFrame;
pub use stats::BusStats;

/// A CAN bus as one endpoint (controller) sees it.
///
/// Implementations deliver the frames of every other endpoint on the bus, in send order per
/// sender, never the endpoint's own frames and never frames sent before the endpoint existed.
/// Errors are [`BusError`]s; see there which ones are reports (call again) and which are
/// persistent.
pub trait CanBus: Send {
    /// Sends one frame (or, on a batching bus, queues it for the next [`CanBus::flush`]).
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError>;
    /// Puts on the bus whatever the last sends queued (a batching shared-memory bus publishes
    /// them as one sample); a no-op for buses that send at once (SocketCAN).
    fn flush(&mut self) -> Result<(), BusError> {
        Ok(())
    }
    /// The next received frame, waiting up to `timeout` (Duration::ZERO = poll, never blocks).
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError>;
    /// As [`CanBus::recv_timeout`], with the index of the bus the frame came on (a
    /// [`Router`]'s; `None` for a single bus): a device on several buses hears each on its own.
    fn recv_from(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<(CanFrame, Option<usize>)>, BusError> {
        Ok(self.recv_timeout(timeout)?.map(|f| (f, None)))
    }
    /// Takes in what is waiting now without waiting, at most `max` frames: `each` gets every
    /// frame (with its bus, as [`CanBus::recv_from`]) and every error in order. A persistent
    /// error ends the drain (of that bus, on a [`Router`]). Returns the frames taken. With the
    /// same result as polling until `None`, in fewer operations where a bus can (the
    /// shared-memory bus looks at its queues once). RT-safe as the bus's polls are.
    fn drain(&mut self, max: usize, each: &mut Drained<'_>) -> usize {
        let mut n = 0;
        while n < max {
            match self.recv_from(Duration::ZERO) {
                Ok(Some(frame)) => {
                    n += 1;
                    each(Ok(frame));
                }
                Ok(None) => break,
                Err(e) => {
                    let persistent = !e.is_report();
                    each(Err(e));
                    if persistent {
                        break;
                    }
                }
            }
        }
        n
    }
}

/// What [`CanBus::drain`] hands out: a frame with the index of its bus, or an error.
pub type Drained<'a> = dyn FnMut(Result<(CanFrame, Option<usize>), BusError>) + 'a;

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        (**self).send(frame)
    }

    fn flush(&mut self) -> Result<(), BusError> {
        (**self).flush()
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        (**self).recv_timeout(timeout)
    }

    fn recv_from(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<(CanFrame, Option<usize>)>, BusError> {
        (**self).recv_from(timeout)
    }

    fn drain(&mut self, max: usize, each: &mut Drained<'_>) -> usize {
        (**self).drain(max, each)
    }
}

impl<B: CanBus + ?Sized> CanBus for &mut B {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        (**self).send(frame)
    }

    fn flush(&mut self) -> Result<(), BusError> {
        (**self).flush()
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        (**self).recv_timeout(timeout)
    }

    fn recv_from(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<(CanFrame, Option<usize>)>, BusError> {
        (**self).recv_from(timeout)
    }

    fn drain(&mut self, max: usize, each: &mut Drained<'_>) -> usize {
        (**self).drain(max, each)
    }
}
