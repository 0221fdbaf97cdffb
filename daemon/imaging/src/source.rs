//! The narrow frame-source trait, what a source hands out, its errors, and cropping.

use std::path::PathBuf;

use sono_ipc_types::{FRAME_MAX_SIDE, FrameSource as SourceKind};
use thiserror::Error;

use crate::recording::RecordedFrame;

/// A region of the grabbed picture: the ultrasound image inside the video frame
/// (`[imaging] crop_px`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Crop {
    /// Left column, pixels.
    pub x: u32,
    /// Top row, pixels.
    pub y: u32,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

impl Crop {
    /// From `[x, y, width, height]` as in `imaging.crop_px`.
    pub fn from_px([x, y, width, height]: [u32; 4]) -> Self {
        Self {
            x,
            y,
            width,
            height,
        }
    }

    /// Whether the region lies inside a `width` x `height` picture.
    pub fn fits(&self, width: u32, height: u32) -> bool {
        u64::from(self.x) + u64::from(self.width) <= u64::from(width)
            && u64::from(self.y) + u64::from(self.height) <= u64::from(height)
    }
}

impl core::fmt::Display for Crop {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "[{}, {}, {}, {}]",
            self.x, self.y, self.width, self.height
        )
    }
}

/// The bytes a buffer must hold for [`copy_region`] to read `crop` from it: up to the last
/// byte of its last pixel (a driver's last row may lack the padding up to `stride`).
pub fn region_bytes(stride: usize, step: usize, offset: usize, crop: Crop) -> usize {
    if crop.width == 0 || crop.height == 0 {
        return 0;
    }
    let last_row = (crop.y + crop.height - 1) as usize;
    let last_col = (crop.x + crop.width - 1) as usize;
    last_row * stride + offset + last_col * step + 1
}

/// Copies the crop region of a grey picture (`stride` bytes per row, pixel `i` of a row at byte
/// `offset + i * step`) into `out`, row-major and tightly packed. A `src` shorter than
/// [`region_bytes`] is not read: `out` is left empty and the result is false.
///
/// Used for plain grey (`step` 1) and for the luma plane of packed YUV (`step` 2).
pub fn copy_region(
    src: &[u8],
    stride: usize,
    step: usize,
    offset: usize,
    crop: Crop,
    out: &mut Vec<u8>,
) -> bool {
    out.clear();
    if src.len() < region_bytes(stride, step, offset, crop) {
        return false;
    }
    let (x, w) = (crop.x as usize, crop.width as usize);
    for row in crop.y as usize..(crop.y + crop.height) as usize {
        let start = row * stride + offset + x * step;
        if step == 1 {
            out.extend_from_slice(&src[start..start + w]);
        } else {
            out.extend((0..w).map(|i| src[start + i * step]));
        }
    }
    true
}

/// Checks that a picture fits a [`sono_ipc_types::UsFrame`] (each side 1..=1024).
pub fn check_size(name: &str, width: u32, height: u32) -> Result<(), SourceError> {
    let ok = |side: u32| (1..=FRAME_MAX_SIDE).contains(&side);
    if ok(width) && ok(height) {
        Ok(())
    } else {
        Err(SourceError::TooLarge {
            name: name.to_owned(),
            width,
            height,
        })
    }
}

/// One grabbed grey image, borrowed from the source until its next call.
#[derive(Debug)]
pub struct Grabbed<'a> {
    /// `width * height` grey pixels, row-major, already cropped.
    pub pixels: &'a [u8],
    /// Width, pixels (at most 1024).
    pub width: u32,
    /// Height, pixels (at most 1024).
    pub height: u32,
    /// When the picture was captured, `CLOCK_MONOTONIC` nanoseconds.
    pub capture_ns: u64,
    /// Where the pixels came from: a file name or a device.
    pub name: &'a str,
    /// Pixel spacing (lateral, axial, m) when the source knows it (a recording); otherwise the
    /// configured one applies.
    pub pixel_spacing_m: Option<[f64; 2]>,
    /// Receive gain, dB, when the source knows it (a recording).
    pub gain_db: Option<f64>,
    /// The frame's line of a recording, with the robot state it was captured at.
    pub recorded: Option<&'a RecordedFrame>,
}

/// What a poll of a source gave.
#[derive(Debug)]
pub enum Next<'a> {
    /// A new frame.
    Frame(Grabbed<'a>),
    /// Nothing yet (not due, or the device had nothing within its poll timeout); poll again.
    Pending,
    /// The source has no more frames (a replay that does not loop).
    Finished,
}

