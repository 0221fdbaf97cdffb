//! The thin typed layer over iceoryx2 that every sono process uses.
//!
//! - [`Ipc`] is one process's node in one [`Namespace`]: services are named `<namespace>/<topic>`
//!   and every shared-memory file carries the namespace's prefix, so two deployments (or two
//!   parallel tests) never see each other. Opening cleans up the resources of dead nodes first.
//! - [`Publisher`] sends small messages by value and large ones written in place into the loaned
//!   shared memory ([`Publisher::publish_in_place`]), never through the stack.
//! - [`Subscriber`] receives the latest sample or all of them, and waits for new data with a
//!   timeout on the topic's event service (for topics whose [`Topic`] declares a wake-up).
//!
//! Time stamps on the wire come from [`now_ns`] (`CLOCK_MONOTONIC`), comparable across processes.

mod access;
mod clock;
mod node;
mod port;

pub use access::SHM_DIR;
pub use clock::now_ns;
pub use node::{CleanupReport, Ipc, IpcError, IpcSettings};
pub use port::{PublishError, Publisher, Received, Subscriber, WaitOutcome};
pub use sono_ipc_types as types;
