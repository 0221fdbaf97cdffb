//! The Python client (`clients/python`, package `sono-rig`) against the Rust side: its message
//! definitions are generated from the Rust types and checked against the Rust layout, its checks
//! give the Rust verdicts, it receives what a running HIL rig publishes with the right values,
//! and a scorer written in Python drives a full HIL scan to its end.
//!
//! Python runs from the virtual environment `.ci/peers` makes.

use std::collections::BTreeMap;
use std::io::Write;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use sono_hil_e2e::{Rig, binary, peers_python, repo_root};
use sono_ipc::Ipc;
use sono_ipc_types::topics;

fn sono_ipc(args: &[&str], stdin: &[u8]) -> String {
    let mut child = Command::new(binary("sono-ipc"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(stdin).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "sono-ipc {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn python(args: &[&str], stdin: &[u8]) -> (i32, String, String) {
    let mut child = Command::new(peers_python())
        .args(args)
        .current_dir(repo_root())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(stdin).unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json_lines(text: &str) -> Vec<Value> {
    text.lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

#[test]
fn the_python_wire_module_is_the_one_generated_from_the_rust_types() {
    let generated = sono_ipc(&["layout", "--python"], b"");
    let path = repo_root().join("clients/python/sono_rig/_wire.py");
    let committed = std::fs::read_to_string(&path).unwrap();
    assert!(
        committed == generated,
        "{} is not what the Rust types give: regenerate it with \
         `target/release/sono-ipc layout --python > clients/python/sono_rig/_wire.py`",
        path.display()
    );
}

#[test]
fn python_layouts_agree_with_the_rust_layout() {
    let layout = sono_ipc(&["layout"], b"");
    let (code, _, err) = python(&["-m", "sono_rig.messages"], layout.as_bytes());
    assert_eq!(code, 0, "Python's messages differ from Rust's:\n{err}");
    // And the check can fail: a Rust layout with one field moved, or one enum code changed, is
    // refused.
    let doc: Value = serde_json::from_str(&layout).unwrap();
    let mut moved = doc.clone();
    let frame = moved["messages"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|m| m["name"] == "CanWireFrame")
        .unwrap();
    frame["fields"][3]["offset"] = 33.into();
    let mut recoded = doc.clone();
    recoded["enums"][0]["variants"][0]["code"] = 77.into();
    for (what, bad) in [("a moved field", moved), ("a changed code", recoded)] {
        let (code, _, err) = python(&["-m", "sono_rig.messages"], bad.to_string().as_bytes());
        assert_eq!(code, 1, "{what} went unnoticed: {err}");
    }
}

/// The field a verdict names (`x_m = 0.2 is outside [0, 0.15]` -> `x_m`), `ok`, or `version`.
fn verdict_field(v: &str) -> &str {
    if v == "ok" {
        return "ok";
    }
    if v.starts_with("wire version") {
        return "version";
    }
    let end = [" = ", " is "]
        .iter()
        .filter_map(|sep| v.find(sep))
        .min()
        .unwrap_or(v.len());
    &v[..end]
}

/// For 400 messages of each topic a client sends (ordinary values and every edge: exact bounds,
/// just outside, NaN, infinities, unknown codes, other wire versions, broken text), Python's
/// check and the Rust `validate` agree: both accept, or both refuse naming the same field.
#[test]
fn python_checks_give_the_rust_verdicts() {
    for topic in ["target", "command", "scan/command", "quality"] {
        let (code, corpus, err) = python(
            &["clients/python/tests/checks_corpus.py", topic, "400", "7"],
            b"",
        );
        assert_eq!(code, 0, "{err}");
        let (hexes, py): (Vec<&str>, Vec<&str>) =
            corpus.lines().map(|l| l.split_once('\t').unwrap()).unzip();
        let rust = sono_ipc(&["check", topic], (hexes.join("\n") + "\n").as_bytes());
        let rust: Vec<&str> = rust.lines().collect();
        assert_eq!(rust.len(), py.len());
        let mut refused = 0;
        for (i, (r, p)) in rust.iter().zip(&py).enumerate() {
            assert_eq!(
                verdict_field(r),
                verdict_field(p),
                "{topic} message {i}: Rust says {r:?}, Python {p:?}\n{}",
                hexes[i]
            );
            refused += usize::from(*r != "ok");
        }
        // Both kinds are in the corpus, or the comparison proves little.
        assert!(
            refused > 40 && refused < 360,
            "{topic}: {refused} of 400 refused"
        );
    }
}

/// Python subscribes to a running rig: the states and frames it gets are the ones the Rust
/// side gets, value for value.
#[test]
fn python_receives_what_a_running_rig_publishes() {
    let mut rig = Rig::new("py-recv", |c| c);
    rig.start_world_and_controller("P1.toml");
    let ipc = Ipc::open(&rig.ipc_settings(), "e2e-frames").unwrap();
    let frames = ipc.subscriber(topics::FRAMES).unwrap();
    let namespace = rig.namespace.clone();
    rig.spawn_program(
        "py-watch",
        &peers_python(),
        &[
            "clients/python/tests/watch.py",
            "--namespace",
            &namespace,
            "--seconds",
            "4",
        ],
    );
    let mut rust_frames: BTreeMap<u64, (u32, u32, u64)> = BTreeMap::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(8) {
        while let Some(f) = frames.receive() {
            let pixels = f.image().unwrap_or(&[]);
            let sum = pixels.iter().map(|&p| u64::from(p)).sum();
            rust_frames.insert(f.header.seq, (f.width, f.height, sum));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert_eq!(
        rig.wait_exit("py-watch", Duration::from_secs(20)),
        Some(0),
        "{}",
        rig.logs()
    );
    let seen = json_lines(&rig.log("py-watch"));
    let trace = rig.trace();
    let rust_states: BTreeMap<u64, _> = trace.states.iter().map(|s| (s.header.seq, s)).collect();
    let (mut states, mut matched_frames) = (0, 0);
    for v in &seen {
        if let Some(seq) = v.get("state").and_then(Value::as_u64) {
            let Some(s) = rust_states.get(&seq) else {
                continue;
            };
            states += 1;
            // Reals as their bits: exact.
            let bits =
                |xs: &[f64]| serde_json::json!(xs.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
            assert_eq!(v["mode"], s.mode, "state {seq}");
            assert_eq!(v["fault_bits"], s.fault_bits, "state {seq}");
            assert_eq!(v["tool_pos_m"], bits(&s.tool_pos_m), "state {seq}");
            assert_eq!(
                v["contact_force_n"],
                s.contact_force_n.to_bits(),
                "state {seq}"
            );
            assert_eq!(v["joint_pos_rad"], bits(&s.joint_pos_rad), "state {seq}");
        }
        if let Some(seq) = v.get("frame").and_then(Value::as_u64)
            && let Some(&(w, h, sum)) = rust_frames.get(&seq)
        {
            matched_frames += 1;
            assert_eq!(
                (v["width"].as_u64(), v["height"].as_u64(), v["sum"].as_u64()),
                (Some(u64::from(w)), Some(u64::from(h)), Some(sum)),
                "frame {seq}"
            );
        }
    }
    assert!(
        states >= 20,
        "{states} states matched of {} Python saw",
        seen.len()
    );
    assert!(
        matched_frames >= 5,
        "{matched_frames} frames matched ({} in Rust)",
        rust_frames.len()
    );
}

/// A scorer written in Python (`clients/python/examples/custom_scorer.py`) in place of
/// sono-scorer, and a scan started and followed from Python (`examples/scan.py`): the planner
/// runs the scan to its end on the Python scores.
#[test]
fn a_python_scorer_drives_a_full_hil_scan() {
    let mut rig = Rig::new("py-scan", |c| c);
    rig.start_world_and_controller("P1.toml");
    let config = rig.config.display().to_string();
    rig.spawn("sono-planner", &["--config", &config]);
    let namespace = rig.namespace.clone();
    let py = peers_python();
    rig.spawn_program(
        "py-scorer",
        &py,
        &[
            "clients/python/examples/custom_scorer.py",
            "--namespace",
            &namespace,
            "--json",
        ],
    );
    rig.wait_for_log("py-scorer", "\"scoring\"", Duration::from_secs(20));
    rig.spawn_program(
        "py-scan",
        &py,
        &[
            "clients/python/examples/scan.py",
            "--namespace",
            &namespace,
            "--max-evals",
            "5",
            "--enable",
            "--timeout-s",
            "300",
        ],
    );
    let exit = rig.wait_exit("py-scan", Duration::from_secs(330));
    let log = rig.log("py-scan");
    assert_eq!(exit, Some(0), "{log}\n{}", rig.logs());
    let result = json_lines(&log)
        .into_iter()
        .find(|v| v.get("state").is_some())
        .expect("the scan's result");
    assert_eq!(result["state"], "Done", "{result}");
    assert_eq!(result["evaluations"], 5, "{result}");
    // Every score of the scan log is one the Python scorer published.
    let published: Vec<f64> = json_lines(&rig.log("py-scorer"))
        .iter()
        .filter_map(|v| v.get("q").and_then(Value::as_f64))
        .collect();
    let id = result["scan_id"].as_u64().unwrap();
    let scan_log = std::fs::read_to_string(rig.dir.join(format!("scans/scan-{id}.jsonl"))).unwrap();
    let mut scores = 0;
    for line in json_lines(&scan_log) {
        if let Some(obs) = line.get("observation") {
            for s in obs["scores"].as_array().unwrap() {
                scores += 1;
                let s = s.as_f64().unwrap();
                assert!(
                    published.iter().any(|q| (q - s).abs() < 1e-12),
                    "score {s} of the scan log was not published by the Python scorer"
                );
            }
        }
    }
    assert!(scores >= 5, "{scores} scores in the scan log");
}
