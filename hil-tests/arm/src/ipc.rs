//! The fake arm process's own IPC: fault injection in, world state out.
//!
//! | service | message | direction | QoS |
//! |---|---|---|---|
//! | `<ns>/hil/fault` | [`FaultCommand`] | `sono-fake-arm inject` (or a test) -> `sono-fake-arm` | event topic, no history: a fault is never replayed to a restarted arm |
//! | `<ns>/hil/world` | [`WorldState`] | `sono-fake-arm` -> the image renderer, tests | polled, history 1, published once per SYNC |
//!
//! A [`FaultCommand`] sets one switch (or fires one action) and, with a non-zero `nodes`
//! mask, which nodes the switches act on (bit j = joint j, bit 6 = F/T sensor; 0 leaves the
//! mask as it is). Values (`value`):
//!
//! | kind | code | value | duration_ms |
//! |---|---|---|---|
//! | `clear` | 0 | - | - (every switch off, mask = all) |
//! | `drop` | 1 | fraction of frames dropped, 0..=1 | - |
//! | `delay` | 2 | feedback delay, SYNC cycles, 0..=64 | - |
//! | `freeze` | 3 | 1 on, 0 off | - |
//! | `mute` | 4 | 1 on, 0 off | - |
//! | `stop-heartbeats` | 5 | 1 on, 0 off | - |
//! | `ft-noise` | 6 | force noise std, N (< 0: back to the configured noise) | - |
//! | `force-spike` | 7 | extra Fz, N | how long, ms |
//! | `drive-fault` | 8 | EMCY error code (0: 0x1000 generic) | - (on every joint in `nodes`) |
//! | `hand-push-x` | 9 | a hand's push on the probe along region x, N, \|v\| <= 100 (0: let go) | - |
//! | `hand-push-y` | 10 | the same along region y | - |

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use sono_canopen::cia402::DriveState;
use sono_canopen::emcy::codes;
use sono_ipc_types::{Header, Message, Qos, Topic, ValidationError};

use crate::arm::{FakeArm, WorldView};
use crate::contact::Contact;
use crate::faults::{FaultSwitches, MAX_DELAY_CYCLES, NodeMask};
use sono_motion::kinematics::JOINTS;

/// Strongest hand push a [`FaultCommand`] may inject, N.
pub const MAX_HAND_PUSH_N: f64 = 100.0;

/// What a [`FaultCommand`] does (its `kind` code).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultKind {
    /// 0: every switch off.
    Clear,
    /// 1: drop a fraction of the outgoing frames.
    Drop,
    /// 2: delay feedback by N cycles.
    Delay,
    /// 3: freeze feedback.
    Freeze,
    /// 4: send nothing.
    Mute,
    /// 5: send no heartbeats.
    StopHeartbeats,
    /// 6: force-sensor noise level.
    FtNoise,
    /// 7: a force spike.
    ForceSpike,
    /// 8: a drive fault with EMCY.
    DriveFault,
    /// 9: a hand pushing the probe along region x (what hand guiding follows).
    HandPushX,
    /// 10: the same along region y.
    HandPushY,
}

impl FaultKind {
    /// Every kind, in code order.
    pub const ALL: [FaultKind; 11] = [
        FaultKind::Clear,
        FaultKind::Drop,
        FaultKind::Delay,
        FaultKind::Freeze,
        FaultKind::Mute,
        FaultKind::StopHeartbeats,
        FaultKind::FtNoise,
        FaultKind::ForceSpike,
        FaultKind::DriveFault,
        FaultKind::HandPushX,
        FaultKind::HandPushY,
    ];

    /// The wire code.
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// The kind of a wire code.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.get(code as usize).copied()
    }
}

/// One fault-injection command on `<ns>/hil/fault`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::HilFaultCommand")]
pub struct FaultCommand {
    /// Version, sequence number, stamp.
    pub header: Header,
    /// [`FaultKind`] code.
    pub kind: u32,
    /// Node mask (bit j = joint j, bit 6 = sensor); 0 keeps the current mask.
    pub nodes: u32,
    /// The value (see the module table).
    pub value: f64,
    /// Duration of a force spike, ms.
    pub duration_ms: f64,
}

impl Message for FaultCommand {
    fn header(&self) -> &Header {
        &self.header
    }
}

