//! The one conformance suite every [`CanBus`] implementation passes (STYLE.md #6).
//!
//! Test support, not for production code: the cases panic on failure. Each case takes a
//! [`BusFactory`] that makes endpoints on one fresh bus; [`conformance_suite!`](crate::conformance_suite) turns the whole
//! list into `#[test]` functions for one implementation:
//!
//! ```ignore
//! sono_canbus::conformance_suite!(memory, Some(MyFactory::new()), overrun_queue = Some(512));
//! ```
//!
//! No case asserts an upper bound on time (shared VMs stall); a frame that does not arrive
//! within [`PATIENCE`] counts as lost.

use core::time::Duration;
use std::collections::VecDeque;
use std::time::Instant;

use crate::{BusError, CanBus, CanFrame};

/// How long a case waits for a frame it expects before it calls the frame lost. A hang guard,
/// not a timing requirement.
pub const PATIENCE: Duration = Duration::from_secs(10);

/// Frames sent before the receivers drain: below every implementation's receive queue.
const BATCH: usize = 200;

/// Makes endpoints on one bus.
pub trait BusFactory {
    /// The endpoint type.
    type Bus: CanBus;
    /// A new endpoint on this factory's bus; it sees frames sent from now on by the others.
    fn endpoint(&mut self) -> Self::Bus;
}

/// Receives the next frame, panicking on an error or when none arrives within [`PATIENCE`].
pub fn expect_frame(bus: &mut impl CanBus, what: &str) -> CanFrame {
    match bus.recv_timeout(PATIENCE) {
        Ok(Some(frame)) => frame,
        Ok(None) => panic!("{what}: no frame within {PATIENCE:?}"),
        Err(e) => panic!("{what}: {e}"),
    }
}

/// Asserts that nothing is waiting (a poll returns `Ok(None)`).
pub fn expect_empty(bus: &mut impl CanBus, what: &str) {
    match bus.recv_timeout(Duration::ZERO) {
        Ok(None) => {}
        other => panic!("{what}: expected an empty bus, got {other:?}"),
    }
}

/// The frame the suite sends for identifier `id`: length `id % 9`, bytes derived from `id`.
pub fn pattern_frame(id: u16) -> CanFrame {
    let dlc = usize::from(id % 9);
    let mut data = [0u8; 8];
    for (i, b) in data.iter_mut().enumerate() {
        *b = (id as u8).wrapping_mul(31).wrapping_add(i as u8 * 17) ^ (id >> 8) as u8;
    }
    CanFrame::new(u32::from(id), &data[..dlc]).expect("pattern frames are valid")
}

/// A frame that names its sender and a sequence number in its data.
fn numbered(sender: u8, seq: u32) -> CanFrame {
    let s = seq.to_le_bytes();
    CanFrame::new(0x180 + u32::from(sender), &[sender, s[0], s[1], s[2], s[3]])
        .expect("numbered frames are valid")
}

fn number_of(frame: &CanFrame) -> (u8, u32) {
    let d = frame.data();
    assert_eq!(d.len(), 5, "not a numbered frame: {frame:?}");
    (d[0], u32::from_le_bytes([d[1], d[2], d[3], d[4]]))
}

/// A frame sent by A arrives at B and C with identifier, length and data intact: every
/// identifier 0..=0x7FF, every length 0..=8.
pub fn frames_reach_every_other_endpoint_intact<F: BusFactory>(f: &mut F) {
    let mut a = f.endpoint();
    let mut b = f.endpoint();
    let mut c = f.endpoint();
    let mut ids = (0..=0x7FFu16).collect::<VecDeque<_>>();
    // Every length with a full and an empty payload pattern too.
    let mut extra: Vec<CanFrame> = (0..=8u8)
        .flat_map(|len| {
            [
                CanFrame::new(0x7FF, &[0xFF; 8][..usize::from(len)]).expect("valid"),
                CanFrame::new(0x000, &[0x00; 8][..usize::from(len)]).expect("valid"),
            ]
        })
        .collect();
    while !ids.is_empty() || !extra.is_empty() {
        let mut sent = Vec::with_capacity(BATCH);
        while sent.len() < BATCH {
            let frame = match ids.pop_front() {
                Some(id) => pattern_frame(id),
                None => match extra.pop() {
                    Some(frame) => frame,
                    None => break,
                },
            };
            a.send(&frame).expect("send");
            sent.push(frame);
        }
        for (name, rx) in [("B", &mut b), ("C", &mut c)] {
            for want in &sent {
                let got = expect_frame(rx, name);
                assert_eq!(got, *want, "{name} got another frame");
                assert_eq!(
                    (got.id(), got.dlc(), got.data()),
                    (want.id(), want.dlc(), want.data())
                );
            }
        }
    }
    expect_empty(&mut b, "B after all frames");
    expect_empty(&mut c, "C after all frames");
}

