//! The scorer process's loop: newest frame in, [`QualityScore`] out.
//!
//! [`serve`] waits on `frames`, takes the newest unread frame (older unread ones are dropped:
//! the planner wants the current image, not a backlog), validates it, scores it and publishes
//! the score with the robot state at capture. A malformed frame or a failed inference is
//! counted and logged, never fatal. Every `stats_period` it logs one line of statistics; it
//! returns on SIGINT or SIGTERM.

use std::time::{Duration, Instant};

use tracing::{error, info, warn};

use sono_ipc::types::{Header, QualityMethod, QualityScore, UsFrame, topics};
use sono_ipc::{Ipc, IpcError, WaitOutcome, now_ns};

use crate::model::Score;
use crate::scorer::Scorer;

/// Timing of the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServeOptions {
    /// How often a statistics line is logged (default 10 s: a day of them is 8640 journal
    /// lines).
    pub stats_period: Duration,
    /// Longest wait for a frame before checking for shutdown and statistics (default 100 ms).
    pub wait_timeout: Duration,
}

impl Default for ServeOptions {
    fn default() -> Self {
        Self {
            stats_period: Duration::from_secs(10),
            wait_timeout: Duration::from_millis(100),
        }
    }
}

/// Counters since start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Totals {
    /// Frames scored and published.
    pub scored: u64,
    /// Frames published by the source but never scored (sequence gaps: overwritten in the
    /// subscriber's buffer or skipped for a newer one).
    pub dropped: u64,
    /// Frames received but rejected: invalid, or scoring failed.
    pub rejected: u64,
    /// Scores that could not be published.
    pub publish_failed: u64,
}

/// Counts the frames a source published that were never taken, from sequence gaps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GapCounter {
    last: Option<u64>,
}

impl GapCounter {
    /// Records a taken frame's sequence number; returns how many were skipped since the last.
    /// A sequence number that does not increase (a restarted source) counts nothing.
    pub fn take(&mut self, seq: u64) -> u64 {
        let skipped = match self.last {
            Some(last) if seq > last => seq - last - 1,
            _ => 0,
        };
        self.last = Some(seq);
        skipped
    }
}

/// Why a frame was not scored.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Rejected {
    /// The frame failed `UsFrame::validate`.
    #[error("invalid frame: {0}")]
    Invalid(String),
    /// Scoring failed.
    #[error("scoring failed: {0}")]
    Score(String),
    /// The score itself failed `QualityScore::validate` (e.g. a NaN from the model).
    #[error("invalid score: {0}")]
    InvalidScore(String),
}

/// Validates and scores one frame.
pub fn score_frame(scorer: &mut Scorer, frame: &UsFrame) -> Result<Score, Rejected> {
    frame
        .validate()
        .map_err(|e| Rejected::Invalid(e.to_string()))?;
    let pixels = frame
        .image()
        .ok_or_else(|| Rejected::Invalid("impossible size".to_owned()))?;
    scorer
        .score_pixels(pixels, frame.width as usize, frame.height as usize)
        .map_err(|e| Rejected::Score(e.to_string()))
}

/// The message for a score of `frame` published at `now_ns`: latency is `now_ns` minus the
/// capture stamp; the capture pose, force and settled flag come from the frame's robot state.
pub fn quality_message(
    frame: &UsFrame,
    score: Score,
    method: QualityMethod,
    model_id: u64,
    seq: u64,
    now_ns: u64,
) -> QualityScore {
    QualityScore {
        header: Header::new(seq, now_ns),
        frame_seq: frame.header.seq,
        frame_stamp_ns: frame.header.stamp_ns,
        q: score.q,
        probs: score.probs,
        latency_ns: now_ns.saturating_sub(frame.header.stamp_ns),
        model_id,
        method: method as u32,
        settled_at_capture: frame.state.settled,
        region_pos_m: frame.state.region_pos_m,
        contact_force_n: frame.state.contact_force_n,
    }
}

/// Frame-to-score latencies of one statistics period.
#[derive(Clone, Debug, Default)]
pub struct LatencyWindow {
    samples_ns: Vec<u64>,
}

impl LatencyWindow {
    /// Adds one latency.
    pub fn push(&mut self, ns: u64) {
        self.samples_ns.push(ns);
    }

    /// Samples in the window.
    pub fn len(&self) -> usize {
        self.samples_ns.len()
    }

    /// True when no sample was added since the last [`LatencyWindow::clear`].
    pub fn is_empty(&self) -> bool {
        self.samples_ns.is_empty()
    }

