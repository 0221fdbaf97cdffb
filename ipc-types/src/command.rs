//! `ProbeTarget` and `ControlCommand`: what clients and the planner ask of the controller.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::{all_finite, code, flag, in_range};
use crate::{Header, Message, ValidationError, wire_enum};

/// The slowest speed a move may ask for, m/s (0.1 mm/s: 1 cm takes 100 s). A slower one is a
/// mistake (a unit slip), and the probe would seem stuck.
pub const MIN_MOVE_SPEED_M_S: f64 = 1e-4;

/// The envelope a target must lie in; filled from the deployment config by the receiver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetLimits {
    /// Allowed region x, `[min, max]`.
    pub x_m: [f64; 2],
    /// Allowed region y, `[min, max]`.
    pub y_m: [f64; 2],
    /// Allowed contact force set-point, `[min, max]` (paper: 8..20 N).
    pub force_n: [f64; 2],
    /// Largest speed a target may ask for.
    pub max_speed_m_s: f64,
}

impl TargetLimits {
    /// Checks a pose (x, y, force) and a requested speed against the envelope: the speed is 0
    /// (the configured one) or within [`MIN_MOVE_SPEED_M_S`] and `max_speed_m_s`.
    pub fn check(
        &self,
        x_m: f64,
        y_m: f64,
        force_n: f64,
        max_speed_m_s: f64,
    ) -> Result<(), ValidationError> {
        in_range("x_m", x_m, self.x_m[0], self.x_m[1])?;
        in_range("y_m", y_m, self.y_m[0], self.y_m[1])?;
        in_range("force_n", force_n, self.force_n[0], self.force_n[1])?;
        if max_speed_m_s != 0.0 {
            in_range(
                "max_speed_m_s",
                max_speed_m_s,
                MIN_MOVE_SPEED_M_S,
                self.max_speed_m_s,
            )?;
        }
        Ok(())
    }
}

/// A probe pose to reach and hold: region x, y and a contact force set-point.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::ProbeTarget")]
pub struct ProbeTarget {
    /// Version, sender sequence number, stamp (the controller rejects stale targets).
    pub header: Header,
    /// Region x of the probe tip.
    pub x_m: f64,
    /// Region y of the probe tip.
    pub y_m: f64,
    /// Contact force set-point along the probe axis.
    pub force_n: f64,
    /// x, y speed limit for this move (0 = the controller's configured speed). `sono-control`
    /// moves at the lower of this and its configured `control.xy.max_speed_m_s`, braking to it
    /// within its acceleration limit when a slower target replaces a faster one.
    pub max_speed_m_s: f64,
    /// Requested orientation (w, x, y, z) when `has_orientation` is 1; otherwise ignored.
    pub orientation_wxyz: [f64; 4],
    /// 1 when `orientation_wxyz` is set, 0 to keep the configured surface-normal orientation.
    /// `sono-control` holds the probe along the surface normal and refuses 1.
    pub has_orientation: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl Message for ProbeTarget {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl ProbeTarget {
    /// A target at (x, y) with the given contact force and the controller's default speed.
    pub fn new(header: Header, x_m: f64, y_m: f64, force_n: f64) -> Self {
        Self {
            header,
            x_m,
            y_m,
            force_n,
            max_speed_m_s: 0.0,
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            has_orientation: 0,
            reserved: 0,
        }
    }

    /// Checks version, finiteness, the workspace, the force range, speed and orientation.
    pub fn validate(&self, limits: &TargetLimits) -> Result<(), ValidationError> {
        self.header.validate()?;
        limits.check(self.x_m, self.y_m, self.force_n, self.max_speed_m_s)?;
        if flag("has_orientation", self.has_orientation)? {
            all_finite("orientation_wxyz", &self.orientation_wxyz)?;
            let norm = self
                .orientation_wxyz
                .iter()
                .map(|c| c * c)
                .sum::<f64>()
                .sqrt();
            in_range("orientation_wxyz norm", norm, 0.999, 1.001)?;
        }
        Ok(())
    }
}

wire_enum! {
    /// What a [`ControlCommand`] asks for.
    pub enum CommandKind {
        /// Bring the drives to Operation Enabled and start following targets.
        Enable = 1,
        /// Retract, then disable the drives.
        Disable = 2,
        /// Hold the current position and force; ignore targets until the next Goto or target.
        Hold = 3,
        /// Retract along the probe axis to the safe height and stay there.
        Retract = 4,
        /// Quick stop now; latched until ClearFault.
        EStop = 5,
        /// Clear latched faults (and EStop); the robot stays where it is, disabled motion.
        ClearFault = 6,
        /// Move to `x_m`, `y_m` and press with `force_n` (same checks as a target).
        Goto = 7,
        /// Hand guiding, to show the robot a good view: from Hold in contact (enabled), x, y
        /// follow the lateral push of a hand on the probe (`[control.hand_guide]`: speed =
        /// gain x (push - deadband), capped), pressing on with the target force; the state's
        /// phase is `HandGuide` and the state's `target_seq` 0. Ends with Hold (stays where it
        /// was left, then settles there, so a demonstration can be captured), a target or
        /// Goto, Retract or Disable, loss of contact, a fault (held where it was) or an EStop.
        /// Refused (`OtherInvalid`) out of Hold, out of contact or while a retract is pending,
        /// `NotEnabled` when not enabled.
        HandGuide = 8,
        /// Re-zero the force/torque sensor (only when out of contact).
        TareForceSensor = 9,
    }
}

/// A command to the controller.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::ControlCommand")]
pub struct ControlCommand {
    /// Version, sender sequence number, stamp (the controller rejects stale commands).
    pub header: Header,
    /// [`CommandKind`] code.
    pub kind: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Goto: region x.
    pub x_m: f64,
    /// Goto: region y.
    pub y_m: f64,
    /// Goto: contact force set-point.
    pub force_n: f64,
    /// Goto: x, y speed limit (0 = configured speed), as [`ProbeTarget::max_speed_m_s`].
    pub max_speed_m_s: f64,
}

impl Message for ControlCommand {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl ControlCommand {
    /// A command without arguments.
    pub fn new(header: Header, kind: CommandKind) -> Self {
        Self {
            header,
            kind: kind as u32,
            reserved: 0,
            x_m: 0.0,
            y_m: 0.0,
            force_n: 0.0,
            max_speed_m_s: 0.0,
        }
    }

    /// A Goto command.
    pub fn goto(header: Header, x_m: f64, y_m: f64, force_n: f64) -> Self {
        Self {
            x_m,
            y_m,
            force_n,
            ..Self::new(header, CommandKind::Goto)
        }
    }

    /// The command kind, or an error for an unknown code.
    pub fn kind(&self) -> Result<CommandKind, ValidationError> {
        code("kind", self.kind)
    }

    /// Checks version and kind; a Goto's arguments are checked like a target's.
    pub fn validate(&self, limits: &TargetLimits) -> Result<CommandKind, ValidationError> {
        self.header.validate()?;
        let kind = self.kind()?;
        if kind == CommandKind::Goto {
            limits.check(self.x_m, self.y_m, self.force_n, self.max_speed_m_s)?;
        }
        Ok(kind)
    }
}