/// Why a [`FaultCommand`] was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FaultCommandError {
    /// Wrong wire version.
    #[error(transparent)]
    Invalid(#[from] ValidationError),
    /// Unknown kind code.
    #[error("unknown fault kind {0}")]
    UnknownKind(u32),
    /// Mask bits beyond the seven nodes.
    #[error("node mask {0:#x} has bits beyond the 7 nodes")]
    BadMask(u32),
    /// Value NaN, infinite or outside the kind's range.
    #[error("value {value} out of range for {kind:?}")]
    BadValue {
        /// The kind.
        kind: FaultKind,
        /// The value.
        value: f64,
    },
}

impl FaultCommand {
    /// A command of the current wire version.
    pub fn new(kind: FaultKind, nodes: NodeMask, value: f64, duration_ms: f64) -> Self {
        Self {
            header: Header::new(0, 0),
            kind: kind.code(),
            nodes: u32::from(nodes.0),
            value,
            duration_ms,
        }
    }

    /// Checks the command and applies it to `arm` at `now_us`. Nothing changes when it is
    /// refused.
    pub fn apply<C: Contact>(
        &self,
        arm: &mut FakeArm<C>,
        now_us: u64,
    ) -> Result<FaultKind, FaultCommandError> {
        self.header.validate()?;
        let kind =
            FaultKind::from_code(self.kind).ok_or(FaultCommandError::UnknownKind(self.kind))?;
        if self.nodes > 0x7F {
            return Err(FaultCommandError::BadMask(self.nodes));
        }
        let v = self.value;
        let bad = || FaultCommandError::BadValue { kind, value: v };
        if !v.is_finite() {
            return Err(bad());
        }
        let flag = |v: f64| {
            if v == 0.0 || v == 1.0 {
                Ok(v == 1.0)
            } else {
                Err(bad())
            }
        };
        let mut sw = *arm.faults();
        match kind {
            FaultKind::Clear => sw = FaultSwitches::default(),
            FaultKind::Drop if (0.0..=1.0).contains(&v) => sw.drop_fraction = v,
            FaultKind::Delay
                if (0.0..=f64::from(MAX_DELAY_CYCLES)).contains(&v) && v.fract() == 0.0 =>
            {
                sw.delay_cycles = v as u32;
            }
            FaultKind::Freeze => sw.freeze_feedback = flag(v)?,
            FaultKind::Mute => sw.mute = flag(v)?,
            FaultKind::StopHeartbeats => sw.stop_heartbeats = flag(v)?,
            FaultKind::FtNoise => sw.ft_noise_n = (v >= 0.0).then_some(v),
            FaultKind::HandPushX if v.abs() <= MAX_HAND_PUSH_N => sw.hand_push_n[0] = v,
            FaultKind::HandPushY if v.abs() <= MAX_HAND_PUSH_N => sw.hand_push_n[1] = v,
            FaultKind::ForceSpike => {
                if !self.duration_ms.is_finite() || self.duration_ms < 0.0 {
                    return Err(bad());
                }
                arm.inject_force_spike(v, self.duration_ms, now_us);
            }
            FaultKind::DriveFault if (0.0..=65535.0).contains(&v) && v.fract() == 0.0 => {
                let code = if v == 0.0 { codes::GENERIC } else { v as u16 };
                let mask = if self.nodes == 0 {
                    NodeMask::ALL
                } else {
                    NodeMask(self.nodes as u8)
                };
                for j in (0..JOINTS).filter(|j| mask.has(*j)) {
                    arm.inject_drive_fault(j, code, now_us);
                }
                return Ok(kind);
            }
            _ => return Err(bad()),
        }
        if self.nodes != 0 && kind != FaultKind::Clear {
            sw.nodes = NodeMask(self.nodes as u8);
        }
        *arm.faults_mut() = sw;
        Ok(kind)
    }
}

/// `<ns>/hil/fault`: fault-injection commands for the fake arm.
pub const FAULT_TOPIC: Topic<FaultCommand> = Topic::new(
    "hil/fault",
    Qos {
        max_publishers: 4,
        max_subscribers: 4,
        subscriber_max_buffer_size: 16,
        history_size: 0,
        max_loans: 2,
        max_nodes: 16,
    },
);

