//! `V4l2Source`: a V4L2 video grabber on the ultrasound machine's video output (feature `v4l2`).
//!
//! - Format: the device's current frame size with the first pixel format it offers of `GREY`,
//!   `YUYV`, `UYVY` (in that order); for packed YUV only the luma plane is kept, which is the
//!   grey B-mode picture.
//! - Streaming: mmap, 4 buffers; each poll waits up to the poll timeout for a buffer, so a stalled
//!   grabber yields [`Next::Pending`] instead of blocking the loop (see `Buffers` for how this
//!   works around `v4l`'s `Stream::next` after a timeout).
//! - Capture stamps: when the driver marks its buffers `V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC` (every
//!   modern capture driver, uvcvideo included), the buffer time stamp is already
//!   `CLOCK_MONOTONIC` (the kernel stamps with `ktime_get_ns`) and is used as is, converted from
//!   its `timeval` to ns. Other timestamp types (`UNKNOWN`, `COPY`) cannot be mapped to the
//!   monotonic clock; then the dequeue time (the clock read when the buffer is handed over) is
//!   the stamp, later than the real capture by the driver's latency.
//! - Rate: the device is asked for the configured frame interval (best effort); frames that come
//!   sooner than 3/4 of the period after the last one handed out are dropped.
//! - Crop: `[imaging] crop_px`, checked against the negotiated size at open.

use std::time::Duration;

use sono_ipc_types::FrameSource as SourceKind;
use v4l::buffer::{Flags, Type};
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::video::capture::Parameters;
use v4l::{Device, FourCC};

use crate::source::{Crop, FrameSource, Grabbed, Next, SourceError, check_size, copy_region};

/// The luma layout of the negotiated pixel format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Layout {
    /// 8-bit grey.
    Grey,
    /// Packed Y0 U Y1 V.
    Yuyv,
    /// Packed U Y0 V Y1.
    Uyvy,
}

impl Layout {
    fn step_offset(self) -> (usize, usize) {
        match self {
            Self::Grey => (1, 0),
            Self::Yuyv => (2, 0),
            Self::Uyvy => (2, 1),
        }
    }
}

const PREFERRED: [(&[u8; 4], Layout); 3] = [
    (b"GREY", Layout::Grey),
    (b"YUYV", Layout::Yuyv),
    (b"UYVY", Layout::Uyvy),
];

/// Options of a V4L2 grabber.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct V4l2Options {
    /// Ultrasound picture inside the video frame.
    pub crop: Crop,
    /// Frames per second wanted.
    pub rate_hz: f64,
    /// Longest wait for one buffer in a poll.
    pub poll_timeout: Duration,
}

/// Where the mmap stream's buffers are, as far as `v4l`'s `Stream::next` is concerned.
///
/// `next` re-queues the buffer it handed out last, then dequeues; after a dequeue that timed
/// out, that buffer is already queued and a second `next` would queue it twice (`EINVAL`).
/// So in steady state the source polls the descriptor itself and calls `next` only when a
/// buffer is ready, and after a timeout inside `next` it first takes a buffer back with a bare
/// `dequeue` (dropping that one picture) before using `next` again.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Buffers {
    /// Streaming not started.
    Fresh,
    /// We hold the buffer `next` returned last; all others are queued.
    Held,
    /// Every buffer is queued, `next`'s bookkeeping points at a queued one.
    AllQueued,
}

/// A V4L2 capture device streaming through mmap buffers.
pub struct V4l2Source {
    device: String,
    stream: Stream<'static>,
    buffers: Buffers,
    poll_timeout_ms: i32,
    _dev: Device,
    layout: Layout,
    fourcc: FourCC,
    frame_width: u32,
    frame_height: u32,
    stride: usize,
    crop: Crop,
    min_interval_ns: u64,
    last_ns: Option<u64>,
    pixels: Vec<u8>,
}

impl core::fmt::Debug for V4l2Source {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.describe())
    }
}