/// An endpoint does not receive its own frames, while another endpoint does.
pub fn an_endpoint_never_receives_its_own_frames<F: BusFactory>(f: &mut F) {
    let mut a = f.endpoint();
    let mut b = f.endpoint();
    for i in 0..10 {
        a.send(&numbered(1, i)).expect("send");
    }
    for i in 0..10 {
        assert_eq!(number_of(&expect_frame(&mut b, "B")), (1, i));
    }
    assert_eq!(a.recv_timeout(Duration::from_millis(20)), Ok(None));
    expect_empty(&mut a, "A polls after sending");
}

/// Two senders, 10 000 frames each, interleaved: the receiver sees each sender's frames in
/// the order they were sent, none missing, none doubled.
pub fn per_sender_order_is_kept_over_10000_frames<F: BusFactory>(f: &mut F) {
    const N: u32 = 10_000;
    let mut a = f.endpoint();
    let mut b = f.endpoint();
    let mut c = f.endpoint();
    let mut next = [0u32; 2];
    let mut sent = 0;
    while sent < N {
        let batch = (BATCH as u32 / 2).min(N - sent);
        for i in sent..sent + batch {
            a.send(&numbered(0, i)).expect("send A");
            c.send(&numbered(1, i)).expect("send C");
        }
        sent += batch;
        for _ in 0..2 * batch {
            let (sender, seq) = number_of(&expect_frame(&mut b, "B"));
            let slot = &mut next[usize::from(sender)];
            assert_eq!(seq, *slot, "sender {sender}: out of order or lost");
            *slot += 1;
        }
    }
    assert_eq!(next, [N, N]);
    expect_empty(&mut b, "B after all frames");
}

/// `recv_timeout(Duration::ZERO)` on an empty bus returns `Ok(None)` (and returns: it is a
/// poll; its cost is measured in the benchmark, not here).
pub fn polling_an_empty_bus_returns_none<F: BusFactory>(f: &mut F) {
    let mut a = f.endpoint();
    let _b = f.endpoint();
    for _ in 0..1000 {
        assert_eq!(a.recv_timeout(Duration::ZERO), Ok(None));
    }
}

/// `recv_timeout(d)` on a quiet bus waits at least `d`, then returns `Ok(None)`.
pub fn a_receive_with_timeout_waits_then_returns_none<F: BusFactory>(f: &mut F) {
    let mut a = f.endpoint();
    let _b = f.endpoint();
    for d in [Duration::from_micros(300), Duration::from_millis(30)] {
        let start = Instant::now();
        assert_eq!(a.recv_timeout(d), Ok(None));
        assert!(
            start.elapsed() >= d,
            "returned before the timeout: {:?} < {d:?}",
            start.elapsed()
        );
    }
}

/// A waiting receive returns a frame that arrives while it waits.
pub fn a_waiting_receive_returns_a_frame_sent_meanwhile<F: BusFactory>(f: &mut F)
where
    F::Bus: 'static,
{
    let mut a = f.endpoint();
    let mut b = f.endpoint();
    let sender = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(20));
        a.send(&numbered(3, 7)).expect("send");
        a
    });
    assert_eq!(number_of(&expect_frame(&mut b, "B")), (3, 7));
    drop(sender.join().expect("sender thread"));
}

/// An endpoint that joins late sees nothing sent before it existed, and everything after.
pub fn a_late_joining_endpoint_does_not_see_old_frames<F: BusFactory>(f: &mut F) {
    let mut a = f.endpoint();
    let mut b = f.endpoint();
    for i in 0..5 {
        a.send(&numbered(1, i)).expect("send");
    }
    for i in 0..5 {
        assert_eq!(number_of(&expect_frame(&mut b, "B")), (1, i));
    }
    let mut late = f.endpoint();
    assert_eq!(late.recv_timeout(Duration::from_millis(20)), Ok(None));
    a.send(&numbered(1, 5)).expect("send");
    assert_eq!(number_of(&expect_frame(&mut late, "late")), (1, 5));
    assert_eq!(number_of(&expect_frame(&mut b, "B")), (1, 5));
    expect_empty(&mut late, "late");
}

