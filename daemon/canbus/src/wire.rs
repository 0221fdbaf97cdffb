//! The shared-memory bus's model of a classic CAN wire: a bit rate, each frame's length in
//! bits (worst-case stuffing, as `sonoctl config check` counts it), arbitration by identifier
//! among the frames at the head of each node's transmit queue (a CAN controller sends its queue
//! in order), and frames queued while the wire is busy. A bus plan that does not fit the wire
//! therefore shows up in the HIL as late and missing frames, as it would on real CAN.
//!
//! Every endpoint runs the same model over the frames it sees (every other endpoint's, and its
//! own as it sends them), so each delivers a frame when the simulated wire has carried it.
//! Endpoints may disagree on the order of frames that reached them late (a sender descheduled
//! between stamping and publishing); the load, the queueing and the loss of the lowest
//! priorities are the same. Pure and allocation-free after [`Wire::new`]: time is passed in.

use crate::CanFrame;
use sono_canopen::bus_load::frame_bits_worst;

/// The node whose CAN controller transmits a frame of CANopen's predefined connection set: a
/// device's TPDOs, EMCY, SDO answers and heartbeat name it (`id & 0x7F`); the master's frames
/// (NMT, SYNC, TIME, RPDOs, SDO requests) are the master's own, 0. One endpoint may host
/// several devices (the fake arm: every drive of a bus), each with its own transmit queue.
fn transmitter(id: u16) -> u8 {
    let node = (id & 0x7F) as u8;
    let device = matches!(id >> 7, 0x1 | 0x3 | 0x5 | 0x7 | 0x9 | 0xB | 0xE);
    if device && node != 0 { node } else { 0 }
}

/// A frame waiting for the wire.
#[derive(Debug, Clone, Copy)]
struct Queued {
    frame: CanFrame,
    /// The transmit queue it waits in: the endpoint and the node sending it.
    sender: (u64, u8),
    stamp_ns: u64,
    own: bool,
}

/// A frame the wire has carried (or is carrying), with when it ends.
#[derive(Debug, Clone, Copy)]
struct Carried {
    frame: CanFrame,
    end_ns: u64,
}

/// Why a frame could not be queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueueFull {
    /// This endpoint's own transmit queue is full (a CAN controller's `ENOBUFS`).
    Own,
    /// The model holds as many frames of others as it can: the frame is lost.
    Others,
}

/// The wire of one bus, as one endpoint models it.
#[derive(Debug, Clone)]
pub struct Wire {
    bit_ns: f64,
    free_at_ns: u64,
    queued: Vec<Queued>,
    carried: Vec<Carried>,
    own_queued: usize,
    own_capacity: usize,
    capacity: usize,
    busy_ns: u64,
    senders: Vec<(u64, u8)>,
}

impl Wire {
    /// A wire at `bitrate_bps`, holding at most `capacity` frames waiting or carried, of which
    /// at most `own_capacity` this endpoint's (its transmit queue). Allocates once.
    pub fn new(bitrate_bps: u32, capacity: usize, own_capacity: usize) -> Self {
        Self {
            bit_ns: 1e9 / f64::from(bitrate_bps.max(1)),
            free_at_ns: 0,
            queued: Vec::with_capacity(capacity),
            carried: Vec::with_capacity(capacity),
            own_queued: 0,
            own_capacity,
            capacity,
            busy_ns: 0,
            senders: Vec::with_capacity(32),
        }
    }

    /// Nanoseconds the wire has been busy carrying frames so far.
    pub fn busy_ns(&self) -> u64 {
        self.busy_ns
    }

    /// Frames waiting for the wire (all endpoints').
    pub fn queued(&self) -> usize {
        self.queued.len()
    }

    /// Queues a frame sent by `sender` at `stamp_ns` (`own`: this endpoint's, never delivered
    /// back to it). RT-safe.
    pub fn offer(
        &mut self,
        frame: CanFrame,
        sender: u64,
        stamp_ns: u64,
        own: bool,
    ) -> Result<(), QueueFull> {
        if own && self.own_queued >= self.own_capacity {
            return Err(QueueFull::Own);
        }
        if self.queued.len() + self.carried.len() >= self.capacity {
            return Err(if own {
                QueueFull::Own
            } else {
                QueueFull::Others
            });
        }
        self.own_queued += usize::from(own);
        self.queued.push(Queued {
            sender: (sender, transmitter(frame.id())),
            frame,
            stamp_ns,
            own,
        });
        Ok(())
    }

