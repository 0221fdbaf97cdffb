//! Process data of the joint drives (CSP mode) and the position/velocity unit conversion.
//!
//! Owns the PDO layouts that the start-up sequence ([`crate::startup`]) maps, so that both stay
//! in one place:
//!
//! | PDO | COB-ID | bytes | content (all little-endian) |
//! |---|---|---|---|
//! | RPDO1 (master -> drive) | 0x200 + id | 6 | 0-1 controlword 0x6040 (u16), 2-5 target position 0x607A (i32, counts) |
//! | TPDO1 (drive -> master) | 0x180 + id | 6 | 0-1 statusword 0x6041 (u16), 2-5 position actual 0x6064 (i32, counts) |
//! | TPDO2 (drive -> master) | 0x280 + id | 4 | 0-3 velocity actual 0x606C (i32, counts/s) |
//!
//! All three use transmission type 1: drives act on RPDO1 and sample TPDO1/TPDO2 at every SYNC.
//! Velocity has its own TPDO so that TPDO1 stays the minimal state a CSP loop needs and either
//! can be remapped without touching the other. Decoders demand the exact mapped length: a
//! shorter or longer PDO means a mapping mismatch, which must not be read as data.

use crate::error::DecodeError;
use crate::frame::{CanFrame, CobKind, NodeId, PdoNum, cob, expect_len};

/// Mapping entries (`index << 16 | sub << 8 | bits`) written to 0x1600/0x1A00/0x1A01.
pub mod mapping {
    /// RPDO1: controlword, target position.
    pub const RPDO1: [u32; 2] = [0x6040_0010, 0x607A_0020];
    /// TPDO1: statusword, position actual value.
    pub const TPDO1: [u32; 2] = [0x6041_0010, 0x6064_0020];
    /// TPDO2: velocity actual value.
    pub const TPDO2: [u32; 1] = [0x606C_0020];
}

fn expect_kind(
    frame: &CanFrame,
    want: fn(CobKind) -> bool,
    expected: &'static str,
) -> Result<(), DecodeError> {
    if want(frame.kind()) {
        Ok(())
    } else {
        Err(DecodeError::WrongCobId {
            cob_id: frame.id(),
            expected,
        })
    }
}

/// RPDO1 of a drive: the cyclic command in CSP mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Rpdo1 {
    /// Controlword (0x6040).
    pub controlword: u16,
    /// Target position (0x607A), drive counts.
    pub target_position: i32,
}

impl Rpdo1 {
    /// Encodes on 0x200 + `node` (master side). RT-safe.
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let c = self.controlword.to_le_bytes();
        let p = self.target_position.to_le_bytes();
        CanFrame::build(
            cob::rpdo(PdoNum::Pdo1, node),
            [c[0], c[1], p[0], p[1], p[2], p[3], 0, 0],
            6,
        )
    }

    /// Decodes (device side). RT-safe.
    pub fn decode(frame: &CanFrame) -> Result<Self, DecodeError> {
        expect_kind(
            frame,
            |k| matches!(k, CobKind::Rpdo(PdoNum::Pdo1, _)),
            "RPDO1",
        )?;
        expect_len(frame, 6)?;
        let d = frame.padded();
        Ok(Self {
            controlword: u16::from_le_bytes([d[0], d[1]]),
            target_position: i32::from_le_bytes([d[2], d[3], d[4], d[5]]),
        })
    }
}

/// TPDO1 of a drive: state and position feedback.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Tpdo1 {
    /// Statusword (0x6041).
    pub statusword: u16,
    /// Position actual value (0x6064), drive counts.
    pub position_actual: i32,
}

impl Tpdo1 {
    /// Encodes on 0x180 + `node` (device side). RT-safe.
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let s = self.statusword.to_le_bytes();
        let p = self.position_actual.to_le_bytes();
        CanFrame::build(
            cob::tpdo(PdoNum::Pdo1, node),
            [s[0], s[1], p[0], p[1], p[2], p[3], 0, 0],
            6,
        )
    }

    /// Decodes (master side). RT-safe.
    pub fn decode(frame: &CanFrame) -> Result<Self, DecodeError> {
        expect_kind(
            frame,
            |k| matches!(k, CobKind::Tpdo(PdoNum::Pdo1, _)),
            "TPDO1",
        )?;
        expect_len(frame, 6)?;
        let d = frame.padded();
        Ok(Self {
            statusword: u16::from_le_bytes([d[0], d[1]]),
            position_actual: i32::from_le_bytes([d[2], d[3], d[4], d[5]]),
        })
    }
}

/// TPDO2 of a drive: velocity feedback.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Tpdo2 {
    /// Velocity actual value (0x606C), counts per second.
    pub velocity_actual: i32,
}

impl Tpdo2 {
    /// Encodes on 0x280 + `node` (device side). RT-safe.
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let v = self.velocity_actual.to_le_bytes();
        CanFrame::build(
            cob::tpdo(PdoNum::Pdo2, node),
            [v[0], v[1], v[2], v[3], 0, 0, 0, 0],
            4,
        )
    }

    /// Decodes (master side). RT-safe.
    pub fn decode(frame: &CanFrame) -> Result<Self, DecodeError> {
        expect_kind(
            frame,
            |k| matches!(k, CobKind::Tpdo(PdoNum::Pdo2, _)),
            "TPDO2",
        )?;
        expect_len(frame, 4)?;
        let d = frame.padded();
        Ok(Self {
            velocity_actual: i32::from_le_bytes([d[0], d[1], d[2], d[3]]),
        })
    }
}

