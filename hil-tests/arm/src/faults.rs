//! Run-time fault injection: switches applied to what the fake arm sends, and one-shot actions.
//!
//! [`FaultSwitches`] are plain fields, set between steps (the process sets them from the
//! `<ns>/hil/fault` topic, see [`crate::ipc`]); every switch acts on the nodes selected by
//! [`FaultSwitches::nodes`] (all by default). Output filters, in this order, per frame:
//!
//! 1. `mute`: the node sends nothing at all (SDO, EMCY, heartbeat, PDOs); it still receives
//!    and runs, so it reacts to what it hears (a muted drive still quick-stops on a lost SYNC).
//! 2. `stop_heartbeats`: heartbeats (and boot-up messages) are not sent; all else is.
//! 3. `freeze_feedback`: every TPDO is replaced by the copy captured when the freeze began
//!    (same statusword, same position, same F/T sequence number).
//! 4. `delay_cycles = N`: TPDOs are held back and sent N SYNCs later (at most
//!    [`MAX_DELAY_CYCLES`]).
//! 5. `drop_fraction = p`: each remaining frame is dropped with probability p (seeded RNG).
//!
//! Not a fault but injected the same way: [`FaultSwitches::hand_push_n`], a hand pushing the
//! probe sideways (what `sonoctl hand-guide` follows).
//!
//! Actions (not switches): a force spike ([`crate::FakeArm::inject_force_spike`]) and a
//! drive fault with an EMCY ([`crate::FakeArm::inject_drive_fault`]); the force-sensor noise
//! level is [`FaultSwitches::ft_noise_n`].

/// Longest feedback delay, SYNC cycles.
pub const MAX_DELAY_CYCLES: u32 = 64;

/// Which nodes a switch acts on: bit `j` = drive of joint `j` (0..6), bit 6 = F/T sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NodeMask(pub u8);

impl NodeMask {
    /// Every drive and the sensor.
    pub const ALL: Self = Self(0x7F);
    /// The F/T sensor only.
    pub const SENSOR: Self = Self(1 << 6);
    /// Bit of the sensor.
    pub const SENSOR_BIT: usize = 6;

    /// Only the drive of joint `joint`.
    pub const fn joint(joint: usize) -> Self {
        Self(1 << (joint % 7))
    }

    /// Whether node slot `slot` (0..6 drives, 6 sensor) is selected.
    pub const fn has(self, slot: usize) -> bool {
        slot < 7 && self.0 & (1 << slot) != 0
    }
}

impl Default for NodeMask {
    fn default() -> Self {
        Self::ALL
    }
}

/// The switches; `Default` is "no fault".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultSwitches {
    /// Nodes the switches below act on.
    pub nodes: NodeMask,
    /// Probability of dropping each outgoing frame, 0..=1.
    pub drop_fraction: f64,
    /// Feedback (TPDO) delay, SYNC cycles (0: none).
    pub delay_cycles: u32,
    /// Keep sending the TPDOs captured when the freeze began.
    pub freeze_feedback: bool,
    /// Send nothing at all.
    pub mute: bool,
    /// Send no heartbeats.
    pub stop_heartbeats: bool,
    /// Force-sensor noise standard deviation, N (`None`: the sensor's configured noise).
    pub ft_noise_n: Option<f64>,
    /// A hand pushing the probe, region x, y, N: the sensor reads it with the sign flipped
    /// (it reads the force the probe exerts); the rigid, position-controlled arm does not give.
    pub hand_push_n: [f64; 2],
}

impl Default for FaultSwitches {
    fn default() -> Self {
        Self {
            nodes: NodeMask::ALL,
            drop_fraction: 0.0,
            delay_cycles: 0,
            freeze_feedback: false,
            mute: false,
            stop_heartbeats: false,
            ft_noise_n: None,
            hand_push_n: [0.0; 2],
        }
    }
}
