//! What clients coming and going cost the controller's loop thread, counted in the running
//! process: the kernel's count of the thread's system calls (a `raw_syscalls:sys_enter`
//! tracepoint counter on that thread alone, its sleep left out) and the controller's own count
//! of the thread's calls into the system heap (`loop_stats.heap_allocations`). Clients connect
//! and disconnect on the client bridge thread, which the same counter sees working.
//!
//! Needs root (perf events on another process's thread) and tracefs (mounted here when it is
//! not; `.ci/run` runs as root).

use std::ffi::CString;
use std::time::Duration;

use sono_hil_e2e::{Rig, summary};
use sono_ipc::Ipc;
use sono_ipc_types::{CommandKind, ControlCommand, ControlMode, Header, ProbeTarget, topics};

const TRACEFS: &str = "/sys/kernel/tracing";

/// The id of the `raw_syscalls:sys_enter` tracepoint, mounting tracefs first if needed.
fn sys_enter_id() -> u64 {
    let path = format!("{TRACEFS}/events/raw_syscalls/sys_enter/id");
    if std::fs::metadata(&path).is_err() {
        let status = std::process::Command::new("mount")
            .args(["-t", "tracefs", "nodev", TRACEFS])
            .status();
        assert!(
            matches!(status, Ok(s) if s.success()),
            "tracefs is not mounted at {TRACEFS} and mounting it failed ({status:?}): this \
             test counts system calls with a tracepoint and needs root"
        );
    }
    std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{path}: {e}"))
        .trim()
        .parse()
        .unwrap()
}

/// A counter of one thread's system calls but `clock_nanosleep` (the loop's sleep).
struct SyscallCounter(i32);

impl SyscallCounter {
    fn on_thread(tid: i32) -> Self {
        // perf_event_attr, version 0 (64 bytes): type, size, config; the rest zero (counting,
        // enabled at once, no sampling).
        let mut attr = [0u8; 64];
        attr[0..4].copy_from_slice(&2u32.to_ne_bytes()); // PERF_TYPE_TRACEPOINT
        attr[4..8].copy_from_slice(&64u32.to_ne_bytes());
        attr[8..16].copy_from_slice(&sys_enter_id().to_ne_bytes());
        // SAFETY: perf_event_open(2) with a valid attr buffer of the size it names.
        let fd = unsafe {
            libc::syscall(
                libc::SYS_perf_event_open,
                attr.as_ptr(),
                tid,
                -1i32,
                -1i32,
                0u64,
            )
        } as i32;
        assert!(
            fd >= 0,
            "perf_event_open on thread {tid}: {} (needs root)",
            std::io::Error::last_os_error()
        );
        let filter = CString::new(format!("id != {}", libc::SYS_clock_nanosleep)).unwrap();
        // PERF_EVENT_IOC_SET_FILTER = _IOW('$', 6, char *).
        const SET_FILTER: libc::c_ulong = 0x4008_2406;
        // SAFETY: ioctl on our own perf fd with a NUL-terminated filter string.
        let rc = unsafe { libc::ioctl(fd, SET_FILTER, filter.as_ptr()) };
        assert_eq!(rc, 0, "filter: {}", std::io::Error::last_os_error());
        Self(fd)
    }

    fn count(&self) -> u64 {
        let mut value = 0u64;
        // SAFETY: reading 8 bytes into a u64 from our own perf fd.
        let n = unsafe { libc::read(self.0, (&raw mut value).cast(), 8) };
        assert_eq!(n, 8, "{}", std::io::Error::last_os_error());
        value
    }
}

impl Drop for SyscallCounter {
    fn drop(&mut self) {
        // SAFETY: closing our own fd.
        unsafe { libc::close(self.0) };
    }
}

/// The thread of `pid` named `name`.
fn thread_named(pid: u32, name: &str) -> i32 {
    for entry in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
        let path = entry.unwrap().path();
        let comm = std::fs::read_to_string(path.join("comm")).unwrap_or_default();
        if comm.trim() == name {
            return path.file_name().unwrap().to_str().unwrap().parse().unwrap();
        }
    }
    panic!("no thread {name:?} in process {pid}");
}

#[test]
fn clients_connecting_and_leaving_cost_the_loop_thread_no_system_call_and_no_allocation() {
    let mut rig = Rig::new("loop-thread", |c| c);
    rig.start_controller_on_flat_surface();
    let pid = rig.pid("sono-control");
    let loop_thread = SyscallCounter::on_thread(thread_named(pid, "sono-rt"));
    let bridge_thread = SyscallCounter::on_thread(thread_named(pid, "sono-clients"));
    // Settled: the bus peers are connected, the drives configured.
    rig.wait_for("disabled", Duration::from_secs(20), |s| {
        s.mode == ControlMode::Disabled as u32
    });
    std::thread::sleep(Duration::from_millis(300));
    let before = rig.state().unwrap();
    let (loop_before, bridge_before) = (loop_thread.count(), bridge_thread.count());

    // Twenty clients, each its own node with the ports a `sonoctl` or a planner opens, one
    // command and one target each (refused: the arm is not enabled), then gone.
    let settings = rig.ipc_settings();
    for i in 0..20 {
        let ipc = Ipc::open(&settings, &format!("churn-{i}")).unwrap();
        let states = ipc.subscriber(topics::STATE).unwrap();
        let commands = ipc.publisher(topics::COMMAND).unwrap();
        let targets = ipc.publisher(topics::TARGET).unwrap();
        let estops = ipc.publisher(topics::ESTOP).unwrap();
        commands
            .publish(&ControlCommand::new(
                Header::new(1, sono_ipc::now_ns()),
                CommandKind::Hold,
            ))
            .unwrap();
        targets
            .publish(&ProbeTarget::new(
                Header::new(1, sono_ipc::now_ns()),
                0.075,
                0.075,
                12.0,
            ))
            .unwrap();
        let heard = (0..200).any(|_| {
            std::thread::sleep(Duration::from_millis(2));
            states.receive().is_some()
        });
        assert!(heard, "client {i} heard no state");
        drop((states, commands, targets, estops, ipc));
    }
    // The last client's departure reaches the bridge at its next poll.
    std::thread::sleep(Duration::from_millis(50));
    let (loop_after, bridge_after) = (loop_thread.count(), bridge_thread.count());
    let after = rig.wait_for("a state after the clients", Duration::from_secs(2), |s| {
        s.header.seq > before.header.seq + 100
    });

    let bridge_calls = bridge_after - bridge_before;
    assert!(
        bridge_calls >= 20,
        "the counter sees the bridge connect and disconnect them ({bridge_calls} system calls)"
    );
    assert_eq!(
        loop_after - loop_before,
        0,
        "system calls on the loop thread (its sleep aside) while 20 clients came and went \
         ({} ticks; the bridge made {bridge_calls})",
        after.loop_stats.ticks - before.loop_stats.ticks
    );
    assert_eq!(
        after.loop_stats.heap_allocations,
        before.loop_stats.heap_allocations,
        "calls into the system heap on the loop thread\n{}",
        summary(&after)
    );
    assert!(
        after.rejected.iter().sum::<u32>() >= before.rejected.iter().sum::<u32>() + 20,
        "the clients' commands and targets reached the loop: {:?} -> {:?}",
        before.rejected,
        after.rejected
    );
    assert_eq!(after.loop_stats.states_dropped, 0);
}
