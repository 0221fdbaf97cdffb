//! `sono-ros2-bridge` against a DDS stack that is not ours: Eclipse Cyclone DDS's Python binding
//! (`hil-tests/peers/ros2_peer.py`, from the venv `.ci/peers` makes) subscribes to the bridge's
//! topics with the ROS 2 type names, decodes every one, and stops the arm with an EStop sent
//! the ROS way; a stopped bridge does not stop the controller.

use std::time::Duration;

use serde_json::Value;
use sono_hil_e2e::{Rig, peers_python, summary};
use sono_ipc_types::ControlMode;

/// A DDS domain of this test run's own, so that no other DDS participant on the machine talks
/// to it.
fn domain() -> String {
    (100 + std::process::id() % 100).to_string()
}

#[test]
fn cyclone_dds_decodes_every_topic_and_its_estop_stops_the_arm() {
    let mut rig = Rig::new("ros2", |c| c);
    rig.start_world_and_controller("P1.toml");
    let config = rig.config.display().to_string();
    rig.spawn("sono-scorer", &["--config", &config]);
    rig.spawn("sono-planner", &["--config", &config]);
    let domain = domain();
    rig.spawn(
        "sono-ros2-bridge",
        &["--config", &config, "--domain-id", &domain],
    );
    rig.wait_for_log(
        "sono-ros2-bridge",
        "bridging namespace",
        Duration::from_secs(20),
    );
    rig.spawn_program(
        "ros2-peer",
        &peers_python(),
        &[
            "hil-tests/peers/ros2_peer.py",
            "--domain",
            &domain,
            "--seconds",
            "5",
            "--estop",
        ],
    );
    let exit = rig.wait_exit("ros2-peer", Duration::from_secs(60));
    let log = rig.log("ros2-peer");
    assert_eq!(exit, Some(0), "{log}\n{}", rig.logs());
    let lines: Vec<Value> = log
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let topic = |name: &str| -> &Value {
        let t = lines
            .iter()
            .find(|v| v["topic"] == name)
            .unwrap_or_else(|| panic!("no report of {name}:\n{log}"));
        assert!(
            t["count"].as_u64().unwrap() > 0,
            "nothing on {name}:\n{log}"
        );
        &t["last"]
    };
    // Disabled, the arm stands still: what ROS got is what the controller publishes now.
    let state = rig.state().expect("a state");
    let close = |a: &Value, b: &[f64]| {
        let a: Vec<f64> = a
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)
    };
    let joints = topic("rt/sono/joint_states");
    assert_eq!(
        joints["names"],
        serde_json::json!([
            "joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6"
        ])
    );
    assert!(
        close(&joints["position"], &state.joint_pos_rad[..6]),
        "{joints} vs {}",
        summary(&state)
    );
    let wrench = topic("rt/sono/wrench");
    assert_eq!(wrench["frame"], "probe_tip");
    let pose = topic("rt/sono/probe_pose");
    assert_eq!(pose["frame"], "base_link");
    assert!(close(&pose["position"], &state.tool_pos_m), "{pose}");
    let q = state.tool_quat_wxyz;
    assert!(
        close(&pose["quaternion_xyzw"], &[q[1], q[2], q[3], q[0]]),
        "{pose}"
    );
    // Stamped in ROS time (the Unix epoch), not the rig's monotonic clock.
    let wall = lines.iter().find_map(|v| v["wall_s"].as_f64()).unwrap();
    let stamp = pose["stamp_s"].as_f64().unwrap();
    assert!(
        (wall - stamp).abs() < 60.0,
        "stamp {stamp} s, wall {wall} s"
    );
    let tf = topic("rt/tf");
    assert_eq!(
        (tf["parent"].as_str(), tf["child"].as_str()),
        (Some("base_link"), Some("probe_tip"))
    );
    let image = topic("rt/sono/image");
    assert_eq!(image["encoding"], "mono8");
    let (w, h) = (
        image["width"].as_u64().unwrap(),
        image["height"].as_u64().unwrap(),
    );
    assert_eq!(image["step"].as_u64(), Some(w));
    assert_eq!(image["bytes"].as_u64(), Some(w * h));
    assert!(
        image["sum"].as_u64().unwrap() > 0,
        "an all-black image: {image}"
    );
    let quality = topic("rt/sono/quality")["data"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&quality));
    let status = &topic("rt/sono/scan_status")["data"];
    assert_eq!(status["state"], "Idle", "{status}");

    // The EStop sent from ROS stops the arm.
    let sent = lines
        .iter()
        .find(|v| v.get("estop_sent").is_some())
        .unwrap();
    assert_eq!(sent["estop_sent"], true, "{sent}");
    rig.wait_for("the EStop from ROS", Duration::from_secs(10), |s| {
        s.mode == ControlMode::EStopped as u32
    });
    assert!(rig.log("sono-ros2-bridge").contains("EStop from ROS"));

    // A stopped bridge is one more client that does not read: the controller goes on.
    rig.signal("sono-ros2-bridge", libc::SIGSTOP);
    let before = rig.trace().states.len();
    std::thread::sleep(Duration::from_millis(1500));
    let after = rig.trace();
    assert!(
        after.states.len() > before,
        "no state while the bridge was stopped"
    );
    let last = after.states.last().unwrap();
    assert_eq!(last.mode, ControlMode::EStopped as u32, "{}", summary(last));
    rig.signal("sono-ros2-bridge", libc::SIGCONT);
}
