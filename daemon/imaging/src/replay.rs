//! `ReplaySource`: a directory of PNGs (sorted by file name) or a recording, at a given rate.

use std::path::{Path, PathBuf};

use sono_ipc_types::FrameSource as SourceKind;

use crate::recording::{RecordedFrame, is_recording, read_recording};
use crate::source::{Crop, FrameSource, Grabbed, Next, SourceError, check_size, copy_region};

/// How to replay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplayOptions {
    /// Frames per second.
    pub rate_hz: f64,
    /// Start again at the first frame after the last.
    pub looping: bool,
    /// Region to keep of each picture. Applies to plain PNG directories; a recording's frames
    /// are already the ultrasound picture and are replayed whole.
    pub crop: Option<Crop>,
}

#[derive(Debug)]
struct Entry {
    path: PathBuf,
    name: String,
    recorded: Option<RecordedFrame>,
}

/// Replays PNG frames. Paced by the `now_ns` passed in: the first frame is due at the first
/// poll, then one every `1 / rate_hz`; after a long pause it resumes at the rate instead of
/// bursting. Each frame's capture stamp is the `now_ns` it was handed out at. A file that
/// passed the header check at open but does not decode (truncated, say) is skipped with a
/// warning naming it, in its time slot; only when a whole pass decodes nothing is that an error.
#[derive(Debug)]
pub struct ReplaySource {
    dir: PathBuf,
    entries: Vec<Entry>,
    crop: Option<Crop>,
    looping: bool,
    period_ns: u64,
    next_index: usize,
    next_due_ns: Option<u64>,
    pixels: Vec<u8>,
    /// Frames skipped in a row (undecodable), and in all.
    failed_in_a_row: usize,
    skipped: u64,
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> SourceError + '_ {
    move |source| SourceError::Io {
        path: path.to_owned(),
        source,
    }
}

fn decode_error(path: &Path, e: impl core::fmt::Display) -> SourceError {
    SourceError::Decode {
        path: path.to_owned(),
        reason: e.to_string(),
    }
}

fn png_entries(dir: &Path) -> Result<Vec<Entry>, SourceError> {
    let mut entries = Vec::new();
    for item in std::fs::read_dir(dir).map_err(io_error(dir))? {
        let item = item.map_err(io_error(dir))?;
        let name = item.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        let path = item.path();
        let is_png = Path::new(&name)
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if !is_png || !path.is_file() {
            return Err(SourceError::NotPng { path });
        }
        entries.push(Entry {
            path,
            name,
            recorded: None,
        });
    }
    entries.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(entries)
}

fn recording_entries(dir: &Path) -> Result<Vec<Entry>, SourceError> {
    Ok(read_recording(dir)?
        .into_iter()
        .map(|frame| Entry {
            path: dir.join(&frame.file),
            name: frame.file.clone(),
            recorded: Some(frame),
        })
        .collect())
}

impl ReplaySource {
    /// Opens a directory of PNGs or a recording and checks every frame's size (PNG headers
    /// only) against the crop region and the 1024 x 1024 limit, so that bad inputs fail here,
    /// naming the file, not in the middle of a scan.
    pub fn open(dir: impl AsRef<Path>, options: ReplayOptions) -> Result<Self, SourceError> {
        let dir = dir.as_ref().to_owned();
        if !dir.exists() {
            return Err(SourceError::NotFound { path: dir });
        }
        if !dir.is_dir() {
            return Err(SourceError::NotADirectory { path: dir });
        }
        let recording = is_recording(&dir);
        let entries = if recording {
            recording_entries(&dir)?
        } else {
            png_entries(&dir)?
        };
        if entries.is_empty() {
            return Err(SourceError::Empty { path: dir });
        }
        let crop = if recording { None } else { options.crop };
        for entry in &entries {
            let (width, height) =
                image::image_dimensions(&entry.path).map_err(|e| decode_error(&entry.path, e))?;
            if let Some(rec) = &entry.recorded
                && (rec.width, rec.height) != (width, height)
            {
                return Err(decode_error(
                    &entry.path,
                    format!(
                        "is {width}x{height} but frames.jsonl says {}x{}",
                        rec.width, rec.height
                    ),
                ));
            }
            let name = entry.path.display().to_string();
            let (w, h) = match crop {
                Some(c) if !c.fits(width, height) => {
                    return Err(SourceError::CropOutside {
                        name,
                        width,
                        height,
                        crop: c,
                    });
                }
                Some(c) => (c.width, c.height),
                None => (width, height),
            };
            check_size(&name, w, h)?;
        }
        let rate_hz = if options.rate_hz.is_finite() && options.rate_hz > 0.0 {
            options.rate_hz
        } else {
            1.0
        };
        Ok(Self {
            dir,
            entries,
            crop,
            looping: options.looping,
            period_ns: (1e9 / rate_hz).round().max(1.0) as u64,
            next_index: 0,
            next_due_ns: None,
            pixels: Vec::new(),
            failed_in_a_row: 0,
            skipped: 0,
        })
    }

