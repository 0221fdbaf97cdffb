//! The typed reasons an incoming message is rejected, and the checks shared by all messages.

use thiserror::Error;

/// Why a message was rejected. Small and `Copy` so the real-time path can count and report it
/// without allocating.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum ValidationError {
    /// The sender speaks another wire layout.
    #[error("wire version {got}, expected {expected}")]
    WrongVersion {
        /// Our [`crate::WIRE_VERSION`].
        expected: u32,
        /// The sender's.
        got: u32,
    },
    /// A floating-point field is NaN or infinite.
    #[error("{field} is not finite")]
    NonFinite {
        /// The field's name.
        field: &'static str,
    },
    /// A numeric field lies outside its allowed range.
    #[error("{field} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// The field's name.
        field: &'static str,
        /// The received value.
        value: f64,
        /// Lowest allowed value.
        min: f64,
        /// Highest allowed value.
        max: f64,
    },
    /// An enum code the receiver does not know.
    #[error("{field} = {code} is not a known code")]
    UnknownCode {
        /// The field's name.
        field: &'static str,
        /// The received code.
        code: u32,
    },
    /// A frame whose size cannot be (zero, too large for the capacity, or a side above 1024).
    #[error(
        "frame of {width} x {height} pixels does not fit 1..={max_side} per side and {capacity} pixels"
    )]
    ImpossibleFrameSize {
        /// Received width.
        width: u32,
        /// Received height.
        height: u32,
        /// Largest allowed side.
        max_side: u32,
        /// Pixel capacity of the message.
        capacity: usize,
    },
    /// A text field that is not UTF-8 or whose length exceeds its capacity.
    #[error("{field} is not valid UTF-8 text of at most its capacity")]
    BadText {
        /// The field's name.
        field: &'static str,
    },
    /// The message is older (or newer) than allowed.
    #[error("message is {age_ns} ns old, at most {max_age_ns} ns allowed")]
    Stale {
        /// Age at the receiver; negative when stamped in the future.
        age_ns: i64,
        /// Allowed age.
        max_age_ns: u64,
    },
}

/// Checks that `value` is finite.
pub(crate) fn finite(field: &'static str, value: f64) -> Result<f64, ValidationError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ValidationError::NonFinite { field })
    }
}

/// Checks that every element of `values` is finite.
pub(crate) fn all_finite(field: &'static str, values: &[f64]) -> Result<(), ValidationError> {
    values
        .iter()
        .try_for_each(|v| finite(field, *v).map(|_| ()))
}

/// Checks that `value` is finite and within `[min, max]`.
pub(crate) fn in_range(
    field: &'static str,
    value: f64,
    min: f64,
    max: f64,
) -> Result<f64, ValidationError> {
    let value = finite(field, value)?;
    if (min..=max).contains(&value) {
        Ok(value)
    } else {
        Err(ValidationError::OutOfRange {
            field,
            value,
            min,
            max,
        })
    }
}

/// Decodes a wire enum code or names the field that carried an unknown one.
pub(crate) fn code<E: crate::WireEnum>(
    field: &'static str,
    code: u32,
) -> Result<E, ValidationError> {
    E::from_code(code).ok_or(ValidationError::UnknownCode { field, code })
}

/// Checks a 0/1 flag.
pub(crate) fn flag(field: &'static str, value: u32) -> Result<bool, ValidationError> {
    match value {
        0 => Ok(false),
        1 => Ok(true),
        code => Err(ValidationError::UnknownCode { field, code }),
    }
}
