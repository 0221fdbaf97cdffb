//! Offline scoring of image files (PNG, JPEG; grey or colour, converted to luma).

use std::path::Path;

use serde::Serialize;
use sono_ipc_types::QUALITY_CLASSES;

use crate::scorer::Scorer;

/// The score of one file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FileScore {
    /// The file as given.
    pub file: String,
    /// Quality in [0, 1].
    pub q: f64,
    /// Class probabilities p_1..p_5 (zeros for segmentation).
    pub probs: [f64; QUALITY_CLASSES],
}

/// Why a file could not be scored.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{file}: {reason}")]
pub struct FileError {
    /// The file as given.
    pub file: String,
    /// What went wrong.
    pub reason: String,
}

/// An 8-bit luma image: pixels (row-major), width, height.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LumaImage {
    /// Row-major pixels.
    pub pixels: Vec<u8>,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
}

/// The largest image file read (a frame is well under a megabyte).
pub const MAX_IMAGE_BYTES: u64 = 64 * 1024 * 1024;

/// Reads a PNG or JPEG file (format from its content) as 8-bit luma. A truncated file is
/// refused, whatever its format (the JPEG decoder would fill the missing part with grey).
pub fn load_luma(path: &Path) -> Result<LumaImage, FileError> {
    use std::io::Read;
    let fail = |reason: String| FileError {
        file: path.display().to_string(),
        reason,
    };
    let file = std::fs::File::open(path).map_err(|e| fail(format!("cannot open: {e}")))?;
    let mut bytes = Vec::new();
    file.take(MAX_IMAGE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| fail(format!("cannot read: {e}")))?;
    if bytes.len() as u64 > MAX_IMAGE_BYTES {
        return Err(fail(format!("larger than {MAX_IMAGE_BYTES} bytes")));
    }
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes.as_slice()))
        .with_guessed_format()
        .map_err(|e| fail(format!("cannot read: {e}")))?;
    match reader.format() {
        None => return Err(fail("not a PNG or JPEG image".to_owned())),
        Some(image::ImageFormat::Jpeg) => {
            if let Some(why) = jpeg_incomplete(&bytes) {
                return Err(fail(format!("cannot decode: {why}")));
            }
        }
        Some(_) => {}
    }
    let luma = reader
        .decode()
        .map_err(|e| fail(format!("cannot decode: {e}")))?
        .into_luma8();
    let (width, height) = (luma.width() as usize, luma.height() as usize);
    Ok(LumaImage {
        pixels: luma.into_raw(),
        width,
        height,
    })
}

/// Why a JPEG stream is not whole: its marker segments are walked from SOI to EOI (the
/// decoder underneath fills a truncated scan with grey and says nothing, and a grey-filled
/// image still gets a score). Pure; the bytes of a file named as JPEG.
pub fn jpeg_incomplete(bytes: &[u8]) -> Option<&'static str> {
    if bytes.get(..2) != Some(&[0xFF, 0xD8]) {
        return Some("no JPEG start-of-image marker");
    }
    let mut i = 2;
    let mut scans = 0;
    loop {
        // Fill bytes (0xFF repeated) may precede a marker.
        while bytes.get(i) == Some(&0xFF) && bytes.get(i + 1) == Some(&0xFF) {
            i += 1;
        }
        let (Some(&0xFF), Some(&marker)) = (bytes.get(i), bytes.get(i + 1)) else {
            return Some("truncated: the file ends before its end-of-image marker");
        };
        i += 2;
        match marker {
            0xD9 if scans > 0 => return None,
            0xD9 => return Some("no image scan before the end-of-image marker"),
            // Markers without a length.
            0x01 | 0xD0..=0xD7 => continue,
            _ => {}
        }
        let Some(len) = bytes
            .get(i..i + 2)
            .map(|b| usize::from(u16::from_be_bytes([b[0], b[1]])))
        else {
            return Some("truncated: the file ends inside a marker segment");
        };
        if len < 2 || i + len > bytes.len() {
            return Some("truncated: the file ends inside a marker segment");
        }
        i += len;
        if marker == 0xDA {
            // Start of scan: entropy-coded data up to the next marker that is neither a
            // stuffed zero nor a restart marker.
            scans += 1;
            loop {
                match (bytes.get(i), bytes.get(i + 1)) {
                    (Some(&0xFF), Some(&(0x00 | 0xD0..=0xD7))) => i += 2,
                    // Fill bytes before the next marker.
                    (Some(&0xFF), Some(&0xFF)) => i += 1,
                    (Some(&0xFF), Some(_)) => break,
                    (Some(_), _) => i += 1,
                    (None, _) => {
                        return Some("truncated: the file ends inside the image data");
                    }
                }
            }
        }
    }
}

/// Scores each file; a bad file gives its error and the others are still scored.
pub fn score_files(
    scorer: &mut Scorer,
    files: &[impl AsRef<Path>],
) -> Vec<Result<FileScore, FileError>> {
    files
        .iter()
        .map(|f| {
            let path = f.as_ref();
            let image = load_luma(path)?;
            let score = scorer
                .score_pixels(&image.pixels, image.width, image.height)
                .map_err(|e| FileError {
                    file: path.display().to_string(),
                    reason: e.to_string(),
                })?;
            Ok(FileScore {
                file: path.display().to_string(),
                q: score.q,
                probs: score.probs,
            })
        })
        .collect()
}
