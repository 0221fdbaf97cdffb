//! The `sono-scorer` process end to end, in a private namespace: rendered frames published in
//! place come back as quality scores with the frame's sequence number and capture state; a
//! malformed frame is counted and the process goes on; SIGTERM ends it with status 0 and no
//! shared-memory files of the namespace are left.

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use common::{fixture, repo_root};
use sono_ipc::types::*;
use sono_ipc::{Ipc, IpcSettings, Publisher, Subscriber, now_ns};
use sono_phantom::{Phantom, Pose, RenderConfig, Renderer};
use sono_scorer::model::model_id;

/// How long a test waits for anything before it fails (never a timing assertion).
const PATIENCE: Duration = Duration::from_secs(30);

struct Rig {
    settings: IpcSettings,
    dir: PathBuf,
}

impl Rig {
    fn new(name: &str) -> Self {
        let ns = format!("s{}-{name}", std::process::id());
        let dir = std::env::temp_dir().join(format!("sono-scorer-rig-{ns}"));
        std::fs::create_dir_all(&dir).unwrap();
        Self {
            settings: IpcSettings {
                namespace: Namespace::new(&ns).unwrap(),
                root_dir: Some(dir.display().to_string()),
            },
            dir,
        }
    }

    /// The shipped deployment file with its `[scorer]` section replaced.
    fn config(&self, method: &str, model: &Path) -> PathBuf {
        let text = std::fs::read_to_string(repo_root().join("config/sono.toml")).unwrap();
        let start = text.find("[scorer]").unwrap();
        let end = start + text[start..].find("\n[").unwrap();
        let section = format!(
            "[scorer]\nmethod = \"{method}\"\nmodel_path = \"{}\"\nthreads = 1\n",
            model.display()
        );
        let path = self.dir.join(format!("sono-{method}.toml"));
        std::fs::write(
            &path,
            format!("{}{section}{}", &text[..start], &text[end..]),
        )
        .unwrap();
        path
    }

    fn start(&self, config: &Path) -> Scorer {
        let mut child = Command::new(env!("CARGO_BIN_EXE_sono-scorer"))
            // The test reads INFO lines: the shell's own log filter must not hide them.
            .env_remove("SONO_LOG")
            .arg("--config")
            .arg(config)
            .args(["--namespace", self.settings.namespace.as_str()])
            .arg("--ipc-root-dir")
            .arg(&self.dir)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = BufReader::new(child.stderr.take().unwrap());
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in stderr.lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut scorer = Scorer {
            child,
            lines,
            seen: Vec::new(),
        };
        scorer.wait_line("ready");
        scorer
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let left = Ipc::end_namespace(&self.settings).unwrap();
            assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

struct Scorer {
    child: Child,
    lines: Receiver<String>,
    seen: Vec<String>,
}

impl Scorer {
    /// Waits for a stderr line containing `text` and returns it.
    fn wait_line(&mut self, text: &str) -> String {
        let deadline = Instant::now() + PATIENCE;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if line.contains(text) {
                        return line;
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    panic!("no line with {text:?}; stderr so far: {:#?}", self.seen)
                }
                Err(RecvTimeoutError::Disconnected) => {
                    panic!("scorer exited without {text:?}; stderr: {:#?}", self.seen)
                }
            }
        }
    }

    /// SIGTERM, then the exit status must be 0; returns the final statistics line.
    fn terminate(mut self) -> String {
        // SAFETY: kill(2) on our own child's pid; no memory is shared with it.
        let rc = unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        assert_eq!(rc, 0);
        let line = self.wait_line("stopped:");
        let status = self.child.wait().unwrap();
        assert!(
            status.success(),
            "exit status {status:?}; stderr {:#?}",
            self.seen
        );
        line
    }
}

/// What the test feeds: a frame's size and the capture state it carries.
#[derive(Clone, Copy)]
struct Capture {
    seq: u64,
    width: u32,
    height: u32,
    x_m: f64,
    y_m: f64,
    force_n: f64,
    settled: bool,
}

