//! The `sono-imaging` process end to end: a replay directory in a private namespace, frames
//! received in order with the right size and pixels, each stamped with the robot state nearest
//! to its capture time, SIGTERM exits 0, nothing left in /dev/shm.

mod common;

use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{TempDir, expected, write_pngs};
use sono_ipc::{Ipc, IpcSettings, now_ns};
use sono_ipc_types::{FrameSource, Header, Namespace, RobotState, topics};

const CROP: [u32; 4] = [1, 1, 6, 4];
const PNGS: usize = 3;

struct Rig {
    settings: IpcSettings,
    dir: TempDir,
    config: PathBuf,
}

impl Rig {
    fn new(name: &str, source: &str) -> Self {
        let ns = format!("t{}-img-{name}", std::process::id());
        let dir = TempDir::new(&format!("proc-{name}"));
        let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/sono.toml");
        let text = std::fs::read_to_string(shipped).unwrap();
        let text = replace_key(&text, "crop_px", &format!("{CROP:?}"));
        let text = replace_key(&text, "source", &format!("{source:?}"));
        let config = dir.path().join("sono.toml");
        std::fs::write(&config, text).unwrap();
        std::fs::create_dir_all(dir.path().join("frames-in")).unwrap();
        let root = dir.path().join("ipc");
        std::fs::create_dir_all(&root).unwrap();
        Self {
            settings: IpcSettings {
                namespace: Namespace::new(&ns).unwrap(),
                root_dir: Some(root.display().to_string()),
            },
            dir,
            config,
        }
    }

    fn pngs(&self) -> PathBuf {
        self.dir.path().join("frames-in")
    }

    fn command(&self, extra: &[&str]) -> Command {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_sono-imaging"));
        // The tests read INFO lines: the shell's own log filter must not hide them.
        cmd.env_remove("SONO_LOG");
        cmd.arg("--config").arg(&self.config);
        cmd.args(["--namespace", self.settings.namespace.as_str()]);
        cmd.arg("--ipc-root-dir")
            .arg(self.settings.root_dir.as_ref().unwrap());
        cmd.args(extra);
        cmd
    }

    fn start(&self, extra: &[&str]) -> Child {
        self.command(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let left = Ipc::end_namespace(&self.settings).unwrap();
            assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
        }
    }
}

/// Replaces the value of the first `key = ...` line under `[imaging]`.
fn replace_key(text: &str, key: &str, value: &str) -> String {
    let mut in_imaging = false;
    let mut done = false;
    let lines: Vec<String> = text
        .lines()
        .map(|line| {
            let trimmed = line.trim_start();
            if trimmed.starts_with('[') {
                in_imaging = trimmed.starts_with("[imaging]");
            }
            if in_imaging && !done && trimmed.starts_with(&format!("{key} ")) {
                done = true;
                format!("{key} = {value}")
            } else {
                line.to_owned()
            }
        })
        .collect();
    assert!(done, "no {key} in [imaging]");
    lines.join("\n") + "\n"
}

fn sigterm(child: &Child) {
    // SAFETY: plain kill(2) on our own child's pid.
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
}

