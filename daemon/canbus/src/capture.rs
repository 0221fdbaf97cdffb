//! Captures in the formats CAN engineers' tools read: can-utils' `candump -l` log
//! (`(seconds.micros) iface ID#DATA`, replayed by `canplayer`) and pcapng with the SocketCAN
//! link type (opened by Wireshark and tshark, whose CANopen dissector decodes it). Pure: text
//! and bytes in and out, no I/O but the `Write` a [`PcapngWriter`] is given.

use std::io::Write;

use crate::CanFrame;

/// What is wrong with a capture line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CaptureError {
    /// Not `(seconds.micros) iface ID#DATA`.
    #[error("expected `(seconds.micros) iface ID#DATA`, found {0:?}")]
    Shape(String),
    /// The timestamp is not `seconds.micros`.
    #[error("timestamp {0:?} is not seconds.micros")]
    Stamp(String),
    /// The frame is not cansend's `ID#DATA` of an 11-bit data frame.
    #[error("frame {text:?}: {why}")]
    Frame {
        /// The frame as written.
        text: String,
        /// Why it is refused.
        why: &'static str,
    },
}

/// One frame of a `candump -l` log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogRecord {
    /// Capture time, ns (the log's clock: CLOCK_REALTIME for can-utils, CLOCK_MONOTONIC here).
    pub stamp_ns: u64,
    /// The interface name as logged.
    pub iface: String,
    /// The frame.
    pub frame: CanFrame,
}

/// cansend's `ID#DATA` of a frame: three hex digits of id, two per byte, upper case.
pub fn cansend_text(frame: &CanFrame) -> String {
    let mut text = format!("{:03X}#", frame.id());
    for b in frame.data() {
        text.push_str(&format!("{b:02X}"));
    }
    text
}

/// Parses cansend's `ID#DATA`: 1..=3 hex digits of an 11-bit id, then 0..=8 hex byte pairs
/// (dots between bytes allowed). Remote, extended and CAN FD frames are refused: the product
/// uses none.
pub fn parse_cansend(text: &str) -> Result<CanFrame, CaptureError> {
    let bad = |why| CaptureError::Frame {
        text: text.chars().take(40).collect(),
        why,
    };
    let (id, data) = text
        .split_once('#')
        .ok_or(bad("expected ID#DATA, e.g. 181#0102"))?;
    if id.is_empty() || id.len() > 3 || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(bad("the id must be 1 to 3 hex digits (an 11-bit frame)"));
    }
    let id = u32::from_str_radix(id, 16).map_err(|_| bad("bad id"))?;
    if data.starts_with(['R', 'r', '#']) {
        return Err(bad("remote and CAN FD frames are not used on these buses"));
    }
    let digits: Vec<u8> = data.bytes().filter(|&b| b != b'.').collect();
    if !digits.iter().all(u8::is_ascii_hexdigit) || !digits.len().is_multiple_of(2) {
        return Err(bad("the data must be whole bytes of hex digits"));
    }
    if digits.len() > 16 {
        return Err(bad("more than 8 data bytes"));
    }
    let bytes: Vec<u8> = digits
        .chunks(2)
        .map(|p| {
            let hex = |c: u8| (c as char).to_digit(16).unwrap_or(0) as u8;
            hex(p[0]) << 4 | hex(p[1])
        })
        .collect();
    CanFrame::new(id, &bytes).map_err(|_| bad("the id is beyond 0x7FF"))
}

/// One line of a `candump -l` log (no newline).
pub fn candump_log_line(stamp_ns: u64, iface: &str, frame: &CanFrame) -> String {
    format!(
        "({}.{:06}) {iface} {}",
        stamp_ns / 1_000_000_000,
        (stamp_ns % 1_000_000_000) / 1000,
        cansend_text(frame)
    )
}

/// Parses one line of a `candump -l` log.
pub fn parse_candump_log_line(line: &str) -> Result<LogRecord, CaptureError> {
    let shape = || CaptureError::Shape(line.chars().take(60).collect());
    let mut parts = line.split_whitespace();
    let (Some(stamp), Some(iface), Some(frame), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(shape());
    };
    let stamp = stamp
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(shape)?;
    let bad_stamp = || CaptureError::Stamp(stamp.chars().take(30).collect());
    let (secs, micros) = stamp.split_once('.').ok_or_else(bad_stamp)?;
    if micros.len() != 6 || !micros.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad_stamp());
    }
    let secs: u64 = secs.parse().map_err(|_| bad_stamp())?;
    let micros: u64 = micros.parse().map_err(|_| bad_stamp())?;
    let stamp_ns = secs
        .checked_mul(1_000_000_000)
        .and_then(|s| s.checked_add(micros * 1000))
        .ok_or_else(bad_stamp)?;
    Ok(LogRecord {
        stamp_ns,
        iface: iface.to_string(),
        frame: parse_cansend(frame)?,
    })
}