/// Endpoints can move to other threads (the trait is `Send`) and keep working there.
pub fn endpoints_work_from_other_threads<F: BusFactory>(f: &mut F)
where
    F::Bus: 'static,
{
    let mut a = f.endpoint();
    let mut b = f.endpoint();
    let receiver = std::thread::spawn(move || {
        for i in 0..100 {
            assert_eq!(number_of(&expect_frame(&mut b, "B")), (2, i));
        }
        b
    });
    let sender = std::thread::spawn(move || {
        for i in 0..100 {
            a.send(&numbered(2, i)).expect("send");
        }
        a
    });
    let (a, b) = (sender.join(), receiver.join());
    drop((a.expect("sender thread"), b.expect("receiver thread")));
}

/// Sending `queue + 100` frames to an endpoint that does not read loses the oldest 100: the
/// receiver reports `Overrun { lost: 100 }` once, then gets the newest `queue` frames in order.
/// (The receiver first reads one frame, so that the bus knows where the sender's count is.)
pub fn an_overrun_drops_the_oldest_frames_and_says_how_many<F: BusFactory>(
    f: &mut F,
    queue: usize,
) {
    let mut a = f.endpoint();
    let mut b = f.endpoint();
    a.send(&numbered(1, 0)).expect("send");
    assert_eq!(number_of(&expect_frame(&mut b, "B")), (1, 0));
    let total = queue as u32 + 100;
    for i in 1..=total {
        a.send(&numbered(1, i)).expect("send");
    }
    assert_eq!(
        b.recv_timeout(PATIENCE),
        Err(BusError::Overrun { lost: 100 })
    );
    for i in 101..=total {
        assert_eq!(number_of(&expect_frame(&mut b, "B")), (1, i));
    }
    expect_empty(&mut b, "B after the overrun");
}

/// Defines one `#[test]` per conformance case in module `$module`. `$factory` is an
/// `Option<impl BusFactory>` built fresh for each case (`None` skips the case; print why);
/// `overrun_queue` is the receive queue depth for the overrun case, `None` for a bus that
/// cannot tell how many frames it lost (then the case is not defined at all, rather than
/// passing without checking anything).
#[macro_export]
macro_rules! conformance_suite {
    ($module:ident, $factory:expr, overrun_queue = None) => {
        $crate::conformance_suite!(@module $module, $factory, {});
    };
    ($module:ident, $factory:expr, overrun_queue = Some($queue:expr)) => {
        $crate::conformance_suite!(@module $module, $factory, {
            #[test]
            fn an_overrun_drops_the_oldest_frames_and_says_how_many() {
                if let Some(mut f) = $factory {
                    $crate::conformance::an_overrun_drops_the_oldest_frames_and_says_how_many(
                        &mut f, $queue,
                    );
                }
            }
        });
    };
    (@module $module:ident, $factory:expr, { $($extra:tt)* }) => {
        mod $module {
            #[allow(unused_imports)]
            use super::*;
            use $crate::conformance as c;

            #[test]
            fn frames_reach_every_other_endpoint_intact() {
                if let Some(mut f) = $factory {
                    c::frames_reach_every_other_endpoint_intact(&mut f);
                }
            }
            #[test]
            fn an_endpoint_never_receives_its_own_frames() {
                if let Some(mut f) = $factory {
                    c::an_endpoint_never_receives_its_own_frames(&mut f);
                }
            }
            #[test]
            fn per_sender_order_is_kept_over_10000_frames() {
                if let Some(mut f) = $factory {
                    c::per_sender_order_is_kept_over_10000_frames(&mut f);
                }
            }
            #[test]
            fn polling_an_empty_bus_returns_none() {
                if let Some(mut f) = $factory {
                    c::polling_an_empty_bus_returns_none(&mut f);
                }
            }
            #[test]
            fn a_receive_with_timeout_waits_then_returns_none() {
                if let Some(mut f) = $factory {
                    c::a_receive_with_timeout_waits_then_returns_none(&mut f);
                }
            }
            #[test]
            fn a_waiting_receive_returns_a_frame_sent_meanwhile() {
                if let Some(mut f) = $factory {
                    c::a_waiting_receive_returns_a_frame_sent_meanwhile(&mut f);
                }
            }
            #[test]
            fn a_late_joining_endpoint_does_not_see_old_frames() {
                if let Some(mut f) = $factory {
                    c::a_late_joining_endpoint_does_not_see_old_frames(&mut f);
                }
            }
            #[test]
            fn endpoints_work_from_other_threads() {
                if let Some(mut f) = $factory {
                    c::endpoints_work_from_other_threads(&mut f);
                }
            }
            $($extra)*
        }
    };
}
