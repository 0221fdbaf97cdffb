//! Semantic checks of a parsed deployment file: ranges, orderings and cross-section rules.

use crate::error::Problem;
use crate::schema::*;

/// Collects every problem rather than stopping at the first, so one run of `config check`
/// shows all that needs fixing.
#[derive(Default)]
struct Checker {
    problems: Vec<Problem>,
    /// Whether the bus plan's load is checked (off only to run an overloaded plan in the HIL).
    bus_load: bool,
}

impl Checker {
    /// A time in ms within `min..=1000` and at least two control periods at `rate_hz`.
    fn ms_of_ticks(&mut self, key: &str, ms: u16, min: u16, rate_hz: f64) {
        let two_ticks_ms = 2000.0 / rate_hz;
        if !(f64::from(ms) >= two_ticks_ms && (min..=1000).contains(&ms)) {
            self.fail(
                key,
                ms,
                format!(
                    "must be within {min}..=1000 and at least two control periods \
                     ({two_ticks_ms} ms at control.rate_hz = {rate_hz})"
                ),
            );
        }
    }

    fn fail(&mut self, key: &str, value: impl core::fmt::Display, message: impl Into<String>) {
        self.problems.push(Problem {
            key: key.to_owned(),
            value: Some(value.to_string()),
            message: message.into(),
            line: None,
        });
    }

    /// `min <= value <= max`, finite.
    fn range(&mut self, key: &str, value: f64, min: f64, max: f64) {
        if !(value.is_finite() && (min..=max).contains(&value)) {
            self.fail(key, value, format!("must be within [{min}, {max}]"));
        }
    }

    /// `value > 0`, finite.
    fn positive(&mut self, key: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.fail(key, value, "must be a positive number");
        }
    }

    /// `[min, max]` with `min < max`, both finite.
    fn interval(&mut self, key: &str, value: [f64; 2]) {
        if !(value.iter().all(|v| v.is_finite()) && value[0] < value[1]) {
            self.fail(
                key,
                format!("{value:?}"),
                "must be [min, max] with min < max",
            );
        }
    }

    /// `inner` lies within `outer` (a NaN anywhere fails).
    fn within(&mut self, key: &str, inner: [f64; 2], outer_key: &str, outer: [f64; 2]) {
        if !(inner[0] >= outer[0] && inner[1] <= outer[1]) {
            self.fail(
                key,
                format!("{inner:?}"),
                format!("must lie within {outer_key} = {outer:?}"),
            );
        }
    }

    fn joints(&mut self, key: &str, values: &[f64], joints: usize) {
        if values.len() != joints {
            self.fail(
                key,
                format!("{values:?}"),
                format!("must have one entry per joint ({joints}, as arm.drive_node_ids)"),
            );
        } else if values.iter().any(|v| !v.is_finite()) {
            self.fail(key, format!("{values:?}"), "must be finite numbers");
        }
    }
}

/// The longest `safety.stale_quick_stop_ms` accepted.
const MAX_STALE_QUICK_STOP_MS: f64 = 1000.0;

/// Runs every check.
pub(crate) fn check(c: &Config) -> Result<(), Vec<Problem>> {
    check_with(c, true)
}

/// Every check; the bus plan's load check only with `bus_load`.
pub(crate) fn check_with(c: &Config, bus_load: bool) -> Result<(), Vec<Problem>> {
    let mut k = Checker {
        bus_load,
        ..Checker::default()
    };
    if let Err(e) = sono_ipc_types::Namespace::new(&c.ipc.namespace) {
        k.fail(
            "ipc.namespace",
            format!("{:?}", c.ipc.namespace),
            e.to_string()
                .replace(&format!("namespace {:?} ", c.ipc.namespace), ""),
        );
    }
    if crate::logging::level(&c.logging.level).is_err() {
        k.fail(
            "logging.level",
            format!("{:?}", c.logging.level),
            "must be one of error, warn, info, debug, trace",
        );
    }
    if c.logging.fault_report_dir.is_empty() {
        k.fail("logging.fault_report_dir", "\"\"", "must name a directory");
    }
    check_control(&mut k, c);
    check_arm(&mut k, c);
    check_kinematics(&mut k, c);
    check_safety(&mut k, &c.safety, c.control.rate_hz);
    check_imaging(&mut k, &c.imaging);
    if c.scorer.method == ScorerMethod::Learned && c.scorer.model_path.is_empty() {
        k.fail(
            "scorer.model_path",
            "\"\"",
            "must name the ONNX model file when scorer.method = \"learned\"",
        );
    }
    if !(1..=16).contains(&c.scorer.threads) {
        k.fail("scorer.threads", c.scorer.threads, "must be within 1..=16");
    }
    check_planner(&mut k, c);
    if k.problems.is_empty() {
        Ok(())
    } else {
        Err(k.problems)
    }
}