/// `LINKTYPE_CAN_SOCKETCAN`: each packet a Linux `struct can_frame`, id in network byte order.
pub const LINKTYPE_CAN_SOCKETCAN: u16 = 227;

/// Bytes of one SocketCAN packet (`struct can_frame`).
const CAN_FRAME_BYTES: u32 = 16;

/// Writes a pcapng capture of one CAN interface: a section header, an interface description
/// (SocketCAN link type, nanosecond timestamps, the interface's name), then one enhanced
/// packet block per frame.
#[derive(Debug)]
pub struct PcapngWriter<W: Write> {
    out: W,
}

impl<W: Write> PcapngWriter<W> {
    /// Writes the section header and the interface description of `iface`.
    pub fn new(mut out: W, iface: &str) -> std::io::Result<Self> {
        // Section header block: byte-order magic, version 1.0, section length unknown.
        let mut shb = Vec::new();
        shb.extend_from_slice(&0x1A2B_3C4Du32.to_le_bytes());
        shb.extend_from_slice(&1u16.to_le_bytes());
        shb.extend_from_slice(&0u16.to_le_bytes());
        shb.extend_from_slice(&(-1i64).to_le_bytes());
        write_block(&mut out, 0x0A0D_0D0A, &shb)?;
        // Interface description block: link type, snap length, if_name, if_tsresol = 10^-9.
        let mut idb = Vec::new();
        idb.extend_from_slice(&LINKTYPE_CAN_SOCKETCAN.to_le_bytes());
        idb.extend_from_slice(&0u16.to_le_bytes());
        idb.extend_from_slice(&CAN_FRAME_BYTES.to_le_bytes());
        push_option(&mut idb, 2, iface.as_bytes());
        push_option(&mut idb, 9, &[9]);
        push_option(&mut idb, 0, &[]);
        write_block(&mut out, 0x0000_0001, &idb)?;
        Ok(Self { out })
    }

    /// Writes one frame captured at `stamp_ns`.
    pub fn write(&mut self, stamp_ns: u64, frame: &CanFrame) -> std::io::Result<()> {
        let mut epb = Vec::with_capacity(20 + CAN_FRAME_BYTES as usize);
        epb.extend_from_slice(&0u32.to_le_bytes());
        epb.extend_from_slice(&((stamp_ns >> 32) as u32).to_le_bytes());
        epb.extend_from_slice(&(stamp_ns as u32).to_le_bytes());
        epb.extend_from_slice(&CAN_FRAME_BYTES.to_le_bytes());
        epb.extend_from_slice(&CAN_FRAME_BYTES.to_le_bytes());
        epb.extend_from_slice(&socketcan_packet(frame));
        write_block(&mut self.out, 0x0000_0006, &epb)
    }

