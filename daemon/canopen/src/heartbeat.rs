//! Heartbeat: the one-byte NMT state frame on 0x700 + node id, its consumer and its producer.
//!
//! The consumer (master side) keeps, per watched node, the time of the last heartbeat and
//! reports [`HeartbeatLost`] once when no heartbeat came for longer than that node's timeout.
//! Unlike CiA 301, which arms a consumer only at the first heartbeat received, monitoring starts
//! when the node is watched: a drive that never speaks is as dangerous as one that stops.

use crate::error::DecodeError;
use crate::frame::{CanFrame, CobKind, NodeId, cob, expect_len};
use crate::nmt::NmtState;

/// One heartbeat frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Heartbeat {
    /// The producing node.
    pub node: NodeId,
    /// Its NMT state ([`NmtState::BootUp`] for the boot-up message).
    pub state: NmtState,
}

impl Heartbeat {
    /// Encodes on 0x700 + node. RT-safe.
    pub fn encode(&self) -> CanFrame {
        CanFrame::build(
            cob::heartbeat(self.node),
            [self.state.byte(), 0, 0, 0, 0, 0, 0, 0],
            1,
        )
    }

    /// Decodes a heartbeat frame. RT-safe.
    pub fn decode(frame: &CanFrame) -> Result<Self, DecodeError> {
        let CobKind::Heartbeat(node) = frame.kind() else {
            return Err(DecodeError::WrongCobId {
                cob_id: frame.id(),
                expected: "heartbeat",
            });
        };
        expect_len(frame, 1)?;
        let byte = frame.padded()[0];
        let state = NmtState::from_byte(byte).ok_or(DecodeError::UnknownNmtState {
            node: node.get(),
            byte: byte & 0x7F,
        })?;
        Ok(Self { node, state })
    }
}

/// A watched node stopped sending heartbeats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct HeartbeatLost {
    /// The silent node.
    pub node: NodeId,
}

/// What a received heartbeat told the consumer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HeartbeatEvent {
    /// The node sent its boot-up message: it was reset and lost its configuration.
    BootUp {
        /// The node.
        node: NodeId,
    },
    /// The node reported a different NMT state than before (or its first state).
    StateChanged {
        /// The node.
        node: NodeId,
        /// Its new state.
        state: NmtState,
    },
    /// A node that had been reported lost is heard again.
    Recovered {
        /// The node.
        node: NodeId,
        /// Its state.
        state: NmtState,
    },
}

/// The consumer table is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("heartbeat consumer table full ({capacity} nodes)")]
pub struct ConsumerFull {
    /// The table's capacity.
    pub capacity: usize,
}

#[derive(Debug, Clone, Copy)]
struct Watched {
    node: NodeId,
    timeout_us: u64,
    last_us: u64,
    state: Option<NmtState>,
    lost: bool,
}

/// Heartbeat consumer for up to `N` nodes (master side).
#[derive(Debug, Clone)]
pub struct HeartbeatConsumer<const N: usize> {
    entries: [Option<Watched>; N],
}

impl<const N: usize> Default for HeartbeatConsumer<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> HeartbeatConsumer<N> {
    /// An empty consumer.
    pub const fn new() -> Self {
        Self { entries: [None; N] }
    }

    /// Starts (or restarts) watching `node` with a consumer timeout of `timeout_ms`; the timer
    /// runs from `now_us`. Not on the cyclic path, but does not allocate.
    pub fn watch(
        &mut self,
        node: NodeId,
        timeout_ms: u16,
        now_us: u64,
    ) -> Result<(), ConsumerFull> {
        let entry = Watched {
            node,
            timeout_us: u64::from(timeout_ms) * 1000,
            last_us: now_us,
            state: None,
            lost: false,
        };
        if let Some(slot) = self
            .entries
            .iter_mut()
            .find(|e| matches!(e, Some(w) if w.node == node))
        {
            *slot = Some(entry);
            return Ok(());
        }
        match self.entries.iter_mut().find(|e| e.is_none()) {
            Some(slot) => {
                *slot = Some(entry);
                Ok(())
            }
            None => Err(ConsumerFull { capacity: N }),
        }
    }

    /// Takes in any frame; heartbeats of watched nodes refresh their timer. Other frames and
    /// malformed heartbeats are ignored (a malformed heartbeat does not count as alive). RT-safe.
    pub fn on_frame(&mut self, frame: &CanFrame, now_us: u64) -> Option<HeartbeatEvent> {
        let hb = Heartbeat::decode(frame).ok()?;
        let w = self
            .entries
            .iter_mut()
            .flatten()
            .find(|w| w.node == hb.node)?;
        w.last_us = now_us;
        let was_lost = core::mem::replace(&mut w.lost, false);
        let previous = w.state.replace(hb.state);
        if hb.state == NmtState::BootUp {
            Some(HeartbeatEvent::BootUp { node: hb.node })
        } else if was_lost {
            Some(HeartbeatEvent::Recovered {
                node: hb.node,
                state: hb.state,
            })
        } else if previous != Some(hb.state) {
            Some(HeartbeatEvent::StateChanged {
                node: hb.node,
                state: hb.state,
            })
        } else {
            None
        }
    }