    /// Puts on the wire every frame whose transmission starts by `now_ns`: whenever the wire is
    /// free, the lowest identifier among the heads of the senders' queues that were sent by
    /// then wins. RT-safe.
    pub fn advance(&mut self, now_ns: u64) {
        while let Some(i) = self.next_to_send(now_ns) {
            let q = self.queued.remove(i);
            let start = self.free_at_ns.max(q.stamp_ns);
            let length = (f64::from(frame_bits_worst(q.frame.dlc())) * self.bit_ns).round() as u64;
            self.free_at_ns = start + length;
            self.busy_ns += length;
            if q.own {
                self.own_queued -= 1;
            } else {
                self.carried.push(Carried {
                    frame: q.frame,
                    end_ns: self.free_at_ns,
                });
            }
        }
    }

    /// The index of the frame that takes the wire next, if it starts by `now_ns`.
    fn next_to_send(&mut self, now_ns: u64) -> Option<usize> {
        // Nothing starts while the wire is busy past `now_ns`, nor with nothing waiting.
        if self.queued.is_empty() || self.free_at_ns > now_ns {
            return None;
        }
        // The heads of the senders' queues (the queue is in arrival order).
        self.senders.clear();
        let mut earliest = u64::MAX;
        for q in &self.queued {
            if !self.senders.contains(&q.sender) {
                if self.senders.len() < self.senders.capacity() {
                    self.senders.push(q.sender);
                }
                earliest = earliest.min(q.stamp_ns);
            }
        }
        let start = self.free_at_ns.max(earliest);
        if earliest == u64::MAX || start > now_ns {
            return None;
        }
        self.senders.clear();
        let mut best: Option<usize> = None;
        for (i, q) in self.queued.iter().enumerate() {
            if self.senders.contains(&q.sender) {
                continue;
            }
            if self.senders.len() < self.senders.capacity() {
                self.senders.push(q.sender);
            }
            if q.stamp_ns <= start && best.is_none_or(|b| q.frame.id() < self.queued[b].frame.id())
            {
                best = Some(i);
            }
        }
        best
    }

