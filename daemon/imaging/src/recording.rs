//! The recording format and its writer.
//!
//! A recording is a directory:
//!
//! ```text
//! DIR/recording.json      {"format":"sono-recording","version":1}
//! DIR/frames.jsonl        one RecordedFrame per line, in capture order
//! DIR/frames/000000.png   8-bit grey PNG of each frame (the UsFrame's pixels, already cropped)
//! ```
//!
//! Each line of `frames.jsonl` is written after its PNG, and flushed, so that a recorder that is
//! killed leaves a valid prefix; a reader ignores a last line without its newline. `sonoctl
//! record` writes this format with [`Recording`]; [`crate::ReplaySource`] replays it.

use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use image::ImageEncoder;
use image::codecs::png::PngEncoder;
use serde::{Deserialize, Serialize};
use sono_ipc_types::{
    ContactPhase, ControlMode, FrameSource as SourceKind, Header, RobotState, UsFrame, WireEnum,
};

use crate::source::SourceError;

/// `format` in `recording.json`.
pub const RECORDING_FORMAT: &str = "sono-recording";
/// `version` in `recording.json`; a reader refuses other versions.
pub const RECORDING_VERSION: u32 = 1;

/// `recording.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingHeader {
    /// Always [`RECORDING_FORMAT`].
    pub format: String,
    /// [`RECORDING_VERSION`] of the writer.
    pub version: u32,
}

/// The robot state a frame was captured at, as a user needs it (pose, force, settled, mode).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedState {
    /// The controller's tick sequence number (0: no state was known).
    pub seq: u64,
    /// The state's stamp, `CLOCK_MONOTONIC` ns of the recording machine.
    pub stamp_ns: u64,
    /// `ControlMode` name (`Disabled`, `Enabled`, `Faulted`, `EStopped`, `Starting`).
    pub mode: String,
    /// `ContactPhase` name (`Idle`, `Approach`, `ForceRamp`, `Hold`, `Retract`).
    pub phase: String,
    /// Position and force within tolerance for the settle time.
    pub settled: bool,
    /// Latched fault bits (see `sono_ipc_types::FAULT_BITS`).
    pub fault_bits: u32,
    /// Probe tip in the base frame, m.
    pub tool_pos_m: [f64; 3],
    /// Probe orientation in the base frame (w, x, y, z).
    pub tool_quat_wxyz: [f64; 4],
    /// Probe tip in the region frame, m.
    pub region_pos_m: [f64; 3],
    /// Measured force in the tool frame, N.
    pub force_n: [f64; 3],
    /// Measured torque in the tool frame, N m.
    pub torque_nm: [f64; 3],
    /// Contact force along the probe axis, N, positive when pressing.
    pub contact_force_n: f64,
    /// Target being tracked: region x, m.
    pub target_x_m: f64,
    /// Target being tracked: region y, m.
    pub target_y_m: f64,
    /// Target contact force, N.
    pub target_force_n: f64,
}

fn name_of<T: WireEnum + core::fmt::Debug>(code: u32) -> String {
    T::from_code(code).map_or_else(|| format!("Unknown({code})"), |v| format!("{v:?}"))
}

fn code_of<T: WireEnum + core::fmt::Debug>(all: &[T], name: &str) -> Option<u32> {
    all.iter()
        .find(|v| format!("{v:?}") == name)
        .map(|v| v.code())
}

impl RecordedState {
    /// The user-facing fields of a state.
    pub fn from_state(s: &RobotState) -> Self {
        Self {
            seq: s.header.seq,
            stamp_ns: s.header.stamp_ns,
            mode: name_of::<ControlMode>(s.mode),
            phase: name_of::<ContactPhase>(s.phase),
            settled: s.settled == 1,
            fault_bits: s.fault_bits,
            tool_pos_m: s.tool_pos_m,
            tool_quat_wxyz: s.tool_quat_wxyz,
            region_pos_m: s.region_pos_m,
            force_n: s.force_n,
            torque_nm: s.torque_nm,
            contact_force_n: s.contact_force_n,
            target_x_m: s.target_x_m,
            target_y_m: s.target_y_m,
            target_force_n: s.target_force_n,
        }
    }

