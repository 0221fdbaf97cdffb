//! Test rigs: a private iceoryx2 namespace per test, checked for leftovers.

#![allow(dead_code)]

use std::sync::atomic::{AtomicU32, Ordering};

use sono_canbus::conformance::BusFactory;
use sono_canbus::{MemoryBus, MemoryHub, ShmBus, SocketCanBus};
use sono_ipc::{Ipc, IpcSettings};
use sono_ipc_types::Namespace;

static RIGS: AtomicU32 = AtomicU32::new(0);

/// A private namespace and iceoryx2 root directory; on drop (after every endpoint of the
/// namespace is gone) asserts that nothing is left in /dev/shm under the namespace's prefix.
pub struct ShmRig {
    pub settings: IpcSettings,
    pub dir: std::path::PathBuf,
    endpoints: u32,
}

impl ShmRig {
    pub fn new(name: &str) -> Self {
        let n = RIGS.fetch_add(1, Ordering::Relaxed);
        let ns = format!("cb{}-{n}-{name}", std::process::id());
        let ns: String = ns.chars().take(32).collect();
        let dir = std::env::temp_dir().join(format!("sono-canbus-test-{ns}"));
        std::fs::create_dir_all(&dir).unwrap();
        Self {
            settings: IpcSettings {
                namespace: Namespace::new(&ns).unwrap(),
                root_dir: Some(dir.display().to_string()),
            },
            dir,
            endpoints: 0,
        }
    }
}

impl BusFactory for ShmRig {
    type Bus = ShmBus;
    fn endpoint(&mut self) -> ShmBus {
        self.endpoints += 1;
        ShmBus::connect(&self.settings, &format!("ep{}", self.endpoints)).unwrap()
    }
}

impl Drop for ShmRig {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let left = Ipc::end_namespace(&self.settings).unwrap();
            assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// An in-process hub.
pub struct MemoryRig(pub MemoryHub);

impl BusFactory for MemoryRig {
    type Bus = MemoryBus;
    fn endpoint(&mut self) -> MemoryBus {
        self.0.endpoint()
    }
}

/// Sockets on the interface named by `SONO_CAN_IFACE`.
pub struct SocketCanRig(pub String);

impl SocketCanRig {
    /// `None` (after saying why) when no interface is configured.
    pub fn from_env() -> Option<Self> {
        match std::env::var("SONO_CAN_IFACE") {
            Ok(iface) if !iface.is_empty() => Some(Self(iface)),
            _ => {
                eprintln!(
                    "skipping: SONO_CAN_IFACE not set (e.g. SONO_CAN_IFACE=vcan0 after `ip link add dev vcan0 type vcan && ip link set up vcan0`)"
                );
                None
            }
        }
    }
}

impl BusFactory for SocketCanRig {
    type Bus = SocketCanBus;
    fn endpoint(&mut self) -> SocketCanBus {
        SocketCanBus::open(&self.0).unwrap_or_else(|e| panic!("{e}"))
    }
}