/// The controller's own CANopen node id (its heartbeat); no drive or sensor may have it.
pub const CONTROLLER_NODE_ID: u8 = 127;

/// Joints of the arms sono-control drives (its kinematics are for 6; `sono-control` checks
/// that both agree at compile time).
pub const ARM_JOINTS: usize = 6;

/// The fastest a joint may be commanded to turn, rad/s: `control.ik.max_step_rad` per tick
/// may not allow more (it is the limit of one IK step, beyond which the step is a failure).
pub const MAX_JOINT_SPEED_RAD_S: f64 = 10.0;

fn check_control(k: &mut Checker, c: &Config) {
    let ctl = &c.control;
    k.range("control.rate_hz", ctl.rate_hz, 100.0, 4000.0);
    // Beyond a second a "fresh" move could be from before the operator last looked.
    k.range(
        "control.target_max_age_ms",
        ctl.target_max_age_ms,
        1.0,
        1000.0,
    );
    k.range(
        "control.command_max_age_ms",
        ctl.command_max_age_ms,
        1.0,
        1000.0,
    );
    let rt = &ctl.realtime;
    if !(1..=99).contains(&rt.priority) {
        k.fail(
            "control.realtime.priority",
            rt.priority,
            "must be a SCHED_FIFO priority within 1..=99",
        );
    }
    let cpus = std::thread::available_parallelism()
        .map_or(1024, usize::from)
        .max(1024);
    if rt.cpus.is_empty() || rt.cpus.iter().any(|cpu| *cpu >= cpus) {
        k.fail(
            "control.realtime.cpus",
            format!("{:?}", rt.cpus),
            "must list at least one CPU number",
        );
    }
    if rt.prefault_stack_bytes > 64 << 20 {
        k.fail(
            "control.realtime.prefault_stack_bytes",
            rt.prefault_stack_bytes,
            "must be at most 64 MiB",
        );
    }
    if rt.timer_slack_ns == 0 {
        k.fail(
            "control.realtime.timer_slack_ns",
            0,
            "must be at least 1 (0 means the default of 50 us)",
        );
    }
    // Half the period, in us (a rate that is not positive is refused on its own).
    let half_period_us = 0.5e6 / ctl.rate_hz;
    if ctl.rate_hz > 0.0 && rt.spin_us as f64 > half_period_us {
        k.fail(
            "control.realtime.spin_us",
            rt.spin_us,
            "must be at most half the period (the rest of the period is the tick's)",
        );
    }
    k.positive("control.xy.max_speed_m_s", ctl.xy.max_speed_m_s);
    k.positive("control.xy.max_accel_m_s2", ctl.xy.max_accel_m_s2);
    if ctl.xy.max_speed_m_s > c.safety.max_speed_m_s {
        k.fail(
            "control.xy.max_speed_m_s",
            ctl.xy.max_speed_m_s,
            format!(
                "must not exceed safety.max_speed_m_s = {}",
                c.safety.max_speed_m_s
            ),
        );
    }
    if ctl.xy.max_accel_m_s2 > c.safety.max_accel_m_s2 {
        k.fail(
            "control.xy.max_accel_m_s2",
            ctl.xy.max_accel_m_s2,
            format!(
                "must not exceed safety.max_accel_m_s2 = {}",
                c.safety.max_accel_m_s2
            ),
        );
    }
    k.positive("control.force.kp_m_s_per_n", ctl.force.kp_m_s_per_n);
    k.range(
        "control.force.ki_m_s_per_n_s",
        ctl.force.ki_m_s_per_n_s,
        0.0,
        f64::MAX,
    );
    k.range(
        "control.force.integral_limit_n_s",
        ctl.force.integral_limit_n_s,
        0.0,
        f64::MAX,
    );
    k.positive("control.force.max_speed_m_s", ctl.force.max_speed_m_s);
    if ctl.force.max_speed_m_s > c.safety.max_speed_m_s {
        k.fail(
            "control.force.max_speed_m_s",
            ctl.force.max_speed_m_s,
            format!(
                "must not exceed safety.max_speed_m_s = {}",
                c.safety.max_speed_m_s
            ),
        );
    }
    let ph = &ctl.phases;
    k.positive("control.phases.approach_speed_m_s", ph.approach_speed_m_s);
    k.positive("control.phases.contact_force_n", ph.contact_force_n);
    if ph.contact_force_n >= c.safety.force_min_n {
        k.fail(
            "control.phases.contact_force_n",
            ph.contact_force_n,
            format!(
                "must be below safety.force_min_n = {}",
                c.safety.force_min_n
            ),
        );
    }
    k.positive("control.phases.force_ramp_rate_n_s", ph.force_ramp_rate_n_s);
    k.positive("control.phases.retract_speed_m_s", ph.retract_speed_m_s);
    k.positive("control.phases.retract_height_m", ph.retract_height_m);
    if ph.retract_height_m > c.safety.workspace_z_m[1] {
        k.fail(
            "control.phases.retract_height_m",
            ph.retract_height_m,
            format!(
                "must lie below safety.workspace_z_m's top {}",
                c.safety.workspace_z_m[1]
            ),
        );
    }
    k.positive("control.settle.pos_tolerance_m", ctl.settle.pos_tolerance_m);
    k.positive(
        "control.settle.force_tolerance_n",
        ctl.settle.force_tolerance_n,
    );
    k.range(
        "control.settle.settle_time_s",
        ctl.settle.settle_time_s,
        0.0,
        60.0,
    );
    k.positive("control.ik.damping", ctl.ik.damping);
    if ctl.ik.max_iterations == 0 {
        k.fail("control.ik.max_iterations", 0, "must be at least 1");
    }
    k.positive("control.ik.pos_tolerance_m", ctl.ik.pos_tolerance_m);
    k.positive("control.ik.rot_tolerance_rad", ctl.ik.rot_tolerance_rad);
    let most = MAX_JOINT_SPEED_RAD_S / ctl.rate_hz;
    if !(ctl.ik.max_step_rad.is_finite()
        && ctl.ik.max_step_rad > 0.0
        && ctl.ik.max_step_rad <= most)
    {
        k.fail(
            "control.ik.max_step_rad",
            ctl.ik.max_step_rad,
            format!(
                "must be positive and at most {MAX_JOINT_SPEED_RAD_S} rad/s / control.rate_hz = \
                 {most} (one tick's joint step)"
            ),
        );
    }
    let hg = &ctl.hand_guide;
    k.positive("control.hand_guide.gain_m_s_per_n", hg.gain_m_s_per_n);
    // A zero deadband would let the sensor's noise and bias walk the probe.
    k.range("control.hand_guide.deadband_n", hg.deadband_n, 0.5, 50.0);
    k.positive("control.hand_guide.max_speed_m_s", hg.max_speed_m_s);
    if hg.max_speed_m_s > ctl.xy.max_speed_m_s {
        k.fail(
            "control.hand_guide.max_speed_m_s",
            hg.max_speed_m_s,
            format!(
                "must not exceed control.xy.max_speed_m_s {}",
                ctl.xy.max_speed_m_s
            ),
        );
    }
}