fn device_error(device: &str, operation: &'static str, e: impl core::fmt::Display) -> SourceError {
    SourceError::Device {
        device: device.to_owned(),
        operation,
        reason: e.to_string(),
    }
}

impl V4l2Source {
    /// Opens `device`, negotiates a grey or YUV format at its current size, checks the crop
    /// region and starts nothing yet (streaming starts at the first poll).
    pub fn open(device: &str, options: V4l2Options) -> Result<Self, SourceError> {
        let dev = Device::with_path(device).map_err(|e| device_error(device, "open", e))?;
        let caps = dev
            .query_caps()
            .map_err(|e| device_error(device, "VIDIOC_QUERYCAP", e))?;
        let needed = v4l::capability::Flags::VIDEO_CAPTURE | v4l::capability::Flags::STREAMING;
        if !caps.capabilities.contains(needed) {
            return Err(device_error(
                device,
                "VIDIOC_QUERYCAP",
                format!(
                    "{} ({}) is not a streaming single-plane capture device: {}",
                    caps.card, caps.driver, caps.capabilities
                ),
            ));
        }
        let offered = dev
            .enum_formats()
            .map_err(|e| device_error(device, "VIDIOC_ENUM_FMT", e))?;
        let Some((fourcc, layout)) = PREFERRED.iter().find_map(|(code, layout)| {
            let cc = FourCC::new(code);
            offered
                .iter()
                .any(|d| d.fourcc == cc)
                .then_some((cc, *layout))
        }) else {
            let names: Vec<String> = offered.iter().map(|d| d.fourcc.to_string()).collect();
            return Err(device_error(
                device,
                "VIDIOC_ENUM_FMT",
                format!("offers {names:?}, none of GREY, YUYV, UYVY"),
            ));
        };
        let mut format = dev
            .format()
            .map_err(|e| device_error(device, "VIDIOC_G_FMT", e))?;
        format.fourcc = fourcc;
        let format = dev
            .set_format(&format)
            .map_err(|e| device_error(device, "VIDIOC_S_FMT", e))?;
        if format.fourcc != fourcc {
            return Err(device_error(
                device,
                "VIDIOC_S_FMT",
                format!("asked for {fourcc}, the driver chose {}", format.fourcc),
            ));
        }
        let crop = options.crop;
        if !crop.fits(format.width, format.height) {
            return Err(SourceError::CropOutside {
                name: device.to_owned(),
                width: format.width,
                height: format.height,
                crop,
            });
        }
        check_size(device, crop.width, crop.height)?;
        let fps = options.rate_hz.round().clamp(1.0, 240.0) as u32;
        // Best effort: many grabbers have a fixed rate; the decimation below copes.
        let _ = dev.set_params(&Parameters::with_fps(fps));
        let mut stream = Stream::with_buffers(&dev, Type::VideoCapture, 4)
            .map_err(|e| device_error(device, "VIDIOC_REQBUFS/mmap", e))?;
        stream.set_timeout(options.poll_timeout.max(Duration::from_millis(1)));
        let (step, _) = layout.step_offset();
        let stride = if format.stride > 0 {
            format.stride as usize
        } else {
            format.width as usize * step
        };
        if stride < format.width as usize * step {
            return Err(device_error(
                device,
                "VIDIOC_S_FMT",
                format!(
                    "{} bytes per line is less than {} pixels of {step} bytes",
                    stride, format.width
                ),
            ));
        }
        let rate = options.rate_hz.clamp(0.1, 1000.0);
        Ok(Self {
            device: device.to_owned(),
            stream,
            buffers: Buffers::Fresh,
            poll_timeout_ms: options.poll_timeout.as_millis().clamp(1, 10_000) as i32,
            _dev: dev,
            layout,
            fourcc,
            frame_width: format.width,
            frame_height: format.height,
            stride,
            crop,
            min_interval_ns: (0.75e9 / rate) as u64,
            last_ns: None,
            pixels: Vec::with_capacity(crop.width as usize * crop.height as usize),
        })
    }
}

