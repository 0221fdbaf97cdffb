//! SDO client (master side): one transfer at a time to one server node.

use super::wire::{self, TOGGLE};
use super::{AbortCode, SdoError, abort_frame};
use crate::frame::{CanFrame, NodeId, cob};

/// What the client wants done after a received frame or a poll.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoEvent {
    /// Send this frame to the server; the transfer goes on.
    Send(CanFrame),
    /// The server confirmed the whole download.
    Downloaded {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// The upload is complete; the bytes are in [`SdoClient::data`].
    Uploaded {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Number of bytes received.
        len: usize,
    },
    /// The transfer failed; send `abort` (if any) to tell the server.
    Failed {
        /// Why.
        error: SdoError,
        /// Abort frame for the server, `None` when the server itself aborted.
        abort: Option<CanFrame>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Idle,
    /// Waiting for 0x60 after an initiate download (`expedited`: that ends the transfer).
    DownloadInitiate {
        expedited: bool,
    },
    /// Waiting for the response to the segment that ended at `sent` bytes.
    DownloadSegment {
        toggle: bool,
        sent: usize,
    },
    /// Waiting for the initiate upload response.
    UploadInitiate,
    /// Waiting for an upload segment with `toggle`.
    UploadSegment {
        toggle: bool,
        size: Option<usize>,
    },
}

/// SDO client for one server node with an `N`-byte transfer buffer (default 64).
///
/// Sans-I/O: [`start_download`](Self::start_download) / [`start_upload`](Self::start_upload)
/// return the first frame; feed every received frame to [`on_frame`](Self::on_frame) and call
/// [`poll`](Self::poll) each tick for the timeout. Nothing allocates, so it may run inside the
/// 1 kHz loop (e.g. to tare the force sensor), although start-up is its main use.
#[derive(Debug, Clone)]
pub struct SdoClient<const N: usize = 64> {
    node: NodeId,
    timeout_us: u64,
    phase: Phase,
    index: u16,
    sub: u8,
    sent_us: u64,
    buf: [u8; N],
    len: usize,
}

impl<const N: usize> SdoClient<N> {
    /// A client for `node` that gives up after `timeout_us` without a response.
    pub const fn new(node: NodeId, timeout_us: u64) -> Self {
        Self {
            node,
            timeout_us,
            phase: Phase::Idle,
            index: 0,
            sub: 0,
            sent_us: 0,
            buf: [0; N],
            len: 0,
        }
    }

    /// The server node.
    pub const fn node(&self) -> NodeId {
        self.node
    }

    /// Whether no transfer is in progress.
    pub fn is_idle(&self) -> bool {
        self.phase == Phase::Idle
    }

    /// The data of the last completed upload (empty before the first one). RT-safe.
    pub fn data(&self) -> &[u8] {
        self.buf.get(..self.len).unwrap_or(&[])
    }

    fn request(&self, d: [u8; 8]) -> CanFrame {
        CanFrame::build(cob::sdo_rx(self.node), d, 8)
    }

    /// Starts writing `data` (1..=N bytes) to `index:sub`: expedited up to 4 bytes, segmented
    /// above. Returns the initiate frame to send. RT-safe.
    pub fn start_download(
        &mut self,
        index: u16,
        sub: u8,
        data: &[u8],
        now_us: u64,
    ) -> Result<CanFrame, SdoError> {
        if !self.is_idle() {
            return Err(SdoError::Busy);
        }
        let Some(dst) = self.buf.get_mut(..data.len()).filter(|_| !data.is_empty()) else {
            return Err(SdoError::BadDownloadLength {
                len: data.len(),
                capacity: N,
            });
        };
        dst.copy_from_slice(data);
        self.len = data.len();
        self.index = index;
        self.sub = sub;
        self.sent_us = now_us;
        let d = if data.len() <= 4 {
            let mut tail = [0u8; 4];
            for (t, s) in tail.iter_mut().zip(data) {
                *t = *s;
            }
            self.phase = Phase::DownloadInitiate { expedited: true };
            let n = (4 - data.len()) as u8;
            wire::with_mux(0x23 | (n << 2), index, sub, tail)
        } else {
            self.phase = Phase::DownloadInitiate { expedited: false };
            wire::with_mux(0x21, index, sub, (data.len() as u32).to_le_bytes())
        };
        Ok(self.request(d))
    }

    /// Starts reading `index:sub`. Returns the initiate frame to send. RT-safe.
    pub fn start_upload(&mut self, index: u16, sub: u8, now_us: u64) -> Result<CanFrame, SdoError> {
        if !self.is_idle() {
            return Err(SdoError::Busy);
        }
        self.index = index;
        self.sub = sub;
        self.len = 0;
        self.sent_us = now_us;
        self.phase = Phase::UploadInitiate;
        Ok(self.request(wire::with_mux(0x40, index, sub, [0; 4])))
    }

    /// Abandons the transfer in progress; returns the abort frame to send, if one was running.
    pub fn cancel(&mut self, code: AbortCode) -> Option<CanFrame> {
        if self.is_idle() {
            return None;
        }
        self.phase = Phase::Idle;
        Some(abort_frame(
            cob::sdo_rx(self.node),
            self.index,
            self.sub,
            code,
        ))
    }

    /// Ends the transfer with `error`, telling the server with `code`.
    fn fail(&mut self, error: SdoError, code: AbortCode) -> SdoEvent {
        self.phase = Phase::Idle;
        self.len = 0;
        SdoEvent::Failed {
            error,
            abort: Some(abort_frame(
                cob::sdo_rx(self.node),
                self.index,
                self.sub,
                code,
            )),
        }
    }

    fn unexpected(&mut self, command: u8) -> SdoEvent {
        let (index, sub) = (self.index, self.sub);
        self.fail(
            SdoError::UnexpectedResponse {
                index,
                sub,
                command,
            },
            AbortCode::InvalidCommand,
        )
    }

    /// Reports the timeout once the server has been silent for longer than the timeout. RT-safe.
    pub fn poll(&mut self, now_us: u64) -> Option<SdoEvent> {
        if self.is_idle() || now_us.saturating_sub(self.sent_us) <= self.timeout_us {
            return None;
        }
        let (index, sub) = (self.index, self.sub);
        Some(self.fail(SdoError::Timeout { index, sub }, AbortCode::Timeout))
    }

    /// Takes in any received frame; returns `None` for frames that are not this server's SDO
    /// responses (or not 8 bytes long), and when idle. RT-safe.
    pub fn on_frame(&mut self, frame: &CanFrame, now_us: u64) -> Option<SdoEvent> {
        if frame.id() != cob::sdo_tx(self.node) || self.is_idle() {
            return None;
        }
        let d = wire::payload(frame)?;
        let (index, sub) = (self.index, self.sub);
        let scs = d[0] >> 5;
        if scs == wire::CS_ABORT {
            self.phase = Phase::Idle;
            self.len = 0;
            return Some(SdoEvent::Failed {
                error: SdoError::Abort {
                    index,
                    sub,
                    code: AbortCode::from_code(wire::u32_tail(&d)),
                },
                abort: None,
            });
        }
        self.sent_us = now_us;
        Some(match self.phase {
            Phase::Idle => return None,
            Phase::DownloadInitiate { expedited } => {
                if scs != wire::SCS_INITIATE_DOWNLOAD || wire::mux(&d) != (index, sub) {
                    return Some(self.unexpected(d[0]));
                }
                if expedited {
                    self.phase = Phase::Idle;
                    self.len = 0;
                    SdoEvent::Downloaded { index, sub }
                } else {
                    self.send_download_segment(false, 0)
                }
            }
            Phase::DownloadSegment { toggle, sent } => {
                if scs != wire::SCS_DOWNLOAD_SEGMENT {
                    return Some(self.unexpected(d[0]));
                }
                if (d[0] & TOGGLE != 0) != toggle {
                    return Some(self.fail(
                        SdoError::ToggleMismatch { index, sub },
                        AbortCode::ToggleNotAlternated,
                    ));
                }
                if sent >= self.len {
                    self.phase = Phase::Idle;
                    self.len = 0;
                    SdoEvent::Downloaded { index, sub }
                } else {
                    self.send_download_segment(!toggle, sent)
                }
            }
            Phase::UploadInitiate => {
                if scs != wire::SCS_INITIATE_UPLOAD || wire::mux(&d) != (index, sub) {
                    return Some(self.unexpected(d[0]));
                }
                let expedited = d[0] & 0x02 != 0;
                let sized = d[0] & 0x01 != 0;
                if expedited {
                    let n = if sized {
                        4 - usize::from((d[0] >> 2) & 0x03)
                    } else {
                        4
                    };
                    let src = d.get(4..4 + n).unwrap_or(&[]);
                    match self.buf.get_mut(..n) {
                        Some(dst) => dst.copy_from_slice(src),
                        None => {
                            return Some(self.fail(
                                SdoError::BufferTooSmall {
                                    index,
                                    sub,
                                    capacity: N,
                                },
                                AbortCode::OutOfMemory,
                            ));
                        }
                    }
                    self.len = n;
                    self.phase = Phase::Idle;
                    SdoEvent::Uploaded { index, sub, len: n }
                } else {
                    let size = sized.then(|| wire::u32_tail(&d) as usize);
                    if size.is_some_and(|s| s > N) {
                        return Some(self.fail(
                            SdoError::BufferTooSmall {
                                index,
                                sub,
                                capacity: N,
                            },
                            AbortCode::OutOfMemory,
                        ));
                    }
                    self.len = 0;
                    self.phase = Phase::UploadSegment {
                        toggle: false,
                        size,
                    };
                    SdoEvent::Send(self.request([0x60, 0, 0, 0, 0, 0, 0, 0]))
                }
            }
            Phase::UploadSegment { toggle, size } => {
                if scs != wire::SCS_UPLOAD_SEGMENT {
                    return Some(self.unexpected(d[0]));
                }
                if (d[0] & TOGGLE != 0) != toggle {
                    return Some(self.fail(
                        SdoError::ToggleMismatch { index, sub },
                        AbortCode::ToggleNotAlternated,
                    ));
                }
                let n = 7 - usize::from((d[0] >> 1) & 0x07);
                let last = d[0] & 0x01 != 0;
                let src = d.get(1..1 + n).unwrap_or(&[]);
                match self.buf.get_mut(self.len..self.len + n) {
                    Some(dst) => dst.copy_from_slice(src),
                    None => {
                        return Some(self.fail(
                            SdoError::BufferTooSmall {
                                index,
                                sub,
                                capacity: N,
                            },
                            AbortCode::OutOfMemory,
                        ));
                    }
                }
                self.len += n;
                if !last {
                    self.phase = Phase::UploadSegment {
                        toggle: !toggle,
                        size,
                    };
                    let t = if toggle { 0 } else { TOGGLE };
                    return Some(SdoEvent::Send(self.request([
                        0x60 | t,
                        0,
                        0,
                        0,
                        0,
                        0,
                        0,
                        0,
                    ])));
                }
                if let Some(indicated) = size.filter(|s| *s != self.len) {
                    let received = self.len;
                    return Some(self.fail(
                        SdoError::SizeMismatch {
                            index,
                            sub,
                            indicated,
                            received,
                        },
                        AbortCode::LengthMismatch,
                    ));
                }
                self.phase = Phase::Idle;
                SdoEvent::Uploaded {
                    index,
                    sub,
                    len: self.len,
                }
            }
        })
    }

    fn send_download_segment(&mut self, toggle: bool, from: usize) -> SdoEvent {
        let src = self.buf.get(..self.len).unwrap_or(&[]);
        let (d, n) = wire::segment(toggle, src, from, wire::CCS_DOWNLOAD_SEGMENT << 5);
        self.phase = Phase::DownloadSegment {
            toggle,
            sent: from + n,
        };
        SdoEvent::Send(self.request(d))
    }
}