    /// The `p`-quantile (0..=1, nearest rank) in nanoseconds; `None` when empty. Sorts the
    /// window in place.
    pub fn quantile_ns(&mut self, p: f64) -> Option<u64> {
        if self.samples_ns.is_empty() {
            return None;
        }
        self.samples_ns.sort_unstable();
        let n = self.samples_ns.len();
        let rank = ((p.clamp(0.0, 1.0) * n as f64).ceil() as usize).clamp(1, n);
        Some(self.samples_ns[rank - 1])
    }

    /// Empties the window, keeping its capacity.
    pub fn clear(&mut self) {
        self.samples_ns.clear();
    }
}

/// Rejections logged one by one before only the counters speak.
const REJECTIONS_LOGGED: u64 = 20;

/// Runs the scorer loop on `ipc` until SIGINT or SIGTERM, with a log line (`tracing`) at
/// start, every `stats_period`, for the first rejections and at the end.
pub fn serve(ipc: &Ipc, scorer: &mut Scorer, options: &ServeOptions) -> Result<Totals, IpcError> {
    let frames = ipc.subscriber(topics::FRAMES)?;
    let quality = ipc.publisher(topics::QUALITY)?;
    let ns = ipc.namespace();
    let method = scorer.method();
    let model_id = scorer.model_id();
    info!(
        "ready: {}; {} -> {}",
        scorer.describe(),
        ns.service_name(topics::FRAMES.name),
        ns.service_name(topics::QUALITY.name)
    );
    let mut totals = Totals::default();
    let mut gaps = GapCounter::default();
    let mut window = LatencyWindow::default();
    let mut period_start = Instant::now();
    let mut period_scored = 0u64;
    let mut last_reject: Option<String> = None;
    let mut seq = 0u64;
    loop {
        if frames.wait(ipc, options.wait_timeout) == WaitOutcome::Interrupted {
            break;
        }
        let mut newest = None;
        while let Some(sample) = frames.receive() {
            newest = Some(sample);
        }
        if let Some(frame) = newest {
            totals.dropped += gaps.take(frame.header.seq);
            let outcome = score_frame(scorer, &frame).and_then(|score| {
                seq += 1;
                let message = quality_message(&frame, score, method, model_id, seq, now_ns());
                message
                    .validate()
                    .map_err(|e| Rejected::InvalidScore(e.to_string()))?;
                Ok(message)
            });
            drop(frame);
            match outcome {
                Ok(message) => match quality.publish(&message) {
                    Ok(()) => {
                        totals.scored += 1;
                        period_scored += 1;
                        window.push(message.latency_ns);
                    }
                    Err(e) => {
                        totals.publish_failed += 1;
                        error!("publishing a score failed: {e}");
                    }
                },
                Err(reason) => {
                    totals.rejected += 1;
                    if totals.rejected <= REJECTIONS_LOGGED {
                        warn!("frame rejected: {reason}");
                    }
                    last_reject = Some(reason.to_string());
                }
            }
        }
        let elapsed = period_start.elapsed();
        if elapsed >= options.stats_period {
            log_stats(
                period_scored as f64 / elapsed.as_secs_f64(),
                &totals,
                &mut window,
                last_reject.as_deref(),
            );
            window.clear();
            period_scored = 0;
            period_start = Instant::now();
        }
    }
    info!(
        "stopped: scored {}, dropped {}, rejected {}, publish failed {}",
        totals.scored, totals.dropped, totals.rejected, totals.publish_failed
    );
    Ok(totals)
}

fn log_stats(rate: f64, totals: &Totals, window: &mut LatencyWindow, last_reject: Option<&str>) {
    let ms =
        |ns: Option<u64>| ns.map_or_else(|| "-".to_owned(), |v| format!("{:.2}", v as f64 / 1e6));
    let p50 = ms(window.quantile_ns(0.5));
    let p99 = ms(window.quantile_ns(0.99));
    let reject = last_reject.map_or_else(String::new, |r| format!(" (last: {r})"));
    info!(
        "{rate:.1} frames/s, scored {}, dropped {}, rejected {}{reject}, latency p50 {p50} ms p99 {p99} ms",
        totals.scored, totals.dropped, totals.rejected
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_skipped_frames_and_a_restarted_source_counts_none() {
        let mut g = GapCounter::default();
        assert_eq!(g.take(5), 0);
        assert_eq!(g.take(6), 0);
        assert_eq!(g.take(9), 2);
        assert_eq!(g.take(1), 0);
        assert_eq!(g.take(3), 1);
    }

    #[test]
    fn quantiles_use_the_nearest_rank() {
        let mut w = LatencyWindow::default();
        assert_eq!(w.quantile_ns(0.5), None);
        for v in (1..=100).rev() {
            w.push(v);
        }
        assert_eq!(w.quantile_ns(0.5), Some(50));
        assert_eq!(w.quantile_ns(0.99), Some(99));
        assert_eq!(w.quantile_ns(1.0), Some(100));
        w.clear();
        assert!(w.is_empty());
    }
}
