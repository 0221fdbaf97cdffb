//! The narrow CAN bus trait of the controller and its implementations.
//!
//! - [`CanBus`]: send one frame, receive the next one with a timeout. Everything that talks CAN
//!   (the controller, the HIL drives, tools) codes against this trait only.
//! - [`ShmBus`]: the user-space shared-memory bus over iceoryx2 (topic
//!   [`CAN_BUS`](sono_ipc_types::topics::CAN_BUS)), for the HIL world: several processes, each
//!   with endpoints that see every frame of every other endpoint. Polls are RT-safe after open;
//!   sends too, except for one small allocation per frame inside iceoryx2 0.10 (see [`ShmBus`]).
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
pub use shm::{RX_QUEUE_FRAMES, ShmBus, TRACKED_SENDERS};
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
    /// Sends one frame.
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError>;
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
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        (**self).send(frame)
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
}

impl<B: CanBus + ?Sized> CanBus for &mut B {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        (**self).send(frame)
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
}
