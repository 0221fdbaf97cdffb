//! The force/torque sensor node: frame layout, device-side encoding, master-side decoding and
//! pairing, and the tare command.
//!
//! The sensor sits between flange and probe on the same bus as the drives. Its PDO mapping is
//! fixed by its firmware (the start-up sequence does not remap it); both TPDOs use transmission
//! type 1, so one sample is taken per SYNC and sent as two frames:
//!
//! | frame | COB-ID | bytes (little-endian) |
//! |---|---|---|
//! | TPDO1 force | 0x180 + id | 0-1 Fx, 2-3 Fy, 4-5 Fz (i16, 1/128 N), 6 sequence, 7 status |
//! | TPDO2 torque | 0x280 + id | 0-1 Tx, 2-3 Ty, 4-5 Tz (i16, 1/1024 N·m), 6 sequence, 7 status |
//!
//! * Force: 1 LSB = 1/128 N = 0.0078 N, range ±255.99 N (covers ±200 N; resolves 16 N to well
//!   under 0.02 N). Torque: 1 LSB = 1/1024 N·m ≈ 0.001 N·m, range ±31.99 N·m.
//! * Sequence: one counter per sample, the same in both frames, +1 (wrapping) per SYNC. The
//!   master pairs the two halves by it, detects stale repeats (same counter again) and counts
//!   missed samples (gaps).
//! * Status byte (same in both frames): bits 0-5 saturation of Fx, Fy, Fz, Tx, Ty, Tz (the
//!   reading is at or beyond the range: treat it as "at least this large", never as data);
//!   bit 6 bias active (a tare is applied); bit 7 sensor fault (readings invalid).
//! * Tare: a confirmed SDO download of one byte to object 0x2100 sub 1: 1 = tare (the current
//!   reading becomes the bias), 0 = clear the bias. SDO rather than an RPDO so that the
//!   controller knows when the tare took effect, and it is only used out of contact.

use crate::error::DecodeError;
use crate::frame::{CanFrame, CobKind, NodeId, PdoNum, cob, expect_len};
use crate::sdo::AbortCode;

/// Newtons per force LSB.
pub const FORCE_N_PER_LSB: f64 = 1.0 / 128.0;
/// Newton-metres per torque LSB.
pub const TORQUE_NM_PER_LSB: f64 = 1.0 / 1024.0;
/// Object index of the tare command.
pub const TARE_INDEX: u16 = 0x2100;
/// Sub-index of the tare command.
pub const TARE_SUB: u8 = 0x01;

/// The sensor status byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FtStatus(pub u8);

impl FtStatus {
    /// Bit 6: bias (tare) applied.
    pub const BIAS_ACTIVE: u8 = 1 << 6;
    /// Bit 7: sensor fault.
    pub const FAULT: u8 = 1 << 7;
    /// Bits 0-2: force saturation, x y z.
    pub const FORCE_SATURATED: u8 = 0x07;
    /// Bits 3-5: torque saturation, x y z.
    pub const TORQUE_SATURATED: u8 = 0x38;

    /// Whether force axis `axis` (0 = x, 1 = y, 2 = z) saturated; false for other axes.
    pub const fn force_saturated(self, axis: usize) -> bool {
        axis < 3 && self.0 & (1 << axis) != 0
    }

    /// Whether torque axis `axis` (0 = x, 1 = y, 2 = z) saturated; false for other axes.
    pub const fn torque_saturated(self, axis: usize) -> bool {
        axis < 3 && self.0 & (1 << (axis + 3)) != 0
    }

    /// Whether any axis saturated.
    pub const fn any_saturated(self) -> bool {
        self.0 & (Self::FORCE_SATURATED | Self::TORQUE_SATURATED) != 0
    }

    /// Whether a tare is applied.
    pub const fn bias_active(self) -> bool {
        self.0 & Self::BIAS_ACTIVE != 0
    }

    /// Whether the sensor reports a fault.
    pub const fn fault(self) -> bool {
        self.0 & Self::FAULT != 0
    }
}

/// Which half of a sample a frame carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FtHalfKind {
    /// TPDO1: Fx, Fy, Fz.
    Force,
    /// TPDO2: Tx, Ty, Tz.
    Torque,
}

