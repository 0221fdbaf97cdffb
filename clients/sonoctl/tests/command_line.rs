//! sonoctl's command line on its own (no deployment running): a bad command line or a bad
//! config file gets a clear message and a distinct exit code, and never reaches the IPC.
//!
//! These tests also make `cargo test --workspace` build the `sonoctl` binary itself (a
//! package's binary is built for its own integration tests only), which the end-to-end tests
//! in `hil-tests/e2e` run.

use std::process::{Command, Output};

fn sonoctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sonoctl"))
        .args(args)
        .output()
        .expect("sonoctl runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn help_lists_the_commands() {
    let out = sonoctl(&["--help"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    for command in ["status", "estop", "scan", "demo", "config"] {
        assert!(text.contains(command), "--help lacks {command}:\n{text}");
    }
}

#[test]
fn an_unknown_command_is_a_usage_error() {
    let out = sonoctl(&["fly"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("fly"), "{}", stderr(&out));
}

#[test]
fn a_bad_number_is_a_usage_error_naming_the_argument() {
    let out = sonoctl(&["goto", "0.1", "north", "5"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("north"), "{}", stderr(&out));
}

#[test]
fn a_missing_config_file_is_named() {
    let missing = std::env::temp_dir().join("sonoctl-no-such-config.toml");
    let missing = missing.to_str().expect("utf-8 temp path");
    let out = sonoctl(&["--config", missing, "status"]);
    assert!(!out.status.success());
    let text = stderr(&out);
    assert!(
        text.contains(missing) && text.contains("cannot read"),
        "{text}"
    );
}

fn shipped_config() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/sono.toml").to_owned()
}

#[test]
fn config_explain_gives_every_key_its_value_and_meaning() {
    let out = sonoctl(&["config", "explain", &shipped_config(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let keys: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON array");
    let keys = keys.as_array().expect("array");
    let force = keys
        .iter()
        .find(|k| k["key"] == "safety.force_max_n")
        .expect("safety.force_max_n explained");
    assert_eq!(force["value"], 20.0);
    assert!(
        force["meaning"].as_str().is_some_and(|m| m.len() > 10),
        "{force}"
    );
    assert!(keys.iter().all(|k| k["meaning"] != "(undocumented)"));

    let text = sonoctl(&["config", "explain", &shipped_config()]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("[control.force]") && text.contains("kp_m_s_per_n = 0.004"),
        "{text}"
    );
}

#[test]
fn config_explain_refuses_an_invalid_file_with_its_problems() {
    let bad = std::fs::read_to_string(shipped_config())
        .expect("config/sono.toml")
        .replace("force_trip_n = 25.0", "force_trip_n = 12.0");
    let path = std::env::temp_dir().join(format!("sonoctl-explain-{}.toml", std::process::id()));
    std::fs::write(&path, bad).expect("write temp config");
    let out = sonoctl(&["config", "explain", path.to_str().expect("utf-8")]);
    let _ = std::fs::remove_file(&path);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("safety.force_trip_n = 12"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_damaged_scan_log_line_is_reported_not_skipped() {
    let dir = std::env::temp_dir().join(format!("sonoctl-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("scan-7.jsonl");
    let png = dir.join("map.png");
    let observation =
        r#"{"observation":{"pose":{"x_m":0.08,"y_m":0.07,"force_n":15.0},"quality":0.9}}"#;
    // A damaged line in the middle: the map would silently lose that observation.
    std::fs::write(
        &log,
        format!("{observation}\n{{\"observation\": {{\"pose\n{observation}\n{{\"done\":{{}}}}\n"),
    )
    .unwrap();
    // The export is refused with `why` in its message (exit 2, bad input).
    let refused = |why: &str| {
        let (log, png) = (log.display().to_string(), png.display().to_string());
        let config = shipped_config();
        let out = sonoctl(&["--config", &config, "map", "export", &log, "--png", &png]);
        assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
        assert!(stderr(&out).contains(why), "{}", stderr(&out));
    };
    refused("scan-7.jsonl:2: not a scan-log line");
    // An observation without its quality is bad input too (it used to become NaN).
    std::fs::write(
        &log,
        "{\"observation\":{\"pose\":{\"x_m\":0.08,\"y_m\":0.07,\"force_n\":15.0}}}\n{\"done\":{}}\n",
    )
    .unwrap();
    refused("scan-7.jsonl:1: observation without a quality");
    assert!(!png.exists(), "no map written from a damaged log");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn demo_list_prints_numbers_and_names_the_line_of_a_bad_one() {
    let dir = std::env::temp_dir().join(format!("sonoctl-demos-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("demos.csv");
    let path = file.display().to_string();
    let config = shipped_config();
    let list = || {
        sonoctl(&[
            "--config", &config, "demo", "list", "--demos", &path, "--json",
        ])
    };
    std::fs::write(
        &file,
        "x_m,y_m,force_n,quality,subject\n# a comment\n0.071,0.082,14.0,0.92,p0\n",
    )
    .unwrap();
    let out = list();
    assert!(out.status.success(), "{}", stderr(&out));
    let listed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        listed,
        serde_json::json!([
            {"x_m": 0.071, "y_m": 0.082, "force_n": 14.0, "quality": 0.92, "subject": "p0"}
        ])
    );
    std::fs::write(
        &file,
        "x_m,y_m,force_n,quality,subject\n0.071,0.082,14.0,0.92,p0\n0.07,0.08,14,high,p1\n",
    )
    .unwrap();
    let out = list();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("demos.csv: demonstrations line 3"),
        "{}",
        stderr(&out)
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_negative_goto_coordinate_is_a_number_not_a_flag() {
    // Read as a value, so it gets as far as the workspace check (or, with no daemon running,
    // the IPC): never clap's "unexpected argument '-0'".
    let out = sonoctl(&[
        "--config",
        &shipped_config(),
        "goto",
        "0.075",
        "-0.01",
        "14",
    ]);
    assert!(
        !stderr(&out).contains("unexpected argument"),
        "{}",
        stderr(&out)
    );
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("y_m"), "{}", stderr(&out));
}

#[test]
fn a_subject_the_demonstrations_file_cannot_hold_is_bad_input() {
    let config = shipped_config();
    for subject in ["", "a,b", "x#1"] {
        let out = sonoctl(&["--config", &config, "demo", "capture", "--subject", subject]);
        assert_eq!(out.status.code(), Some(2), "{subject:?}: {}", stderr(&out));
        assert!(stderr(&out).contains("--subject"), "{}", stderr(&out));
    }
}

#[test]
fn a_demonstrations_file_is_read_by_sonoctl_bounded_before_any_ipc() {
    let config = shipped_config();
    let dir = std::env::temp_dir().join(format!("sonoctl-demos-bound-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let not_demos = dir.join("passwd");
    std::fs::write(&not_demos, "root:x:0:0:root:/root:/bin/bash\n").unwrap();
    let not_demos = not_demos.display().to_string();
    for (args, why) in [
        (
            vec!["scan", "start", "--demos", "/dev/zero", "--detach"],
            "not a regular file",
        ),
        (
            vec!["demo", "list", "--demos", "/dev/zero"],
            "not a regular file",
        ),
        (
            vec!["scan", "start", "--demos", &not_demos, "--detach"],
            "expected header",
        ),
    ] {
        let mut all = vec!["--config", &config];
        all.extend(&args);
        // Refused on reading (2), not for the missing controller (3): no IPC before it.
        let out = sonoctl(&all);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(why), "{args:?}: {}", stderr(&out));
    }
    std::fs::remove_dir_all(&dir).ok();
}
