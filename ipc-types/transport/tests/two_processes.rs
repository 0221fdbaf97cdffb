//! Two real processes exchange every message type over iceoryx2; a killed subscriber does not
//! break the publisher, and a restarted one receives again (after cleaning the dead node).

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

use sono_ipc::types::*;
use sono_ipc::{Ipc, IpcSettings, Publisher, now_ns};

struct Rig {
    settings: IpcSettings,
    dir: std::path::PathBuf,
}

impl Rig {
    fn new(name: &str) -> Self {
        let ns = format!("t{}-{name}", std::process::id());
        let dir = std::env::temp_dir().join(format!("sono-ipc-test-{ns}"));
        std::fs::create_dir_all(&dir).unwrap();
        Self {
            settings: IpcSettings {
                namespace: Namespace::new(&ns).unwrap(),
                root_dir: Some(dir.display().to_string()),
            },
            dir,
        }
    }

    fn ipc(&self) -> Ipc {
        Ipc::open(&self.settings, "test-publisher").unwrap()
    }

    /// Starts `sono-ipc listen TOPIC` and waits until it says it is connected.
    fn listener(&self, topic: &str, count: Option<u64>) -> (Child, BufReader<ChildStdout>) {
        let (child, out, _) = self.listener_with_banner(topic, count);
        (child, out)
    }

