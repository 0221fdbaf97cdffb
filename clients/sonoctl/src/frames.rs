//! `frames save` and `record`: frames of the frame source, with the robot state each was
//! captured at, written as a recording (`sono_imaging::recording`) that `sono-imaging` replays
//! (`imaging.source = "replay"`, `imaging.replay_path = DIR`).

use std::path::Path;
use std::time::{Duration, Instant};

use sono_imaging::recording::Recording;
use sono_ipc::WaitOutcome;
use sono_ipc_types::topics;

use crate::exit::Exit;
use crate::link::Link;

/// When a capture ends.
#[derive(Clone, Copy, Debug)]
pub enum Until {
    /// After this many frames (`frames save --count`).
    Frames(u64),
    /// After this long (`record --seconds`), or at Ctrl-C.
    Elapsed(Duration),
}

/// What a capture wrote.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CaptureSummary {
    /// Frames written.
    pub frames: u64,
    /// Frames received but refused as invalid (bad size, NaN), with a message each.
    pub invalid: u64,
    /// Frames the source published that never reached us (gaps in the sequence numbers).
    pub missed: u64,
    /// From the first to the last frame written, s.
    pub span_s: f64,
}

/// Captures frames into a new recording at `dir` until `until`. Every received frame is
/// written, in order; a recording cut short (Ctrl-C, a write error) keeps what it has.
/// `no_frame_timeout` is how long to wait for the first (and each next) frame.
pub fn capture(
    link: &Link,
    dir: &Path,
    until: Until,
    no_frame_timeout: Duration,
) -> Result<CaptureSummary, Exit> {
    let mut recording = Recording::create(dir).map_err(|e| Exit::BadInput(e.to_string()))?;
    let frames = link.ipc.subscriber(topics::FRAMES)?;
    let mut summary = CaptureSummary::default();
    let (mut first_ns, mut last_ns, mut last_seq) = (None, 0u64, None::<u64>);
    let start = Instant::now();
    let mut last_frame_at = Instant::now();
    let mut failure = None;
    let done = |s: &CaptureSummary| match until {
        Until::Frames(n) => s.frames >= n,
        Until::Elapsed(d) => start.elapsed() >= d,
    };
    while !done(&summary) && failure.is_none() {
        if last_frame_at.elapsed() > no_frame_timeout {
            failure = Some(Exit::Timeout(format!(
                "no frame for {no_frame_timeout:?} after {} frames: is a frame source running?",
                summary.frames
            )));
            break;
        }
        match frames.wait(&link.ipc, Duration::from_millis(100)) {
            WaitOutcome::Interrupted => break,
            WaitOutcome::TimedOut => continue,
            WaitOutcome::Notified => {}
        }
        while let Some(frame) = frames.receive() {
            last_frame_at = Instant::now();
            if done(&summary) {
                break;
            }
            let seq = frame.header.seq;
            if let Some(prev) = last_seq
                && seq > prev + 1
            {
                summary.missed += seq - prev - 1;
            }
            last_seq = Some(seq);
            if let Err(e) = frame.validate() {
                eprintln!("sonoctl: frame {seq} not recorded: {e}");
                summary.invalid += 1;
                continue;
            }
            if let Err(e) = recording.append(&frame) {
                failure = Some(Exit::Failed(e.to_string()));
                break;
            }
            summary.frames += 1;
            first_ns.get_or_insert(frame.header.stamp_ns);
            last_ns = frame.header.stamp_ns;
        }
    }
    summary.span_s = first_ns.map_or(0.0, |f| last_ns.saturating_sub(f) as f64 * 1e-9);
    let written = recording
        .finish()
        .map_err(|e| Exit::Failed(e.to_string()))?;
    debug_assert_eq!(written, summary.frames);
    match failure {
        Some(exit) => Err(exit),
        None => Ok(summary),
    }
}

/// Prints what a capture wrote.
pub fn report(summary: &CaptureSummary, dir: &Path) {
    println!(
        "recorded {} frames over {:.1} s in {} ({} invalid, {} missed)",
        summary.frames,
        summary.span_s,
        dir.display(),
        summary.invalid,
        summary.missed
    );
}
