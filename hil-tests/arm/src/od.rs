//! The object dictionary of a fake CiA 402 drive: what the controller's start-up plan writes,
//! and what it may read back.
//!
//! | index | sub | type | access | meaning |
//! |---|---|---|---|---|
//! | 0x1000 | 0 | u32 | ro | device type 0x0002_0192 (CiA 402, servo) |
//! | 0x1001 | 0 | u8 | ro | error register |
//! | 0x1005 | 0 | u32 | rw | SYNC COB-ID (0x80) |
//! | 0x1006 | 0 | u32 | rw | communication cycle period, us (SYNC watchdog) |
//! | 0x1008 | 0 | str | ro | device name (segmented upload) |
//! | 0x1018 | 0 / 1-4 | u8 / u32 | ro | identity (CiA 301 mandatory): vendor 0 (none), product code 0x402, revision 0x0001_0000, serial = node id |
//! | 0x1016 | 0 / 1 | u8 / u32 | ro / rw | consumer heartbeat: 1 entry, `node << 16 \| ms` |
//! | 0x1017 | 0 | u16 | rw | producer heartbeat time, ms |
//! | 0x1400-3, 0x1800-3 | 0 / 1 / 2 / 5 | u8 / u32 / u8 / u16 | ro / rw / rw / rw | PDO communication: COB-ID (bit 31 = disabled), transmission type, event timer (ms; RPDO: deadline monitoring, 0 = off) |
//! | 0x1600-3, 0x1A00-3 | 0 / 1-8 | u8 / u32 | rw | PDO mapping: count, entries `index << 16 \| sub << 8 \| bits` |
//! | 0x603F | 0 | u16 | ro | last error code |
//! | 0x6007 | 0 | i16 | rw | abort connection option code, 0..=3 |
//! | 0x6040 | 0 | u16 | rw | controlword (RPDO-mappable) |
//! | 0x6041 | 0 | u16 | ro | statusword (TPDO-mappable) |
//! | 0x605A | 0 | i16 | rw | quick stop option code: 1-4 end in Switch on disabled, 5-8 stay in Quick stop active (holding); 0 (coast) is refused |
//! | 0x6060 | 0 | i8 | rw | modes of operation: only 8 (CSP) is accepted |
//! | 0x6061 | 0 | i8 | ro | modes of operation display (TPDO-mappable) |
//! | 0x6064 | 0 | i32 | ro | position actual value, counts (TPDO-mappable) |
//! | 0x6065 | 0 | u32 | rw | following error window, counts |
//! | 0x6066 | 0 | u16 | rw | following error time out, ms |
//! | 0x606C | 0 | i32 | ro | velocity actual value, counts/s (TPDO-mappable) |
//! | 0x607A | 0 | i32 | rw | target position, counts (RPDO-mappable) |
//! | 0x6085 | 0 | u32 | rw | quick stop deceleration, counts/s^2 |
//! | 0x6502 | 0 | u32 | ro | supported drive modes (bit 7: CSP) |
//!
//! PDO rules as CiA 301 has them: a mapping may only change while its PDO is disabled and its
//! count is 0; a count is accepted only when every entry names a mappable object with its exact
//! bit length and all fit in 8 bytes; the COB-ID of a valid PDO cannot be changed without
//! disabling it first. Violations answer with the CiA 301 abort codes.

use sono_canopen::NodeId;
use sono_canopen::frame::{PdoNum, cob};
use sono_canopen::sdo::{AbortCode, ObjectDictionary};
use sono_canopen::startup::{ConsumerEntry, PDO_DISABLED};

/// Device type 0x1000: CiA 402 (0x0192), additional information 0x0002 (servo drive).
pub const DEVICE_TYPE: u32 = 0x0002_0192;
/// Device name 0x1008.
pub const DEVICE_NAME: &[u8] = b"sono fake CiA 402 drive";
/// Identity 0x1018:01-03 (vendor id, product code, revision); :04, the serial number, is the
/// node id.
pub const IDENTITY: [u32; 3] = [0, 0x0402, 0x0001_0000];
/// Most entries a PDO mapping holds.
pub const MAX_MAP_ENTRIES: usize = 8;

/// Objects a receive PDO may carry.
const RPDO_MAPPABLE: [u32; 2] = [0x6040_0010, 0x607A_0020];
/// Objects a transmit PDO may carry.
const TPDO_MAPPABLE: [u32; 4] = [0x6041_0010, 0x6061_0008, 0x6064_0020, 0x606C_0020];