    /// The next frame the wire has finished carrying by `now_ns`, oldest first. RT-safe.
    pub fn deliver(&mut self, now_ns: u64) -> Option<CanFrame> {
        let first = self.carried.first()?;
        if first.end_ns > now_ns {
            return None;
        }
        Some(self.carried.remove(0).frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u16, dlc: usize) -> CanFrame {
        CanFrame::new(u32::from(id), &[0u8; 8][..dlc]).unwrap()
    }

    fn wire() -> Wire {
        Wire::new(1_000_000, 64, 8)
    }

    #[test]
    fn a_frame_arrives_when_its_bits_have_passed() {
        let mut w = wire();
        w.offer(frame(0x181, 6), 1, 1_000, false).unwrap();
        w.advance(1_000);
        assert!(w.deliver(1_000 + 114_000).is_none(), "115 bits at 1 us");
        assert_eq!(w.deliver(1_000 + 115_000).map(|f| f.id()), Some(0x181));
        assert_eq!(w.busy_ns(), 115_000);
    }

    #[test]
    fn the_lowest_identifier_wins_when_the_wire_frees() {
        let mut w = wire();
        // A frame of node 9 holds the wire; two of others queue behind it.
        w.offer(frame(0x709, 1), 9, 0, false).unwrap();
        w.offer(frame(0x285, 4), 5, 10_000, false).unwrap();
        w.offer(frame(0x183, 6), 3, 20_000, false).unwrap();
        w.advance(1_000_000);
        let order: Vec<u16> = std::iter::from_fn(|| w.deliver(u64::MAX))
            .map(|f| f.id())
            .collect();
        assert_eq!(order, [0x709, 0x183, 0x285]);
    }

    #[test]
    fn a_node_sends_its_queue_in_order_whatever_the_identifiers() {
        let mut w = wire();
        w.offer(frame(0x201, 6), 1, 0, false).unwrap();
        w.offer(frame(0x080, 0), 1, 0, false).unwrap();
        w.offer(frame(0x185, 6), 5, 0, false).unwrap();
        w.advance(u64::MAX / 2);
        let order: Vec<u16> = std::iter::from_fn(|| w.deliver(u64::MAX))
            .map(|f| f.id())
            .collect();
        // Node 1's RPDO waits behind nothing of its own; its SYNC comes after it.
        assert_eq!(order, [0x185, 0x201, 0x080]);
    }

    #[test]
    fn an_overloaded_wire_falls_behind_and_fills_the_transmit_queue() {
        let mut w = Wire::new(1_000_000, 4096, 8);
        // 21 frames a millisecond (2,275 bits at 1 Mbit/s), 50 ms; this endpoint sends SYNC and
        // six RPDOs, and reads what the drives and the sensor send.
        let mut full = 0;
        let mut velocities = 0;
        for ms in 0..50u64 {
            let t = ms * 1_000_000;
            for node in 1..=6u16 {
                if w.offer(frame(0x200 + node, 6), 127, t, true).is_err() {
                    full += 1;
                }
            }
            if w.offer(frame(0x080, 0), 127, t, true).is_err() {
                full += 1;
            }
            for node in 1..=6u16 {
                w.offer(frame(0x180 + node, 6), u64::from(node), t, false)
                    .unwrap();
                w.offer(frame(0x280 + node, 4), u64::from(node), t, false)
                    .unwrap();
            }
            w.offer(frame(0x190, 8), 16, t, false).unwrap();
            w.offer(frame(0x290, 8), 16, t, false).unwrap();
            w.advance(t + 999_999);
            while let Some(f) = w.deliver(t + 999_999) {
                velocities += usize::from((0x281..=0x286).contains(&f.id()));
            }
        }
        assert!(w.queued() > 300, "the backlog grows: {}", w.queued());
        assert!(full > 0, "this endpoint's transmit queue fills");
        // 300 velocity frames were sent; at the lowest priority most wait for ever.
        assert!(
            velocities < 100,
            "{velocities} of 300 velocities got through"
        );
        assert!(
            (w.busy_ns() as f64 / 50e6 - 1.0).abs() < 0.01,
            "the wire never idles"
        );
    }

    #[test]
    fn a_wire_within_its_capacity_keeps_up() {
        let mut w = wire();
        for ms in 0..50u64 {
            let t = ms * 1_000_000;
            w.offer(frame(0x080, 0), 127, t, true).unwrap();
            for node in 1..=2u16 {
                w.offer(frame(0x200 + node, 6), 127, t, true).unwrap();
                w.offer(frame(0x180 + node, 6), u64::from(node), t + 300_000, false)
                    .unwrap();
            }
            w.advance(t + 999_999);
            let got = std::iter::from_fn(|| w.deliver(t + 999_999)).count();
            assert_eq!(got, 2, "both TPDOs within the cycle at {ms} ms");
            assert_eq!(w.queued(), 0);
        }
    }

    #[test]
    fn each_device_of_one_endpoint_has_its_own_transmit_queue() {
        assert_eq!(transmitter(0x182), 2);
        assert_eq!(transmitter(0x281), 1);
        assert_eq!(transmitter(0x702), 2);
        assert_eq!(transmitter(0x581), 1);
        assert_eq!(transmitter(0x201), 0, "an RPDO is the master's");
        assert_eq!(transmitter(0x601), 0, "an SDO request is the master's");
        assert_eq!(transmitter(0x080), 0);
        let mut w = wire();
        // One endpoint (the fake arm) hosts drives 1 and 2: drive 2's TPDO1 does not wait
        // behind drive 1's velocity.
        w.offer(frame(0x709, 1), 9, 0, false).unwrap();
        w.offer(frame(0x281, 4), 7, 1_000, false).unwrap();
        w.offer(frame(0x182, 6), 7, 2_000, false).unwrap();
        w.advance(u64::MAX / 2);
        let order: Vec<u16> = std::iter::from_fn(|| w.deliver(u64::MAX))
            .map(|f| f.id())
            .collect();
        assert_eq!(order, [0x709, 0x182, 0x281]);
    }
}
