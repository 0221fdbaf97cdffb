//! `RobotState`: what the controller publishes every tick.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::{all_finite, code, flag};
use crate::{Header, Message, ValidationError, wire_enum};

/// Joint capacity of [`RobotState`]; arms with fewer joints leave the rest zero.
pub const MAX_JOINTS: usize = 8;

wire_enum! {
    /// What the controller is doing overall.
    pub enum ControlMode {
        /// Drives disabled; nothing moves.
        Disabled = 0,
        /// Drives enabled, following targets.
        Enabled = 1,
        /// A fault is latched; the robot is quick-stopped or retracting. Needs `ClearFault`.
        Faulted = 2,
        /// Emergency stop: quick stop active until `ClearFault`.
        EStopped = 3,
        /// Configuring the drives (SDO start-up) or bringing them to Operation Enabled.
        Starting = 4,
    }
}

wire_enum! {
    /// Where the probe is in the contact cycle.
    pub enum ContactPhase {
        /// Not in contact, not moving toward it.
        Idle = 0,
        /// Moving down along the probe axis until contact is detected.
        Approach = 1,
        /// In contact, ramping the force set-point to the target force.
        ForceRamp = 2,
        /// In contact, holding the target force and tracking the target x, y.
        Hold = 3,
        /// Moving up along the probe axis to the safe height.
        Retract = 4,
        /// In contact, holding the target force, x, y following a hand's push on the probe
        /// (`CommandKind::HandGuide`); never `settled`.
        HandGuide = 5,
    }
}

wire_enum! {
    /// Why the controller rejected a target or command (index into `RobotState::rejected`).
    pub enum RejectReason {
        /// Another wire version.
        WrongVersion = 0,
        /// NaN or infinite field.
        NonFinite = 1,
        /// x or y outside the workspace.
        OutsideWorkspace = 2,
        /// Force outside the configured set-point range.
        ForceOutOfRange = 3,
        /// Older than the configured maximum age; or a target or Goto stamped before the
        /// controller took the last Hold, Retract, Disable or EStop (sent before the stop).
        Stale = 4,
        /// Unknown command kind or field code.
        UnknownCode = 5,
        /// The controller is not enabled (or faulted) and the command would move the robot.
        NotEnabled = 6,
        /// Any other invalid value (e.g. a speed out of range).
        OtherInvalid = 7,
        /// Hand guiding refused because of the F/T sensor's lateral reading: sliding friction
        /// showed the sensor turned from `[kinematics] ft_sensor_rpy_deg`, or has not
        /// confirmed it yet where `control.hand_guide.require_sensor_check` asks for that (see
        /// `RobotState::sensor_axes`), or it found a standing lateral reading (fitted apart
        /// from the friction) of more than half the deadband.
        SensorAxes = 8,
    }
}

/// Number of [`RejectReason`]s, the length of `RobotState::rejected`.
pub const REJECT_REASONS: usize = 9;

wire_enum! {
    /// What the friction of a sliding probe says about the F/T sensor's configured mounting
    /// (`sono_motion::sensor_axes`).
    pub enum SensorAxes {
        /// Not enough sliding in contact, in varied enough directions, or too little friction,
        /// to judge yet.
        Unchecked = 0,
        /// The friction on the surface runs along the motion, as it should (a turn about the
        /// probe axis only is checked).
        Agrees = 1,
        /// The friction runs more than 60 degrees off the motion: the sensor is turned from
        /// what the config says; hand guiding is refused. Kept until the controller restarts.
        Disagrees = 2,
    }
}

/// The meaning of each bit of `RobotState::fault_bits` (bits 0..16 from the safety shaper of
/// `sono-motion`, 16.. from the controller itself); `sono-control` tests that both agree.
pub const FAULT_BITS: [(u32, &str); 17] = [
    (1 << 0, "ForceTrip"),
    (1 << 1, "FeedbackStale"),
    (1 << 2, "HeartbeatLost"),
    (1 << 3, "Emcy"),
    (1 << 4, "EStop"),
    (1 << 5, "IkFailure"),
    (1 << 6, "JointLimit"),
    (1 << 7, "ControlTimeout"),
    (1 << 8, "NonFiniteCommand"),
    (1 << 16, "StartupFailed"),
    (1 << 17, "DriveFault"),
    (1 << 18, "DriveRebooted"),
    (1 << 19, "SensorFault"),
    (1 << 20, "SensorImplausible"),
    (1 << 21, "DriveStopped"),
    (1 << 22, "FollowingError"),
    (1 << 23, "LoopStalled"),
];