    /// Flushes what was written.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    /// The writer, back.
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// A frame as Linux's `struct can_frame`: id (network byte order), length, three zero bytes,
/// eight data bytes (zero past the length).
pub fn socketcan_packet(frame: &CanFrame) -> [u8; 16] {
    let mut p = [0u8; 16];
    p[..4].copy_from_slice(&u32::from(frame.id()).to_be_bytes());
    p[4] = frame.dlc();
    p[8..].copy_from_slice(&frame.padded());
    p
}

/// One pcapng option: code, length, value padded to 4 bytes.
fn push_option(block: &mut Vec<u8>, code: u16, value: &[u8]) {
    block.extend_from_slice(&code.to_le_bytes());
    block.extend_from_slice(&(value.len() as u16).to_le_bytes());
    block.extend_from_slice(value);
    block.resize(block.len().next_multiple_of(4), 0);
}

/// One pcapng block: type, total length, body (padded to 4 bytes), total length again.
fn write_block(out: &mut impl Write, kind: u32, body: &[u8]) -> std::io::Result<()> {
    let padded = body.len().next_multiple_of(4);
    let total = (12 + padded) as u32;
    out.write_all(&kind.to_le_bytes())?;
    out.write_all(&total.to_le_bytes())?;
    out.write_all(body)?;
    out.write_all(&[0u8; 3][..padded - body.len()])?;
    out.write_all(&total.to_le_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::new(id, data).unwrap()
    }

    #[test]
    fn a_log_line_is_candumps_and_reads_back() {
        let f = frame(0x601, &[0x2B, 0x40, 0x60, 0x00, 0x06, 0x00, 0x00, 0x00]);
        let line = candump_log_line(1_700_000_000_123_456_789, "can0", &f);
        assert_eq!(line, "(1700000000.123456) can0 601#2B40600006000000");
        let r = parse_candump_log_line(&line).unwrap();
        assert_eq!(r.stamp_ns, 1_700_000_000_123_456_000);
        assert_eq!((r.iface.as_str(), r.frame), ("can0", f));
        // SYNC: no data.
        let sync = frame(0x080, &[]);
        assert_eq!(
            candump_log_line(5_000, "x/can", &sync),
            "(0.000005) x/can 080#"
        );
        assert_eq!(
            parse_candump_log_line("(0.000005) x/can 080#")
                .unwrap()
                .frame,
            sync
        );
        // can-utils writes dots nowhere in -l logs, but cansend accepts them.
        assert_eq!(parse_cansend("181#01.02").unwrap(), frame(0x181, &[1, 2]));
    }

    #[test]
    fn a_bad_log_line_says_what_is_wrong() {
        for (line, what) in [
            ("1.000000 can0 080#", "expected `(seconds.micros)"),
            ("(1.0) can0 080#", "is not seconds.micros"),
            ("(1.000000) can0", "expected `(seconds.micros)"),
            ("(1.000000) can0 12345678#00", "1 to 3 hex digits"),
            ("(1.000000) can0 800#00", "beyond 0x7FF"),
            ("(1.000000) can0 123#R", "remote"),
            ("(1.000000) can0 123#0", "whole bytes"),
            ("(1.000000) can0 123#000102030405060708", "more than 8"),
            ("(1.000000) can0 123#zz", "whole bytes"),
        ] {
            let e = parse_candump_log_line(line).unwrap_err().to_string();
            assert!(e.contains(what), "{line}: {e}");
        }
    }

    #[test]
    fn pcapng_blocks_are_well_formed_and_hold_socketcan_frames() {
        let frames = [frame(0x080, &[]), frame(0x1A5, &[1, 2, 3, 4, 5, 6])];
        let mut w = PcapngWriter::new(Vec::new(), "rig/can").unwrap();
        for (i, f) in frames.iter().enumerate() {
            w.write(1_000_000_007 + i as u64 * 1_000_000, f).unwrap();
        }
        let bytes = w.into_inner();
        // Walk the blocks by their lengths: each length twice, a multiple of 4, to the end.
        let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
        let mut blocks = Vec::new();
        let mut o = 0;
        while o < bytes.len() {
            let (kind, len) = (u32_at(o), u32_at(o + 4) as usize);
            assert_eq!(len % 4, 0);
            assert_eq!(
                u32_at(o + len - 4) as usize,
                len,
                "trailing length of block at {o}"
            );
            blocks.push((kind, o));
            o += len;
        }
        assert_eq!(o, bytes.len());
        let kinds: Vec<u32> = blocks.iter().map(|b| b.0).collect();
        assert_eq!(kinds, [0x0A0D_0D0A, 1, 6, 6]);
        assert_eq!(u32_at(8), 0x1A2B_3C4D);
        let idb = blocks[1].1;
        assert_eq!(u16::from_le_bytes([bytes[idb + 8], bytes[idb + 9]]), 227);
        for (k, f) in frames.iter().enumerate() {
            let epb = blocks[2 + k].1;
            let stamp = (u64::from(u32_at(epb + 12)) << 32) | u64::from(u32_at(epb + 16));
            assert_eq!(stamp, 1_000_000_007 + k as u64 * 1_000_000);
            assert_eq!(u32_at(epb + 20), 16);
            let packet = &bytes[epb + 28..epb + 44];
            assert_eq!(packet, socketcan_packet(f));
            assert_eq!(
                u32::from_be_bytes(packet[..4].try_into().unwrap()),
                u32::from(f.id())
            );
            assert_eq!(usize::from(packet[4]), f.data().len());
        }
    }
}
