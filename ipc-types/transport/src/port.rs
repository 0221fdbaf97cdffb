//! Typed publishers and subscribers over one topic each.

use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use sono_ipc_types::{Message, PlainData, Topic};

use crate::node::{Ipc, IpcError};

type PubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

fn open_pubsub<T: Message>(ipc: &Ipc, topic: Topic<T>) -> Result<PubSub<T>, IpcError> {
    let name = ipc.namespace().service_name(topic.name);
    let q = topic.qos;
    ipc.node()
        .service_builder(&ipc.service_name(&name)?)
        .publish_subscribe::<T>()
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
        .history_size(q.history_size)
        .subscriber_max_borrowed_samples(2)
        .max_nodes(q.max_nodes)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::Service {
            service: name,
            reason: format!("{e:?}"),
        })
}

fn open_event<T>(
    ipc: &Ipc,
    topic: Topic<T>,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
    let name = ipc.namespace().event_name(topic.name);
    let q = topic.qos;
    ipc.node()
        .service_builder(&ipc.service_name(&name)?)
        .event()
        .max_notifiers(q.max_publishers)
        .max_listeners(q.max_subscribers)
        .max_nodes(q.max_nodes)
        .open_or_create()
        .map_err(|e| IpcError::Service {
            service: name,
            reason: format!("{e:?}"),
        })
}

fn port_error(port: &'static str, ipc: &Ipc, topic: &str, e: impl core::fmt::Debug) -> IpcError {
    IpcError::Port {
        port,
        service: ipc.namespace().service_name(topic),
        reason: format!("{e:?}"),
    }
}

/// Why a publish failed. `Copy`, so reporting it allocates nothing: the 1 kHz loop publishes too.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PublishError {
    /// No shared-memory chunk was available (all loaned or held by slow subscribers).
    #[error("no sample could be loaned")]
    Loan,
    /// The sample could not be delivered.
    #[error("the sample could not be sent")]
    Send,
}

/// Publishes messages of one topic.
pub struct Publisher<T: Message> {
    port: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    notifier: Option<Notifier<ipc::Service>>,
    _service: PubSub<T>,
}

impl<T: Message> core::fmt::Debug for Publisher<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Publisher")
            .field("wakeup", &self.notifier.is_some())
            .finish()
    }
}

impl<T: Message> Publisher<T> {
    pub(crate) fn create(ipc: &Ipc, topic: Topic<T>) -> Result<Self, IpcError> {
        let service = open_pubsub(ipc, topic)?;
        let port = service
            .publisher_builder()
            .max_loaned_samples(topic.qos.max_loans)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| port_error("publisher", ipc, topic.name, e))?;
        let notifier = if topic.wakeup {
            let events = open_event(ipc, topic)?;
            Some(
                events
                    .notifier_builder()
                    .create()
                    .map_err(|e| port_error("notifier", ipc, topic.name, e))?,
            )
        } else {
            None
        };
        Ok(Self {
            port,
            notifier,
            _service: service,
        })
    }

    /// Sends a copy of a small message, then wakes waiting subscribers.
    ///
    /// For polled topics (no notifier): a loan, a copy, a send; lock-free and without system
    /// calls, but iceoryx2 0.10 allocates one small reference-counted block per loaned sample
    /// (`ChunkMutSharedState`), so it is not allocation-free.
    pub fn publish(&self, value: &T) -> Result<(), PublishError>
    where
        T: Copy,
    {
        let sample = self.port.loan_uninit().map_err(|_| PublishError::Loan)?;
        sample
            .write_payload(*value)
            .send()
            .map_err(|_| PublishError::Send)?;
        self.wake();
        Ok(())
    }

    /// Loans a sample and lets `fill` write the message in place in shared memory (the way to
    /// send a 1 MiB frame: it is never built on the stack), then sends it and wakes subscribers.
    ///
    /// `fill` sees whatever an earlier sample left in the chunk (or zeros): it must set every
    /// field it means to send.
    pub fn publish_in_place(&self, fill: impl FnOnce(&mut T)) -> Result<(), PublishError>
    where
        T: PlainData,
    {
        let mut sample = self.port.loan_uninit().map_err(|_| PublishError::Loan)?;
        // SAFETY: `T: PlainData` means any initialized bytes are a valid `T`. The chunk's bytes
        // are initialized: the segment is zero-filled at creation by the OS and afterwards only
        // ever holds whole `T` values written by publishers of this service.
        let message: &mut T = unsafe { sample.payload_mut().assume_init_mut() };
        fill(message);
        // SAFETY: see above; `fill` had a valid `&mut T` throughout.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|_| PublishError::Send)?;
        self.wake();
        Ok(())
    }

    fn wake(&self) {
        if let Some(notifier) = &self.notifier {
            // A failed wake-up only delays a subscriber until its next timeout.
            let _ = notifier.notify();
        }
    }
}