/// One decoded sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FtHalf {
    /// Force or torque.
    pub kind: FtHalfKind,
    /// Raw x, y, z in LSB.
    pub raw: [i16; 3],
    /// Sample sequence counter.
    pub seq: u8,
    /// Status byte.
    pub status: FtStatus,
}

impl FtHalf {
    /// Decodes TPDO1 or TPDO2 of a sensor node (any node id; the caller routes by node). RT-safe.
    pub fn decode(frame: &CanFrame) -> Result<Self, DecodeError> {
        let kind = match frame.kind() {
            CobKind::Tpdo(PdoNum::Pdo1, _) => FtHalfKind::Force,
            CobKind::Tpdo(PdoNum::Pdo2, _) => FtHalfKind::Torque,
            _ => {
                return Err(DecodeError::WrongCobId {
                    cob_id: frame.id(),
                    expected: "F/T sensor TPDO1/TPDO2",
                });
            }
        };
        expect_len(frame, 8)?;
        let d = frame.padded();
        Ok(Self {
            kind,
            raw: [
                i16::from_le_bytes([d[0], d[1]]),
                i16::from_le_bytes([d[2], d[3]]),
                i16::from_le_bytes([d[4], d[5]]),
            ],
            seq: d[6],
            status: FtStatus(d[7]),
        })
    }

    /// Encodes on TPDO1 (force) or TPDO2 (torque) of `node`. RT-safe.
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let pdo = match self.kind {
            FtHalfKind::Force => PdoNum::Pdo1,
            FtHalfKind::Torque => PdoNum::Pdo2,
        };
        let [x, y, z] = self.raw.map(i16::to_le_bytes);
        CanFrame::build(
            cob::tpdo(pdo, node),
            [x[0], x[1], y[0], y[1], z[0], z[1], self.seq, self.status.0],
            8,
        )
    }

    /// The values in SI units (N for force, N·m for torque). RT-safe.
    pub fn si(&self) -> [f64; 3] {
        let lsb = match self.kind {
            FtHalfKind::Force => FORCE_N_PER_LSB,
            FtHalfKind::Torque => TORQUE_NM_PER_LSB,
        };
        self.raw.map(|r| f64::from(r) * lsb)
    }
}

/// One sample as the sensor measures it (device side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FtSample {
    /// Force, N, sensor frame.
    pub force_n: [f64; 3],
    /// Torque, N·m, sensor frame.
    pub torque_nm: [f64; 3],
    /// Sequence counter.
    pub seq: u8,
    /// Bias-active and fault bits (saturation bits are added by [`encode`](Self::encode)).
    pub status: FtStatus,
}

fn to_raw(v: f64, lsb: f64) -> (i16, bool, bool) {
    if !v.is_finite() {
        return (0, false, true);
    }
    let r = (v / lsb).round();
    if r >= f64::from(i16::MAX) {
        (i16::MAX, true, false)
    } else if r <= f64::from(i16::MIN) {
        (i16::MIN, true, false)
    } else {
        (r as i16, false, false)
    }
}

impl FtSample {
    /// Encodes as [TPDO1, TPDO2] of `node`. Values at or beyond the range are clamped and
    /// flagged saturated; a non-finite value is sent as 0 with the fault bit. RT-safe.
    pub fn encode(&self, node: NodeId) -> [CanFrame; 2] {
        let mut status = self.status.0;
        let mut raw = [[0i16; 3]; 2];
        for (h, (vals, lsb)) in [
            (self.force_n, FORCE_N_PER_LSB),
            (self.torque_nm, TORQUE_NM_PER_LSB),
        ]
        .into_iter()
        .enumerate()
        {
            for (axis, v) in vals.into_iter().enumerate() {
                let (r, sat, bad) = to_raw(v, lsb);
                if let Some(slot) = raw.get_mut(h).and_then(|a| a.get_mut(axis)) {
                    *slot = r;
                }
                if sat {
                    status |= 1 << (3 * h + axis);
                }
                if bad {
                    status |= FtStatus::FAULT;
                }
            }
        }
        let [force, torque] = raw;
        let half = |kind, raw| FtHalf {
            kind,
            raw,
            seq: self.seq,
            status: FtStatus(status),
        };
        [
            half(FtHalfKind::Force, force).encode(node),
            half(FtHalfKind::Torque, torque).encode(node),
        ]
    }
}