fn check_arm(k: &mut Checker, c: &Config) {
    let arm = &c.arm;
    check_bus_plan(k, c);
    let mut ids = arm.drive_node_ids.clone();
    ids.push(arm.ft_sensor_node_id);
    if arm.drive_node_ids.len() != ARM_JOINTS {
        k.fail(
            "arm.drive_node_ids",
            format!("{:?}", arm.drive_node_ids),
            format!(
                "must list {ARM_JOINTS} drives, base to wrist (sono-control's kinematics are for \
                 {ARM_JOINTS}-joint arms)"
            ),
        );
    }
    if ids.iter().any(|id| !(1..CONTROLLER_NODE_ID).contains(id)) {
        k.fail(
            "arm.drive_node_ids",
            format!(
                "{:?} + ft_sensor_node_id {}",
                arm.drive_node_ids, arm.ft_sensor_node_id
            ),
            format!(
                "node ids must be within 1..={} ({CONTROLLER_NODE_ID} is the controller's own: \
                 the drives watch its heartbeat)",
                CONTROLLER_NODE_ID - 1
            ),
        );
    }
    ids.sort_unstable();
    if ids.windows(2).any(|w| w[0] == w[1]) {
        k.fail(
            "arm.drive_node_ids",
            format!(
                "{:?} + ft_sensor_node_id {}",
                arm.drive_node_ids, arm.ft_sensor_node_id
            ),
            "node ids must be unique on the bus",
        );
    }
    if arm.counts_per_rev < 1000 {
        k.fail(
            "arm.counts_per_rev",
            arm.counts_per_rev,
            "must be at least 1000",
        );
    }
    if arm.heartbeat_producer_ms == 0 {
        k.fail("arm.heartbeat_producer_ms", 0, "must be at least 1");
    }
    // At least two periods (one late beat is no lost node), at most a second (a dead drive
    // or controller must not go unnoticed for longer).
    let producer = u32::from(arm.heartbeat_producer_ms);
    if u32::from(arm.heartbeat_timeout_ms) < 2 * producer || arm.heartbeat_timeout_ms > 1000 {
        k.fail(
            "arm.heartbeat_timeout_ms",
            arm.heartbeat_timeout_ms,
            format!(
                "must be at least twice arm.heartbeat_producer_ms = {producer} and at most 1000"
            ),
        );
    }
    if arm.sdo_timeout_ms == 0 {
        k.fail("arm.sdo_timeout_ms", 0, "must be at least 1");
    }
    // The controller compares each joint with its commands of the last ticks: the window must
    // hold a few ticks of the largest step (transport lag), and still mean something.
    let step = c.control.ik.max_step_rad;
    let low = FOLLOWING_ERROR_STEPS * step;
    if !(arm.following_error_rad.is_finite()
        && arm.following_error_rad >= low
        && arm.following_error_rad <= MAX_FOLLOWING_ERROR_RAD)
    {
        k.fail(
            "arm.following_error_rad",
            arm.following_error_rad,
            format!(
                "must be within [{low}, {MAX_FOLLOWING_ERROR_RAD}]: at least \
                 {FOLLOWING_ERROR_STEPS} x control.ik.max_step_rad = {step} (a joint lags its \
                 command by a few ticks)"
            ),
        );
    }
    // At least two ticks: one late set-point is not a silent controller.
    k.ms_of_ticks(
        "arm.rpdo_timeout_ms",
        arm.rpdo_timeout_ms,
        1,
        c.control.rate_hz,
    );
    k.range(
        "arm.quick_stop_decel_rad_s2",
        arm.quick_stop_decel_rad_s2,
        0.1,
        1000.0,
    );
    // At least two ticks: one late reading is not a joint that does not follow.
    k.ms_of_ticks(
        "arm.following_error_ms",
        arm.following_error_ms,
        2,
        c.control.rate_hz,
    );
}

