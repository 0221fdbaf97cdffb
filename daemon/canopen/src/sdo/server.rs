//! SDO server (device side) over an [`ObjectDictionary`].

use super::wire::{self, TOGGLE};
use super::{AbortCode, abort_frame};
use crate::frame::{CanFrame, NodeId, cob};

/// A device's object dictionary as the SDO server sees it.
///
/// Values are plain little-endian bytes, as on the wire; the dictionary decides types, ranges
/// and access rights and answers with the matching [`AbortCode`].
pub trait ObjectDictionary {
    /// Copies the value of `index:sub` into `buf` and returns its length. A value longer than
    /// `buf` must be refused with [`AbortCode::OutOfMemory`]; a returned length beyond `buf` is
    /// treated by the server as [`AbortCode::General`].
    fn read(&self, index: u16, sub: u8, buf: &mut [u8]) -> Result<usize, AbortCode>;

    /// Stores `data` (the complete value) into `index:sub`.
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode>;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Idle,
    Download { toggle: bool, size: Option<usize> },
    Upload { toggle: bool, sent: usize },
}

/// SDO server of one node with an `N`-byte transfer buffer (default 64).
///
/// Segmented downloads are collected in the buffer and written to the dictionary in one
/// [`ObjectDictionary::write`] when the last segment arrives, so an aborted transfer changes
/// nothing. Uploads read the value once at the initiate request.
#[derive(Debug, Clone)]
pub struct SdoServer<const N: usize = 64> {
    node: NodeId,
    timeout_us: u64,
    phase: Phase,
    index: u16,
    sub: u8,
    last_us: u64,
    buf: [u8; N],
    len: usize,
}

impl<const N: usize> SdoServer<N> {
    /// A server for `node` that drops a segmented transfer (abort 0x05040000) after `timeout_us`
    /// without a request from the client.
    pub const fn new(node: NodeId, timeout_us: u64) -> Self {
        Self {
            node,
            timeout_us,
            phase: Phase::Idle,
            index: 0,
            sub: 0,
            last_us: 0,
            buf: [0; N],
            len: 0,
        }
    }

    /// Whether no segmented transfer is in progress.
    pub fn is_idle(&self) -> bool {
        self.phase == Phase::Idle
    }

    fn response(&self, d: [u8; 8]) -> CanFrame {
        CanFrame::build(cob::sdo_tx(self.node), d, 8)
    }

    fn abort(&mut self, index: u16, sub: u8, code: AbortCode) -> Option<CanFrame> {
        self.phase = Phase::Idle;
        Some(abort_frame(cob::sdo_tx(self.node), index, sub, code))
    }

    /// Aborts a segmented transfer the client has abandoned. RT-safe.
    pub fn poll(&mut self, now_us: u64) -> Option<CanFrame> {
        if self.is_idle() || now_us.saturating_sub(self.last_us) <= self.timeout_us {
            return None;
        }
        let (index, sub) = (self.index, self.sub);
        self.abort(index, sub, AbortCode::Timeout)
    }

    /// Takes in any received frame and returns the response to send, if any. Frames that are not
    /// SDO requests to this node, or not 8 bytes long, are ignored. RT-safe as long as the
    /// dictionary's `read`/`write` are.
    pub fn on_frame<D: ObjectDictionary + ?Sized>(
        &mut self,
        od: &mut D,
        frame: &CanFrame,
        now_us: u64,
    ) -> Option<CanFrame> {
        if frame.id() != cob::sdo_rx(self.node) {
            return None;
        }
        let d = wire::payload(frame)?;
        self.last_us = now_us;
        let ccs = d[0] >> 5;
        let (index, sub) = wire::mux(&d);
        match ccs {
            wire::CCS_INITIATE_DOWNLOAD => self.initiate_download(od, &d, index, sub),
            wire::CCS_DOWNLOAD_SEGMENT => self.download_segment(od, &d),
            wire::CCS_INITIATE_UPLOAD => self.initiate_upload(od, index, sub),
            wire::CCS_UPLOAD_SEGMENT => self.upload_segment(&d),
            wire::CS_ABORT => {
                self.phase = Phase::Idle;
                None
            }
            // Block upload/download (5, 6) and the undefined 7.
            _ => self.abort(index, sub, AbortCode::InvalidCommand),
        }
    }