/// One complete sample as the master sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrench {
    /// Force, N, sensor frame.
    pub force_n: [f64; 3],
    /// Torque, N·m, sensor frame.
    pub torque_nm: [f64; 3],
    /// Sequence counter of the sample.
    pub seq: u8,
    /// Status (OR of both halves).
    pub status: FtStatus,
    /// Samples missed since the previous wrench (0 when consecutive, or for the first).
    pub missed: u8,
}

/// A sensor frame the receiver refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FtError {
    /// The frame could not be decoded.
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// A half with the sequence counter of the last complete sample again: a stale repeat.
    #[error("stale F/T frame: sequence {seq} repeated")]
    StaleRepeat {
        /// The repeated counter.
        seq: u8,
    },
}

/// Pairs the force and torque halves of one sensor node into [`Wrench`]es (master side).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FtReceiver {
    node: NodeId,
    force: Option<FtHalf>,
    torque: Option<FtHalf>,
    last_seq: Option<u8>,
}

impl FtReceiver {
    /// A receiver for the sensor with node id `node`.
    pub const fn new(node: NodeId) -> Self {
        Self {
            node,
            force: None,
            torque: None,
            last_seq: None,
        }
    }

    /// Takes in any frame: `None` for frames that are not this sensor's TPDO1/TPDO2 or when the
    /// sample is not complete yet; `Some(Ok(wrench))` when both halves of a new sample are in;
    /// `Some(Err(..))` for a malformed or stale frame. RT-safe.
    pub fn on_frame(&mut self, frame: &CanFrame) -> Option<Result<Wrench, FtError>> {
        match frame.kind() {
            CobKind::Tpdo(PdoNum::Pdo1 | PdoNum::Pdo2, n) if n == self.node => {}
            _ => return None,
        }
        let half = match FtHalf::decode(frame) {
            Ok(h) => h,
            Err(e) => return Some(Err(e.into())),
        };
        if self.last_seq == Some(half.seq) {
            return Some(Err(FtError::StaleRepeat { seq: half.seq }));
        }
        // A half waiting for its other half is dropped when a half of another sample arrives:
        // it is never paired with a later sample's (one lost frame must not pair a force with a
        // torque read 256 samples later).
        let (mine, other) = match half.kind {
            FtHalfKind::Force => (&mut self.force, &mut self.torque),
            FtHalfKind::Torque => (&mut self.torque, &mut self.force),
        };
        *mine = Some(half);
        if other.is_some_and(|o| o.seq != half.seq) {
            *other = None;
        }
        let (f, t) = match (self.force, self.torque) {
            (Some(f), Some(t)) if f.seq == t.seq => (f, t),
            _ => return None,
        };
        self.force = None;
        self.torque = None;
        let missed = self
            .last_seq
            .map_or(0, |l| f.seq.wrapping_sub(l).wrapping_sub(1));
        self.last_seq = Some(f.seq);
        Some(Ok(Wrench {
            force_n: f.si(),
            torque_nm: t.si(),
            seq: f.seq,
            status: FtStatus(f.status.0 | t.status.0),
            missed,
        }))
    }
}

/// The tare command written to 0x2100:01.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TareCommand {
    /// 0: remove the bias.
    ClearBias,
    /// 1: the current reading becomes the bias.
    Tare,
}

impl TareCommand {
    /// The byte to download (master side: `client.start_download(TARE_INDEX, TARE_SUB,
    /// &cmd.bytes(), now_us)`).
    pub const fn bytes(self) -> [u8; 1] {
        match self {
            TareCommand::ClearBias => [0],
            TareCommand::Tare => [1],
        }
    }

