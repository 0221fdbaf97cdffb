//! The controller's view of the deployment file: the pure crates' parameter structs, built once
//! from the validated [`Config`] at start-up.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use sono_canopen::frame::NodeId;
use sono_canopen::pdo::PositionScale;
use sono_canopen::startup::{
    AbortConnectionOption, ConsumerEntry, DriveConfig, FollowingErrorLimit,
};
use sono_motion::kinematics::{DhJoint, IkParams, JOINTS, JointLimit, JointVector};
use sono_motion::law::{ForcePi, HandGuide, LawConfig, PhaseParams, SettleCriteria, XyMotion};
use sono_motion::safety::{
    ForceLimits, RetractParams, SafetyConfig, SetpointLimits, StalenessConfig,
};
use sono_motion::{Arm, JointMotionLimits};
use sono_rt_config::Config;
use thiserror::Error;

/// Node id the controller uses for its own heartbeat (the drives consume it, 0x1016).
pub use sono_rt_config::CONTROLLER_NODE_ID;

const _: () = assert!(sono_rt_config::ARM_JOINTS == JOINTS);

/// A config the controller cannot run with even though it is a valid deployment file.
#[derive(Debug, Error)]
pub enum SettingsError {
    /// The kinematics are for 6 joints.
    #[error(
        "arm.drive_node_ids lists {0} drives; the controller's kinematics are for {JOINTS} joints"
    )]
    JointCount(usize),
    /// A node id out of range (validated in the config already; kept for defence in depth).
    #[error("node id {0} is not within 1..=127")]
    NodeId(u8),
    /// The quick stop deceleration does not fit the drives' 0x6085 (u32 counts/s^2).
    #[error(
        "arm.quick_stop_decel_rad_s2 = {0} is more counts/s^2 than 0x6085 holds at arm.counts_per_rev"
    )]
    QuickStopDecel(f64),
    /// The encoder resolution is impossible.
    #[error("arm.counts_per_rev = {0} cannot be used: {1}")]
    Scale(u32, String),
}

/// Everything the loop needs, derived from the config.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Tick period, s.
    pub period_s: f64,
    /// Tick period, ns.
    pub period_ns: u64,
    /// Node id of each joint's drive.
    pub drives: [NodeId; JOINTS],
    /// The force/torque sensor node.
    pub ft_sensor: NodeId,
    /// Start-up SDO plan parameters per drive.
    pub drive_configs: [DriveConfig; JOINTS],
    /// Heartbeat consumer timeout for the drives and the sensor, ms.
    pub heartbeat_timeout_ms: u16,
    /// The controller's own heartbeat period, ms.
    pub heartbeat_producer_ms: u16,
    /// Counts <-> radians.
    pub scale: PositionScale,
    /// Kinematics.
    pub arm: Arm,
    /// The F/T sensor's axes in the tool frame: tool reading = `ft_mount * sensor reading`.
    pub ft_mount: UnitQuaternion<f64>,
    /// Region frame in the base frame (axes parallel, origin at the corner of A on the surface).
    pub region_origin_m: Vector3<f64>,
    /// Start pose of the joints.
    pub home_q_rad: JointVector,
    /// Differential IK parameters.
    pub ik: IkParams,
    /// The hybrid law.
    pub law: LawConfig,
    /// Hand guiding waits for the sensor mounting check to agree (not only for it not to
    /// disagree).
    pub hand_guide_requires_sensor_check: bool,
    /// Safety shaping.
    pub safety: SafetyConfig,
    /// Targets and Goto commands are checked against this before the shaper sees them.
    pub target_limits: sono_ipc_types::TargetLimits,
    /// Oldest accepted command, ns.
    pub command_max_age_ns: u64,
    /// Oldest accepted target, ns.
    pub target_max_age_ns: u64,
    /// A joint further than this from its recent commands is not following, rad.
    pub following_error_rad: f64,
    /// Consecutive ticks outside the window that latch `FollowingError`.
    pub following_error_ticks: u32,
    /// A tick this long after the one before is a stall (`LoopStalled`), ns.
    pub stall_limit_ns: u64,
    /// Commanded joint speed and acceleration limits.
    pub joint_motion: JointMotionLimits,
}

fn node(id: u8) -> Result<NodeId, SettingsError> {
    NodeId::new(id).map_err(|_| SettingsError::NodeId(id))
}

fn joints(values: &[f64]) -> JointVector {
    JointVector::from_fn(|i, _| values[i])
}

