//! `[kinematics]`: the arm's DH table, joint limits, tool, sensor mounting and region frame.

use super::{ARM_JOINTS, Checker, Num};
use crate::schema::*;

/// Longest DH length (`d`, `a`), m: the links of a probe-holding arm (UR10e's longest is 0.61).
pub(crate) const MAX_LINK_M: f64 = 2.0;

/// Largest DH angle (`alpha`, theta offset), rad: one turn, 2 pi, rounded up.
pub(crate) const MAX_DH_ANGLE_RAD: f64 = 6.3;

/// Largest joint limit (and home angle), rad: two turns either way, 4 pi, rounded up.
pub(crate) const MAX_JOINT_RAD: f64 = 12.6;

/// Slowest joint speed and acceleration limit, rad/s and rad/s^2: a joint slower than this
/// takes minutes to turn.
pub(crate) const MIN_JOINT_RATE: f64 = 0.01;

/// Largest joint acceleration limit, rad/s^2.
pub(crate) const MAX_JOINT_ACCEL_RAD_S2: f64 = 1000.0;

/// Largest tool offset along each flange axis, m: a probe holder, not a boom.
pub(crate) const MAX_TOOL_OFFSET_M: f64 = 0.5;

/// `[kinematics]`: one bounded entry per joint, consistent limits, the tool, the region
/// frame within reach and the sensor mounting.
pub(super) fn check_kinematics(k: &mut Checker, c: &Config) {
    let kin = &c.kinematics;
    // Against the controller's joint count, not the drive list's: a list one drive short would
    // otherwise have every array reported as one entry too long.
    let n = ARM_JOINTS;
    let link = "a link of a probe-holding arm";
    k.joints("kinematics.dh_d_m", &kin.dh_d_m, n, MAX_LINK_M, link);
    k.joints("kinematics.dh_a_m", &kin.dh_a_m, n, MAX_LINK_M, link);
    let turn = "at most a turn";
    k.joints(
        "kinematics.dh_alpha_rad",
        &kin.dh_alpha_rad,
        n,
        MAX_DH_ANGLE_RAD,
        turn,
    );
    k.joints(
        "kinematics.dh_theta_offset_rad",
        &kin.dh_theta_offset_rad,
        n,
        MAX_DH_ANGLE_RAD,
        turn,
    );
    let turns = "at most two turns either way";
    k.joints(
        "kinematics.joint_min_rad",
        &kin.joint_min_rad,
        n,
        MAX_JOINT_RAD,
        turns,
    );
    k.joints(
        "kinematics.joint_max_rad",
        &kin.joint_max_rad,
        n,
        MAX_JOINT_RAD,
        turns,
    );
    k.joints(
        "kinematics.home_joints_rad",
        &kin.home_joints_rad,
        n,
        MAX_JOINT_RAD,
        turns,
    );
    k.joints(
        "kinematics.joint_max_speed_rad_s",
        &kin.joint_max_speed_rad_s,
        n,
        f64::INFINITY,
        "",
    );
    k.joints(
        "kinematics.joint_max_accel_rad_s2",
        &kin.joint_max_accel_rad_s2,
        n,
        f64::INFINITY,
        "",
    );
    // Within what the IK's own step bound lets through (10 rad/s), and not crawling.
    let max_speed = c.control.ik.max_step_rad * c.control.rate_hz;
    if !kin
        .joint_max_speed_rad_s
        .iter()
        .all(|v| (MIN_JOINT_RATE..=max_speed).contains(v))
    {
        k.fail(
            "kinematics.joint_max_speed_rad_s",
            format!("{:?}", kin.joint_max_speed_rad_s),
            format!(
                "must be within [{MIN_JOINT_RATE}, control.ik.max_step_rad x control.rate_hz = \
                 {}] rad/s for every joint",
                Num(max_speed)
            ),
        );
    }
    if !kin
        .joint_max_accel_rad_s2
        .iter()
        .all(|a| (MIN_JOINT_RATE..=MAX_JOINT_ACCEL_RAD_S2).contains(a))
    {
        k.fail(
            "kinematics.joint_max_accel_rad_s2",
            format!("{:?}", kin.joint_max_accel_rad_s2),
            format!(
                "must be within [{MIN_JOINT_RATE}, {MAX_JOINT_ACCEL_RAD_S2}] rad/s^2 for every \
                 joint"
            ),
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
    if !kin
        .tool_offset_m
        .iter()
        .all(|v| v.is_finite() && v.abs() <= MAX_TOOL_OFFSET_M)
    {
        k.fail(
            "kinematics.tool_offset_m",
            format!("{:?}", kin.tool_offset_m),
            format!(
                "must be three finite offsets within [-{MAX_TOOL_OFFSET_M}, {MAX_TOOL_OFFSET_M}] \
                 m (a probe holder on the flange)"
            ),
        );
    }
    check_region_origin(k, kin);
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

/// The region's corner within the arm's reach: no further from the base than its links and
/// tool laid end to end (an upper bound of the reach, so a reachable corner always passes).
fn check_region_origin(k: &mut Checker, kin: &Kinematics) {
    let origin = kin.region_origin_m;
    if origin.iter().any(|v| !v.is_finite()) {
        k.fail(
            "kinematics.region_origin_m",
            format!("{origin:?}"),
            "must be three finite coordinates",
        );
        return;
    }
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let reach = kin
        .dh_d_m
        .iter()
        .zip(&kin.dh_a_m)
        .map(|(d, a)| norm(&[*d, *a]))
        .sum::<f64>()
        + norm(&kin.tool_offset_m);
    // A table or tool that is no number is refused on its own.
    if reach.is_finite() && norm(&origin) > reach {
        k.fail(
            "kinematics.region_origin_m",
            format!("{origin:?}"),
            format!(
                "must lie within the arm's reach, at most the DH lengths and \
                 kinematics.tool_offset_m together ({reach:.3} m) from the base; it is {:.3} m",
                norm(&origin)
            ),
        );
    }
}
