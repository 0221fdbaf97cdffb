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

/// Reads a PNG or JPEG file (format from its content) as 8-bit luma.
pub fn load_luma(path: &Path) -> Result<LumaImage, FileError> {
    let fail = |reason: String| FileError {
        file: path.display().to_string(),
        reason,
    };
    let reader = image::ImageReader::open(path)
        .map_err(|e| fail(format!("cannot open: {e}")))?
        .with_guessed_format()
        .map_err(|e| fail(format!("cannot read: {e}")))?;
    if reader.format().is_none() {
        return Err(fail("not a PNG or JPEG image".to_owned()));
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