    /// Reports one node whose heartbeat is overdue at `now_us` (strictly more than its timeout
    /// since the last one). Each loss is reported once; call until `None`. RT-safe.
    pub fn poll(&mut self, now_us: u64) -> Option<HeartbeatLost> {
        let w = self
            .entries
            .iter_mut()
            .flatten()
            .find(|w| !w.lost && now_us.saturating_sub(w.last_us) > w.timeout_us)?;
        w.lost = true;
        Some(HeartbeatLost { node: w.node })
    }

    /// Whether `node` is watched and currently considered lost.
    pub fn is_lost(&self, node: NodeId) -> bool {
        self.entries
            .iter()
            .flatten()
            .any(|w| w.node == node && w.lost)
    }

    /// The last NMT state heard from `node`, if any.
    pub fn state(&self, node: NodeId) -> Option<NmtState> {
        self.entries
            .iter()
            .flatten()
            .find(|w| w.node == node)
            .and_then(|w| w.state)
    }
}

/// Heartbeat producer (device side, also the controller's own heartbeat).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeartbeatProducer {
    node: NodeId,
    period_us: u64,
    next_us: Option<u64>,
}

impl HeartbeatProducer {
    /// A producer with period `period_ms` (object 0x1017); 0 disables it.
    pub const fn new(node: NodeId, period_ms: u16) -> Self {
        Self {
            node,
            period_us: period_ms as u64 * 1000,
            next_us: None,
        }
    }

    /// Changes the period (a write to 0x1017); the next heartbeat is due one period from `now_us`.
    pub fn set_period_ms(&mut self, period_ms: u16, now_us: u64) {
        self.period_us = u64::from(period_ms) * 1000;
        self.next_us = Some(now_us.saturating_add(self.period_us));
    }

    /// The boot-up frame a node sends once after reset.
    pub fn boot_up(&self) -> CanFrame {
        Heartbeat {
            node: self.node,
            state: NmtState::BootUp,
        }
        .encode()
    }

    /// Returns the heartbeat frame when one is due at `now_us` (the first call sends at once).
    /// Missed periods are not caught up. RT-safe.
    pub fn poll(&mut self, now_us: u64, state: NmtState) -> Option<CanFrame> {
        if self.period_us == 0 {
            return None;
        }
        match self.next_us {
            Some(next) if now_us < next => None,
            _ => {
                self.next_us = Some(now_us.saturating_add(self.period_us));
                Some(
                    Heartbeat {
                        node: self.node,
                        state,
                    }
                    .encode(),
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn n(id: u8) -> NodeId {
        NodeId::new(id).unwrap()
    }

    #[test]
    fn heartbeats_round_trip() {
        for state in [
            NmtState::BootUp,
            NmtState::Stopped,
            NmtState::Operational,
            NmtState::PreOperational,
        ] {
            let hb = Heartbeat { node: n(9), state };
            let f = hb.encode();
            assert_eq!(f.id(), 0x709);
            assert_eq!(Heartbeat::decode(&f), Ok(hb));
        }
    }

    #[test]
    fn consumer_reports_a_lost_node_once_after_the_timeout() {
        let mut c = HeartbeatConsumer::<4>::new();
        c.watch(n(1), 50, 0).unwrap();
        c.watch(n(2), 50, 0).unwrap();
        let hb2 = Heartbeat {
            node: n(2),
            state: NmtState::Operational,
        }
        .encode();
        assert_eq!(
            c.on_frame(&hb2, 40_000),
            Some(HeartbeatEvent::StateChanged {
                node: n(2),
                state: NmtState::Operational
            })
        );
        assert_eq!(c.poll(50_000), None);
        assert_eq!(c.poll(50_001), Some(HeartbeatLost { node: n(1) }));
        assert_eq!(c.poll(60_000), None);
        assert_eq!(c.poll(90_001), Some(HeartbeatLost { node: n(2) }));
        assert!(c.is_lost(n(1)) && c.is_lost(n(2)));
        assert_eq!(
            c.on_frame(&hb2, 95_000),
            Some(HeartbeatEvent::Recovered {
                node: n(2),
                state: NmtState::Operational
            })
        );
        assert!(!c.is_lost(n(2)));
    }

    #[test]
    fn consumer_reports_a_boot_up_as_a_reset_node() {
        let mut c = HeartbeatConsumer::<1>::new();
        c.watch(n(1), 50, 0).unwrap();
        let f = Heartbeat {
            node: n(1),
            state: NmtState::BootUp,
        }
        .encode();
        assert_eq!(
            c.on_frame(&f, 1),
            Some(HeartbeatEvent::BootUp { node: n(1) })
        );
        assert_eq!(c.watch(n(2), 50, 0), Err(ConsumerFull { capacity: 1 }));
    }

    #[test]
    fn producer_sends_once_per_period() {
        let mut p = HeartbeatProducer::new(n(4), 10);
        assert!(p.poll(0, NmtState::PreOperational).is_some());
        assert!(p.poll(9_999, NmtState::PreOperational).is_none());
        let f = p.poll(10_000, NmtState::Operational).unwrap();
        assert_eq!((f.id(), f.data()), (0x704, &[0x05][..]));
        assert_eq!(p.boot_up().data(), &[0x00]);
        let mut off = HeartbeatProducer::new(n(4), 0);
        assert!(off.poll(0, NmtState::Operational).is_none());
    }
}