/// A received sample: the message, still in shared memory.
pub struct Received<T: Message>(Sample<ipc::Service, T, ()>);

impl<T: Message> core::ops::Deref for Received<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.0.payload()
    }
}

impl<T: Message> core::fmt::Debug for Received<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        self.0.payload().fmt(f)
    }
}

/// What a wait ended with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WaitOutcome {
    /// A publisher signalled new data (it may already have been taken).
    Notified,
    /// The timeout passed without a signal.
    TimedOut,
    /// SIGINT or SIGTERM arrived: shut down.
    Interrupted,
}

/// Receives messages of one topic.
pub struct Subscriber<T: Message> {
    port: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    listener: Option<Listener<ipc::Service>>,
    service: PubSub<T>,
}

impl<T: Message> core::fmt::Debug for Subscriber<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Subscriber")
            .field("wakeup", &self.listener.is_some())
            .finish()
    }
}

impl<T: Message> Subscriber<T> {
    pub(crate) fn create(ipc: &Ipc, topic: Topic<T>) -> Result<Self, IpcError> {
        let service = open_pubsub(ipc, topic)?;
        let port = service
            .subscriber_builder()
            .buffer_size(topic.qos.subscriber_max_buffer_size)
            .create()
            .map_err(|e| port_error("subscriber", ipc, topic.name, e))?;
        let listener = if topic.wakeup {
            let events = open_event(ipc, topic)?;
            Some(
                events
                    .listener_builder()
                    .create()
                    .map_err(|e| port_error("listener", ipc, topic.name, e))?,
            )
        } else {
            None
        };
        Ok(Self {
            port,
            listener,
            service,
        })
    }

    /// How many publishers the topic has now (a killed process's port counts until iceoryx2
    /// cleans it up): 0 says at once that nobody will answer.
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The next unread sample, oldest first. RT-safe.
    pub fn receive(&self) -> Option<Received<T>> {
        self.port.receive().ok().flatten().map(Received)
    }

    /// The newest unread sample, dropping older unread ones. RT-safe.
    pub fn receive_latest(&self) -> Option<Received<T>> {
        let mut latest = None;
        while let Some(sample) = self.receive() {
            latest = Some(sample);
        }
        latest
    }

    /// Calls `each` on every unread sample, oldest first; returns how many there were. RT-safe.
    pub fn receive_all(&self, mut each: impl FnMut(&T)) -> usize {
        let mut count = 0;
        while let Some(sample) = self.receive() {
            each(&sample);
            count += 1;
        }
        count
    }

    /// Blocks until a publisher signals new data, the timeout passes, or a termination signal
    /// arrives. Returns at once when unread data is already there. On a polled topic (no event
    /// service) it polls every millisecond instead.
    pub fn wait(&self, ipc: &Ipc, timeout: Duration) -> WaitOutcome {
        if ipc.shutdown_requested() {
            return WaitOutcome::Interrupted;
        }
        if self.port.has_samples().unwrap_or(false) {
            return WaitOutcome::Notified;
        }
        match &self.listener {
            Some(listener) => match listener.timed_wait(|_| {}, timeout) {
                Ok(0) => WaitOutcome::TimedOut,
                Ok(_) => WaitOutcome::Notified,
                Err(_) if ipc.shutdown_requested() => WaitOutcome::Interrupted,
                Err(_) => WaitOutcome::TimedOut,
            },
            None => {
                let deadline = std::time::Instant::now() + timeout;
                while std::time::Instant::now() < deadline {
                    if !ipc.sleep(Duration::from_millis(1)) {
                        return WaitOutcome::Interrupted;
                    }
                    if self.port.has_samples().unwrap_or(false) {
                        return WaitOutcome::Notified;
                    }
                }
                WaitOutcome::TimedOut
            }
        }
    }
}
