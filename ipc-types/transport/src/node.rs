//! One process's iceoryx2 node in one namespace, and the services it opens.

use core::sync::atomic::{AtomicBool, Ordering};
use core::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::node::{NodeView, NodeWaitFailure};
use iceoryx2::prelude::*;
use sono_ipc_types::{Message, Namespace, Topic};
use thiserror::Error;

use crate::port::{Publisher, Subscriber};

/// SIGINT or SIGTERM was seen by some node of this process. iceoryx2 reports a termination
/// request once: its signal handler's "last signal" is swapped out by the check that sees it, so
/// a check whose answer was dropped (an ignored `sleep` result) would lose the request and the
/// process would never stop. Latching it here makes every later check see it.
static TERMINATION_REQUESTED: AtomicBool = AtomicBool::new(false);

fn latch_termination() -> bool {
    TERMINATION_REQUESTED.store(true, Ordering::Relaxed);
    true
}

/// Where a process's services live.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IpcSettings {
    /// The deployment's namespace.
    pub namespace: Namespace,
    /// Directory for iceoryx2's non-shared-memory files (default `/tmp/iceoryx2/`); tests use a
    /// private temporary directory.
    pub root_dir: Option<String>,
}

impl IpcSettings {
    /// Settings for a namespace with iceoryx2's default root directory.
    pub fn new(namespace: Namespace) -> Self {
        Self {
            namespace,
            root_dir: None,
        }
    }
}

/// A failure to set up IPC; carries the service or node it concerns.
#[derive(Debug, Error)]
pub enum IpcError {
    /// A node or configuration could not be created.
    #[error("cannot create iceoryx2 node {node:?}: {reason}")]
    Node {
        /// Node name.
        node: String,
        /// What iceoryx2 reported.
        reason: String,
    },
    /// A service could not be opened or created (often: another process opened it with other
    /// QoS or another message type, i.e. another build of the product).
    #[error("cannot open service {service:?}: {reason}")]
    Service {
        /// Service name.
        service: String,
        /// What iceoryx2 reported.
        reason: String,
    },
    /// A file of the namespace that another local user owns and anyone may write: a node
    /// started over it could be locked out or disturbed by anyone.
    #[error("refusing namespace {namespace}: {file}")]
    UnsafeFile {
        /// The namespace.
        namespace: String,
        /// The file and why.
        file: String,
    },
    /// A publisher, subscriber, notifier or listener could not be created.
    #[error("cannot create a {port} on {service:?}: {reason}")]
    Port {
        /// Which port.
        port: &'static str,
        /// Service name.
        service: String,
        /// What iceoryx2 reported.
        reason: String,
    },
}

/// What start-up cleanup found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub removed: usize,
    /// Dead nodes that could not be cleaned (e.g. owned by another user).
    pub failed: usize,
}

/// One process's node in one namespace.
pub struct Ipc {
    node: Node<ipc::Service>,
    namespace: Namespace,
    node_name: String,
    cleanup: CleanupReport,
}

impl core::fmt::Debug for Ipc {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Ipc")
            .field("namespace", &self.namespace)
            .field("node", &self.node_name)
            .finish()
    }
}

fn node_error(node: &str, reason: impl core::fmt::Debug) -> IpcError {
    IpcError::Node {
        node: node.to_owned(),
        reason: format!("{reason:?}"),
    }
}

impl Ipc {
    /// Opens this process's node `node_name` in the settings' namespace, after removing the
    /// stale resources of dead nodes in that namespace.
    pub fn open(settings: &IpcSettings, node_name: &str) -> Result<Self, IpcError> {
        let config = Self::config(settings).map_err(|reason| node_error(node_name, reason))?;
        // Before the node (refuse a planted file) and after it (iceoryx2 creates its
        // node-management segment writable by all): no other user may write our files.
        Self::restrict_files(settings)?;
        let cleanup = Self::cleanup_dead_nodes(&config);
        let name = NodeName::new(node_name).map_err(|e| node_error(node_name, e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| node_error(node_name, e))?;
        Self::restrict_files(settings)?;
        Ok(Self {
            node,
            namespace: settings.namespace.clone(),
            node_name: node_name.to_owned(),
            cleanup,
        })
    }

    /// See [`crate::access`]: the namespace's shared-memory files lose the other users' rights.
    fn restrict_files(settings: &IpcSettings) -> Result<(), IpcError> {
        // SAFETY: geteuid has no preconditions and cannot fail.
        let euid = unsafe { libc::geteuid() };
        crate::access::restrict_namespace_files(
            std::path::Path::new(crate::access::SHM_DIR),
            &settings.namespace.file_prefix(),
            euid,
        )
        .map(|_| ())
        .map_err(|e| IpcError::UnsafeFile {
            namespace: settings.namespace.to_string(),
            file: e.to_string(),
        })
    }

    fn config(settings: &IpcSettings) -> Result<Config, String> {
        let mut config = Config::default();
        let prefix = settings.namespace.file_prefix();
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|e| format!("prefix {prefix:?}: {e:?}"))?;
        if let Some(root) = &settings.root_dir {
            let mut root = root.clone();
            if !root.ends_with('/') {
                root.push('/');
            }
            let path =
                Path::new(root.as_bytes()).map_err(|e| format!("root_dir {root:?}: {e:?}"))?;
            config.global.set_root_path(&path);
        }
        Ok(config)
    }