    /// Parses the data of an SDO write to 0x2100:01 (device side), with the abort code to
    /// answer when it is not one byte of 0 or 1.
    pub fn from_write(data: &[u8]) -> Result<Self, AbortCode> {
        match data {
            [0] => Ok(TareCommand::ClearBias),
            [1] => Ok(TareCommand::Tare),
            [_] => Err(AbortCode::InvalidValue),
            [] => Err(AbortCode::LengthTooLow),
            _ => Err(AbortCode::LengthTooHigh),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn n() -> NodeId {
        NodeId::new(0x10).unwrap()
    }

    fn sample(seq: u8, fz: f64) -> FtSample {
        FtSample {
            force_n: [1.5, -2.25, fz],
            torque_nm: [0.125, -0.5, 3.0],
            seq,
            status: FtStatus(FtStatus::BIAS_ACTIVE),
        }
    }

    #[test]
    fn a_sample_round_trips_within_one_lsb() {
        let mut rx = FtReceiver::new(n());
        let [f, t] = sample(7, 16.0).encode(n());
        assert_eq!((f.id(), t.id()), (0x190, 0x290));
        assert_eq!(rx.on_frame(&f), None);
        let w = rx.on_frame(&t).unwrap().unwrap();
        assert_eq!(w.force_n, [1.5, -2.25, 16.0]);
        assert_eq!(w.torque_nm, [0.125, -0.5, 3.0]);
        assert_eq!((w.seq, w.missed), (7, 0));
        assert!(w.status.bias_active() && !w.status.any_saturated());
    }

    #[test]
    fn sixteen_newtons_resolve_to_better_than_two_hundredths() {
        let fz = 16.0 + 0.013;
        let [f, _] = sample(0, fz).encode(n());
        let h = FtHalf::decode(&f).unwrap();
        assert!((h.si()[2] - fz).abs() < 0.02 / 2.0);
    }

    #[test]
    fn two_hundred_newtons_fit_and_three_hundred_saturate() {
        let [f, _] = sample(0, 200.0).encode(n());
        let h = FtHalf::decode(&f).unwrap();
        assert_eq!(h.si()[2], 200.0);
        assert!(!h.status.force_saturated(2));
        let [f, _] = sample(0, -300.0).encode(n());
        let h = FtHalf::decode(&f).unwrap();
        assert_eq!(h.raw[2], i16::MIN);
        assert!(h.status.force_saturated(2) && !h.status.force_saturated(0));
    }

    #[test]
    fn nan_is_sent_as_a_sensor_fault() {
        let [f, _] = sample(0, f64::NAN).encode(n());
        assert!(FtHalf::decode(&f).unwrap().status.fault());
    }

    #[test]
    fn a_repeated_sequence_is_reported_stale_and_gaps_are_counted() {
        let mut rx = FtReceiver::new(n());
        let [f, t] = sample(250, 10.0).encode(n());
        rx.on_frame(&f);
        assert!(rx.on_frame(&t).unwrap().is_ok());
        assert_eq!(
            rx.on_frame(&f),
            Some(Err(FtError::StaleRepeat { seq: 250 }))
        );
        let [f, t] = sample(2, 10.0).encode(n());
        rx.on_frame(&t);
        let w = rx.on_frame(&f).unwrap().unwrap();
        assert_eq!(w.missed, 7); // 251..=255, 0, 1
    }

    #[test]
    fn halves_of_different_samples_are_not_paired() {
        let mut rx = FtReceiver::new(n());
        let [f5, _] = sample(5, 1.0).encode(n());
        let [f6, t6] = sample(6, 2.0).encode(n());
        assert_eq!(rx.on_frame(&f5), None);
        assert_eq!(rx.on_frame(&t6), None);
        let w = rx.on_frame(&f6).unwrap().unwrap();
        assert_eq!((w.seq, w.force_n[2]), (6, 2.0));
    }

    #[test]
    fn a_half_whose_other_half_was_lost_never_pairs_with_a_later_sample() {
        let mut rx = FtReceiver::new(n());
        // Sample 10's torque is lost; then only torques arrive, 256 samples on: the seq comes
        // round to 10 again while force 10 would still be waiting.
        let [f10, _] = sample(10, 1.0).encode(n());
        assert_eq!(rx.on_frame(&f10), None);
        for seq in (11..=255).chain(0..=10) {
            let [_, t] = sample(seq, 2.0).encode(n());
            assert_eq!(rx.on_frame(&t), None, "torque {seq} paired");
        }
    }

    #[test]
    fn tare_writes_parse_one_byte_of_zero_or_one() {
        for c in [TareCommand::Tare, TareCommand::ClearBias] {
            assert_eq!(TareCommand::from_write(&c.bytes()), Ok(c));
        }
        assert_eq!(TareCommand::from_write(&[2]), Err(AbortCode::InvalidValue));
        assert_eq!(
            TareCommand::from_write(&[1, 0]),
            Err(AbortCode::LengthTooHigh)
        );
    }
}
