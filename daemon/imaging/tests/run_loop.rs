//! `run()` in-process with a scripted fake source: a stall is reported once, its end too, and
//! the loop keeps publishing.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use sono_imaging::{FrameSource, Next, RunOptions, SourceError, run};
use sono_ipc::{Ipc, IpcSettings, now_ns};
use sono_ipc_types::{FrameSource as SourceKind, Header, Namespace, RobotState, topics};

/// The log lines of the code run under [`Captured::run`], as text.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl std::io::Write for Captured {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(bytes);
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Captured {
    /// Runs `f` with its `tracing` events (all levels) written here.
    fn run<T>(&self, f: impl FnOnce() -> T) -> T {
        let writer = self.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_writer(move || writer.clone())
            .with_ansi(false)
            .with_max_level(tracing::Level::TRACE)
            .finish();
        tracing::subscriber::with_default(subscriber, f)
    }

    fn text(&self) -> String {
        String::from_utf8(self.0.lock().unwrap().clone()).unwrap()
    }
}

/// Two frames, then nothing for `stall_ns`, then two frames, then the end.
struct Stalling {
    pixels: Vec<u8>,
    sent: usize,
    stall_ns: u64,
    stall_from: Option<u64>,
}

impl FrameSource for Stalling {
    fn kind(&self) -> SourceKind {
        SourceKind::Replay
    }

    fn describe(&self) -> String {
        "scripted stalling source".to_owned()
    }

    fn next_frame(&mut self, now_ns: u64) -> Result<Next<'_>, SourceError> {
        if self.sent == 4 {
            return Ok(Next::Finished);
        }
        if self.sent == 2 {
            let from = *self.stall_from.get_or_insert(now_ns);
            if now_ns < from + self.stall_ns {
                return Ok(Next::Pending);
            }
        }
        self.sent += 1;
        Ok(Next::Frame(sono_imaging::Grabbed {
            pixels: &self.pixels,
            width: 4,
            height: 2,
            capture_ns: now_ns,
            name: "scripted",
            pixel_spacing_m: None,
            gain_db: None,
            recorded: None,
        }))
    }
}

#[test]
fn a_stalled_source_is_reported_once_and_publishing_goes_on() {
    let ns = format!("t{}-img-runloop", std::process::id());
    let root = std::env::temp_dir().join(format!("sono-imaging-test-{ns}"));
    std::fs::create_dir_all(&root).unwrap();
    let settings = IpcSettings {
        namespace: Namespace::new(&ns).unwrap(),
        root_dir: Some(root.display().to_string()),
    };
    let ipc = Ipc::open(&settings, "test-run").unwrap();
    let mut source = Stalling {
        pixels: vec![7; 8],
        sent: 0,
        stall_ns: 300_000_000,
        stall_from: None,
    };
    let mut options = RunOptions::for_rate([0.0002, 0.0003], 30.0);
    options.stall_after = Duration::from_millis(100);
    let captured = Captured::default();
    let summary = captured.run(|| run(&ipc, &mut source, &options)).unwrap();
    let log = captured.text();
    assert_eq!(summary.published, 4, "{log}");
    assert_eq!(summary.stalls, 1, "{log}");
    assert!(summary.finished);
    assert_eq!(log.matches("stalled").count(), 1, "{log}");
    assert_eq!(log.matches("resumed").count(), 1, "{log}");
    drop(ipc);
    let left = Ipc::end_namespace(&settings).unwrap();
    assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&root);
}

/// Frames captured `gaps` apart (the first `gaps[0]` after `last`, its start); a controller
/// publishing settled states, stamped when the loop polls, until the first frame; and a client
/// of the published frames (a frame's samples go with its publisher when the run ends).
struct Spaced {
    frames: sono_ipc::Subscriber<sono_ipc_types::UsFrame>,
    got: Vec<(u64, u32)>,
    pixels: Vec<u8>,
    last: u64,
    gaps: Vec<u64>,
    sent: usize,
    states: sono_ipc::Publisher<RobotState>,
    state_seq: u64,
}

impl FrameSource for Spaced {
    fn kind(&self) -> SourceKind {
        SourceKind::Replay
    }

    fn describe(&self) -> String {
        "scripted source".to_owned()
    }

    fn next_frame(&mut self, now_ns: u64) -> Result<Next<'_>, SourceError> {
        self.frames
            .receive_all(|f| self.got.push((f.state.header.seq, f.state.settled)));
        if self.sent == 0 {
            self.state_seq += 1;
            let mut state = RobotState::new(Header::new(self.state_seq, now_ns));
            state.settled = 1;
            self.states.publish(&state).unwrap();
        }
        let Some(&gap) = self.gaps.get(self.sent) else {
            // Once the last frame has come back.
            // (Or after 5 s: then the test fails on the count instead of hanging.)
            let waited = now_ns > self.last + 5_000_000_000;
            return Ok(if self.got.len() < self.gaps.len() && !waited {
                Next::Pending
            } else {
                Next::Finished
            });
        };
        if now_ns < self.last + gap {
            return Ok(Next::Pending);
        }
        self.sent += 1;
        self.last = now_ns;
        Ok(Next::Frame(sono_imaging::Grabbed {
            pixels: &self.pixels,
            width: 4,
            height: 2,
            capture_ns: now_ns,
            name: "scripted",
            pixel_spacing_m: None,
            gain_db: None,
            recorded: None,
        }))
    }
}

#[test]
fn a_frame_long_after_the_last_robot_state_is_published_without_it() {
    let ns = format!("t{}-img-gap", std::process::id());
    let root = std::env::temp_dir().join(format!("sono-imaging-test-{ns}"));
    std::fs::create_dir_all(&root).unwrap();
    let settings = IpcSettings {
        namespace: Namespace::new(&ns).unwrap(),
        root_dir: Some(root.display().to_string()),
    };
    let ipc = Ipc::open(&settings, "test-run").unwrap();
    // Settled states until the first frame, then the controller falls silent.
    let mut source = Spaced {
        frames: ipc.subscriber(topics::FRAMES).unwrap(),
        got: Vec::new(),
        pixels: vec![7; 8],
        last: now_ns(),
        gaps: vec![5_000_000, 200_000_000],
        sent: 0,
        states: ipc.publisher(topics::STATE).unwrap(),
        state_seq: 0,
    };
    let options = RunOptions::for_rate([0.0002, 0.0003], 30.0);
    let captured = Captured::default();
    let summary = captured.run(|| run(&ipc, &mut source, &options)).unwrap();
    let log = captured.text();
    assert_eq!((summary.published, summary.unstamped), (2, 1), "{log}");
    let got = std::mem::take(&mut source.got);
    assert_eq!(got.len(), 2);
    assert!(got[0].0 > 0 && got[0].1 == 1, "{got:?}");
    assert_eq!(
        got[1],
        (0, 0),
        "the second frame kept the old pose and `settled`"
    );
    assert_eq!(
        log.matches("no robot state within 25 ms").count(),
        1,
        "{log}"
    );
    drop(source);
    drop(ipc);
    let left = Ipc::end_namespace(&settings).unwrap();
    assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&root);
}
