//! The publishing loop of `sono-imaging`: poll the source, stamp each frame with the nearest
//! robot state, write it in place into shared memory.

use std::time::Duration;

use sono_ipc::{Ipc, IpcError, now_ns};
use sono_ipc_types::{Header, RobotState, topics};
use tracing::{error, info, warn};

use crate::source::{FrameSource, Next, SourceError};
use crate::stamp::{StallEvent, StallMonitor, StateRing};

/// Settings of the loop that do not come from the source.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunOptions {
    /// Pixel spacing (lateral, axial, m) for frames whose source does not know it
    /// (`[imaging] pixel_spacing_m`).
    pub pixel_spacing_m: [f64; 2],
    /// Receive gain for frames whose source does not know it, dB.
    pub gain_db: f64,
    /// A source without a frame for longer than this is reported as stalled.
    pub stall_after: Duration,
    /// Recent states kept to find the one nearest to each capture stamp.
    pub state_ring: usize,
    /// A frame whose nearest state is further than this from its capture gets none (a zeroed
    /// state: not settled), rather than an old state's pose and `settled` flag.
    pub max_state_gap: Duration,
}

impl RunOptions {
    /// Defaults for a frame rate: stall after 10 frame periods (at least 0.5 s), 256 states.
    pub fn for_rate(pixel_spacing_m: [f64; 2], frame_rate_hz: f64) -> Self {
        let period_s = 1.0 / frame_rate_hz.clamp(0.1, 1000.0);
        Self {
            pixel_spacing_m,
            gain_db: 0.0,
            stall_after: Duration::from_secs_f64((10.0 * period_s).max(0.5)),
            state_ring: 256,
            max_state_gap: Duration::from_nanos(sono_ipc_types::FRAME_STATE_MAX_GAP_NS),
        }
    }
}

/// What a run did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunSummary {
    /// Frames published.
    pub published: u64,
    /// Frames that could not be sent (no shared-memory chunk free).
    pub not_sent: u64,
    /// Received states dropped as invalid.
    pub invalid_states: u64,
    /// Stalls reported.
    pub stalls: u64,
    /// Frames published with no state near their capture (no controller state yet, or none
    /// within `max_state_gap`).
    pub unstamped: u64,
    /// The source ended (a replay that does not loop); otherwise a signal stopped the run.
    pub finished: bool,
}

/// Why the loop stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Opening the services failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The source failed (not a stall: those are reported and waited out).
    #[error(transparent)]
    Source(#[from] SourceError),
}

/// Publishes the source's frames on `topics::FRAMES` until SIGINT/SIGTERM or the end of the
/// source. Each frame is stamped with the state from `topics::STATE` nearest to its capture
/// time (a zeroed state, seq 0, when none is within `max_state_gap`: before any arrived, or
/// while the controller is silent). Stalls (once per stall), unstamped stretches and unsent
/// frames are logged (`tracing`).
pub fn run(
    ipc: &Ipc,
    source: &mut dyn FrameSource,
    options: &RunOptions,
) -> Result<RunSummary, RunError> {
    let states = ipc.subscriber(topics::STATE)?;
    let frames = ipc.publisher(topics::FRAMES)?;
    let kind = source.kind() as u32;
    let mut ring = StateRing::new(options.state_ring);
    let stall_ns = options.stall_after.as_nanos().min(u128::from(u64::MAX)) as u64;
    let mut stall = StallMonitor::new(stall_ns, now_ns());
    let mut summary = RunSummary::default();
    let gap_ns = options.max_state_gap.as_nanos().min(u128::from(u64::MAX)) as u64;
    let mut seq = 0u64;
    let mut unstamped_since: Option<u64> = None;
    let drain = |ring: &mut StateRing, summary: &mut RunSummary| {
        let mut invalid = 0;
        states.receive_all(|s| match s.validate() {
            Ok(()) => ring.push(*s),
            Err(_) => invalid += 1,
        });
        summary.invalid_states += invalid;
    };
    while !ipc.shutdown_requested() {
        drain(&mut ring, &mut summary);
        let now = now_ns();
        let grabbed = match source.next_frame(now)? {
            Next::Finished => {
                summary.finished = true;
                break;
            }
            Next::Pending => {
                if let Some(StallEvent::Stalled { since_ns }) = stall.idle(now) {
                    summary.stalls += 1;
                    warn!(
                        "source stalled: no frame for {} ms ({}); waiting",
                        since_ns / 1_000_000,
                        source.describe()
                    );
                }
                // Short, so that states keep being drained and a signal is seen promptly.
                ipc.sleep(Duration::from_millis(1));
                continue;
            }
            Next::Frame(grabbed) => grabbed,
        };
        if let Some(StallEvent::Resumed { gap_ns }) = stall.frame(now) {
            info!(
                "source resumed after {} ms without frames",
                gap_ns / 1_000_000
            );
        }
        seq += 1;
        let capture_ns = grabbed.capture_ns;
        // The states that came in while the source waited for this frame.
        drain(&mut ring, &mut summary);
        let state = match ring
            .nearest(capture_ns)
            .filter(|s| s.header.stamp_ns.abs_diff(capture_ns) <= gap_ns)
        {
            Some(s) => {
                if let Some(first) = unstamped_since.take() {
                    info!("frames stamped with robot states again (after frame {first})");
                }
                *s
            }
            None => {
                summary.unstamped += 1;
                // (Before the first state, a controller that is not up yet: nothing to say.)
                if unstamped_since.is_none() && !ring.is_empty() {
                    warn!(
                        "no robot state within {} ms of frame {seq}: published without one \
                         (not settled) until the controller's states come back",
                        gap_ns / 1_000_000
                    );
                    unstamped_since = Some(seq);
                }
                RobotState::new(Header::new(0, capture_ns))
            }
        };
        let spacing = grabbed.pixel_spacing_m.unwrap_or(options.pixel_spacing_m);
        let gain = grabbed.gain_db.unwrap_or(options.gain_db);
        let n = grabbed.pixels.len();
        let sent = frames.publish_in_place(|msg| {
            msg.header = Header::new(seq, capture_ns);
            msg.width = grabbed.width;
            msg.height = grabbed.height;
            msg.source = kind;
            msg.reserved = 0;
            msg.pixel_spacing_m = spacing;
            msg.gain_db = gain;
            msg.state = state;
            msg.pixels[..n].copy_from_slice(grabbed.pixels);
        });
        match sent {
            Ok(()) => summary.published += 1,
            Err(e) => {
                summary.not_sent += 1;
                error!("frame {seq} not sent: {e}");
            }
        }
    }
    Ok(summary)
}
