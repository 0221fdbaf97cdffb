//! How much of a classic CAN bus one control cycle takes: frame lengths in bits (with
//! worst-case bit stuffing) and the cycle's traffic per bus, for the deployment check
//! (`sonoctl config check`) and the shared-memory bus's wire model. Pure arithmetic.
//!
//! A classic base frame (11-bit identifier) of `n` data bytes is 44 + 8n bits from start of
//! frame to the end of frame, plus 3 bits of interframe space: 47 + 8n. Stuffing inserts a bit
//! after five equal ones in the 34 + 8n bits from the start of frame to the end of the CRC;
//! at worst one every four bits after the first (the stuffed bit starts the next run), so
//! floor((34 + 8n - 1) / 4) more. SYNC (0 bytes): 55 bits; a heartbeat (1 byte): 65; a 6-byte
//! PDO: 115; 8 bytes: 135.

/// Bits on the wire of a classic base frame with `dlc` data bytes (0..=8, clamped), interframe
/// space included, without stuffing.
pub const fn frame_bits_nominal(dlc: u8) -> u32 {
    let n = if dlc > 8 { 8 } else { dlc as u32 };
    47 + 8 * n
}

/// As [`frame_bits_nominal`], with the most stuff bits the frame can carry.
pub const fn frame_bits_worst(dlc: u8) -> u32 {
    let n = if dlc > 8 { 8 } else { dlc as u32 };
    frame_bits_nominal(dlc) + (34 + 8 * n - 1) / 4
}

/// The most a deployment may load a bus, as a fraction of its bit rate at worst-case stuffing.
/// CiA's practice keeps a CANopen bus well below full load; 80 % of the worst case leaves room
/// for what the cycle does not count (SDO answers, EMCY bursts, error frames and the
/// retransmissions after them) without a frame of the cycle missing its period.
pub const MAX_LOAD: f64 = 0.80;

/// The cyclic traffic of one bus, per control cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusTraffic {
    /// Bit rate, bit/s.
    pub bitrate_bps: u32,
    /// Control cycle (SYNC period), s.
    pub cycle_s: f64,
    /// CiA 402 drives on this bus.
    pub drives: u32,
    /// Whether the force/torque sensor is on this bus.
    pub ft_sensor: bool,
    /// TPDO2 (velocity) of each drive comes every this many SYNCs.
    pub velocity_every_syncs: u32,
    /// Heartbeat period of the drives and the sensor, s.
    pub heartbeat_s: f64,
    /// Heartbeat period of the controller (on every bus), s.
    pub controller_heartbeat_s: f64,
}

/// Bytes of the cycle's frames (see `crate::pdo`): RPDO1 controlword + target position,
/// TPDO1 statusword + position, TPDO2 velocity, two force/torque halves.
const RPDO1_BYTES: u8 = 6;
const TPDO1_BYTES: u8 = 6;
const TPDO2_BYTES: u8 = 4;
const FT_HALF_BYTES: u8 = 8;
const HEARTBEAT_BYTES: u8 = 1;

impl BusTraffic {
    /// Bits per cycle at worst-case stuffing (fractional: frames sent every n-th cycle count
    /// 1/n).
    pub fn bits_per_cycle(&self) -> f64 {
        let bits = |dlc| f64::from(frame_bits_worst(dlc));
        let per_cycle = |period_s: f64| {
            if period_s > 0.0 {
                self.cycle_s / period_s
            } else {
                0.0
            }
        };
        let every = f64::from(self.velocity_every_syncs.max(1));
        let nodes = f64::from(self.drives) + f64::from(u8::from(self.ft_sensor));
        let mut total = bits(0); // SYNC
        total += f64::from(self.drives) * (bits(RPDO1_BYTES) + bits(TPDO1_BYTES));
        total += f64::from(self.drives) * bits(TPDO2_BYTES) / every;
        if self.ft_sensor {
            total += 2.0 * bits(FT_HALF_BYTES);
        }
        total += nodes * bits(HEARTBEAT_BYTES) * per_cycle(self.heartbeat_s);
        total += bits(HEARTBEAT_BYTES) * per_cycle(self.controller_heartbeat_s);
        total
    }

    /// The fraction of the bus's bit rate one cycle takes at worst-case stuffing.
    pub fn load(&self) -> f64 {
        let capacity = f64::from(self.bitrate_bps) * self.cycle_s;
        if capacity > 0.0 {
            self.bits_per_cycle() / capacity
        } else {
            f64::INFINITY
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_lengths_are_the_standards() {
        assert_eq!(frame_bits_nominal(0), 47);
        assert_eq!(frame_bits_worst(0), 55);
        assert_eq!(frame_bits_worst(6), 115);
        assert_eq!(frame_bits_worst(4), 95);
        assert_eq!(frame_bits_worst(8), 135);
        assert_eq!(frame_bits_worst(9), frame_bits_worst(8));
    }

    fn one_bus() -> BusTraffic {
        BusTraffic {
            bitrate_bps: 1_000_000,
            cycle_s: 0.001,
            drives: 6,
            ft_sensor: true,
            velocity_every_syncs: 1,
            heartbeat_s: 0.0,
            controller_heartbeat_s: 0.0,
        }
    }

    #[test]
    fn the_old_one_bus_cycle_takes_more_than_twice_the_bus() {
        // SYNC, 6 RPDO1, 6 TPDO1, 6 TPDO2, 2 F/T frames: 21 frames.
        let b = one_bus();
        assert_eq!(
            b.bits_per_cycle(),
            55.0 + 6.0 * (115.0 + 115.0 + 95.0) + 2.0 * 135.0
        );
        assert!((b.load() - 2.275).abs() < 1e-9, "{}", b.load());
        let nominal = 47 + 6 * (95 + 95 + 79) + 2 * 111;
        assert_eq!(nominal, 1883);
    }

    #[test]
    fn two_drives_per_bus_and_the_sensor_apart_fit_with_margin() {
        let joints = BusTraffic {
            drives: 2,
            ft_sensor: false,
            velocity_every_syncs: 10,
            heartbeat_s: 0.010,
            controller_heartbeat_s: 0.010,
            ..one_bus()
        };
        // 55 + 2 x 230 + 2 x 95 / 10 + 3 heartbeats (65 bits) every 10 cycles
        assert!((joints.bits_per_cycle() - 553.5).abs() < 1e-9);
        assert!(joints.load() < MAX_LOAD);
        let sensor = BusTraffic {
            drives: 0,
            ft_sensor: true,
            ..joints
        };
        assert!((sensor.bits_per_cycle() - (55.0 + 270.0 + 13.0)).abs() < 1e-9);
        assert!(sensor.load() < 0.5);
        // Three drives on a bus would be 79.95 %: no room for what the cycle does not count.
        let three = BusTraffic {
            drives: 3,
            ..joints
        };
        assert!(three.load() > 0.79 && three.load() < MAX_LOAD);
    }
}
