//! `[arm]`: the CAN bus plan, the CANopen nodes and what is written to each drive.

use super::{ARM_JOINTS, Checker, Num};
use crate::schema::*;

/// The controller's own CANopen node id (its heartbeat); no drive or sensor may have it.
pub const CONTROLLER_NODE_ID: u8 = 127;

/// Most CAN buses one controller drives.
pub const MAX_BUSES: usize = 4;
const _: () = assert!(MAX_BUSES == sono_ipc_types::CAN_BUSES);

/// Steps of `control.ik.max_step_rad` the following error window must hold at least.
pub const FOLLOWING_ERROR_STEPS: f64 = 3.0;
/// Largest following error window, rad (about 29 degrees: beyond it the check protects nothing).
pub const MAX_FOLLOWING_ERROR_RAD: f64 = 0.5;

/// Most encoder counts per joint revolution: a 2^20-count motor encoder behind a 256:1 gear;
/// the joint limits (two turns either way at most) then still fit the drives' i32 positions.
pub const MAX_COUNTS_PER_REV: u32 = 1 << 28;

/// Longest wait for one SDO answer at start-up, ms: a node silent for 10 s is not there.
pub const MAX_SDO_TIMEOUT_MS: u32 = 10_000;

/// `[arm]`: the bus plan, the node ids, and the times, windows and decelerations written to
/// each drive.
pub(super) fn check_arm(k: &mut Checker, c: &Config) {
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
    k.count(
        "arm.counts_per_rev",
        u64::from(arm.counts_per_rev),
        1000,
        u64::from(MAX_COUNTS_PER_REV),
        "a coarser encoder cannot hold a probe to a millimetre, a finer one's positions \
         overflow the drives' i32 over two turns",
    );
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
    k.count(
        "arm.sdo_timeout_ms",
        u64::from(arm.sdo_timeout_ms),
        1,
        u64::from(MAX_SDO_TIMEOUT_MS),
        "a node silent for longer is not there",
    );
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
            Num(arm.following_error_rad),
            format!(
                "must be within [{}, {MAX_FOLLOWING_ERROR_RAD}]: at least \
                 {FOLLOWING_ERROR_STEPS} x control.ik.max_step_rad = {} (a joint lags its \
                 command by a few ticks)",
                Num(low),
                Num(step)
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
    // 0x6085 is a u32 of counts/s^2: a fine encoder cannot take every deceleration.
    let counts_per_rad = f64::from(arm.counts_per_rev) / core::f64::consts::TAU;
    let most = f64::from(u32::MAX) / counts_per_rad;
    if arm.quick_stop_decel_rad_s2 * counts_per_rad > f64::from(u32::MAX) {
        k.fail(
            "arm.quick_stop_decel_rad_s2",
            Num(arm.quick_stop_decel_rad_s2),
            format!(
                "must be at most {} rad/s^2 at arm.counts_per_rev = {} (the drives' 0x6085 holds \
                 at most 2^32 - 1 counts/s^2)",
                Num(most.floor()),
                arm.counts_per_rev
            ),
        );
    }
    // At least two ticks: one late reading is not a joint that does not follow.
    k.ms_of_ticks(
        "arm.following_error_ms",
        arm.following_error_ms,
        2,
        c.control.rate_hz,
    );
}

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