    /// A `RobotState` with these fields (the rest zero), or `None` for an unknown mode or phase.
    pub fn to_state(&self) -> Option<RobotState> {
        let mut s = RobotState::new(Header::new(self.seq, self.stamp_ns));
        s.mode = code_of(ControlMode::ALL, &self.mode)?;
        s.phase = code_of(ContactPhase::ALL, &self.phase)?;
        s.settled = u32::from(self.settled);
        s.fault_bits = self.fault_bits;
        s.tool_pos_m = self.tool_pos_m;
        s.tool_quat_wxyz = self.tool_quat_wxyz;
        s.region_pos_m = self.region_pos_m;
        s.force_n = self.force_n;
        s.torque_nm = self.torque_nm;
        s.contact_force_n = self.contact_force_n;
        s.target_x_m = self.target_x_m;
        s.target_y_m = self.target_y_m;
        s.target_force_n = self.target_force_n;
        Some(s)
    }
}

/// One line of `frames.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedFrame {
    /// The PNG, relative to the recording directory (`frames/000000.png`).
    pub file: String,
    /// The frame's sequence number on the `frames` topic.
    pub seq: u64,
    /// Capture stamp, `CLOCK_MONOTONIC` ns of the recording machine.
    pub capture_ns: u64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Where the frame came from: `Hil`, `V4l2` or `Replay`.
    pub source: String,
    /// Pixel spacing: lateral, axial, m.
    pub pixel_spacing_m: [f64; 2],
    /// Receive gain, dB.
    pub gain_db: f64,
    /// The robot state the frame was stamped with.
    pub state: RecordedState,
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> SourceError + '_ {
    move |source| SourceError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Writes a recording: [`Recording::create`], [`Recording::append`] per frame,
/// [`Recording::finish`].
#[derive(Debug)]
pub struct Recording {
    dir: PathBuf,
    index: File,
    frames: u64,
}

impl Recording {
    /// Creates the recording directory (and its parents). Refuses a directory that already
    /// holds a recording, so nothing is overwritten.
    pub fn create(dir: impl AsRef<Path>) -> Result<Self, SourceError> {
        let dir = dir.as_ref().to_owned();
        let index_path = dir.join("frames.jsonl");
        if index_path.exists() {
            return Err(SourceError::Io {
                path: index_path,
                source: std::io::Error::new(
                    std::io::ErrorKind::AlreadyExists,
                    "a recording is already there; choose another directory",
                ),
            });
        }
        let frames_dir = dir.join("frames");
        std::fs::create_dir_all(&frames_dir).map_err(io_error(&frames_dir))?;
        let header_path = dir.join("recording.json");
        let header = RecordingHeader {
            format: RECORDING_FORMAT.to_owned(),
            version: RECORDING_VERSION,
        };
        let text = serde_json::to_string(&header).expect("the header serializes");
        std::fs::write(&header_path, text + "\n").map_err(io_error(&header_path))?;
        let index = File::options()
            .create_new(true)
            .append(true)
            .open(&index_path)
            .map_err(io_error(&index_path))?;
        Ok(Self {
            dir,
            index,
            frames: 0,
        })
    }