/// A radian value could not be expressed in drive counts.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ScaleError {
    /// Counts per revolution must be positive.
    #[error("counts per revolution must be positive")]
    ZeroCountsPerRev,
    /// NaN or infinite input.
    #[error("value {value} is not finite")]
    NotFinite {
        /// The input.
        value: f64,
    },
    /// The result does not fit in an i32.
    #[error("{value} rad is outside the i32 count range")]
    OutOfRange {
        /// The input, radians (or rad/s).
        value: f64,
    },
}

/// Conversion between drive counts and radians.
///
/// `counts_per_rev` is counts per revolution of the *joint* (the side the kinematics see): for
/// a motor-side encoder include the gear ratio, e.g. a 2^17 encoder behind a 100:1 gear is
/// 13_107_200. Positive counts are positive radians; flip the sign in the kinematics config if a
/// joint is wired the other way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PositionScale {
    counts_per_rev: u32,
}

impl PositionScale {
    /// A scale with `counts_per_rev` counts per joint revolution (must be > 0).
    pub const fn new(counts_per_rev: u32) -> Result<Self, ScaleError> {
        if counts_per_rev == 0 {
            Err(ScaleError::ZeroCountsPerRev)
        } else {
            Ok(Self { counts_per_rev })
        }
    }

    /// Counts per joint revolution.
    pub const fn counts_per_rev(&self) -> u32 {
        self.counts_per_rev
    }

    fn rad_per_count(&self) -> f64 {
        core::f64::consts::TAU / f64::from(self.counts_per_rev)
    }

    /// Counts to radians. RT-safe.
    pub fn to_rad(&self, counts: i32) -> f64 {
        f64::from(counts) * self.rad_per_count()
    }

    /// Radians to the nearest count; rejects NaN, infinities and values beyond i32. RT-safe.
    pub fn to_counts(&self, rad: f64) -> Result<i32, ScaleError> {
        if !rad.is_finite() {
            return Err(ScaleError::NotFinite { value: rad });
        }
        let c = (rad / self.rad_per_count()).round();
        if c < f64::from(i32::MIN) || c > f64::from(i32::MAX) {
            return Err(ScaleError::OutOfRange { value: rad });
        }
        Ok(c as i32)
    }

    /// Counts per second to radians per second. RT-safe.
    pub fn to_rad_per_s(&self, counts_per_s: i32) -> f64 {
        self.to_rad(counts_per_s)
    }

    /// Radians per second to counts per second (same checks as [`Self::to_counts`]). RT-safe.
    pub fn to_counts_per_s(&self, rad_per_s: f64) -> Result<i32, ScaleError> {
        self.to_counts(rad_per_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn n() -> NodeId {
        NodeId::new(2).unwrap()
    }

    #[test]
    fn drive_pdos_round_trip() {
        let r = Rpdo1 {
            controlword: 0x000F,
            target_position: -123_456,
        };
        let f = r.encode(n());
        assert_eq!((f.id(), f.dlc()), (0x202, 6));
        assert_eq!(Rpdo1::decode(&f), Ok(r));
        let t = Tpdo1 {
            statusword: 0x0637,
            position_actual: i32::MIN,
        };
        let f = t.encode(n());
        assert_eq!((f.id(), f.dlc()), (0x182, 6));
        assert_eq!(Tpdo1::decode(&f), Ok(t));
        let v = Tpdo2 {
            velocity_actual: 42,
        };
        let f = v.encode(n());
        assert_eq!((f.id(), f.dlc()), (0x282, 4));
        assert_eq!(Tpdo2::decode(&f), Ok(v));
    }

    #[test]
    fn pdo_decoders_reject_other_cob_ids_and_lengths() {
        let f = Tpdo1 {
            statusword: 0,
            position_actual: 0,
        }
        .encode(n());
        assert!(matches!(
            Rpdo1::decode(&f),
            Err(DecodeError::WrongCobId { .. })
        ));
        let short = CanFrame::new(0x182, &[0; 5]).unwrap();
        assert_eq!(
            Tpdo1::decode(&short),
            Err(DecodeError::BadLength {
                cob_id: 0x182,
                expected: 6,
                got: 5
            })
        );
    }

    #[test]
    fn a_quarter_turn_is_a_quarter_of_the_counts() {
        let s = PositionScale::new(4096).unwrap();
        assert_eq!(s.to_counts(core::f64::consts::FRAC_PI_2), Ok(1024));
        assert!((s.to_rad(-1024) + core::f64::consts::FRAC_PI_2).abs() < 1e-12);
        for c in [-100_000, -1, 0, 1, 77_777] {
            assert_eq!(s.to_counts(s.to_rad(c)), Ok(c));
        }
    }

    #[test]
    fn scale_rejects_nan_and_out_of_range_radians() {
        let s = PositionScale::new(1 << 20).unwrap();
        assert!(matches!(
            s.to_counts(f64::NAN),
            Err(ScaleError::NotFinite { .. })
        ));
        assert!(matches!(
            s.to_counts(1e6),
            Err(ScaleError::OutOfRange { .. })
        ));
        assert_eq!(PositionScale::new(0), Err(ScaleError::ZeroCountsPerRev));
    }
}
