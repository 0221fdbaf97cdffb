//! The HIL world as one process serving the real controller: contact on the phantom, and
//! frames of what the probe sees, stamped with the controller's state at capture.

use std::time::{Duration, Instant};

use sono_hil_e2e::{Rig, summary};
use sono_ipc::Ipc;
use sono_ipc_types::{ControlMode, topics};

#[test]
fn the_world_serves_the_controller_and_streams_stamped_frames() {
    let mut rig = Rig::new("world", |c| c);
    rig.start_world_and_controller("P1.toml");
    let settled = rig.enable_and_settle(0.08, 0.075, 16.0);
    assert!(
        (settled.contact_force_n - 16.0).abs() < 0.5,
        "{}",
        summary(&settled)
    );

    let ipc = Ipc::open(&rig.ipc_settings(), "e2e-frames").unwrap();
    let frames = ipc.subscriber(topics::FRAMES).unwrap();
    let start = Instant::now();
    let mut seen = Vec::new();
    while seen.len() < 10 && start.elapsed() < Duration::from_secs(10) {
        if let Some(frame) = frames.receive() {
            frame.validate().unwrap();
            seen.push((
                frame.header.seq,
                frame.header.stamp_ns,
                frame.state.header.stamp_ns,
                frame.state.mode,
                frame.width,
                frame.state.contact_force_n,
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(seen.len() >= 10, "only {} frames in 10 s", seen.len());
    assert!(
        seen.windows(2).all(|w| w[1].0 > w[0].0),
        "frame numbers increase"
    );
    for (seq, capture, state_stamp, mode, width, force) in &seen {
        assert_eq!(*width, 256);
        assert_eq!(
            *mode,
            ControlMode::Enabled as u32,
            "frame {seq} carries the controller's state"
        );
        // The state sample is the newest before capture: within a few frame periods.
        assert!(
            capture.abs_diff(*state_stamp) < 500_000_000,
            "frame {seq}: state {state_stamp} vs capture {capture}"
        );
        assert!((force - 16.0).abs() < 1.0, "frame {seq} at {force} N");
    }
    drop(frames);
    drop(ipc);
}