    /// The recording directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Writes one received frame (its PNG, then its line). An invalid frame (bad size, NaN) is
    /// refused with the validation error.
    pub fn append(&mut self, frame: &UsFrame) -> Result<(), SourceError> {
        let name = format!("frames/{:06}.png", self.frames);
        let path = self.dir.join(&name);
        let bad = |reason: String| SourceError::BadRecording {
            path: path.clone(),
            line: 0,
            reason,
        };
        frame
            .validate()
            .map_err(|e| bad(format!("frame {} not recorded: {e}", frame.header.seq)))?;
        let pixels = frame.image().expect("validated size");
        // Encoded whole in memory, then written: `image::save_buffer` writes the end of the PNG
        // when its writer is dropped and loses the error there (a full disk left a truncated
        // file behind an index line that says it was recorded).
        let mut png = Vec::with_capacity(pixels.len() / 2 + 1024);
        PngEncoder::new(&mut png)
            .write_image(
                pixels,
                frame.width,
                frame.height,
                image::ExtendedColorType::L8,
            )
            .map_err(|e| bad(format!("cannot encode PNG: {e}")))?;
        std::fs::write(&path, &png).map_err(io_error(&path))?;
        let line = RecordedFrame {
            file: name,
            seq: frame.header.seq,
            capture_ns: frame.header.stamp_ns,
            width: frame.width,
            height: frame.height,
            source: name_of::<SourceKind>(frame.source),
            pixel_spacing_m: frame.pixel_spacing_m,
            gain_db: frame.gain_db,
            state: RecordedState::from_state(&frame.state),
        };
        let mut text = serde_json::to_string(&line).expect("a frame line serializes");
        text.push('\n');
        let index_path = self.dir.join("frames.jsonl");
        self.index
            .write_all(text.as_bytes())
            .map_err(io_error(&index_path))?;
        self.frames += 1;
        Ok(())
    }

    /// Flushes everything to disk (fsync) and returns the number of frames written.
    pub fn finish(self) -> Result<u64, SourceError> {
        let index_path = self.dir.join("frames.jsonl");
        self.index.sync_all().map_err(io_error(&index_path))?;
        Ok(self.frames)
    }
}

/// Whether `dir` is a recording (it has a `frames.jsonl`) rather than a directory of PNGs.
pub fn is_recording(dir: &Path) -> bool {
    dir.join("frames.jsonl").is_file()
}

/// Reads a recording's `recording.json` and `frames.jsonl`. A last line without its newline
/// (a recorder killed mid-write) is ignored; any other bad line is an error naming it.
pub fn read_recording(dir: &Path) -> Result<Vec<RecordedFrame>, SourceError> {
    let header_path = dir.join("recording.json");
    let text = std::fs::read_to_string(&header_path).map_err(io_error(&header_path))?;
    let bad = |path: &Path, line: usize, reason: String| SourceError::BadRecording {
        path: path.to_owned(),
        line,
        reason,
    };
    let header: RecordingHeader =
        serde_json::from_str(&text).map_err(|e| bad(&header_path, 1, e.to_string()))?;
    if header.format != RECORDING_FORMAT || header.version != RECORDING_VERSION {
        return Err(bad(
            &header_path,
            1,
            format!(
                "format {:?} version {}, expected {RECORDING_FORMAT:?} version {RECORDING_VERSION}",
                header.format, header.version
            ),
        ));
    }
    let index_path = dir.join("frames.jsonl");
    let file = File::open(&index_path).map_err(io_error(&index_path))?;
    let mut reader = BufReader::new(file);
    let mut frames = Vec::new();
    let mut line = String::new();
    for number in 1.. {
        line.clear();
        let n = reader.read_line(&mut line).map_err(io_error(&index_path))?;
        if n == 0 || !line.ends_with('\n') {
            break;
        }
        if line.trim().is_empty() {
            continue;
        }
        let frame: RecordedFrame =
            serde_json::from_str(&line).map_err(|e| bad(&index_path, number, e.to_string()))?;
        if let Err(e) = UsFrame::validate_optics(frame.pixel_spacing_m, frame.gain_db) {
            return Err(bad(&index_path, number, e.to_string()));
        }
        if frame.file.contains("..") || Path::new(&frame.file).is_absolute() {
            return Err(bad(
                &index_path,
                number,
                format!("file {:?} must lie inside the recording", frame.file),
            ));
        }
        frames.push(frame);
    }
    Ok(frames)
}