/// Median, 99th percentile and worst case of a duration, nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct Percentiles {
    /// Median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// Worst case.
    pub max_ns: u64,
}

/// Timing statistics of the 1 kHz loop since start (fixed histograms inside the controller).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct LoopStats {
    /// Ticks run since start.
    pub ticks: u64,
    /// Nominal period.
    pub period_ns: u64,
    /// Duration of the last period (wake-up to wake-up).
    pub last_period_ns: u64,
    /// Longest period seen.
    pub worst_period_ns: u64,
    /// Ticks whose compute finished after their deadline.
    pub late_ticks: u64,
    /// Longest run of consecutive late ticks.
    pub longest_late_run: u64,
    /// Wake-up latency: actual wake-up minus the absolute deadline.
    pub wake_latency: Percentiles,
    /// Compute time per tick: the whole of the tick's work, from wake-up (SYNC sent) to the
    /// state handed to the client bridge.
    pub compute: Percentiles,
    /// Calls the loop thread made into the system heap since its first tick (its small blocks
    /// come from a lock-free pool): 0 on a healthy controller.
    pub heap_allocations: u64,
    /// States the client bridge had no room for (it fell behind): not published.
    pub states_dropped: u64,
}

/// The controller's state, published every tick.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::RobotState")]
pub struct RobotState {
    /// Version, tick sequence number, stamp of the feedback this state was estimated from.
    pub header: Header,
    /// [`ControlMode`] code.
    pub mode: u32,
    /// [`ContactPhase`] code.
    pub phase: u32,
    /// Latched fault bits (meaning in [`FAULT_BITS`]); 0 when healthy.
    pub fault_bits: u32,
    /// 1 when position and force have been within tolerance for the configured settle time.
    pub settled: u32,
    /// Number of valid entries in the joint arrays.
    pub joint_count: u32,
    /// Last [`RejectReason`] code, or `u32::MAX` when nothing was rejected yet.
    pub last_reject_reason: u32,
    /// Probe tip position in the base frame.
    pub tool_pos_m: [f64; 3],
    /// Probe orientation in the base frame, unit quaternion (w, x, y, z).
    pub tool_quat_wxyz: [f64; 4],
    /// Probe tip position in the region frame (x, y on the surface plane of A, z up).
    pub region_pos_m: [f64; 3],
    /// Measured force in the tool frame.
    pub force_n: [f64; 3],
    /// Measured torque in the tool frame.
    pub torque_nm: [f64; 3],
    /// Contact force along the probe axis, positive when pressing.
    pub contact_force_n: f64,
    /// Angle from the probe's sliding motion to the drag its F/T sensor reads, counter-clockwise
    /// about region z, degrees (about 0 with the sensor mounted as configured); 0 while
    /// `sensor_axes` is `Unchecked`.
    pub sensor_axes_angle_deg: f64,
    /// Sequence number of the target being tracked (0 when none, and from hand guiding until
    /// the next target: the probe is where the hand put it, not where a client asked).
    pub target_seq: u64,
    /// Target being tracked after safety shaping: region x, y and contact force (from hand
    /// guiding until the next target, x, y follow the probe's set-point).
    pub target_x_m: f64,
    /// See `target_x_m`.
    pub target_y_m: f64,
    /// See `target_x_m`.
    pub target_force_n: f64,
    /// Joint positions.
    pub joint_pos_rad: [f64; MAX_JOINTS],
    /// Joint velocities.
    pub joint_vel_rad_s: [f64; MAX_JOINTS],
    /// Rejected targets and commands since start, indexed by [`RejectReason`] code.
    pub rejected: [u32; REJECT_REASONS],
    /// [`SensorAxes`] code: the check of the F/T sensor's mounting.
    pub sensor_axes: u32,
    /// Tares of the F/T sensor it confirmed since the controller started.
    pub sensor_tares: u32,
    /// Tares of the F/T sensor that failed (SDO abort or timeout) since the controller started.
    pub sensor_tare_failures: u32,
    /// 1 while a Hold command keeps the probe where it braked: it follows no target until the
    /// next one (`target_seq` still shows the old one); 0 otherwise.
    pub held: u32,
    /// Reserved, zero (keeps `loop_stats` 8-byte aligned without implicit padding).
    pub reserved: u32,
    /// Measured load of each CAN bus of the plan (`[arm] interfaces`, in order; 0 past the
    /// last), per mille of its bit rate, over the last second: the worst-case bits of every
    /// frame the controller sent or received there.
    pub bus_load_permille: [u16; 4],
    /// Loop timing.
    pub loop_stats: LoopStats,
}