/// A timeout or interruption: poll again.
fn transient(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::Interrupted
    )
}

/// `CLOCK_MONOTONIC` ns of a buffer time stamp when the driver uses that clock.
fn monotonic_stamp_ns(flags: Flags, sec: i64, usec: i64) -> Option<u64> {
    let monotonic = (flags & Flags::TIMESTAMP_MASK) == Flags::TIMESTAMP_MONOTONIC;
    (monotonic && sec >= 0 && usec >= 0).then(|| sec as u64 * 1_000_000_000 + usec as u64 * 1_000)
}

impl FrameSource for V4l2Source {
    fn kind(&self) -> SourceKind {
        SourceKind::V4l2
    }

    fn describe(&self) -> String {
        format!(
            "V4L2 {} ({} {}x{}, crop {})",
            self.device, self.fourcc, self.frame_width, self.frame_height, self.crop
        )
    }

    fn next_frame(&mut self, _now_ns: u64) -> Result<Next<'_>, SourceError> {
        match self.buffers {
            Buffers::Fresh => {}
            Buffers::Held => match self
                .stream
                .handle()
                .poll(libc::POLLIN, self.poll_timeout_ms)
            {
                Ok(0) => return Ok(Next::Pending),
                Ok(_) => {}
                Err(e) if transient(&e) => return Ok(Next::Pending),
                Err(e) => return Err(device_error(&self.device, "poll", e)),
            },
            Buffers::AllQueued => {
                return match CaptureStream::dequeue(&mut self.stream) {
                    Ok(_) => {
                        self.buffers = Buffers::Held;
                        Ok(Next::Pending)
                    }
                    Err(e) if transient(&e) => Ok(Next::Pending),
                    Err(e) => Err(device_error(&self.device, "VIDIOC_DQBUF", e)),
                };
            }
        }
        let (bytes, meta) = match CaptureStream::next(&mut self.stream) {
            Ok(got) => got,
            Err(e) if transient(&e) => {
                self.buffers = Buffers::AllQueued;
                return Ok(Next::Pending);
            }
            Err(e) => return Err(device_error(&self.device, "VIDIOC_QBUF/DQBUF", e)),
        };
        self.buffers = Buffers::Held;
        if meta.flags.contains(Flags::ERROR) {
            return Ok(Next::Pending);
        }
        // Without the driver's own stamp: the time it handed the buffer over (after the wait,
        // not `now_ns`, which was taken before it).
        let capture_ns = monotonic_stamp_ns(meta.flags, meta.timestamp.sec, meta.timestamp.usec)
            .unwrap_or_else(sono_ipc::now_ns);
        if let Some(last) = self.last_ns
            && capture_ns < last.saturating_add(self.min_interval_ns)
        {
            return Ok(Next::Pending);
        }
        let (step, offset) = self.layout.step_offset();
        let used = (meta.bytesused as usize).min(bytes.len());
        // A short buffer (driver hiccup) is skipped rather than published as a torn picture.
        if !copy_region(
            &bytes[..used],
            self.stride,
            step,
            offset,
            self.crop,
            &mut self.pixels,
        ) {
            return Ok(Next::Pending);
        }
        self.last_ns = Some(capture_ns);
        Ok(Next::Frame(Grabbed {
            pixels: &self.pixels,
            width: self.crop.width,
            height: self.crop.height,
            capture_ns,
            name: &self.device,
            pixel_spacing_m: None,
            gain_db: None,
            recorded: None,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_buffer_stamps_are_used_and_others_are_not() {
        let mono = Flags::TIMESTAMP_MONOTONIC;
        assert_eq!(monotonic_stamp_ns(mono, 12, 345), Some(12_000_345_000));
        assert_eq!(monotonic_stamp_ns(Flags::TIMESTAMP_COPY, 12, 345), None);
        assert_eq!(monotonic_stamp_ns(Flags::default(), 12, 345), None);
    }
}
