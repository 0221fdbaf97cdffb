//! The conformance suite (one set of cases, `sono_canbus::conformance`) run for every bus:
//! the in-process bus, the shared-memory bus (each case in a private namespace, checked for
//! leftovers in /dev/shm) and SocketCAN when `SONO_CAN_IFACE` names an interface.

mod common;

use common::{MemoryRig, ShmRig, SocketCanRig};
use sono_canbus::{DEFAULT_CAPACITY, MemoryHub, RX_QUEUE_BATCHES};

sono_canbus::conformance_suite!(
    memory,
    Some(MemoryRig(MemoryHub::new())),
    overrun_queue = Some(DEFAULT_CAPACITY)
);

sono_canbus::conformance_suite!(
    shm,
    Some(ShmRig::new("conf")),
    overrun_queue = Some(RX_QUEUE_BATCHES)
);

// The kernel drops silently on a full socket queue (no count without SO_RXQ_OVFL): no overrun case.
sono_canbus::conformance_suite!(socketcan, SocketCanRig::from_env(), overrun_queue = None);