/// Most CAN buses one controller drives.
pub const MAX_BUSES: usize = 4;
const _: () = assert!(MAX_BUSES == sono_ipc_types::CAN_BUSES);

/// The buses: names, the node of each drive and of the sensor on one of them, and each bus's
/// worst-case load per cycle within [`sono_canopen::bus_load::MAX_LOAD`].
fn check_bus_plan(k: &mut Checker, c: &Config) {
    let arm = &c.arm;
    let n = arm.interfaces.len();
    if n == 0 || n > MAX_BUSES {
        k.fail(
            "arm.interfaces",
            format!("{:?}", arm.interfaces),
            format!("must name 1..={MAX_BUSES} buses"),
        );
        return;
    }
    let name_ok = |s: &String| {
        (1..=15).contains(&s.len())
            && s.chars()
                .all(|ch| ch.is_ascii_alphanumeric() || matches!(ch, '_' | '-' | '.'))
    };
    if !arm.interfaces.iter().all(name_ok) {
        k.fail(
            "arm.interfaces",
            format!("{:?}", arm.interfaces),
            "each must be an interface name of 1..=15 letters, digits, '_', '-' or '.' (e.g. \"can0\")",
        );
    }
    let mut unique = arm.interfaces.clone();
    unique.sort_unstable();
    unique.dedup();
    if unique.len() != n {
        k.fail(
            "arm.interfaces",
            format!("{:?}", arm.interfaces),
            "must not name a bus twice",
        );
    }
    if !(10_000..=1_000_000).contains(&arm.bitrate_bps) {
        k.fail(
            "arm.bitrate_bps",
            arm.bitrate_bps,
            "must be within 10000..=1000000 (classic CAN)",
        );
        return;
    }
    if arm.drive_buses.len() != ARM_JOINTS || arm.drive_buses.iter().any(|b| usize::from(*b) >= n) {
        k.fail(
            "arm.drive_buses",
            format!("{:?}", arm.drive_buses),
            format!(
                "must give each of the {ARM_JOINTS} drives a bus index below {n} (the number of \
                 arm.interfaces)"
            ),
        );
        return;
    }
    if usize::from(arm.ft_sensor_bus) >= n {
        k.fail(
            "arm.ft_sensor_bus",
            arm.ft_sensor_bus,
            format!("must be a bus index below {n} (the number of arm.interfaces)"),
        );
        return;
    }
    if !(1..=240).contains(&arm.velocity_every_syncs) {
        k.fail(
            "arm.velocity_every_syncs",
            arm.velocity_every_syncs,
            "must be within 1..=240 (a synchronous TPDO transmission type)",
        );
        return;
    }
    for (bus, load) in c.bus_loads().iter().enumerate() {
        if k.bus_load && (load.is_nan() || *load > sono_canopen::bus_load::MAX_LOAD) {
            k.fail(
                "arm.interfaces",
                format!("{:?}", arm.interfaces[bus]),
                format!(
                    "takes {:.0} % of its {} bit/s per {} ms cycle at worst-case bit stuffing, \
                     above the {:.0} % a CANopen bus may carry: move drives or the F/T sensor to \
                     another bus (arm.drive_buses, arm.ft_sensor_bus), send velocities less \
                     often (arm.velocity_every_syncs) or slow the cycle",
                    load * 100.0,
                    arm.bitrate_bps,
                    1000.0 / c.control.rate_hz,
                    sono_canopen::bus_load::MAX_LOAD * 100.0
                ),
            );
        }
    }
}

