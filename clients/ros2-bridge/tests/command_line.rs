//! `sono-ros2-bridge`'s command line: bad input is refused with a message, before any IPC or
//! DDS. (Also makes cargo build the binary for `hil-tests/e2e/tests/ros2_bridge.rs`.)

use std::process::Command;

fn bridge(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sono-ros2-bridge"))
        .args(args)
        .env("ROS_DOMAIN_ID", "")
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_missing_config_is_named() {
    let (code, err) = bridge(&["--config", "/nonexistent/sono.toml"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("/nonexistent/sono.toml"), "{err}");
}

#[test]
fn an_impossible_rate_is_refused() {
    let (code, err) = bridge(&["--config", "config/sono.toml", "--state-rate-hz", "0"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("0.1..=1000"), "{err}");
}

#[test]
fn a_bad_ros_domain_id_is_refused() {
    let out = Command::new(env!("CARGO_BIN_EXE_sono-ros2-bridge"))
        .args(["--config", "../../config/sono.toml"])
        .env("ROS_DOMAIN_ID", "300")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("ROS_DOMAIN_ID=\"300\""), "{err}");
}