struct Feeder {
    frames: Publisher<UsFrame>,
    scores: Subscriber<QualityScore>,
    received: Vec<QualityScore>,
    renderer: Renderer,
    phantom: Phantom,
    ipc: Ipc,
}

impl Feeder {
    fn new(rig: &Rig) -> Self {
        let ipc = Ipc::open(&rig.settings, "test-feeder").unwrap();
        Self {
            frames: ipc.publisher(topics::FRAMES).unwrap(),
            scores: ipc.subscriber(topics::QUALITY).unwrap(),
            received: Vec::new(),
            renderer: Renderer::new(RenderConfig::default()),
            phantom: Phantom::load(repo_root().join("hil-tests/phantoms/P1.toml")).unwrap(),
            ipc,
        }
    }

    /// Publishes one frame rendered at the capture's pose and force (of the given size: the
    /// rendered pixels, or none for an impossible size); returns its capture stamp.
    fn publish(&mut self, c: Capture) -> u64 {
        let frame = self
            .renderer
            .render(&self.phantom, Pose::new(c.x_m, c.y_m), c.force_n, c.seq);
        let stamp = now_ns();
        self.frames
            .publish_in_place(|f| {
                f.header = Header::new(c.seq, stamp);
                f.width = c.width;
                f.height = c.height;
                f.source = FrameSource::Hil as u32;
                f.reserved = 0;
                f.pixel_spacing_m = [frame.pixel_spacing_m; 2];
                f.gain_db = frame.gain_db;
                let mut state = RobotState::new(Header::new(c.seq * 10, stamp));
                state.settled = u32::from(c.settled);
                state.region_pos_m = [c.x_m, c.y_m, 0.0];
                state.contact_force_n = c.force_n;
                f.state = state;
                if c.width as usize * c.height as usize == frame.pixels.len() {
                    f.pixels[..frame.pixels.len()].copy_from_slice(&frame.pixels);
                }
            })
            .unwrap();
        stamp
    }

    /// Waits for the score of frame `seq`.
    fn score_of(&mut self, seq: u64) -> QualityScore {
        let deadline = Instant::now() + PATIENCE;
        loop {
            let mut got = Vec::new();
            self.scores.receive_all(|s| got.push(*s));
            self.received.extend(got);
            if let Some(s) = self.received.iter().find(|s| s.frame_seq == seq) {
                return *s;
            }
            assert!(Instant::now() < deadline, "no score for frame {seq}");
            self.scores.wait(&self.ipc, Duration::from_millis(50));
        }
    }

    /// Publishes frames with rising sequence numbers until the scorer answers one (its
    /// subscription and ours are connected); returns the next free sequence number.
    fn warm_up(&mut self, mut seq: u64) -> u64 {
        let deadline = Instant::now() + PATIENCE;
        loop {
            self.publish(capture(seq, 0.08, 0.075, 16.0, false));
            let until = Instant::now() + Duration::from_millis(500);
            while Instant::now() < until {
                self.scores.wait(&self.ipc, Duration::from_millis(50));
                let mut any = false;
                self.scores.receive_all(|_| any = true);
                if any {
                    return seq + 1;
                }
            }
            assert!(Instant::now() < deadline, "the scorer never answered");
            seq += 1;
        }
    }
}

fn capture(seq: u64, x_m: f64, y_m: f64, force_n: f64, settled: bool) -> Capture {
    Capture {
        seq,
        width: 256,
        height: 256,
        x_m,
        y_m,
        force_n,
        settled,
    }
}

