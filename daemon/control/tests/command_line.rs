//! sono-control's command line and config handling, before anything touches a bus: a bad
//! option or a bad deployment file stops the process at once with a message that names the
//! problem (file, line, key), and it never opens the bus or the IPC.
//!
//! These tests also make `cargo test --workspace` build the `sono-control` binary itself,
//! which the end-to-end tests in `hil-tests/e2e` run.

use std::process::{Command, Output};

fn control(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sono-control"))
        .args(args)
        .output()
        .expect("sono-control runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn shipped_config() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/sono.toml");
    std::fs::read_to_string(path).expect("config/sono.toml")
}

#[test]
fn an_unknown_rt_policy_is_a_usage_error() {
    let out = control(&["--rt", "sometimes"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("sometimes"), "{}", stderr(&out));
}

#[test]
fn a_missing_config_file_is_named() {
    let missing = std::env::temp_dir().join("sono-control-no-such-config.toml");
    let missing = missing.to_str().expect("utf-8 temp path");
    let out = control(&["--config", missing]);
    assert!(!out.status.success());
    let text = stderr(&out);
    assert!(
        text.contains(missing) && text.contains("cannot read"),
        "{text}"
    );
}

#[test]
fn an_inverted_force_range_is_refused_with_its_line() {
    let text = shipped_config();
    let (line_no, line) = text
        .lines()
        .enumerate()
        .find(|(_, l)| l.trim_start().starts_with("force_max_n"))
        .expect("config/sono.toml sets safety.force_max_n");
    let bad = text.replacen(line, "force_max_n = 5.0", 1);
    let path = std::env::temp_dir().join(format!("sono-control-bad-{}.toml", std::process::id()));
    std::fs::write(&path, bad).expect("write temp config");
    let out = control(&["--config", path.to_str().expect("utf-8 temp path")]);
    let _ = std::fs::remove_file(&path);
    assert!(!out.status.success());
    let text = stderr(&out);
    assert!(
        text.contains(&format!(":{}: safety.force_max_n = 5", line_no + 1)),
        "the error should name line {} and the key:\n{text}",
        line_no + 1
    );
}
