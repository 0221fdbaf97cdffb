//! One conformance suite for every frame source that exists on this machine: replay (PNG
//! directory and recording) always; V4L2 where the build has it and a `/dev/video*` exists.

mod common;

use std::time::{Duration, Instant};

use common::{TempDir, write_pngs};
use sono_imaging::{Crop, FrameSource, Next, Recording, ReplayOptions, ReplaySource, boxed_frame};
use sono_ipc::now_ns;
use sono_ipc_types::{FRAME_MAX_SIDE, Header, RobotState};

/// Polls `source` with the real clock until `count` frames came, and checks what every source
/// promises: a possible size, `width * height` pixels, capture stamps on `CLOCK_MONOTONIC` that
/// never go backwards and are not in the future.
fn conforms(source: &mut dyn FrameSource, count: usize) {
    let name = source.describe();
    assert!(!name.is_empty());
    let give_up = Instant::now() + Duration::from_secs(30);
    let mut last_stamp = 0u64;
    let mut got = 0;
    while got < count {
        assert!(
            Instant::now() < give_up,
            "{name}: only {got} of {count} frames"
        );
        match source.next_frame(now_ns()).unwrap() {
            Next::Frame(g) => {
                let after = now_ns();
                assert!(
                    (1..=FRAME_MAX_SIDE).contains(&g.width),
                    "{name}: width {}",
                    g.width
                );
                assert!(
                    (1..=FRAME_MAX_SIDE).contains(&g.height),
                    "{name}: height {}",
                    g.height
                );
                assert_eq!(g.pixels.len(), (g.width * g.height) as usize, "{name}");
                assert!(g.capture_ns >= last_stamp, "{name}: stamp went backwards");
                assert!(g.capture_ns <= after, "{name}: stamp in the future");
                // Same clock domain as now_ns (CLOCK_REALTIME would be decades away).
                assert!(
                    after - g.capture_ns < 3_600_000_000_000,
                    "{name}: not CLOCK_MONOTONIC"
                );
                last_stamp = g.capture_ns;
                got += 1;
            }
            Next::Pending => std::thread::sleep(Duration::from_millis(1)),
            Next::Finished => panic!("{name}: finished after {got} of {count} frames"),
        }
    }
}

#[test]
fn png_replay_conforms() {
    let dir = TempDir::new("conf-png");
    write_pngs(dir.path(), 3);
    let options = ReplayOptions {
        rate_hz: 200.0,
        looping: true,
        crop: Some(Crop::from_px([1, 1, 4, 4])),
    };
    conforms(&mut ReplaySource::open(dir.path(), options).unwrap(), 7);
}

#[test]
fn recording_replay_conforms() {
    let dir = TempDir::new("conf-rec");
    let mut rec = Recording::create(dir.path()).unwrap();
    let mut frame = boxed_frame();
    for i in 0..2u64 {
        frame.header = Header::new(i + 1, 1_000 + i);
        frame.width = 5;
        frame.height = 3;
        frame.pixel_spacing_m = [0.0002, 0.0003];
        frame.state = RobotState::new(Header::new(0, 1_000));
        frame.pixels[..15].fill(i as u8 * 7);
        rec.append(&frame).unwrap();
    }
    rec.finish().unwrap();
    let options = ReplayOptions {
        rate_hz: 200.0,
        looping: true,
        crop: None,
    };
    conforms(&mut ReplaySource::open(dir.path(), options).unwrap(), 5);
}

fn video_devices() -> Vec<String> {
    let mut found: Vec<String> = std::fs::read_dir("/dev")
        .map(|dir| {
            dir.filter_map(|e| e.ok()?.file_name().into_string().ok())
                .filter(|n| n.starts_with("video"))
                .map(|n| format!("/dev/{n}"))
                .collect()
        })
        .unwrap_or_default();
    found.sort();
    found
}

#[test]
fn v4l2_conforms_where_a_device_exists() {
    let devices = video_devices();
    if !sono_imaging::HAS_V4L2 {
        eprintln!(
            "SKIPPED v4l2_conforms_where_a_device_exists: built without the `v4l2` feature \
             (devices here: {devices:?})"
        );
        return;
    }
    if devices.is_empty() {
        eprintln!("SKIPPED v4l2_conforms_where_a_device_exists: no /dev/video* on this machine");
        return;
    }
    // A small region at the top left fits any grabber's picture. Metadata and output nodes
    // (also /dev/video*) do not open as capture devices: take the first that does.
    let mut refused = Vec::new();
    for device in &devices {
        match sono_imaging::open_v4l2(device, Crop::from_px([0, 0, 64, 48]), 30.0) {
            Ok(mut source) => return conforms(source.as_mut(), 10),
            Err(e) => refused.push(e.to_string()),
        }
    }
    eprintln!("SKIPPED v4l2_conforms_where_a_device_exists: no capture device opened: {refused:?}");
}