fn check_score(s: &QualityScore, c: Capture, stamp: u64, method: QualityMethod, id: u64) {
    s.validate().unwrap();
    assert_eq!(s.frame_seq, c.seq);
    assert_eq!(s.frame_stamp_ns, stamp);
    assert_eq!(
        s.latency_ns,
        s.header.stamp_ns - stamp,
        "publish time minus capture"
    );
    assert_eq!(s.method, method as u32);
    assert_eq!(s.model_id, id);
    assert_eq!(s.settled_at_capture, u32::from(c.settled));
    assert_eq!(s.region_pos_m, [c.x_m, c.y_m, 0.0]);
    assert_eq!(s.contact_force_n, c.force_n);
    assert!((0.0..=1.0).contains(&s.q));
}

#[test]
fn scores_frames_rejects_malformed_ones_and_exits_cleanly_on_sigterm() {
    let rig = Rig::new("learned");
    let model = fixture("tiny.onnx");
    let id = model_id(&std::fs::read(&model).unwrap());
    let mut scorer = rig.start(&rig.config("learned", &model));
    {
        let mut feeder = Feeder::new(&rig);
        let mut seq = feeder.warm_up(1);
        let poses = [
            (0.08, 0.075, 16.0, true),
            (0.03, 0.12, 10.0, false),
            (0.1, 0.05, 19.5, true),
        ];
        for (x, y, f, settled) in poses {
            let c = capture(seq, x, y, f, settled);
            let stamp = feeder.publish(c);
            let s = feeder.score_of(seq);
            check_score(&s, c, stamp, QualityMethod::Learned, id);
            assert!((s.probs.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            seq += 1;
        }
        // Malformed: width 0, then 5000 (beyond the 1024 limit). Neither is scored, and the
        // next good frame still is.
        let bad = [seq, seq + 1];
        for (i, width) in [0u32, 5000].into_iter().enumerate() {
            feeder.publish(Capture {
                width,
                ..capture(bad[i], 0.08, 0.075, 16.0, false)
            });
            scorer.wait_line("frame rejected: invalid frame");
        }
        let c = capture(seq + 2, 0.08, 0.075, 16.0, true);
        let stamp = feeder.publish(c);
        check_score(
            &feeder.score_of(c.seq),
            c,
            stamp,
            QualityMethod::Learned,
            id,
        );
        assert!(feeder.received.iter().all(|s| !bad.contains(&s.frame_seq)));
    }
    let last = scorer.terminate();
    assert!(last.contains("rejected 2"), "{last}");
}

#[test]
fn the_segmentation_method_publishes_q_s_without_probabilities() {
    let rig = Rig::new("segment");
    let scorer_proc = rig.start(&rig.config("segmentation", Path::new("")));
    {
        let mut feeder = Feeder::new(&rig);
        let seq = feeder.warm_up(1);
        let c = capture(seq, 0.08, 0.075, 16.0, true);
        let stamp = feeder.publish(c);
        let s = feeder.score_of(seq);
        check_score(&s, c, stamp, QualityMethod::Segmentation, 0);
        assert_eq!(s.probs, [0.0; 5]);
        assert!(s.q > 0.5, "P1's optimum should segment well: {}", s.q);
    }
    scorer_proc.terminate();
}

#[test]
fn the_shipped_model_scores_through_the_process() {
    let model = common::real_model();
    let rig = Rig::new("shipped");
    let id = model_id(&std::fs::read(&model).unwrap());
    let scorer = rig.start(&rig.config("learned", &model));
    {
        let mut feeder = Feeder::new(&rig);
        let seq = feeder.warm_up(1);
        let c = capture(seq, 0.08, 0.075, 16.0, true);
        let stamp = feeder.publish(c);
        check_score(&feeder.score_of(seq), c, stamp, QualityMethod::Learned, id);
    }
    scorer.terminate();
}

#[test]
fn a_missing_model_stops_the_process_at_start_with_the_path() {
    let rig = Rig::new("missing");
    let config = rig.config("learned", &rig.dir.join("absent.onnx"));
    let out = Command::new(env!("CARGO_BIN_EXE_sono-scorer"))
        .arg("--config")
        .arg(&config)
        .args(["--namespace", rig.settings.namespace.as_str()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("absent.onnx") && err.contains("does not exist"),
        "{err}"
    );
}