/// Communication parameters of one PDO.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoComm {
    /// COB-ID entry; bit 31 set = PDO disabled.
    pub cob_id: u32,
    /// Transmission type: 0-240 synchronous (TPDO: every n-th SYNC), 254/255 event driven.
    pub transmission_type: u8,
    /// Event timer (sub-index 5), ms. For an RPDO, CiA 301's deadline monitoring: the drive
    /// signals an RPDO timeout when none arrived for this long after the first; 0: off.
    pub event_timer_ms: u16,
}

impl PdoComm {
    /// Whether the PDO is valid (bit 31 clear).
    pub const fn enabled(&self) -> bool {
        self.cob_id & PDO_DISABLED == 0
    }

    /// The 11-bit identifier.
    pub const fn id(&self) -> u16 {
        (self.cob_id & 0x7FF) as u16
    }
}

/// Mapping of one PDO.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoMap {
    /// Number of valid entries.
    pub count: u8,
    /// Entries, `index << 16 | sub << 8 | bits`.
    pub entries: [u32; MAX_MAP_ENTRIES],
}

impl PdoMap {
    const EMPTY: Self = Self {
        count: 0,
        entries: [0; MAX_MAP_ENTRIES],
    };

    fn with(entries: &[u32]) -> Self {
        let mut m = Self::EMPTY;
        for (d, s) in m.entries.iter_mut().zip(entries) {
            *d = *s;
        }
        m.count = entries.len().min(MAX_MAP_ENTRIES) as u8;
        m
    }

    /// The valid entries.
    pub fn active(&self) -> &[u32] {
        self.entries.get(..usize::from(self.count)).unwrap_or(&[])
    }

    /// Total mapped length, bytes.
    pub fn len_bytes(&self) -> usize {
        self.active()
            .iter()
            .map(|e| (e & 0xFF) as usize)
            .sum::<usize>()
            / 8
    }
}

/// Which objects an SDO write changed since the drive last looked (bits).
pub mod changed {
    /// 0x1017 producer heartbeat time.
    pub const HEARTBEAT_PRODUCER: u32 = 1 << 0;
    /// 0x1016 consumer heartbeat entry.
    pub const HEARTBEAT_CONSUMER: u32 = 1 << 1;
    /// 0x6040 controlword (written by SDO, to be applied at once).
    pub const CONTROLWORD: u32 = 1 << 2;
    /// 0x607A target position (written by SDO).
    pub const TARGET: u32 = 1 << 3;
    /// 0x1006 cycle period.
    pub const CYCLE: u32 = 1 << 4;
    /// 0x605A quick stop option code.
    pub const QUICK_STOP_OPTION: u32 = 1 << 5;
}

/// The stored objects of one drive. The drive logic owns the live values (statusword, position)
/// and copies them in before the SDO server reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DriveObjects {
    /// 0x1001.
    pub error_register: u8,
    /// 0x1005.
    pub sync_cob_id: u32,
    /// 0x1006, us (0: no SYNC watchdog).
    pub cycle_period_us: u32,
    /// 0x1016:01 (0: not used).
    pub consumer_heartbeat: u32,
    /// 0x1017, ms.
    pub producer_heartbeat_ms: u16,
    /// 0x1400-0x1403.
    pub rpdo_comm: [PdoComm; 4],
    /// 0x1600-0x1603.
    pub rpdo_map: [PdoMap; 4],
    /// 0x1800-0x1803.
    pub tpdo_comm: [PdoComm; 4],
    /// 0x1A00-0x1A03.
    pub tpdo_map: [PdoMap; 4],
    /// 0x603F.
    pub error_code: u16,
    /// 0x6007.
    pub abort_connection: i16,
    /// 0x6040.
    pub controlword: u16,
    /// 0x6041 (live, copied in by the drive).
    pub statusword: u16,
    /// 0x605A.
    pub quick_stop_option: i16,
    /// 0x6060.
    pub mode: i8,
    /// 0x6061.
    pub mode_display: i8,
    /// 0x6064 (live).
    pub position_actual: i32,
    /// 0x6065, counts.
    pub following_error_window: u32,
    /// 0x6066, ms.
    pub following_error_timeout_ms: u16,
    /// 0x606C (live).
    pub velocity_actual: i32,
    /// 0x607A.
    pub target_position: i32,
    /// 0x6085, counts/s^2.
    pub quick_stop_decel: u32,
    /// What SDO writes changed ([`changed`] bits); the drive takes and clears them.
    pub changed: u32,
    /// 0x1018:04, the serial number (the node id).
    pub serial_number: u32,
}