    /// Number of frames in one pass.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Always false: an empty replay is refused at open.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Frames skipped so far because they did not decode.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Whether this is a recording (with per-frame metadata) rather than a PNG directory.
    pub fn is_recording(&self) -> bool {
        self.entries.first().is_some_and(|e| e.recorded.is_some())
    }

    fn load(&mut self, index: usize) -> Result<(u32, u32), SourceError> {
        let path = &self.entries[index].path;
        let image = image::ImageReader::open(path)
            .map_err(io_error(path))?
            .with_guessed_format()
            .map_err(io_error(path))?
            .decode()
            .map_err(|e| decode_error(path, e))?
            .into_luma8();
        let (width, height) = image.dimensions();
        let crop = match self.crop {
            Some(c) if !c.fits(width, height) => {
                return Err(SourceError::CropOutside {
                    name: path.display().to_string(),
                    width,
                    height,
                    crop: c,
                });
            }
            Some(c) => c,
            None => Crop::from_px([0, 0, width, height]),
        };
        check_size(&path.display().to_string(), crop.width, crop.height)?;
        // The crop fits the decoded picture (checked above): the copy cannot come up short.
        let copied = copy_region(image.as_raw(), width as usize, 1, 0, crop, &mut self.pixels);
        debug_assert!(copied);
        Ok((crop.width, crop.height))
    }
}

impl FrameSource for ReplaySource {
    fn kind(&self) -> SourceKind {
        SourceKind::Replay
    }

    fn describe(&self) -> String {
        format!(
            "replay of {} ({} {}, {:.1} Hz, {}{})",
            self.dir.display(),
            self.entries.len(),
            if self.is_recording() {
                "recorded frames"
            } else {
                "PNG files"
            },
            1e9 / self.period_ns as f64,
            if self.looping { "looping" } else { "once" },
            self.crop.map(|c| format!(", crop {c}")).unwrap_or_default(),
        )
    }

    fn next_frame(&mut self, now_ns: u64) -> Result<Next<'_>, SourceError> {
        if self.next_index >= self.entries.len() {
            if !self.looping {
                return Ok(Next::Finished);
            }
            self.next_index = 0;
        }
        let due = *self.next_due_ns.get_or_insert(now_ns);
        if now_ns < due {
            return Ok(Next::Pending);
        }
        // On time: keep the grid; late by more than a period: restart it from now.
        let next = due + self.period_ns;
        self.next_due_ns = Some(if next > now_ns {
            next
        } else {
            now_ns + self.period_ns
        });
        let index = self.next_index;
        self.next_index += 1;
        let (width, height) = match self.load(index) {
            Ok(size) => size,
            Err(e) if self.failed_in_a_row + 1 < self.entries.len() => {
                self.failed_in_a_row += 1;
                self.skipped += 1;
                // A looping replay says it once per file, on the first pass.
                if self.skipped <= self.entries.len() as u64 {
                    tracing::warn!("frame skipped: {e}");
                }
                return Ok(Next::Pending);
            }
            Err(e) => return Err(e),
        };
        self.failed_in_a_row = 0;
        let entry = &self.entries[index];
        let recorded = entry.recorded.as_ref();
        Ok(Next::Frame(Grabbed {
            pixels: &self.pixels,
            width,
            height,
            capture_ns: now_ns,
            name: &entry.name,
            pixel_spacing_m: recorded.map(|r| r.pixel_spacing_m),
            gain_db: recorded.map(|r| r.gain_db),
            recorded,
        }))
    }
}
