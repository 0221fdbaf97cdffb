//! The last ticks before a fault: the loop keeps a ring of its published states, and when a
//! fault latches it hands a copy to a non-real-time thread that writes the report file.
//!
//! The hand-off is one pre-allocated slot guarded by an atomic flag (single producer, single
//! consumer): the loop copies into the slot only when the writer has emptied it, so neither side
//! ever waits for the other.

use std::cell::UnsafeCell;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use sono_ipc_types::RobotState;

/// Ticks kept (1 s at 1 kHz).
pub const REPORT_TICKS: usize = 1000;

/// The loop's ring of recent states.
pub struct Ring {
    states: Box<[RobotState; REPORT_TICKS]>,
    next: usize,
    filled: usize,
}

impl Ring {
    /// An empty ring (allocated here, once).
    pub fn new() -> Self {
        let zero = RobotState::new(sono_ipc_types::Header::new(0, 0));
        Self {
            states: Box::new([zero; REPORT_TICKS]),
            next: 0,
            filled: 0,
        }
    }

    /// Records one tick. RT-safe.
    pub fn push(&mut self, state: &RobotState) {
        self.states[self.next] = *state;
        self.next = (self.next + 1) % REPORT_TICKS;
        self.filled = (self.filled + 1).min(REPORT_TICKS);
    }

    fn copy_ordered(&self, into: &mut [RobotState; REPORT_TICKS]) -> usize {
        let start = (self.next + REPORT_TICKS - self.filled) % REPORT_TICKS;
        for (i, slot) in into.iter_mut().take(self.filled).enumerate() {
            *slot = self.states[(start + i) % REPORT_TICKS];
        }
        self.filled
    }
}

impl Default for Ring {
    fn default() -> Self {
        Self::new()
    }
}

/// The hand-off slot between the loop and the report writer.
pub struct Handoff {
    full: AtomicBool,
    slot: UnsafeCell<(Box<[RobotState; REPORT_TICKS]>, usize)>,
}

// SAFETY: `slot` is written only by the producer while `full` is false and read only by the
// consumer while `full` is true; the flag's Release/Acquire orders the accesses.
unsafe impl Sync for Handoff {}

impl Handoff {
    /// An empty slot (allocated here, once).
    pub fn new() -> Self {
        let zero = RobotState::new(sono_ipc_types::Header::new(0, 0));
        Self {
            full: AtomicBool::new(false),
            slot: UnsafeCell::new((Box::new([zero; REPORT_TICKS]), 0)),
        }
    }

    /// Copies the ring into the slot if the writer has taken the previous report; returns
    /// whether it did. RT-safe (a 1000-state copy, no allocation, never waits).
    pub fn offer(&self, ring: &Ring) -> bool {
        if self.full.load(Ordering::Acquire) {
            return false;
        }
        // SAFETY: `full` is false, so the consumer does not touch the slot (see the Sync impl).
        let slot = unsafe { &mut *self.slot.get() };
        slot.1 = ring.copy_ordered(&mut slot.0);
        self.full.store(true, Ordering::Release);
        true
    }

    /// Writes a waiting report into `dir` and frees the slot; returns the file written.
    pub fn write_pending(&self, dir: &Path, reason: &str) -> std::io::Result<Option<PathBuf>> {
        if !self.full.load(Ordering::Acquire) {
            return Ok(None);
        }
        // SAFETY: `full` is true, so the producer does not touch the slot until we clear it.
        let (states, len) = unsafe { &*self.slot.get() };
        let result = write_report(dir, &states[..*len], reason);
        self.full.store(false, Ordering::Release);
        result.map(Some)
    }
}

impl Default for Handoff {
    fn default() -> Self {
        Self::new()
    }
}

/// Writes `states` as CSV (one row per tick, oldest first) to a new file in `dir`.
pub fn write_report(dir: &Path, states: &[RobotState], reason: &str) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let last = states.last().map_or(0, |s| s.header.stamp_ns);
    let path = dir.join(format!("fault-{last}.csv"));
    let mut out = std::io::BufWriter::new(std::fs::File::create(&path)?);
    writeln!(out, "# sono-control fault report: {reason}")?;
    writeln!(
        out,
        "seq,stamp_ns,mode,phase,fault_bits,settled,x_m,y_m,z_m,contact_force_n,target_x_m,target_y_m,target_force_n,q0,q1,q2,q3,q4,q5,last_period_ns"
    )?;
    for s in states {
        let q = &s.joint_pos_rad;
        writeln!(
            out,
            "{},{},{},{},{:#x},{},{:.6},{:.6},{:.6},{:.3},{:.6},{:.6},{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
            s.header.seq,
            s.header.stamp_ns,
            s.mode,
            s.phase,
            s.fault_bits,
            s.settled,
            s.region_pos_m[0],
            s.region_pos_m[1],
            s.region_pos_m[2],
            s.contact_force_n,
            s.target_x_m,
            s.target_y_m,
            s.target_force_n,
            q[0],
            q[1],
            q[2],
            q[3],
            q[4],
            q[5],
            s.loop_stats.last_period_ns
        )?;
    }
    out.flush()?;
    out.get_ref().sync_all()?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_holds_the_last_ticks_oldest_first() {
        let mut ring = Ring::new();
        for seq in 0..1500 {
            ring.push(&RobotState::new(sono_ipc_types::Header::new(
                seq,
                seq * 1000,
            )));
        }
        let handoff = Handoff::new();
        assert!(handoff.offer(&ring));
        assert!(!handoff.offer(&ring), "the slot is taken until written");
        let dir = std::env::temp_dir().join(format!("sono-fault-test-{}", std::process::id()));
        let path = handoff.write_pending(&dir, "test").unwrap().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let rows: Vec<_> = text.lines().skip(2).collect();
        assert_eq!(rows.len(), REPORT_TICKS);
        assert!(rows[0].starts_with("500,"), "{}", rows[0]);
        assert!(rows[999].starts_with("1499,"), "{}", rows[999]);
        assert!(handoff.offer(&ring), "free again after writing");
        std::fs::remove_dir_all(dir).unwrap();
    }
}