/// `<ns>/hil/world`: the fake arm's [`WorldView`], once per SYNC.
pub const WORLD_TOPIC: Topic<WorldState> = Topic::polled(
    "hil/world",
    Qos {
        max_publishers: 1,
        max_subscribers: 8,
        subscriber_max_buffer_size: 4,
        history_size: 1,
        max_loans: 2,
        max_nodes: 16,
    },
);

/// The [`WorldView`] on the wire: what the renderer needs to draw what the arm does.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::HilWorldState")]
pub struct WorldState {
    /// Version, sequence number, `CLOCK_MONOTONIC` stamp of publication.
    pub header: Header,
    /// The arm's clock at the snapshot, us.
    pub time_us: u64,
    /// Probe tip, region frame, m.
    pub tip_region_m: [f64; 3],
    /// Probe tip velocity, m/s.
    pub tip_velocity_m_s: [f64; 3],
    /// Tool orientation (tool -> region axes), `[w, x, y, z]`.
    pub tool_quat_wxyz: [f64; 4],
    /// Normal contact force, N.
    pub contact_force_n: f64,
    /// Penetration below the surface, m.
    pub penetration_m: f64,
    /// True force on the sensor, in its own axes (the tool frame turned by
    /// `ArmParams::ft_mount`), N.
    pub sensor_force_n: [f64; 3],
    /// Joint positions, rad.
    pub joints_rad: [f64; JOINTS],
    /// Joint velocities, rad/s.
    pub joint_velocities_rad_s: [f64; JOINTS],
    /// CiA 402 state of each drive: the statusword state pattern (bits 0-6).
    pub drive_states: [u32; JOINTS],
    /// Fault flags of each drive ([`crate::DriveFaults`] bits).
    pub drive_faults: [u32; JOINTS],
    /// NMT state byte of each drive (0x00, 0x04, 0x05, 0x7F).
    pub drive_nmt: [u32; JOINTS],
    /// NMT state byte of the sensor.
    pub sensor_nmt: u32,
    /// 1 when the sensor has a tare applied.
    pub sensor_bias_active: u32,
}

impl Message for WorldState {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl WorldState {
    /// The wire form of a view.
    pub fn from_view(view: &WorldView, seq: u64, stamp_ns: u64) -> Self {
        Self {
            header: Header::new(seq, stamp_ns),
            time_us: view.time_us,
            tip_region_m: view.tip_region_m,
            tip_velocity_m_s: view.tip_velocity_m_s,
            tool_quat_wxyz: view.tool_quat_wxyz,
            contact_force_n: view.contact_force_n,
            penetration_m: view.penetration_m,
            sensor_force_n: view.sensor_force_n,
            joints_rad: view.joints_rad,
            joint_velocities_rad_s: view.joint_velocities_rad_s,
            drive_states: view
                .drive_states
                .map(|s: DriveState| u32::from(s.statusword_bits() & 0x6F)),
            drive_faults: view.drive_faults.map(|f| u32::from(f.0)),
            drive_nmt: view.drive_nmt.map(|n| u32::from(n.byte())),
            sensor_nmt: u32::from(view.sensor_nmt.byte()),
            sensor_bias_active: u32::from(view.sensor_bias_active),
        }
    }

    /// Checks the wire version and that every number is finite.
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        let finite = self
            .tip_region_m
            .iter()
            .chain(&self.tool_quat_wxyz)
            .chain(&self.joints_rad)
            .chain([&self.contact_force_n, &self.penetration_m])
            .all(|v| v.is_finite());
        if finite {
            Ok(())
        } else {
            Err(ValidationError::NonFinite {
                field: "world state",
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_have_no_implicit_padding() {
        assert_eq!(core::mem::size_of::<FaultCommand>(), 24 + 4 + 4 + 8 + 8);
        let fields = 8 + 8 * (3 + 3 + 4 + 1 + 1 + 3 + 6 + 6) + 4 * (6 * 3 + 2);
        assert_eq!(core::mem::size_of::<WorldState>(), 24 + fields);
    }

    #[test]
    fn fault_kinds_round_trip_through_their_codes() {
        for k in FaultKind::ALL {
            assert_eq!(FaultKind::from_code(k.code()), Some(k));
        }
        assert_eq!(FaultKind::from_code(11), None);
    }
}
