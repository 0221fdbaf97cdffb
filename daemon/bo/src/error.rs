//! Error types of the crate: small typed enums with the offending values.

use thiserror::Error;

/// Errors of the optimiser, the GP and the prior.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum BoError {
    /// A bound has `lo >= hi` or a non-finite end.
    #[error("invalid bounds for {name}: [{lo}, {hi}]")]
    InvalidBounds {
        /// Which quantity the bounds are for.
        name: &'static str,
        /// Lower end.
        lo: f64,
        /// Upper end.
        hi: f64,
    },
    /// A configuration value is out of its allowed range.
    #[error("invalid config {key}: {value} ({expected})")]
    InvalidConfig {
        /// The field name.
        key: &'static str,
        /// The value given.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// An observed quality is not finite.
    #[error("quality {quality} is not finite")]
    NonFiniteQuality {
        /// The value given.
        quality: f64,
    },
    /// A pose is not finite or lies outside the search space (beyond a 1 % tolerance).
    #[error("pose ({x_m}, {y_m}, {force_n}) lies outside the search space")]
    PoseOutsideSpace {
        /// x in metres.
        x_m: f64,
        /// y in metres.
        y_m: f64,
        /// Force in newtons.
        force_n: f64,
    },
    /// The kernel matrix stayed indefinite even with the largest jitter.
    #[error("kernel matrix not positive definite with {points} points even with jitter {jitter}")]
    NotPositiveDefinite {
        /// Number of training points.
        points: usize,
        /// The largest jitter tried.
        jitter: f64,
    },
    /// The expert prior needs at least one demonstration.
    #[error("the expert prior needs at least one demonstration")]
    NoDemonstrations,
}

/// What is wrong with one line of a demonstrations file.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParseErrorKind {
    /// The first non-comment line is not the expected header.
    #[error("expected header `x_m,y_m,force_n,quality,subject`, found `{found}`")]
    BadHeader {
        /// The header line found.
        found: String,
    },
    /// The line does not have five comma-separated fields.
    #[error("expected 5 fields, found {found}")]
    FieldCount {
        /// Number of fields found.
        found: usize,
    },
    /// A numeric field is not a finite number.
    #[error("field {field}: `{text}` is not a finite number")]
    BadNumber {
        /// Column name.
        field: &'static str,
        /// The text found.
        text: String,
    },
    /// The quality is outside [0, 1].
    #[error("quality {quality} is outside [0, 1]")]
    QualityOutOfRange {
        /// The value found.
        quality: f64,
    },
    /// The subject field is empty.
    #[error("empty subject")]
    EmptySubject,
    /// The text has no header at all.
    #[error("no header line")]
    Empty,
    /// More demonstrations than [`crate::prior::MAX_DEMONSTRATIONS`] (this line is the first
    /// one too many).
    #[error("more than {limit} demonstrations (the expert prior's fit grows with their cube)")]
    TooMany {
        /// The most a file may hold.
        limit: usize,
    },
}

/// A demonstrations-file error with its 1-based line number.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("demonstrations line {line}: {kind}")]
pub struct ParseError {
    /// 1-based line number in the text.
    pub line: usize,
    /// What is wrong.
    pub kind: ParseErrorKind,
}