/// Steps of `control.ik.max_step_rad` the following error window must hold at least.
pub const FOLLOWING_ERROR_STEPS: f64 = 3.0;
/// Largest following error window, rad (about 29 degrees: beyond it the check protects nothing).
pub const MAX_FOLLOWING_ERROR_RAD: f64 = 0.5;

fn check_kinematics(k: &mut Checker, c: &Config) {
    let kin = &c.kinematics;
    // Against the controller's joint count, not the drive list's: a list one drive short would
    // otherwise have every array reported as one entry too long.
    let n = ARM_JOINTS;
    k.joints("kinematics.dh_d_m", &kin.dh_d_m, n);
    k.joints("kinematics.dh_a_m", &kin.dh_a_m, n);
    k.joints("kinematics.dh_alpha_rad", &kin.dh_alpha_rad, n);
    k.joints(
        "kinematics.dh_theta_offset_rad",
        &kin.dh_theta_offset_rad,
        n,
    );
    k.joints("kinematics.joint_min_rad", &kin.joint_min_rad, n);
    k.joints("kinematics.joint_max_rad", &kin.joint_max_rad, n);
    k.joints("kinematics.home_joints_rad", &kin.home_joints_rad, n);
    k.joints(
        "kinematics.joint_max_speed_rad_s",
        &kin.joint_max_speed_rad_s,
        n,
    );
    k.joints(
        "kinematics.joint_max_accel_rad_s2",
        &kin.joint_max_accel_rad_s2,
        n,
    );
    // Within what the IK's own step bound lets through (10 rad/s), and positive.
    let max_speed = c.control.ik.max_step_rad * c.control.rate_hz;
    if !kin
        .joint_max_speed_rad_s
        .iter()
        .all(|v| v.is_finite() && *v > 0.0 && *v <= max_speed.max(0.0))
    {
        k.fail(
            "kinematics.joint_max_speed_rad_s",
            format!("{:?}", kin.joint_max_speed_rad_s),
            format!(
                "must be positive and at most control.ik.max_step_rad x control.rate_hz = \
                 {max_speed} rad/s for every joint"
            ),
        );
    }
    if !kin
        .joint_max_accel_rad_s2
        .iter()
        .all(|a| a.is_finite() && *a > 0.0 && *a <= 1000.0)
    {
        k.fail(
            "kinematics.joint_max_accel_rad_s2",
            format!("{:?}", kin.joint_max_accel_rad_s2),
            "must be within (0, 1000] rad/s^2 for every joint",
        );
    }
    if kin
        .joint_min_rad
        .iter()
        .zip(&kin.joint_max_rad)
        .any(|(lo, hi)| lo >= hi)
    {
        k.fail(
            "kinematics.joint_min_rad",
            format!("{:?}", kin.joint_min_rad),
            "must be below kinematics.joint_max_rad for every joint",
        );
    }
    let inside = kin
        .home_joints_rad
        .iter()
        .zip(kin.joint_min_rad.iter().zip(&kin.joint_max_rad))
        .all(|(q, (lo, hi))| lo <= q && q <= hi);
    if !inside {
        k.fail(
            "kinematics.home_joints_rad",
            format!("{:?}", kin.home_joints_rad),
            "must lie within the joint limits",
        );
    }
    if kin
        .tool_offset_m
        .iter()
        .chain(&kin.region_origin_m)
        .any(|v| !v.is_finite())
    {
        k.fail(
            "kinematics.tool_offset_m",
            format!("{:?}", kin.tool_offset_m),
            "tool_offset_m and region_origin_m must be finite",
        );
    }
    if !kin
        .ft_sensor_rpy_deg
        .iter()
        .all(|a| a.is_finite() && a.abs() <= 360.0)
    {
        k.fail(
            "kinematics.ft_sensor_rpy_deg",
            format!("{:?}", kin.ft_sensor_rpy_deg),
            "must be three finite angles within [-360, 360] degrees",
        );
    }
}