impl Settings {
    /// Derives the settings; the config is already validated.
    pub fn from_config(c: &Config) -> Result<Self, SettingsError> {
        if c.arm.drive_node_ids.len() != JOINTS {
            return Err(SettingsError::JointCount(c.arm.drive_node_ids.len()));
        }
        let period_s = 1.0 / c.control.rate_hz;
        let period_ns = (period_s * 1e9).round() as u64;
        let mut drives = [node(1)?; JOINTS];
        for (slot, id) in drives.iter_mut().zip(&c.arm.drive_node_ids) {
            *slot = node(*id)?;
        }
        let controller = node(CONTROLLER_NODE_ID)?;
        let scale = PositionScale::new(c.arm.counts_per_rev)
            .map_err(|e| SettingsError::Scale(c.arm.counts_per_rev, format!("{e:?}")))?;
        // The config bounds the window (0.03..=0.5 rad at >= 1000 counts per revolution), so
        // the conversion cannot fail; a failure would give the tightest window, not none.
        let following_error = FollowingErrorLimit {
            window_counts: scale
                .to_counts(c.arm.following_error_rad)
                .map_or(1, |counts| counts.max(1).unsigned_abs()),
            timeout_ms: c.arm.following_error_ms,
        };
        // 0x6085 is a u32 of counts/s^2: a fine encoder behind a large gear can take a
        // deceleration beyond it, which must be refused, never left at the factory ramp.
        let counts_per_rad = f64::from(c.arm.counts_per_rev) / core::f64::consts::TAU;
        let decel = (c.arm.quick_stop_decel_rad_s2 * counts_per_rad).round();
        if !(1.0..=f64::from(u32::MAX)).contains(&decel) {
            return Err(SettingsError::QuickStopDecel(c.arm.quick_stop_decel_rad_s2));
        }
        let quick_stop_decel = decel as u32;
        let drive_configs = drives.map(|drive| DriveConfig {
            node: drive,
            cycle_period_us: (period_s * 1e6).round() as u32,
            heartbeat_producer_ms: c.arm.heartbeat_producer_ms,
            heartbeat_consumer: Some(ConsumerEntry {
                producer: controller,
                timeout_ms: c.arm.heartbeat_timeout_ms,
            }),
            following_error: Some(following_error),
            abort_connection: AbortConnectionOption::QuickStop,
            rpdo_timeout_ms: Some(c.arm.rpdo_timeout_ms),
            velocity_every_syncs: c.arm.velocity_every_syncs,
            quick_stop_decel_counts_s2: Some(quick_stop_decel),
            disable_unused_pdos: true,
            sdo_timeout_us: u64::from(c.arm.sdo_timeout_ms) * 1000,
        });
        let k = &c.kinematics;
        let dh: [DhJoint; JOINTS] = core::array::from_fn(|i| {
            DhJoint::new(
                k.dh_d_m[i],
                k.dh_a_m[i],
                k.dh_alpha_rad[i],
                k.dh_theta_offset_rad[i],
            )
        });
        let limits: [JointLimit; JOINTS] =
            core::array::from_fn(|i| JointLimit::new(k.joint_min_rad[i], k.joint_max_rad[i]));
        let tool = Isometry3::from_parts(
            Translation3::from(Vector3::from(k.tool_offset_m)),
            UnitQuaternion::identity(),
        );
        let arm = Arm::with_tool(dh, limits, tool);
        let ctl = &c.control;
        let law = LawConfig::new(
            XyMotion::new(ctl.xy.max_speed_m_s, ctl.xy.max_accel_m_s2),
            ForcePi::new(
                ctl.force.kp_m_s_per_n,
                ctl.force.ki_m_s_per_n_s,
                ctl.force.integral_limit_n_s,
                ctl.force.max_speed_m_s,
            ),
            PhaseParams::new(
                ctl.phases.approach_speed_m_s,
                ctl.phases.contact_force_n,
                ctl.phases.force_ramp_rate_n_s,
                ctl.phases.retract_speed_m_s,
                ctl.phases.retract_height_m,
            ),
            SettleCriteria::new(
                ctl.settle.pos_tolerance_m,
                ctl.settle.force_tolerance_n,
                ctl.settle.settle_time_s,
            ),
            HandGuide::new(
                ctl.hand_guide.gain_m_s_per_n,
                ctl.hand_guide.deadband_n,
                ctl.hand_guide.max_speed_m_s,
            ),
        );
        let s = &c.safety;
        let safety = SafetyConfig::new(
            SetpointLimits::new(
                Vector3::new(s.workspace_x_m[0], s.workspace_y_m[0], s.workspace_z_m[0]),
                Vector3::new(s.workspace_x_m[1], s.workspace_y_m[1], s.workspace_z_m[1]),
                s.max_speed_m_s,
                s.max_accel_m_s2,
            ),
            ForceLimits::new(s.force_min_n, s.force_max_n, s.force_trip_n),
            StalenessConfig::new(
                s.stale_hold_ticks,
                s.stale_retract_ticks,
                s.stale_quick_stop_ms,
                period_s,
            ),
            RetractParams::new(
                ctl.phases.retract_speed_m_s,
                ctl.phases.retract_height_m,
                s.max_accel_m_s2,
            ),
            ctl.target_max_age_ms,
        );
        Ok(Self {
            period_s,
            period_ns,
            drives,
            ft_sensor: node(c.arm.ft_sensor_node_id)?,
            drive_configs,
            heartbeat_timeout_ms: c.arm.heartbeat_timeout_ms,
            heartbeat_producer_ms: c.arm.heartbeat_producer_ms,
            scale,
            arm,
            ft_mount: sono_motion::sensor_axes::mounting(k.ft_sensor_rpy_deg),
            region_origin_m: Vector3::from(k.region_origin_m),
            home_q_rad: joints(&k.home_joints_rad),
            ik: IkParams::new(
                ctl.ik.damping,
                ctl.ik.max_iterations,
                ctl.ik.pos_tolerance_m,
                ctl.ik.rot_tolerance_rad,
                ctl.ik.max_step_rad,
            ),
            law,
            hand_guide_requires_sensor_check: ctl.hand_guide.require_sensor_check,
            safety,
            target_limits: c.target_limits(),
            command_max_age_ns: (ctl.command_max_age_ms * 1e6) as u64,
            target_max_age_ns: (ctl.target_max_age_ms * 1e6) as u64,
            following_error_rad: c.arm.following_error_rad,
            following_error_ticks: ((f64::from(c.arm.following_error_ms) * 1e-3 / period_s).ceil()
                as u32)
                .max(1),
            stall_limit_ns: (c.safety.stall_limit_ms * 1e6).round() as u64,
            joint_motion: JointMotionLimits::new(
                joints(&k.joint_max_speed_rad_s),
                joints(&k.joint_max_accel_rad_s2),
            ),
        })
    }
}