impl DriveObjects {
    /// Factory defaults of a drive with id `node`: RPDO1, TPDO1 and TPDO2 enabled with the
    /// [`sono_canopen::pdo`] layouts and transmission type 1, the other PDOs disabled and empty,
    /// heartbeat every `heartbeat_ms`, no SYNC watchdog until 0x1006 is written, 0x6007 = 3.
    pub fn factory(
        node: NodeId,
        heartbeat_ms: u16,
        quick_stop_option: i16,
        following_error_window: u32,
        following_error_timeout_ms: u16,
        quick_stop_decel: u32,
    ) -> Self {
        let disabled = |id: u16| PdoComm {
            cob_id: PDO_DISABLED | u32::from(id),
            transmission_type: 1,
            event_timer_ms: 0,
        };
        let enabled = |id: u16| PdoComm {
            cob_id: u32::from(id),
            transmission_type: 1,
            event_timer_ms: 0,
        };
        let rpdo_comm = PdoNum::ALL.map(|p| {
            let id = cob::rpdo(p, node);
            if p == PdoNum::Pdo1 {
                enabled(id)
            } else {
                disabled(id)
            }
        });
        let tpdo_comm = PdoNum::ALL.map(|p| {
            let id = cob::tpdo(p, node);
            if matches!(p, PdoNum::Pdo1 | PdoNum::Pdo2) {
                enabled(id)
            } else {
                disabled(id)
            }
        });
        let mut rpdo_map = [PdoMap::EMPTY; 4];
        rpdo_map[0] = PdoMap::with(&sono_canopen::pdo::mapping::RPDO1);
        let mut tpdo_map = [PdoMap::EMPTY; 4];
        tpdo_map[0] = PdoMap::with(&sono_canopen::pdo::mapping::TPDO1);
        tpdo_map[1] = PdoMap::with(&sono_canopen::pdo::mapping::TPDO2);
        Self {
            error_register: 0,
            sync_cob_id: u32::from(cob::SYNC),
            cycle_period_us: 0,
            consumer_heartbeat: 0,
            producer_heartbeat_ms: heartbeat_ms,
            rpdo_comm,
            rpdo_map,
            tpdo_comm,
            tpdo_map,
            error_code: 0,
            abort_connection: 3,
            controlword: 0,
            statusword: 0,
            quick_stop_option,
            mode: 0,
            mode_display: 0,
            position_actual: 0,
            following_error_window,
            following_error_timeout_ms,
            velocity_actual: 0,
            target_position: 0,
            quick_stop_decel,
            changed: 0,
            serial_number: u32::from(node.get()),
        }
    }

    /// The consumer heartbeat entry, when one is configured.
    pub fn consumer(&self) -> Option<ConsumerEntry> {
        ConsumerEntry::from_u32(self.consumer_heartbeat).filter(|c| c.timeout_ms > 0)
    }

    /// Takes and clears the [`changed`] bits.
    pub fn take_changed(&mut self) -> u32 {
        core::mem::take(&mut self.changed)
    }
}

fn put(buf: &mut [u8], bytes: &[u8]) -> Result<usize, AbortCode> {
    let dst = buf.get_mut(..bytes.len()).ok_or(AbortCode::OutOfMemory)?;
    dst.copy_from_slice(bytes);
    Ok(bytes.len())
}

fn exact<const N: usize>(data: &[u8]) -> Result<[u8; N], AbortCode> {
    match data.len().cmp(&N) {
        core::cmp::Ordering::Less => Err(AbortCode::LengthTooLow),
        core::cmp::Ordering::Greater => Err(AbortCode::LengthTooHigh),
        core::cmp::Ordering::Equal => {
            let mut b = [0u8; N];
            b.copy_from_slice(data);
            Ok(b)
        }
    }
}

fn u8_of(data: &[u8]) -> Result<u8, AbortCode> {
    exact::<1>(data).map(|b| b[0])
}
fn u16_of(data: &[u8]) -> Result<u16, AbortCode> {
    exact::<2>(data).map(u16::from_le_bytes)
}
fn u32_of(data: &[u8]) -> Result<u32, AbortCode> {
    exact::<4>(data).map(u32::from_le_bytes)
}