fn check_safety(k: &mut Checker, s: &Safety, rate_hz: f64) {
    k.positive("safety.force_min_n", s.force_min_n);
    // Written so that a NaN fails too: every comparison with NaN is false.
    if !(s.force_max_n.is_finite() && s.force_max_n > s.force_min_n) {
        k.fail(
            "safety.force_max_n",
            s.force_max_n,
            format!(
                "must be greater than safety.force_min_n = {}",
                s.force_min_n
            ),
        );
    }
    if s.force_trip_n <= s.force_max_n {
        k.fail(
            "safety.force_trip_n",
            s.force_trip_n,
            format!(
                "must be greater than safety.force_max_n = {}",
                s.force_max_n
            ),
        );
    }
    k.range("safety.force_trip_n", s.force_trip_n, 0.0, 100.0);
    k.interval("safety.workspace_x_m", s.workspace_x_m);
    k.interval("safety.workspace_y_m", s.workspace_y_m);
    k.interval("safety.workspace_z_m", s.workspace_z_m);
    k.range("safety.max_speed_m_s", s.max_speed_m_s, 1e-4, 0.5);
    k.range("safety.max_accel_m_s2", s.max_accel_m_s2, 1e-3, 10.0);
    if s.stale_hold_ticks == 0 {
        k.fail("safety.stale_hold_ticks", 0, "must be at least 1");
    }
    if s.stale_retract_ticks <= s.stale_hold_ticks {
        k.fail(
            "safety.stale_retract_ticks",
            s.stale_retract_ticks,
            format!(
                "must be greater than safety.stale_hold_ticks = {}",
                s.stale_hold_ticks
            ),
        );
    }
    let retract_ms = f64::from(s.stale_retract_ticks) * 1000.0 / rate_hz;
    if s.stale_quick_stop_ms.is_nan() || s.stale_quick_stop_ms <= retract_ms {
        k.fail("safety.stale_quick_stop_ms", s.stale_quick_stop_ms, format!("must be longer than safety.stale_retract_ticks at control.rate_hz ({retract_ms} ms)"));
    } else if s.stale_quick_stop_ms > MAX_STALE_QUICK_STOP_MS {
        // A huge value (or inf) would switch the quick stop after lost feedback off.
        k.fail(
            "safety.stale_quick_stop_ms",
            s.stale_quick_stop_ms,
            format!("must be at most {MAX_STALE_QUICK_STOP_MS} ms (the quick stop after lost feedback must come)"),
        );
    }
    // From two periods (one late tick is the scheduler's jitter, not a stall) to the time
    // without valid control that quick-stops anyway.
    let two_ticks_ms = 2000.0 / rate_hz;
    if !(s.stall_limit_ms.is_finite()
        && s.stall_limit_ms >= two_ticks_ms
        && s.stall_limit_ms <= s.stale_quick_stop_ms)
    {
        k.fail(
            "safety.stall_limit_ms",
            s.stall_limit_ms,
            format!(
                "must be within [{two_ticks_ms}, safety.stale_quick_stop_ms = {}]: at least two \
                 control periods",
                s.stale_quick_stop_ms
            ),
        );
    }
}