fn finish(child: Child) -> Output {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A state the test publishes: `live` ones carry the current stamp, decoys one second older
/// and are published right after each live one, so that the newest arrival is never the nearest.
fn test_state(seq: u64, stamp_ns: u64) -> RobotState {
    let mut s = RobotState::new(Header::new(seq, stamp_ns));
    s.contact_force_n = seq as f64;
    s
}

#[test]
fn replays_a_directory_in_order_stamped_with_the_nearest_state_and_exits_on_sigterm() {
    let rig = Rig::new("e2e", "hil");
    write_pngs(&rig.pngs(), PNGS);
    let ipc = Ipc::open(&rig.settings, "test-client").unwrap();
    let frames = ipc.subscriber(topics::FRAMES).unwrap();
    let states = ipc.publisher(topics::STATE).unwrap();
    let child = rig.start(&[
        "--source",
        "replay",
        "--replay",
        rig.pngs().to_str().unwrap(),
        "--rate",
        "60",
        "--loop",
    ]);

    let mut seq_state = 0u64;
    let mut last_seq = 0u64;
    let mut stamped = 0;
    let mut received = 0;
    let give_up = Instant::now() + Duration::from_secs(60);
    while stamped < 20 {
        assert!(
            Instant::now() < give_up,
            "{received} frames, {stamped} stamped"
        );
        // One live state and, after it, a decoy one second older.
        seq_state += 2;
        let now = now_ns();
        states.publish(&test_state(seq_state - 1, now)).unwrap();
        states
            .publish(&test_state(seq_state, now - 1_000_000_000))
            .unwrap();
        std::thread::sleep(Duration::from_millis(1));
        while let Some(frame) = frames.receive() {
            received += 1;
            frame.validate().unwrap();
            let seq = frame.header.seq;
            assert!(seq > last_seq, "frame {seq} after {last_seq}");
            last_seq = seq;
            assert_eq!((frame.width, frame.height), (CROP[2], CROP[3]));
            assert_eq!(frame.source, FrameSource::Replay as u32);
            assert_eq!(frame.pixel_spacing_m, [0.0002, 0.0003]);
            let index = (seq - 1) as usize % PNGS;
            assert_eq!(
                frame.image().unwrap(),
                expected(index, CROP).as_slice(),
                "frame {seq}"
            );
            let state = frame.state;
            if state.header.seq != 0 {
                assert_eq!(state.header.seq % 2, 1, "a decoy was picked: {state:?}");
                assert_eq!(state.contact_force_n, state.header.seq as f64);
                stamped += 1;
            }
        }
    }
    sigterm(&child);
    let out = finish(child);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("stopped by signal"), "{log}");
    drop(frames);
    drop(states);
    drop(ipc);
}

#[test]
fn a_replay_that_does_not_loop_publishes_each_frame_once_and_exits_0() {
    let rig = Rig::new("once", "hil");
    write_pngs(&rig.pngs(), PNGS);
    let out = finish(rig.start(&[
        "--source",
        "replay",
        "--replay",
        rig.pngs().to_str().unwrap(),
        "--rate",
        "100",
    ]));
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("replay finished (3 frames published"), "{log}");
}

#[test]
fn source_hil_means_the_world_publishes_and_the_process_exits_0() {
    let rig = Rig::new("hil", "hil");
    let out = finish(rig.start(&[]));
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("the HIL world publishes"), "{log}");
}

fn failure(rig: &Rig, extra: &[&str]) -> String {
    let out = rig.command(extra).output().unwrap();
    assert!(!out.status.success());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn bad_replay_inputs_fail_at_start_naming_the_file() {
    let rig = Rig::new("bad", "hil");
    let missing = rig.dir.path().join("missing");
    let text = failure(
        &rig,
        &["--source", "replay", "--replay", missing.to_str().unwrap()],
    );
    assert!(
        text.contains("missing") && text.contains("no such file"),
        "{text}"
    );
    // 8x6 pictures cannot hold the 1,1,6,4 crop once they are 4x4.
    common::write_png(&rig.pngs(), "tiny.png", 0, 4, 4);
    let text = failure(
        &rig,
        &[
            "--source",
            "replay",
            "--replay",
            rig.pngs().to_str().unwrap(),
        ],
    );
    assert!(text.contains("tiny.png") && text.contains("crop"), "{text}");
    let text = failure(&rig, &["--source", "v4l2"]);
    assert!(text.contains("device") || text.contains("V4L2"), "{text}");
}

#[test]
fn version_says_whether_this_build_has_the_v4l2_grabber() {
    let out = Command::new(env!("CARGO_BIN_EXE_sono-imaging"))
        .arg("--version")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let expected = if cfg!(feature = "v4l2") {
        "(sources: v4l2, replay)"
    } else {
        "(sources: replay; built without the v4l2 feature)"
    };
    assert!(text.contains(expected), "{text}");
}
