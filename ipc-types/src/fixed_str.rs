//! A fixed-capacity UTF-8 string that can live in shared memory.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Text of at most `N` bytes, stored inline. Truncates on a character boundary when too long.
/// Use an `N` that is a multiple of 4 so that the type has no padding.
#[derive(Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct FixedStr<const N: usize> {
    len: u32,
    bytes: [u8; N],
}

impl<const N: usize> FixedStr<N> {
    /// Offset of the length (`u32`), for [`crate::layout`].
    pub const LEN_OFFSET: usize = core::mem::offset_of!(Self, len);
    /// Offset of the bytes (`[u8; N]`), for [`crate::layout`].
    pub const BYTES_OFFSET: usize = core::mem::offset_of!(Self, bytes);

    /// The empty string.
    pub const EMPTY: Self = Self {
        len: 0,
        bytes: [0; N],
    };

    /// Copies `text`, truncated to the last character boundary that fits.
    pub fn new(text: &str) -> Self {
        let mut end = text.len().min(N);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        let mut bytes = [0; N];
        bytes[..end].copy_from_slice(&text.as_bytes()[..end]);
        Self {
            len: end as u32,
            bytes,
        }
    }

    /// The text, or `None` when the length or bytes received over IPC are not valid.
    pub fn as_str(&self) -> Option<&str> {
        let len = usize::try_from(self.len).ok().filter(|len| *len <= N)?;
        core::str::from_utf8(&self.bytes[..len]).ok()
    }
}

impl<const N: usize> Default for FixedStr<N> {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl<const N: usize> core::fmt::Debug for FixedStr<N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.as_str() {
            Some(text) => write!(f, "{text:?}"),
            None => write!(f, "<invalid text, len {}>", self.len),
        }
    }
}