fn check_imaging(k: &mut Checker, im: &Imaging) {
    match im.source {
        FrameSourceKind::V4l2 if im.device.as_deref().is_none_or(str::is_empty) => k.fail(
            "imaging.device",
            "(missing)",
            "must name the V4L2 device (e.g. \"/dev/video0\") when imaging.source = \"v4l2\"",
        ),
        FrameSourceKind::Replay if im.replay_path.as_deref().is_none_or(str::is_empty) => k.fail(
            "imaging.replay_path",
            "(missing)",
            "must name the directory or recording to replay when imaging.source = \"replay\"",
        ),
        _ => {}
    }
    k.range("imaging.frame_rate_hz", im.frame_rate_hz, 0.1, 240.0);
    let [_, _, w, h] = im.crop_px;
    if !(1..=sono_ipc_types::FRAME_MAX_SIDE).contains(&w)
        || !(1..=sono_ipc_types::FRAME_MAX_SIDE).contains(&h)
    {
        k.fail(
            "imaging.crop_px",
            format!("{:?}", im.crop_px),
            format!(
                "width and height must be within 1..={}",
                sono_ipc_types::FRAME_MAX_SIDE
            ),
        );
    }
    for (i, v) in im.pixel_spacing_m.iter().enumerate() {
        k.range(&format!("imaging.pixel_spacing_m[{i}]"), *v, 1e-6, 1e-2);
    }
}

fn check_planner(k: &mut Checker, c: &Config) {
    let p = &c.planner;
    k.interval("planner.x_m", p.x_m);
    k.interval("planner.y_m", p.y_m);
    k.interval("planner.force_n", p.force_n);
    k.within(
        "planner.x_m",
        p.x_m,
        "safety.workspace_x_m",
        c.safety.workspace_x_m,
    );
    k.within(
        "planner.y_m",
        p.y_m,
        "safety.workspace_y_m",
        c.safety.workspace_y_m,
    );
    k.within(
        "planner.force_n",
        p.force_n,
        "[safety.force_min_n, safety.force_max_n]",
        [c.safety.force_min_n, c.safety.force_max_n],
    );
    k.range("planner.xi", p.xi, 0.0, 10.0);
    k.range("planner.exploit_xi", p.exploit_xi, 0.0, 10.0);
    if p.exploit_evals > 250 {
        k.fail(
            "planner.exploit_evals",
            p.exploit_evals,
            "must be within 0..=250",
        );
    }
    if !(1..=500).contains(&p.max_evals) {
        k.fail("planner.max_evals", p.max_evals, "must be within 1..=500");
    }
    k.range("planner.quality_threshold", p.quality_threshold, 0.0, 1.0);
    k.range("planner.ei_tolerance", p.ei_tolerance, 0.0, 1.0);
    if !(1..=100).contains(&p.samples_per_eval) {
        k.fail(
            "planner.samples_per_eval",
            p.samples_per_eval,
            "must be within 1..=100",
        );
    }
    k.positive("planner.settle_timeout_s", p.settle_timeout_s);
    k.positive("planner.score_timeout_s", p.score_timeout_s);
    if p.scan_log_dir.is_empty() {
        k.fail("planner.scan_log_dir", "\"\"", "must name a directory");
    }
    if p.kernel.ard && !p.kernel.fit {
        k.fail(
            "planner.kernel.ard",
            "true",
            "needs planner.kernel.fit = true (per-axis length scales are fitted, never fixed), \
             or set ard = false",
        );
    }
    k.positive("planner.kernel.lengthscale", p.kernel.lengthscale);
    k.positive("planner.kernel.signal_var", p.kernel.signal_var);
    k.positive("planner.kernel.noise_var", p.kernel.noise_var);
    k.positive("planner.prior_sigma.dx_m", p.prior_sigma.dx_m);
    k.positive("planner.prior_sigma.dy_m", p.prior_sigma.dy_m);
    k.positive("planner.prior_sigma.df_n", p.prior_sigma.df_n);
    k.positive("planner.prior_sigma.s_q", p.prior_sigma.s_q);
}