    fn initiate_download<D: ObjectDictionary + ?Sized>(
        &mut self,
        od: &mut D,
        d: &[u8; 8],
        index: u16,
        sub: u8,
    ) -> Option<CanFrame> {
        self.index = index;
        self.sub = sub;
        let expedited = d[0] & 0x02 != 0;
        let sized = d[0] & 0x01 != 0;
        if expedited {
            self.phase = Phase::Idle;
            let n = if sized {
                4 - usize::from((d[0] >> 2) & 0x03)
            } else {
                4
            };
            let data = d.get(4..4 + n).unwrap_or(&[]);
            return match od.write(index, sub, data) {
                Ok(()) => Some(self.response(wire::with_mux(0x60, index, sub, [0; 4]))),
                Err(code) => self.abort(index, sub, code),
            };
        }
        let size = sized.then(|| wire::u32_tail(d) as usize);
        if size.is_some_and(|s| s > N) {
            return self.abort(index, sub, AbortCode::OutOfMemory);
        }
        self.len = 0;
        self.phase = Phase::Download {
            toggle: false,
            size,
        };
        Some(self.response(wire::with_mux(0x60, index, sub, [0; 4])))
    }

    fn download_segment<D: ObjectDictionary + ?Sized>(
        &mut self,
        od: &mut D,
        d: &[u8; 8],
    ) -> Option<CanFrame> {
        let (index, sub) = (self.index, self.sub);
        let Phase::Download { toggle, size } = self.phase else {
            return self.abort(index, sub, AbortCode::InvalidCommand);
        };
        if (d[0] & TOGGLE != 0) != toggle {
            return self.abort(index, sub, AbortCode::ToggleNotAlternated);
        }
        let n = 7 - usize::from((d[0] >> 1) & 0x07);
        let last = d[0] & 0x01 != 0;
        let src = d.get(1..1 + n).unwrap_or(&[]);
        match self.buf.get_mut(self.len..self.len + n) {
            Some(dst) => dst.copy_from_slice(src),
            None => return self.abort(index, sub, AbortCode::OutOfMemory),
        }
        self.len += n;
        let ack = self.response([0x20 | (d[0] & TOGGLE), 0, 0, 0, 0, 0, 0, 0]);
        if !last {
            self.phase = Phase::Download {
                toggle: !toggle,
                size,
            };
            return Some(ack);
        }
        self.phase = Phase::Idle;
        if let Some(s) = size.filter(|s| *s != self.len) {
            let code = if self.len > s {
                AbortCode::LengthTooHigh
            } else {
                AbortCode::LengthTooLow
            };
            return self.abort(index, sub, code);
        }
        let data = self.buf.get(..self.len).unwrap_or(&[]);
        match od.write(index, sub, data) {
            Ok(()) => Some(ack),
            Err(code) => self.abort(index, sub, code),
        }
    }

    fn initiate_upload<D: ObjectDictionary + ?Sized>(
        &mut self,
        od: &D,
        index: u16,
        sub: u8,
    ) -> Option<CanFrame> {
        self.index = index;
        self.sub = sub;
        self.phase = Phase::Idle;
        let len = match od.read(index, sub, &mut self.buf) {
            Ok(len) if len <= N => len,
            Ok(_) => return self.abort(index, sub, AbortCode::General),
            Err(code) => return self.abort(index, sub, code),
        };
        self.len = len;
        if (1..=4).contains(&len) {
            let mut tail = [0u8; 4];
            for (t, s) in tail.iter_mut().zip(self.buf.iter().take(len)) {
                *t = *s;
            }
            let n = (4 - len) as u8;
            return Some(self.response(wire::with_mux(0x43 | (n << 2), index, sub, tail)));
        }
        self.phase = Phase::Upload {
            toggle: false,
            sent: 0,
        };
        Some(self.response(wire::with_mux(0x41, index, sub, (len as u32).to_le_bytes())))
    }

    fn upload_segment(&mut self, d: &[u8; 8]) -> Option<CanFrame> {
        let (index, sub) = (self.index, self.sub);
        let Phase::Upload { toggle, sent } = self.phase else {
            return self.abort(index, sub, AbortCode::InvalidCommand);
        };
        if (d[0] & TOGGLE != 0) != toggle {
            return self.abort(index, sub, AbortCode::ToggleNotAlternated);
        }
        let src = self.buf.get(..self.len).unwrap_or(&[]);
        let (payload, n) = wire::segment(toggle, src, sent, wire::SCS_UPLOAD_SEGMENT << 5);
        let sent = sent + n;
        self.phase = if sent >= self.len {
            Phase::Idle
        } else {
            Phase::Upload {
                toggle: !toggle,
                sent,
            }
        };
        Some(self.response(payload))
    }
}
