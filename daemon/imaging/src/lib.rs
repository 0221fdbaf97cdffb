//! Frame sources and the `sono-imaging` process (see `DESIGN.md`, "Imaging and scoring").
//!
//! - [`FrameSource`] is the narrow trait every source implements: poll with `now_ns`, get a
//!   cropped grey picture with its `CLOCK_MONOTONIC` capture stamp. Implementations:
//!   [`ReplaySource`] (a directory of PNGs or a [recording](recording)) and, with the `v4l2`
//!   feature, `V4l2Source` (a V4L2 frame grabber). The HIL world publishes its frames itself.
//! - [`recording`] defines the recording format and its writer [`Recording`] (used by
//!   `sonoctl record`).
//! - [`run()`] is the process's loop: it stamps every frame with the [`RobotState`] nearest to
//!   its capture time and publishes it in place on `topics::FRAMES`.
//!
//! [`RobotState`]: sono_ipc_types::RobotState

pub mod recording;
mod replay;
mod run;
mod source;
mod stamp;
#[cfg(feature = "v4l2")]
mod v4l2;

pub use recording::{RecordedFrame, RecordedState, Recording};
pub use replay::{ReplayOptions, ReplaySource};
pub use run::{RunError, RunOptions, RunSummary, run};
pub use source::{Crop, FrameSource, Grabbed, Next, SourceError, check_size, copy_region};
pub use stamp::{StallEvent, StallMonitor, StateRing};
#[cfg(feature = "v4l2")]
pub use v4l2::{V4l2Options, V4l2Source};

/// Whether this build includes the V4L2 grabber (feature `v4l2`).
pub const HAS_V4L2: bool = cfg!(feature = "v4l2");

/// A zeroed [`UsFrame`](sono_ipc_types::UsFrame) on the heap (1 MiB: never on the stack), for
/// tests and tools that build frames outside shared memory.
pub fn boxed_frame() -> Box<sono_ipc_types::UsFrame> {
    let layout = std::alloc::Layout::new::<sono_ipc_types::UsFrame>();
    // SAFETY: the layout has a non-zero size; `UsFrame` is `PlainData` (integers, floats and
    // arrays of them only), so all-zero bytes are a valid value, and the pointer comes from the
    // global allocator with `UsFrame`'s layout, as `Box::from_raw` requires.
    unsafe {
        let ptr = std::alloc::alloc_zeroed(layout).cast::<sono_ipc_types::UsFrame>();
        if ptr.is_null() {
            std::alloc::handle_alloc_error(layout);
        }
        Box::from_raw(ptr)
    }
}

/// Opens the V4L2 source, or explains that this build has none.
#[cfg(feature = "v4l2")]
pub fn open_v4l2(
    device: &str,
    crop: Crop,
    rate_hz: f64,
) -> Result<Box<dyn FrameSource>, SourceError> {
    let options = V4l2Options {
        crop,
        rate_hz,
        poll_timeout: std::time::Duration::from_millis(50),
    };
    Ok(Box::new(V4l2Source::open(device, options)?))
}

/// Opens the V4L2 source, or explains that this build has none.
#[cfg(not(feature = "v4l2"))]
pub fn open_v4l2(
    device: &str,
    _crop: Crop,
    _rate_hz: f64,
) -> Result<Box<dyn FrameSource>, SourceError> {
    Err(SourceError::V4l2Unavailable {
        device: device.to_owned(),
    })
}
