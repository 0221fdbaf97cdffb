//! The narrow CAN bus trait of the controller and its implementations.
//!
//! - [`CanBus`]: send one frame, receive the next one with a timeout. Everything that talks CAN
//!   (the controller, the HIL drives, tools) codes against this trait only.
//! - [`MemoryHub`] / [`MemoryBus`]: an in-process bus for unit tests and in-process simulation
//!   (uses a mutex; not for the real-time loop).
//!
//! All buses behave like a classic CAN bus seen from one controller: an endpoint receives the
//! frames of every other endpoint, never its own, in send order per sender, and nothing that was
//! sent before it joined.

#![cfg_attr(not(test), deny(clippy::unwrap_used))]

use core::time::Duration;

mod error;
mod memory;
mod stats;

pub use error::BusError;
pub use memory::{MemoryBus, MemoryHub};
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
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        (**self).send(frame)
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        (**self).recv_timeout(timeout)
    }
}

impl<B: CanBus + ?Sized> CanBus for &mut B {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        (**self).send(frame)
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        (**self).recv_timeout(timeout)
    }
}