fn write_comm(c: &mut PdoComm, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
    match sub {
        0 => Err(AbortCode::ReadOnly),
        1 => {
            let v = u32_of(data)?;
            // Bit 29: 29-bit identifiers, not on this bus; bits 11-28 must be zero.
            if v & 0x3FFF_F800 != 0 {
                return Err(AbortCode::InvalidValue);
            }
            let new_enabled = v & PDO_DISABLED == 0;
            if c.enabled() && new_enabled && (v & 0x7FF) as u16 != c.id() {
                return Err(AbortCode::InvalidValue);
            }
            c.cob_id = v & !(1 << 30);
            Ok(())
        }
        2 => {
            let t = u8_of(data)?;
            if (241..=253).contains(&t) {
                return Err(AbortCode::InvalidValue);
            }
            c.transmission_type = t;
            Ok(())
        }
        5 => {
            c.event_timer_ms = u16_of(data)?;
            Ok(())
        }
        _ => Err(AbortCode::NoSuchSubIndex),
    }
}

fn write_map(
    m: &mut PdoMap,
    comm: &PdoComm,
    mappable: &[u32],
    sub: u8,
    data: &[u8],
) -> Result<(), AbortCode> {
    if comm.enabled() {
        return Err(AbortCode::CannotStoreDeviceState);
    }
    match sub {
        0 => {
            let n = u8_of(data)?;
            if usize::from(n) > MAX_MAP_ENTRIES {
                return Err(AbortCode::PdoTooLong);
            }
            let entries = m.entries.get(..usize::from(n)).unwrap_or(&[]);
            if entries.iter().any(|e| !mappable.contains(e)) {
                return Err(AbortCode::NotMappable);
            }
            if entries.iter().map(|e| e & 0xFF).sum::<u32>() > 64 {
                return Err(AbortCode::PdoTooLong);
            }
            m.count = n;
            Ok(())
        }
        1..=8 => {
            let e = u32_of(data)?;
            if m.count != 0 {
                return Err(AbortCode::CannotStoreDeviceState);
            }
            if e != 0 && !mappable.contains(&e) {
                return Err(AbortCode::NotMappable);
            }
            if let Some(slot) = m.entries.get_mut(usize::from(sub - 1)) {
                *slot = e;
            }
            Ok(())
        }
        _ => Err(AbortCode::NoSuchSubIndex),
    }
}

fn read_comm(c: &PdoComm, sub: u8, buf: &mut [u8]) -> Result<usize, AbortCode> {
    match sub {
        0 => put(buf, &[5]),
        1 => put(buf, &c.cob_id.to_le_bytes()),
        2 => put(buf, &[c.transmission_type]),
        5 => put(buf, &c.event_timer_ms.to_le_bytes()),
        _ => Err(AbortCode::NoSuchSubIndex),
    }
}

fn read_map(m: &PdoMap, sub: u8, buf: &mut [u8]) -> Result<usize, AbortCode> {
    match sub {
        0 => put(buf, &[m.count]),
        1..=8 => put(
            buf,
            &m.entries
                .get(usize::from(sub - 1))
                .copied()
                .unwrap_or(0)
                .to_le_bytes(),
        ),
        _ => Err(AbortCode::NoSuchSubIndex),
    }
}

fn only_sub0(sub: u8) -> Result<(), AbortCode> {
    if sub == 0 {
        Ok(())
    } else {
        Err(AbortCode::NoSuchSubIndex)
    }
}

