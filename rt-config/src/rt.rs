//! Real-time set-up of the calling thread: SCHED_FIFO, CPU affinity, mlockall, stack prefault
//! and timer slack. Each step reports what it actually obtained (read back from the kernel), and
//! [`setup_current_thread`] refuses to go on without them unless the caller asked for
//! [`RtPolicy::BestEffort`] (`sono-control --rt best-effort`).

use thiserror::Error;

use crate::Realtime;

/// Whether missing real-time guarantees are fatal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RtPolicy {
    /// Every step must succeed (production, and tests run as root).
    Required,
    /// Go on without what cannot be had, and say so (development, CI without privileges).
    BestEffort,
}

/// What the kernel granted, read back after each request.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RtReport {
    /// SCHED_FIFO priority now in effect, or why it is not.
    pub fifo_priority: Result<i32, String>,
    /// CPUs the thread may now run on, or why affinity could not be set.
    pub cpus: Result<Vec<usize>, String>,
    /// Whether all memory is locked (`Ok(false)` when not requested).
    pub memory_locked: Result<bool, String>,
    /// Stack bytes touched.
    pub stack_prefaulted_bytes: usize,
    /// Timer slack now in effect, ns, or why it could not be set.
    pub timer_slack_ns: Result<u64, String>,
}

impl RtReport {
    /// Every requested guarantee was obtained.
    pub fn complete(&self) -> bool {
        self.fifo_priority.is_ok()
            && self.cpus.is_ok()
            && self.memory_locked.is_ok()
            && self.timer_slack_ns.is_ok()
    }
}

impl core::fmt::Display for RtReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        fn show<T: core::fmt::Debug>(r: &Result<T, String>) -> String {
            match r {
                Ok(v) => format!("{v:?}"),
                Err(e) => format!("NOT OBTAINED ({e})"),
            }
        }
        write!(
            f,
            "SCHED_FIFO priority {}, CPUs {}, memory locked {}, stack prefaulted {} B, timer slack {} ns",
            show(&self.fifo_priority),
            show(&self.cpus),
            show(&self.memory_locked),
            self.stack_prefaulted_bytes,
            show(&self.timer_slack_ns)
        )
    }
}

/// The real-time set-up was required and something was not granted.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
#[error(
    "real-time set-up incomplete: {report} (run as root or with CAP_SYS_NICE and LimitRTPRIO/LimitMEMLOCK, or start with `--rt best-effort` to run without real-time guarantees)"
)]
pub struct RtError {
    /// What was and was not obtained.
    pub report: RtReport,
}

fn errno() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Makes the calling thread SCHED_FIFO at `priority`; returns the priority read back.
pub fn set_fifo_priority(priority: i32) -> Result<i32, String> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: plain syscall on the calling thread with a valid parameter struct.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc != 0 {
        return Err(std::io::Error::from_raw_os_error(rc).to_string());
    }
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid out-pointers for the calling thread.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    match (rc, policy) {
        (0, libc::SCHED_FIFO) => Ok(param.sched_priority),
        (0, other) => Err(format!("policy read back as {other}, not SCHED_FIFO")),
        (rc, _) => Err(std::io::Error::from_raw_os_error(rc).to_string()),
    }
}

/// Pins the calling thread to `cpus`; returns the CPU set read back.
pub fn set_affinity(cpus: &[usize]) -> Result<Vec<usize>, String> {
    // SAFETY: cpu_set_t is plain data; zeroed is the empty set.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    for &cpu in cpus {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Err(format!("CPU {cpu} is beyond CPU_SETSIZE"));
        }
        // SAFETY: `cpu` is below CPU_SETSIZE.
        unsafe { libc::CPU_SET(cpu, &mut set) };
    }
    // SAFETY: valid set of the right size for the calling thread (tid 0).
    if unsafe { libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set) } != 0 {
        return Err(errno());
    }
    // SAFETY: as above, read back into a zeroed set.
    let mut got: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    // SAFETY: valid set of the right size for the calling thread.
    if unsafe { libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &mut got) } != 0 {
        return Err(errno());
    }
    // SAFETY: index below CPU_SETSIZE.
    Ok((0..libc::CPU_SETSIZE as usize)
        .filter(|cpu| unsafe { libc::CPU_ISSET(*cpu, &got) })
        .collect())
}

/// Locks all current and future pages of the process in memory.
pub fn lock_memory() -> Result<bool, String> {
    // SAFETY: plain syscall.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        return Err(errno());
    }
    Ok(true)
}

/// Touches `bytes` of the calling thread's stack so that the pages are mapped (and, with
/// memory locked, stay mapped) before the loop starts.
pub fn prefault_stack(bytes: usize) -> usize {
    const CHUNK: usize = 16 * 1024;
    #[inline(never)]
    fn touch(remaining: usize) -> usize {
        let mut page = [0u8; CHUNK];
        // The volatile-like black_box keeps the writes and the recursion from being optimised out.
        std::hint::black_box(&mut page);
        if remaining > CHUNK {
            CHUNK + touch(remaining - CHUNK)
        } else {
            CHUNK
        }
    }
    if bytes == 0 { 0 } else { touch(bytes) }
}

/// Sets the calling thread's timer slack; returns the value read back. The kernel reports 0 for
/// SCHED_FIFO threads: real-time tasks get no slack whatever was asked.
pub fn set_timer_slack(ns: u64) -> Result<u64, String> {
    // SAFETY: prctl with integer arguments only.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) } != 0 {
        return Err(errno());
    }
    // SAFETY: as above.
    let got = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    if got < 0 {
        Err(errno())
    } else {
        Ok(got as u64)
    }
}

/// Applies every step of `rt` to the calling thread. With [`RtPolicy::Required`] any step that
/// is not granted is an error carrying the full report.
pub fn setup_current_thread(rt: &Realtime, policy: RtPolicy) -> Result<RtReport, RtError> {
    let report = RtReport {
        memory_locked: if rt.lock_memory {
            lock_memory()
        } else {
            Ok(false)
        },
        fifo_priority: set_fifo_priority(rt.priority),
        cpus: set_affinity(&rt.cpus),
        stack_prefaulted_bytes: prefault_stack(rt.prefault_stack_bytes),
        timer_slack_ns: set_timer_slack(rt.timer_slack_ns),
    };
    if policy == RtPolicy::Required && !report.complete() {
        return Err(RtError { report });
    }
    Ok(report)
}

/// Makes a write to a closed pipe end the process quietly (the default Unix disposition of
/// SIGPIPE), as `sono-hil truth | head` expects of a command-line tool. Rust starts every
/// program with SIGPIPE ignored, so without this `println!` panics with "failed printing to
/// stdout: Broken pipe" and a backtrace. Process-wide: call it first thing in `main`, only for
/// commands that print a report and own nothing to clean up (not for a daemon, a supervisor
/// of child processes or a long-running server, which must see the `EPIPE` instead).
pub fn exit_quietly_on_closed_pipe() {
    // SAFETY: `signal` with `SIG_DFL` only resets a disposition; it runs before the caller
    // starts any thread, so no handler is being replaced under another thread's feet.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
