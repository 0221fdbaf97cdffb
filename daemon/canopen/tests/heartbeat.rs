//! A heartbeat producer feeding a consumer, with the producer going silent.

use sono_canopen::NodeId;
use sono_canopen::heartbeat::{
    HeartbeatConsumer, HeartbeatEvent, HeartbeatLost, HeartbeatProducer,
};
use sono_canopen::nmt::NmtState;

#[test]
fn consumer_reports_a_drive_lost_once_its_producer_stops_for_longer_than_the_timeout() {
    let drive = NodeId::new(2).unwrap();
    let mut producer = HeartbeatProducer::new(drive, 10);
    let mut consumer = HeartbeatConsumer::<6>::new();
    consumer.watch(drive, 25, 0).unwrap();
    let mut lost_at = None;
    for ms in 0..200u64 {
        let now = ms * 1000;
        // The drive dies at 100 ms.
        if ms < 100
            && let Some(f) = producer.poll(now, NmtState::Operational)
        {
            let ev = consumer.on_frame(&f, now);
            if ms == 0 {
                assert_eq!(
                    ev,
                    Some(HeartbeatEvent::StateChanged {
                        node: drive,
                        state: NmtState::Operational
                    })
                );
            }
        }
        if let Some(HeartbeatLost { node }) = consumer.poll(now) {
            assert_eq!(node, drive);
            assert!(lost_at.is_none(), "reported once");
            lost_at = Some(ms);
        }
    }
    // Last heartbeat at 90 ms; more than 25 ms later is 116 ms.
    assert_eq!(lost_at, Some(116));
    assert_eq!(consumer.state(drive), Some(NmtState::Operational));
}

#[test]
fn a_drive_that_never_speaks_is_reported_lost() {
    let mut consumer = HeartbeatConsumer::<1>::new();
    consumer.watch(NodeId::new(1).unwrap(), 50, 1_000).unwrap();
    assert_eq!(consumer.poll(51_000), None);
    assert_eq!(
        consumer.poll(51_001),
        Some(HeartbeatLost {
            node: NodeId::new(1).unwrap()
        })
    );
}
