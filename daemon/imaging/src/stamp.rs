//! Pure helpers of the publishing loop: the ring of recent robot states (nearest-stamp lookup)
//! and the stall monitor. Time is passed in.

use sono_ipc_types::RobotState;

/// A fixed ring of the most recent valid [`RobotState`]s, to stamp each frame with the state
/// nearest to its capture time.
#[derive(Debug)]
pub struct StateRing {
    states: Vec<RobotState>,
    capacity: usize,
    next: usize,
}

impl StateRing {
    /// A ring of `capacity` states (at least 1); 256 covers a quarter second at 1 kHz.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            states: Vec::with_capacity(capacity),
            capacity,
            next: 0,
        }
    }

    /// Adds a state, overwriting the oldest when full. Does not allocate after the ring filled.
    pub fn push(&mut self, state: RobotState) {
        if self.states.len() < self.capacity {
            self.states.push(state);
        } else {
            self.states[self.next] = state;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// Number of states held.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether no state arrived yet.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// The state whose `header.stamp_ns` is nearest to `stamp_ns` (ties: the later one).
    pub fn nearest(&self, stamp_ns: u64) -> Option<&RobotState> {
        self.states.iter().min_by_key(|s| {
            let d = s.header.stamp_ns.abs_diff(stamp_ns);
            // Ties go to the later state: smaller key for larger stamps.
            (d, u64::MAX - s.header.stamp_ns)
        })
    }
}

/// What the stall monitor noticed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StallEvent {
    /// No frame for `since_ns` (reported once per stall).
    Stalled {
        /// Time since the last frame (or since start).
        since_ns: u64,
    },
    /// Frames came back after a stall of `gap_ns`.
    Resumed {
        /// Time without frames.
        gap_ns: u64,
    },
}

/// Reports a source that gives no frame for longer than a threshold, once per stall.
#[derive(Debug)]
pub struct StallMonitor {
    threshold_ns: u64,
    last_frame_ns: u64,
    stalled: bool,
}

impl StallMonitor {
    /// Starts watching at `now_ns`.
    pub fn new(threshold_ns: u64, now_ns: u64) -> Self {
        Self {
            threshold_ns,
            last_frame_ns: now_ns,
            stalled: false,
        }
    }

    /// A frame arrived at `now_ns`.
    pub fn frame(&mut self, now_ns: u64) -> Option<StallEvent> {
        let gap_ns = now_ns.saturating_sub(self.last_frame_ns);
        self.last_frame_ns = now_ns;
        core::mem::take(&mut self.stalled).then_some(StallEvent::Resumed { gap_ns })
    }

    /// A poll at `now_ns` gave no frame.
    pub fn idle(&mut self, now_ns: u64) -> Option<StallEvent> {
        let since_ns = now_ns.saturating_sub(self.last_frame_ns);
        if !self.stalled && since_ns > self.threshold_ns {
            self.stalled = true;
            return Some(StallEvent::Stalled { since_ns });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sono_ipc_types::Header;

    fn state(seq: u64, stamp_ns: u64) -> RobotState {
        RobotState::new(Header::new(seq, stamp_ns))
    }

    #[test]
    fn nearest_state_is_picked_by_stamp_not_arrival_order() {
        let mut ring = StateRing::new(8);
        assert!(ring.nearest(5).is_none());
        ring.push(state(1, 100));
        ring.push(state(2, 300));
        ring.push(state(3, 10)); // arrives last but is oldest
        assert_eq!(ring.nearest(120).unwrap().header.seq, 1);
        assert_eq!(ring.nearest(250).unwrap().header.seq, 2);
        assert_eq!(ring.nearest(0).unwrap().header.seq, 3);
        assert_eq!(ring.nearest(200).unwrap().header.seq, 2, "tie: the later");
    }

    #[test]
    fn ring_forgets_the_oldest_when_full() {
        let mut ring = StateRing::new(2);
        for seq in 1..=3 {
            ring.push(state(seq, seq * 100));
        }
        assert_eq!(ring.len(), 2);
        assert_eq!(ring.nearest(0).unwrap().header.seq, 2);
    }

    #[test]
    fn a_stall_is_reported_once_and_its_end_too() {
        let mut m = StallMonitor::new(1_000, 0);
        assert_eq!(m.idle(500), None);
        assert_eq!(m.idle(1_500), Some(StallEvent::Stalled { since_ns: 1_500 }));
        assert_eq!(m.idle(5_000), None);
        assert_eq!(m.frame(6_000), Some(StallEvent::Resumed { gap_ns: 6_000 }));
        assert_eq!(m.frame(6_100), None);
        assert_eq!(m.idle(6_500), None);
        assert_eq!(m.idle(7_200), Some(StallEvent::Stalled { since_ns: 1_100 }));
    }
}
