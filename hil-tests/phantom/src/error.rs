//! Errors of this crate: phantom files that cannot be read, parsed or validated, images that
//! cannot be written, data sets that cannot be balanced.

use std::path::PathBuf;

/// Why a phantom could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhantomError {
    /// The error happened while loading this file.
    #[error("{}: {source}", file.display())]
    InFile {
        /// The phantom file.
        file: PathBuf,
        /// What went wrong in it.
        source: Box<PhantomError>,
    },
    /// The file could not be read.
    #[error("cannot read the file: {0}")]
    Io(String),
    /// The text is not valid TOML, a key is unknown, or a value has the wrong type; the message
    /// (from the TOML parser) names the key and its line.
    #[error("{message}")]
    Parse {
        /// The parser's message.
        message: String,
    },
    /// A value is impossible.
    #[error("`{key}` = {value}: expected {expected}")]
    Invalid {
        /// The key, dotted from the top of the file (e.g. `bladder.semi_axes_m[1]`).
        key: String,
        /// The offending value as written back.
        value: String,
        /// What the key must hold.
        expected: String,
    },
}

/// Why a frame could not be saved.
#[derive(Debug, thiserror::Error)]
pub enum SaveError {
    /// The PNG encoder or the file system failed.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The target file.
        path: PathBuf,
        /// The underlying error.
        source: image::ImageError,
    },
}

/// Why a balanced data set could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DatasetError {
    /// Some label never or too rarely occurs for this phantom and force range.
    #[error("label {label} reached {got} of {wanted} samples after {tries} draws")]
    Unbalanced {
        /// The 1..=5 label that fell short.
        label: u8,
        /// Samples found with it.
        got: usize,
        /// Samples wanted per label.
        wanted: usize,
        /// Draws made.
        tries: usize,
    },
    /// Too few poses near the optimum reach the quality floor (a phantom that never shows well).
    #[error("{got} of {wanted} poses near the optimum reached q* >= {min_q} after {tries} draws")]
    TooFewGood {
        /// Poses found at or above the floor.
        got: usize,
        /// Poses wanted.
        wanted: usize,
        /// The quality floor.
        min_q: f64,
        /// Draws made.
        tries: usize,
    },
    /// The force range is empty, reversed or not finite.
    #[error("force range [{lo}, {hi}] N: expected finite 0 <= lo < hi")]
    BadForceRange {
        /// Lower bound, N.
        lo: f64,
        /// Upper bound, N.
        hi: f64,
    },
}