    fn cleanup_dead_nodes(config: &Config) -> CleanupReport {
        let mut report = CleanupReport::default();
        let _ = Node::<ipc::Service>::list(config, |state| {
            if let NodeState::Dead(view) = state {
                match view.try_remove_stale_resources() {
                    Ok(()) => report.removed += 1,
                    Err(_) => report.failed += 1,
                }
            }
            CallbackProgression::Continue
        });
        report
    }

    /// Removes what a namespace leaves in shared memory after its last process stopped:
    /// iceoryx2 keeps one persistent management segment per prefix (`sono_<ns>_..global_mgmt`)
    /// on purpose. Refuses while a live node is still in the namespace. Returns whether a
    /// segment was removed.
    pub fn remove_namespace_files(settings: &IpcSettings) -> Result<bool, IpcError> {
        let what = format!("namespace {}", settings.namespace);
        let config = Self::config(settings).map_err(|reason| node_error(&what, reason))?;
        Self::cleanup_dead_nodes(&config);
        let mut alive = Vec::new();
        let _ = Node::<ipc::Service>::list(&config, |state| {
            if let NodeState::Alive(view) = state {
                alive.push(
                    view.details()
                        .as_ref()
                        .map_or_else(|| "?".to_owned(), |d| format!("{:?}", d.name())),
                );
            }
            CallbackProgression::Continue
        });
        if !alive.is_empty() {
            return Err(node_error(
                &what,
                format!("still used by live nodes {alive:?}"),
            ));
        }
        // SAFETY: no live node is left in this namespace (checked just above); a process that
        // opens it from now on recreates the segment.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) }
            .map_err(|e| node_error(&what, e))
    }

    /// The shared-memory files of `namespace` (`/dev/shm/sono_<ns>_*`, sorted): after its
    /// processes stopped and [`Self::remove_namespace_files`], none should be left. Empty when
    /// `/dev/shm` cannot be read.
    pub fn shm_files(namespace: &Namespace) -> Vec<String> {
        let prefix = namespace.file_prefix();
        let mut files: Vec<String> = std::fs::read_dir("/dev/shm")
            .map(|dir| {
                dir.filter_map(|e| e.ok()?.file_name().into_string().ok())
                    .filter(|name| name.starts_with(&prefix))
                    .collect()
            })
            .unwrap_or_default();
        files.sort();
        files
    }

    /// Ends a namespace whose processes have all stopped: [`Self::remove_namespace_files`],
    /// then the files still left ([`Self::shm_files`]; empty when it ended cleanly).
    pub fn end_namespace(settings: &IpcSettings) -> Result<Vec<String>, IpcError> {
        Self::remove_namespace_files(settings)?;
        Ok(Self::shm_files(&settings.namespace))
    }

    /// What the start-up cleanup of dead nodes did.
    pub fn cleanup_report(&self) -> CleanupReport {
        self.cleanup
    }

    /// The namespace this node lives in.
    pub fn namespace(&self) -> &Namespace {
        &self.namespace
    }

    /// Creates a publisher on `topic`.
    pub fn publisher<T: Message>(&self, topic: Topic<T>) -> Result<Publisher<T>, IpcError> {
        Publisher::create(self, topic)
    }

    /// Creates a subscriber on `topic`.
    pub fn subscriber<T: Message>(&self, topic: Topic<T>) -> Result<Subscriber<T>, IpcError> {
        Subscriber::create(self, topic)
    }

    /// True once SIGINT or SIGTERM was received (and from then on: the request is latched for
    /// the whole process). Call it in every loop: iceoryx2 installs its signal handling on the
    /// first call, and without it SIGTERM kills the process like SIGKILL and leaves stale files
    /// behind.
    pub fn shutdown_requested(&self) -> bool {
        if TERMINATION_REQUESTED.load(Ordering::Relaxed) {
            return true;
        }
        match self.node.wait(Duration::ZERO) {
            Ok(()) => false,
            Err(NodeWaitFailure::TerminationRequest) => latch_termination(),
            // A zero-length sleep cut short by a signal: look at what the signal was.
            Err(NodeWaitFailure::Interrupt) => self
                .node
                .wait(Duration::ZERO)
                .is_err_and(|e| e == NodeWaitFailure::TerminationRequest && latch_termination()),
        }
    }

    /// Sleeps up to `timeout`, returning `false` early when SIGINT or SIGTERM arrives (or
    /// arrived before). Another signal that cuts the sleep short returns `true` early.
    pub fn sleep(&self, timeout: Duration) -> bool {
        if TERMINATION_REQUESTED.load(Ordering::Relaxed) {
            return false;
        }
        match self.node.wait(timeout) {
            Ok(()) => true,
            Err(NodeWaitFailure::TerminationRequest) => !latch_termination(),
            Err(NodeWaitFailure::Interrupt) => !self.shutdown_requested(),
        }
    }

    pub(crate) fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    pub(crate) fn service_name(&self, name: &str) -> Result<ServiceName, IpcError> {
        ServiceName::new(name).map_err(|e| IpcError::Service {
            service: name.to_owned(),
            reason: format!("{e:?}"),
        })
    }
}