impl Message for RobotState {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl RobotState {
    /// A zeroed state of the current wire version (mode Disabled, phase Idle).
    pub fn new(header: Header) -> Self {
        Self {
            header,
            mode: ControlMode::Disabled as u32,
            phase: ContactPhase::Idle as u32,
            fault_bits: 0,
            settled: 0,
            joint_count: 0,
            last_reject_reason: u32::MAX,
            tool_pos_m: [0.0; 3],
            tool_quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            region_pos_m: [0.0; 3],
            force_n: [0.0; 3],
            torque_nm: [0.0; 3],
            contact_force_n: 0.0,
            sensor_axes_angle_deg: 0.0,
            target_seq: 0,
            target_x_m: 0.0,
            target_y_m: 0.0,
            target_force_n: 0.0,
            joint_pos_rad: [0.0; MAX_JOINTS],
            joint_vel_rad_s: [0.0; MAX_JOINTS],
            rejected: [0; REJECT_REASONS],
            sensor_axes: SensorAxes::Unchecked as u32,
            sensor_tares: 0,
            sensor_tare_failures: 0,
            held: 0,
            reserved: 0,
            bus_load_permille: [0; 4],
            loop_stats: LoopStats::default(),
        }
    }

    /// Checks a received state: version, codes, flags, joint count and that every float is finite.
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        self.mode()?;
        self.phase()?;
        self.is_settled()?;
        self.is_held()?;
        if self.joint_count as usize > MAX_JOINTS {
            return Err(ValidationError::OutOfRange {
                field: "joint_count",
                value: self.joint_count as f64,
                min: 0.0,
                max: MAX_JOINTS as f64,
            });
        }
        all_finite("tool_pos_m", &self.tool_pos_m)?;
        all_finite("tool_quat_wxyz", &self.tool_quat_wxyz)?;
        all_finite("region_pos_m", &self.region_pos_m)?;
        all_finite("force_n", &self.force_n)?;
        all_finite("torque_nm", &self.torque_nm)?;
        all_finite("contact_force_n", &[self.contact_force_n])?;
        all_finite("sensor_axes_angle_deg", &[self.sensor_axes_angle_deg])?;
        self.sensor_axes()?;
        all_finite(
            "target",
            &[self.target_x_m, self.target_y_m, self.target_force_n],
        )?;
        all_finite("joint_pos_rad", &self.joint_pos_rad)?;
        all_finite("joint_vel_rad_s", &self.joint_vel_rad_s)
    }

    /// The sensor mounting check, or an error for an unknown code.
    pub fn sensor_axes(&self) -> Result<SensorAxes, ValidationError> {
        code("sensor_axes", self.sensor_axes)
    }

    /// The mode, or an error for an unknown code.
    pub fn mode(&self) -> Result<ControlMode, ValidationError> {
        code("mode", self.mode)
    }

    /// The contact phase, or an error for an unknown code.
    pub fn phase(&self) -> Result<ContactPhase, ValidationError> {
        code("phase", self.phase)
    }

    /// The settled flag, or an error when it is neither 0 nor 1.
    pub fn is_settled(&self) -> Result<bool, ValidationError> {
        flag("settled", self.settled)
    }

    /// The held flag, or an error when it is neither 0 nor 1.
    pub fn is_held(&self) -> Result<bool, ValidationError> {
        flag("held", self.held)
    }
}
