//! `run()` in-process with a scripted fake source: a stall is reported once, its end too, and
//! the loop keeps publishing.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use sono_imaging::{FrameSource, Next, RunOptions, SourceError, run};
use sono_ipc::{Ipc, IpcSettings};
use sono_ipc_types::{FrameSource as SourceKind, Namespace};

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