    /// As [`Rig::listener`], also returning the listener's first line.
    fn listener_with_banner(
        &self,
        topic: &str,
        count: Option<u64>,
    ) -> (Child, BufReader<ChildStdout>, String) {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_sono-ipc"));
        cmd.args([
            "listen",
            topic,
            "--namespace",
            self.settings.namespace.as_str(),
            "--timeout-s",
            "20",
        ]);
        cmd.arg("--root-dir").arg(&self.dir);
        if let Some(count) = count {
            cmd.args(["--count", &count.to_string()]);
        }
        let mut child = cmd.stdout(Stdio::piped()).spawn().unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut first = String::new();
        out.read_line(&mut first).unwrap();
        assert!(first.starts_with("listening on"), "{first}");
        (child, out, first)
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            // Every process of the namespace has stopped by now: nothing may stay in /dev/shm.
            let left = Ipc::end_namespace(&self.settings).unwrap();
            assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Publishes with `send` every 2 ms until the listener prints a line, and returns the line.
fn heard(out: &mut BufReader<ChildStdout>, send: impl FnMut()) -> String {
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    std::thread::scope(|scope| {
        scope.spawn(move || {
            let mut line = String::new();
            out.read_line(&mut line).unwrap();
            tx.send(line).unwrap();
        });
        let mut send = send;
        let start = Instant::now();
        loop {
            if let Ok(line) = rx.try_recv() {
                return line;
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "listener heard nothing"
            );
            send();
            std::thread::sleep(Duration::from_millis(2));
        }
    })
}

fn exchange<T: Message + Copy>(rig: &Rig, topic: Topic<T>, message: T) -> String {
    let ipc = rig.ipc();
    let publisher: Publisher<T> = ipc.publisher(topic).unwrap();
    let (mut child, mut out) = rig.listener(topic.name, Some(1));
    let line = heard(&mut out, || publisher.publish(&message).unwrap());
    assert!(child.wait().unwrap().success());
    // Refused while this process's node is alive.
    assert!(Ipc::remove_namespace_files(&rig.settings).is_err());
    line
}

fn header() -> Header {
    Header::new(7, now_ns())
}

#[test]
fn robot_state_crosses_processes() {
    let mut state = RobotState::new(header());
    state.contact_force_n = 16.25;
    let line = exchange(&Rig::new("state"), topics::STATE, state);
    assert!(
        line.starts_with("seq 7 valid") && line.contains("contact_force_n: 16.25"),
        "{line}"
    );
}

#[test]
fn probe_target_crosses_processes_and_a_nan_one_is_flagged_invalid() {
    let line = exchange(
        &Rig::new("target"),
        topics::TARGET,
        ProbeTarget::new(header(), 0.05, 0.07, 16.0),
    );
    assert!(
        line.starts_with("seq 7 valid") && line.contains("y_m: 0.07"),
        "{line}"
    );
    let line = exchange(
        &Rig::new("target-nan"),
        topics::TARGET,
        ProbeTarget::new(header(), f64::NAN, 0.07, 16.0),
    );
    assert!(line.contains("INVALID (x_m is not finite)"), "{line}");
}

#[test]
fn control_command_crosses_processes() {
    let line = exchange(
        &Rig::new("command"),
        topics::COMMAND,
        ControlCommand::goto(header(), 0.1, 0.02, 12.0),
    );
    assert!(
        line.starts_with("seq 7 valid")
            && line.contains("kind: 7")
            && line.contains("force_n: 12.0"),
        "{line}"
    );
}

#[test]
fn quality_score_crosses_processes() {
    let score = QualityScore {
        header: header(),
        frame_seq: 41,
        frame_stamp_ns: 1,
        q: 0.625,
        probs: [0.0, 0.0, 0.5, 0.5, 0.0],
        latency_ns: 5,
        model_id: 9,
        method: QualityMethod::Learned as u32,
        settled_at_capture: 1,
        region_pos_m: [0.1, 0.1, 0.0],
        contact_force_n: 16.0,
    };
    let line = exchange(&Rig::new("quality"), topics::QUALITY, score);
    assert!(
        line.starts_with("seq 7 valid") && line.contains("frame_seq: 41"),
        "{line}"
    );
}

#[test]
fn scan_command_and_status_cross_processes() {
    let command = ScanCommand {
        header: header(),
        kind: ScanCommandKind::Start as u32,
        prior: PriorKind::Zero as u32,
        vars: SearchVars::Xyf as u32,
        max_evals: 15,
        fixed_force_n: 0.0,
        deadline_ns: 0,
        demos_path: FixedStr::new("demos.csv"),
        demos_csv: FixedStr::new("x_m,y_m,force_n,quality,subject\n"),
        subject: FixedStr::EMPTY,
        reserved: 0,
    };
    let line = exchange(&Rig::new("scan-cmd"), topics::SCAN_COMMAND, command);
    assert!(
        line.starts_with("seq 7 valid") && line.contains("\"demos.csv\""),
        "{line}"
    );
    let status = ScanStatus {
        header: header(),
        scan_id: 12,
        state: ScanState::Done as u32,
        iteration: 15,
        max_evals: 15,
        vars: SearchVars::Xyf as u32,
        best_q: 0.93,
        best_pose: [0.08, 0.07, 16.0],
        current_target: [0.08, 0.07, 16.0],
        reason: FixedStr::new("budget reached"),
        reserved: 0,
    };
    let line = exchange(&Rig::new("scan-status"), topics::SCAN_STATUS, status);
    assert!(
        line.starts_with("seq 7 valid") && line.contains("budget reached"),
        "{line}"
    );
}

#[test]
fn can_frames_cross_processes() {
    let mut batch = CanWireBatch::new(header());
    batch.len = 2;
    for (i, slot) in batch.frames.iter_mut().take(2).enumerate() {
        *slot = CanWireFrame {
            header: Header::new(i as u64, now_ns()),
            sender_id: 3,
            can_id: 0x181 + i as u32,
            dlc: 6,
            bus: 0,
            reserved: [0; 2],
            data: [1, 2, 3, 4, 5, 6, 0, 0],
        };
    }
    let line = exchange(&Rig::new("can"), topics::CAN_FROM_DEVICES, batch);
    assert!(
        line.starts_with("seq 7 valid")
            && line.contains("can_id: 385")
            && line.contains("can_id: 386"),
        "{line}"
    );
}

#[test]
fn a_one_mebibyte_frame_written_in_place_crosses_processes_intact() {
    let rig = Rig::new("frames");
    let ipc = rig.ipc();
    let publisher = ipc.publisher(topics::FRAMES).unwrap();
    let (mut child, mut out) = rig.listener("frames", Some(1));
    let line = heard(&mut out, || {
        publisher
            .publish_in_place(|frame| {
                frame.header = header();
                frame.width = 1024;
                frame.height = 1024;
                frame.source = FrameSource::Hil as u32;
                frame.reserved = 0;
                frame.pixel_spacing_m = [1e-4, 1e-4];
                frame.gain_db = 3.0;
                frame.state = RobotState::new(Header::new(99, now_ns()));
                for (i, px) in frame.pixels.iter_mut().enumerate() {
                    *px = (i % 251) as u8;
                }
            })
            .unwrap()
    });
    assert!(child.wait().unwrap().success());
    let checksum: u64 = (0..FRAME_PIXEL_CAPACITY).map(|i| (i % 251) as u64).sum();
    assert!(line.starts_with("seq 7 valid"), "{line}");
    assert!(
        line.contains(&format!(
            "UsFrame 1024x1024 checksum {checksum} state.seq 99"
        )),
        "{line}"
    );
}

#[test]
fn a_killed_subscriber_does_not_break_the_publisher_and_a_restarted_one_receives_again() {
    let rig = Rig::new("restart");
    let ipc = rig.ipc();
    let publisher = ipc.publisher(topics::STATE).unwrap();
    let mut seq = 0;
    let mut state = || {
        seq += 1;
        RobotState::new(Header::new(seq, now_ns()))
    };
    let (mut doomed, mut out) = rig.listener("state", None);
    let line = heard(&mut out, || publisher.publish(&state()).unwrap());
    assert!(line.contains("valid"), "{line}");
    doomed.kill().unwrap(); // SIGKILL: no clean-up of its own
    doomed.wait().unwrap();
    for _ in 0..200 {
        publisher
            .publish(&state())
            .expect("publishing with a dead subscriber must keep working");
    }
    let (mut restarted, mut out, banner) = rig.listener_with_banner("state", Some(1));
    assert!(
        banner.contains("dead nodes cleaned: 1"),
        "the killed node is cleaned at start-up: {banner}"
    );
    let line = heard(&mut out, || publisher.publish(&state()).unwrap());
    assert!(line.contains("valid"), "{line}");
    assert!(restarted.wait().unwrap().success());
}