/// A source of grey ultrasound pictures.
///
/// Time is passed in: a source paces or stamps from `now_ns` (`CLOCK_MONOTONIC`) and never reads
/// the clock for pacing itself (a V4L2 source stamps from the driver's buffer time stamps).
pub trait FrameSource {
    /// Which [`SourceKind`] the published frames carry.
    fn kind(&self) -> SourceKind;

    /// A one-line description for logs (device and format, or directory and frame count).
    fn describe(&self) -> String;

    /// Returns the next frame if one is due at `now_ns`. May block briefly (a V4L2 source waits
    /// up to its poll timeout for the driver).
    fn next_frame(&mut self, now_ns: u64) -> Result<Next<'_>, SourceError>;
}

/// Why a source could not be opened or read. Every variant names the file or device.
#[derive(Debug, Error)]
pub enum SourceError {
    /// The replay path does not exist.
    #[error("{}: no such file or directory", path.display())]
    NotFound {
        /// The missing path.
        path: PathBuf,
    },
    /// The replay path is not a directory.
    #[error("{}: not a directory (a replay is a directory of PNGs or a recording)", path.display())]
    NotADirectory {
        /// The path.
        path: PathBuf,
    },
    /// Reading a file or directory failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A replay directory holds a file that is not a PNG.
    #[error("{}: not a PNG file (a replay directory holds only *.png frames)", path.display())]
    NotPng {
        /// The file.
        path: PathBuf,
    },
    /// A PNG could not be decoded.
    #[error("{}: cannot decode PNG: {reason}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        reason: String,
    },
    /// A replay directory or recording has no frames.
    #[error("{}: no frames to replay (no *.png files, or an empty frames.jsonl)", path.display())]
    Empty {
        /// The directory.
        path: PathBuf,
    },
    /// The crop region does not lie inside a picture.
    #[error(
        "{name}: picture is {width}x{height}, but the crop region {crop} (imaging.crop_px x, y, width, height) does not fit inside it"
    )]
    CropOutside {
        /// The file or device.
        name: String,
        /// Picture width.
        width: u32,
        /// Picture height.
        height: u32,
        /// The crop region.
        crop: Crop,
    },
    /// A frame is larger than a `UsFrame` holds after cropping.
    #[error(
        "{name}: frame is {width}x{height} after cropping; a UsFrame holds at most {max}x{max} (set imaging.crop_px to the ultrasound picture)",
        max = FRAME_MAX_SIDE
    )]
    TooLarge {
        /// The file or device.
        name: String,
        /// Width after cropping.
        width: u32,
        /// Height after cropping.
        height: u32,
    },
    /// A recording's `frames.jsonl` or `recording.json` is malformed.
    #[error("{}:{line}: {reason}", path.display())]
    BadRecording {
        /// The file.
        path: PathBuf,
        /// 1-based line (0: the whole file).
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A V4L2 call failed.
    #[error("{device}: {operation}: {reason}")]
    Device {
        /// The device path.
        device: String,
        /// What was being done.
        operation: &'static str,
        /// What the driver said.
        reason: String,
    },
    /// This build has no V4L2 support.
    #[error(
        "{device}: this sono-imaging was built without V4L2 support; rebuild with `--features v4l2` (the v4l crate's bindgen needs libclang)"
    )]
    V4l2Unavailable {
        /// The device asked for.
        device: String,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_region_read_ends_at_its_last_pixel_and_copies_from_exactly_that_many_bytes() {
        // YUYV 6 x 4, luma at even bytes, rows padded to 16 bytes; the crop's last pixel is
        // column 4 of row 3.
        let crop = Crop::from_px([2, 1, 3, 3]);
        let need = region_bytes(16, 2, 0, crop);
        assert_eq!(need, 3 * 16 + 4 * 2 + 1);
        let src: Vec<u8> = (0..need as u8).collect();
        let mut out = Vec::new();
        assert!(copy_region(&src, 16, 2, 0, crop, &mut out));
        assert_eq!(out, [20, 22, 24, 36, 38, 40, 52, 54, 56]);
        assert!(!copy_region(&src[..need - 1], 16, 2, 0, crop, &mut out));
        assert!(out.is_empty());
        assert_eq!(region_bytes(16, 1, 0, Crop::from_px([0, 0, 0, 4])), 0);
    }
}
