//! From the rig's messages to ROS 2's, as REP 103/105 have them: SI units, right-handed frames,
//! `base_link` the arm's base, `probe_tip` the probe's tip (its z axis along the probe). Pure
//! functions of plain data.

use sono_ipc_types::{RobotState, ScanState, ScanStatus, UsFrame, WireEnum};

use crate::msgs::{
    Header, Image, JointState, Pose, PoseStamped, Quaternion, TfMessage, Time, Transform,
    TransformStamped, Vector3, Wrench, WrenchStamped,
};

/// The arm's base frame.
pub const BASE_FRAME: &str = "base_link";
/// The probe tip's frame (the tool frame of the controller).
pub const PROBE_FRAME: &str = "probe_tip";

/// Turns the rig's `CLOCK_MONOTONIC` stamps into ROS time (the Unix epoch), from one reading of
/// both clocks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Clock {
    /// `CLOCK_REALTIME - CLOCK_MONOTONIC`, ns.
    pub realtime_minus_monotonic_ns: i128,
}

impl Clock {
    /// ROS time of a monotonic stamp.
    pub fn stamp(&self, monotonic_ns: u64) -> Time {
        Time::from_unix_ns(i128::from(monotonic_ns) + self.realtime_minus_monotonic_ns)
    }
}

fn header(stamp: Time, frame: &str) -> Header {
    Header {
        stamp,
        frame_id: frame.to_owned(),
    }
}

fn vector(v: [f64; 3]) -> Vector3 {
    Vector3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

fn quaternion(wxyz: [f64; 4]) -> Quaternion {
    Quaternion {
        x: wxyz[1],
        y: wxyz[2],
        z: wxyz[3],
        w: wxyz[0],
    }
}

/// The joints' names, base to wrist: `joint_1` .. `joint_N`.
pub fn joint_names(count: usize) -> Vec<String> {
    (1..=count).map(|i| format!("joint_{i}")).collect()
}

/// `sensor_msgs/JointState`: the state's joints (`joint_count` of them), no effort.
pub fn joint_state(s: &RobotState, clock: &Clock, names: &[String]) -> JointState {
    let n = (s.joint_count as usize)
        .min(s.joint_pos_rad.len())
        .min(names.len());
    JointState {
        header: header(clock.stamp(s.header.stamp_ns), ""),
        name: names[..n].to_vec(),
        position: s.joint_pos_rad[..n].to_vec(),
        velocity: s.joint_vel_rad_s[..n].to_vec(),
        effort: Vec::new(),
    }
}

/// `geometry_msgs/WrenchStamped`: the F/T sensor's reading in the probe's frame.
pub fn wrench(s: &RobotState, clock: &Clock) -> WrenchStamped {
    WrenchStamped {
        header: header(clock.stamp(s.header.stamp_ns), PROBE_FRAME),
        wrench: Wrench {
            force: vector(s.force_n),
            torque: vector(s.torque_nm),
        },
    }
}

/// `geometry_msgs/PoseStamped`: the probe tip in the base frame.
pub fn pose(s: &RobotState, clock: &Clock) -> PoseStamped {
    PoseStamped {
        header: header(clock.stamp(s.header.stamp_ns), BASE_FRAME),
        pose: Pose {
            position: vector(s.tool_pos_m),
            orientation: quaternion(s.tool_quat_wxyz),
        },
    }
}

/// `tf2_msgs/TFMessage`: `base_link` -> `probe_tip`.
pub fn tf(s: &RobotState, clock: &Clock) -> TfMessage {
    TfMessage {
        transforms: vec![TransformStamped {
            header: header(clock.stamp(s.header.stamp_ns), BASE_FRAME),
            child_frame_id: PROBE_FRAME.to_owned(),
            transform: Transform {
                translation: vector(s.tool_pos_m),
                rotation: quaternion(s.tool_quat_wxyz),
            },
        }],
    }
}

/// `sensor_msgs/Image` (`mono8`) of a frame, or `None` for an impossible size.
pub fn image(f: &UsFrame, clock: &Clock) -> Option<Image> {
    let pixels = f.image()?;
    Some(Image {
        header: header(clock.stamp(f.header.stamp_ns), PROBE_FRAME),
        height: f.height,
        width: f.width,
        encoding: "mono8".to_owned(),
        is_bigendian: 0,
        step: f.width,
        data: pixels.to_vec(),
    })
}

/// The scan's status as one JSON object (for `std_msgs/String`).
pub fn scan_status_json(s: &ScanStatus) -> String {
    let state =
        ScanState::from_code(s.state).map_or_else(|| "?".to_owned(), |st| format!("{st:?}"));
    serde_json::json!({
        "scan_id": s.scan_id,
        "state": state,
        "iteration": s.iteration,
        "max_evals": s.max_evals,
        "best_q": s.best_q,
        "best_pose": {"x_m": s.best_pose[0], "y_m": s.best_pose[1], "force_n": s.best_pose[2]},
        "current_target": {"x_m": s.current_target[0], "y_m": s.current_target[1], "force_n": s.current_target[2]},
        "reason": s.reason.as_str().unwrap_or(""),
    })
    .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use sono_ipc_types::Header as WireHeader;

    fn state() -> RobotState {
        let mut s = RobotState::new(WireHeader::new(7, 2_000_000_000));
        s.joint_count = 6;
        s.joint_pos_rad[..6].copy_from_slice(&[0.0, -1.2, 1.9, -2.27, -1.57, 1.57]);
        s.tool_pos_m = [0.1, 0.2, 0.3];
        s.tool_quat_wxyz = [0.5, 0.5, -0.5, 0.5];
        s.force_n = [1.0, 2.0, 12.0];
        s
    }

    const CLOCK: Clock = Clock {
        realtime_minus_monotonic_ns: 1_700_000_000_000_000_000,
    };

    #[test]
    fn stamps_move_to_the_unix_epoch() {
        let t = CLOCK.stamp(2_500_000_001);
        assert_eq!(t.sec, 1_700_000_002);
        assert_eq!(t.nanosec, 500_000_001);
    }

    #[test]
    fn joint_states_carry_the_configured_joints_only() {
        let names = joint_names(6);
        let j = joint_state(&state(), &CLOCK, &names);
        assert_eq!(
            j.name,
            [
                "joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6"
            ]
        );
        assert_eq!(j.position, [0.0, -1.2, 1.9, -2.27, -1.57, 1.57]);
        assert_eq!(j.velocity.len(), 6);
        assert!(j.effort.is_empty());
    }

    #[test]
    fn quaternions_go_out_in_ros_order() {
        let p = pose(&state(), &CLOCK);
        assert_eq!(p.header.frame_id, "base_link");
        assert_eq!((p.pose.orientation.x, p.pose.orientation.w), (0.5, 0.5));
        assert_eq!(p.pose.orientation.y, -0.5);
        let t = tf(&state(), &CLOCK);
        assert_eq!(t.transforms[0].child_frame_id, "probe_tip");
        assert_eq!(t.transforms[0].transform.translation.z, 0.3);
        assert_eq!(wrench(&state(), &CLOCK).wrench.force.z, 12.0);
    }
}