impl ObjectDictionary for DriveObjects {
    fn read(&self, index: u16, sub: u8, buf: &mut [u8]) -> Result<usize, AbortCode> {
        match index {
            0x1400..=0x1403 => {
                return read_comm(&self.rpdo_comm[usize::from(index - 0x1400)], sub, buf);
            }
            0x1600..=0x1603 => {
                return read_map(&self.rpdo_map[usize::from(index - 0x1600)], sub, buf);
            }
            0x1800..=0x1803 => {
                return read_comm(&self.tpdo_comm[usize::from(index - 0x1800)], sub, buf);
            }
            0x1A00..=0x1A03 => {
                return read_map(&self.tpdo_map[usize::from(index - 0x1A00)], sub, buf);
            }
            0x1016 => {
                return match sub {
                    0 => put(buf, &[1]),
                    1 => put(buf, &self.consumer_heartbeat.to_le_bytes()),
                    _ => Err(AbortCode::NoSuchSubIndex),
                };
            }
            0x1018 => {
                return match sub {
                    0 => put(buf, &[4]),
                    1..=3 => put(buf, &IDENTITY[usize::from(sub - 1)].to_le_bytes()),
                    4 => put(buf, &self.serial_number.to_le_bytes()),
                    _ => Err(AbortCode::NoSuchSubIndex),
                };
            }
            _ => {}
        }
        only_sub0(sub)?;
        match index {
            0x1000 => put(buf, &DEVICE_TYPE.to_le_bytes()),
            0x1001 => put(buf, &[self.error_register]),
            0x1005 => put(buf, &self.sync_cob_id.to_le_bytes()),
            0x1006 => put(buf, &self.cycle_period_us.to_le_bytes()),
            0x1008 => put(buf, DEVICE_NAME),
            0x1017 => put(buf, &self.producer_heartbeat_ms.to_le_bytes()),
            0x603F => put(buf, &self.error_code.to_le_bytes()),
            0x6007 => put(buf, &self.abort_connection.to_le_bytes()),
            0x6040 => put(buf, &self.controlword.to_le_bytes()),
            0x6041 => put(buf, &self.statusword.to_le_bytes()),
            0x605A => put(buf, &self.quick_stop_option.to_le_bytes()),
            0x6060 => put(buf, &self.mode.to_le_bytes()),
            0x6061 => put(buf, &self.mode_display.to_le_bytes()),
            0x6064 => put(buf, &self.position_actual.to_le_bytes()),
            0x6065 => put(buf, &self.following_error_window.to_le_bytes()),
            0x6066 => put(buf, &self.following_error_timeout_ms.to_le_bytes()),
            0x606C => put(buf, &self.velocity_actual.to_le_bytes()),
            0x607A => put(buf, &self.target_position.to_le_bytes()),
            0x6085 => put(buf, &self.quick_stop_decel.to_le_bytes()),
            0x6502 => put(buf, &(1u32 << 7).to_le_bytes()),
            _ => Err(AbortCode::NoSuchObject),
        }
    }

    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        match index {
            0x1400..=0x1403 => {
                return write_comm(&mut self.rpdo_comm[usize::from(index - 0x1400)], sub, data);
            }
            0x1800..=0x1803 => {
                return write_comm(&mut self.tpdo_comm[usize::from(index - 0x1800)], sub, data);
            }
            0x1600..=0x1603 => {
                let i = usize::from(index - 0x1600);
                return write_map(
                    &mut self.rpdo_map[i],
                    &self.rpdo_comm[i],
                    &RPDO_MAPPABLE,
                    sub,
                    data,
                );
            }
            0x1A00..=0x1A03 => {
                let i = usize::from(index - 0x1A00);
                return write_map(
                    &mut self.tpdo_map[i],
                    &self.tpdo_comm[i],
                    &TPDO_MAPPABLE,
                    sub,
                    data,
                );
            }
            0x1016 => {
                return match sub {
                    0 => Err(AbortCode::ReadOnly),
                    1 => {
                        self.consumer_heartbeat = u32_of(data)?;
                        self.changed |= changed::HEARTBEAT_CONSUMER;
                        Ok(())
                    }
                    _ => Err(AbortCode::NoSuchSubIndex),
                };
            }
            0x1018 if sub <= 4 => return Err(AbortCode::ReadOnly),
            0x1018 => return Err(AbortCode::NoSuchSubIndex),
            _ => {}
        }
        only_sub0(sub)?;
        match index {
            0x1005 => {
                let v = u32_of(data)?;
                if v & 0x7FF != u32::from(cob::SYNC) {
                    // The fake consumes SYNC on 0x080 only.
                    return Err(AbortCode::InvalidValue);
                }
                self.sync_cob_id = v;
            }
            0x1006 => {
                self.cycle_period_us = u32_of(data)?;
                self.changed |= changed::CYCLE;
            }
            0x1017 => {
                self.producer_heartbeat_ms = u16_of(data)?;
                self.changed |= changed::HEARTBEAT_PRODUCER;
            }
            0x6007 => {
                let v = exact::<2>(data).map(i16::from_le_bytes)?;
                if !(0..=3).contains(&v) {
                    return Err(AbortCode::InvalidValue);
                }
                self.abort_connection = v;
            }
            0x6040 => {
                self.controlword = u16_of(data)?;
                self.changed |= changed::CONTROLWORD;
            }
            0x6060 => {
                let v = exact::<1>(data).map(|b| b[0] as i8)?;
                if v != 8 {
                    // Only cyclic synchronous position is simulated.
                    return Err(AbortCode::InvalidValue);
                }
                self.mode = v;
                self.mode_display = v;
            }
            0x605A => {
                let v = exact::<2>(data).map(i16::from_le_bytes)?;
                // 0 (disable the drive function: the joint coasts) is not simulated.
                if !(1..=8).contains(&v) {
                    return Err(AbortCode::InvalidValue);
                }
                self.quick_stop_option = v;
                self.changed |= changed::QUICK_STOP_OPTION;
            }
            0x6065 => self.following_error_window = u32_of(data)?,
            0x6066 => self.following_error_timeout_ms = u16_of(data)?,
            0x607A => {
                self.target_position = exact::<4>(data).map(i32::from_le_bytes)?;
                self.changed |= changed::TARGET;
            }
            0x6085 => {
                let v = u32_of(data)?;
                if v == 0 {
                    return Err(AbortCode::ValueTooLow);
                }
                self.quick_stop_decel = v;
            }
            0x1000 | 0x1001 | 0x1008 | 0x603F | 0x6041 | 0x6061 | 0x6064 | 0x606C | 0x6502 => {
                return Err(AbortCode::ReadOnly);
            }
            _ => return Err(AbortCode::NoSuchObject),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn od() -> DriveObjects {
        DriveObjects::factory(NodeId::new(3).unwrap(), 10, 2, 1000, 10, 100_000)
    }

    #[test]
    fn a_mapping_cannot_change_while_its_pdo_is_enabled() {
        let mut o = od();
        assert_eq!(
            o.write(0x1600, 0, &[0]),
            Err(AbortCode::CannotStoreDeviceState)
        );
        o.write(0x1400, 1, &0x8000_0203u32.to_le_bytes()).unwrap();
        o.write(0x1600, 0, &[0]).unwrap();
        assert_eq!(
            o.write(0x1600, 1, &0x6064_0020u32.to_le_bytes()),
            Err(AbortCode::NotMappable)
        );
    }

    #[test]
    fn the_identity_object_is_read_only_and_names_the_node() {
        let mut o = od();
        let mut b = [0u8; 4];
        assert_eq!(o.read(0x1018, 0, &mut b), Ok(1));
        assert_eq!(b[0], 4);
        assert_eq!(o.read(0x1018, 2, &mut b), Ok(4));
        assert_eq!(u32::from_le_bytes(b), 0x0402);
        assert_eq!(o.read(0x1018, 4, &mut b), Ok(4));
        assert_eq!(u32::from_le_bytes(b), 3, "serial number = node id");
        assert_eq!(o.read(0x1018, 5, &mut b), Err(AbortCode::NoSuchSubIndex));
        assert_eq!(o.write(0x1018, 1, &[0; 4]), Err(AbortCode::ReadOnly));
    }

    #[test]
    fn a_valid_pdo_keeps_its_cob_id() {
        let mut o = od();
        let mut before = [0u8; 4];
        assert_eq!(o.read(0x1800, 1, &mut before), Ok(4));
        assert_eq!(
            o.write(0x1800, 1, &0x185u32.to_le_bytes()),
            Err(AbortCode::InvalidValue)
        );
        let mut after = [0u8; 4];
        assert_eq!(o.read(0x1800, 1, &mut after), Ok(4));
        assert_eq!(after, before, "the refused write left the COB-ID as it was");
        assert_ne!(u32::from_le_bytes(after), 0x185);
    }

    #[test]
    fn only_csp_mode_is_accepted() {
        let mut o = od();
        assert_eq!(o.write(0x6060, 0, &[1]), Err(AbortCode::InvalidValue));
        o.write(0x6060, 0, &[8]).unwrap();
        let mut b = [0u8; 4];
        assert_eq!(o.read(0x6061, 0, &mut b), Ok(1));
        assert_eq!(b[0], 8);
    }

    #[test]
    fn wrong_lengths_and_read_only_objects_are_refused() {
        let mut o = od();
        assert_eq!(o.write(0x1017, 0, &[1]), Err(AbortCode::LengthTooLow));
        assert_eq!(o.write(0x6041, 0, &[0, 0]), Err(AbortCode::ReadOnly));
        assert_eq!(o.write(0x2000, 0, &[0]), Err(AbortCode::NoSuchObject));
    }
}
