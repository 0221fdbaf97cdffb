//! The evaluation harness through the real binary: `sono-hil eval` (JSON keys, metric ranges,
//! determinism, a short expert-prior scan that finds good images, argument errors),
//! `sono-hil table2` on a tiny budget and the q* server of `sono-hil bench-bo`.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use serde_json::Value;

fn repo(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn phantom(name: &str) -> String {
    repo(&format!("hil-tests/phantoms/{name}.toml"))
        .display()
        .to_string()
}

fn demos() -> String {
    repo("config/demos.csv").display().to_string()
}

fn sono_hil(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sono-hil"))
        .args(args)
        .output()
        .expect("sono-hil runs")
}

fn eval_json(extra: &[&str]) -> Value {
    let demos = demos();
    let mut args = vec!["eval", "--demos", &demos, "--json"];
    args.extend_from_slice(extra);
    let out = sono_hil(&args);
    assert!(
        out.status.success(),
        "sono-hil {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("eval --json prints one JSON object")
}

const METRIC_KEYS: [&str; 12] = [
    "evaluations",
    "top_quality",
    "returned_q_true",
    "d1",
    "d5",
    "d10",
    "d20",
    "zncc",
    "position_accuracy_pct",
    "force_accuracy_pct",
    "evals_to_q90",
    "wall_s",
];

/// Everything in a run but its wall time, for determinism checks.
fn without_wall(run: &Value) -> Value {
    let mut r = run.clone();
    r.as_object_mut().unwrap().remove("wall_s");
    r
}

#[test]
fn eval_json_has_every_key_and_metrics_in_range() {
    let p1 = phantom("P1");
    let v = eval_json(&[
        "--phantom",
        &p1,
        "--prior",
        "zero",
        "--quality",
        "segmentation",
        "--vars",
        "xy-best",
        "--max-evals",
        "6",
        "--seeds",
        "2",
    ]);
    for key in [
        "phantom", "prior", "quality", "vars", "truth", "runs", "median",
    ] {
        assert!(v.get(key).is_some(), "missing top-level key {key}: {v}");
    }
    assert_eq!(v["phantom"], "P1");
    assert_eq!(v["vars"], "xy-best");
    for key in ["x_m", "y_m", "force_n", "q"] {
        assert!(v["truth"][key].is_f64(), "truth.{key}");
    }
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    let truth_f = v["truth"]["force_n"].as_f64().unwrap();
    for run in runs {
        for key in METRIC_KEYS.iter().chain(&["seed", "returned"]) {
            assert!(run.get(*key).is_some(), "missing run key {key}: {run}");
        }
        for key in ["x_m", "y_m", "force_n", "q_true"] {
            assert!(run["returned"][key].is_f64(), "returned.{key}");
        }
        let n = run["evaluations"].as_f64().unwrap();
        assert!((1.0..=6.0).contains(&n));
        let top = run["top_quality"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&top));
        let d: Vec<f64> = ["d1", "d5", "d10", "d20"]
            .iter()
            .map(|k| run[*k].as_f64().unwrap())
            .collect();
        for (k, (dv, n)) in d.iter().zip([1.0, 5.0, 10.0, 20.0]).enumerate() {
            assert!((0.0..=n).contains(dv), "d[{k}] = {dv}");
        }
        assert!(
            d.windows(2).all(|w| w[0] <= w[1] + 1e-12),
            "D_n grows with n"
        );
        assert!((-1.0..=1.0).contains(&run["zncc"].as_f64().unwrap()));
        assert!(run["position_accuracy_pct"].as_f64().unwrap() <= 100.0);
        // A 2-D search at f* returns f*: full force accuracy.
        assert!((run["returned"]["force_n"].as_f64().unwrap() - truth_f).abs() < 1e-9);
        assert!((run["force_accuracy_pct"].as_f64().unwrap() - 100.0).abs() < 1e-9);
        let e = &run["evals_to_q90"];
        assert!(e.is_null() || (1.0..=n).contains(&e.as_f64().unwrap()));
    }
    for key in METRIC_KEYS {
        assert!(v["median"].get(key).is_some(), "missing median key {key}");
    }
}

#[test]
fn a_tiny_run_is_deterministic_for_a_seed_whatever_the_thread_count() {
    let p0 = phantom("P0");
    let args = |threads: &'static str| {
        vec![
            "--phantom".to_string(),
            p0.clone(),
            "--prior".into(),
            "expert".into(),
            "--quality".into(),
            "segmentation".into(),
            "--vars".into(),
            "xyf".into(),
            "--max-evals".into(),
            "5".into(),
            "--seeds".into(),
            "2".into(),
            "--first-seed".into(),
            "7".into(),
            "--threads".into(),
            threads.into(),
        ]
    };
    let run = |threads| {
        let a = args(threads);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        eval_json(&a)["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(without_wall)
            .collect::<Vec<_>>()
    };
    let one = run("1");
    let two = run("2");
    assert_eq!(one, two);
    assert_eq!(one[0]["seed"], 7);
    assert_ne!(
        one[0]["acquired"], one[1]["acquired"],
        "different seeds give different speckle"
    );
}

#[test]
fn an_expert_prior_xyf_scan_on_p1_finds_good_images_within_20_evaluations() {
    let p1 = phantom("P1");
    let v = eval_json(&[
        "--phantom",
        &p1,
        "--prior",
        "expert",
        "--quality",
        "segmentation",
        "--vars",
        "xyf",
        "--max-evals",
        "20",
        "--seeds",
        "1",
    ]);
    let top = v["runs"][0]["top_quality"].as_f64().unwrap();
    assert!(top >= 0.8, "top quality {top}: {}", v["runs"][0]);
}

#[test]
fn an_expert_prior_xyf_scan_with_the_learned_quality_finds_good_images() {
    let model = repo("models/usqnet.onnx");
    let (p1, m) = (phantom("P1"), model.display().to_string());
    let v = eval_json(&[
        "--phantom",
        &p1,
        "--model",
        &m,
        "--prior",
        "expert",
        "--quality",
        "learned",
        "--vars",
        "xyf",
        "--max-evals",
        "15",
        "--seeds",
        "1",
    ]);
    let top = v["runs"][0]["top_quality"].as_f64().unwrap();
    assert!(top >= 0.8, "top quality {top}: {}", v["runs"][0]);
}

#[test]
fn bad_arguments_give_clear_errors() {
    let demos = demos();
    let base = |phantom: &str, vars: &str, seeds: &str| {
        sono_hil(&[
            "eval",
            "--demos",
            &demos,
            "--phantom",
            phantom,
            "--prior",
            "zero",
            "--quality",
            "segmentation",
            "--vars",
            vars,
            "--seeds",
            seeds,
            "--max-evals",
            "2",
        ])
    };
    let p1 = phantom("P1");
    let missing = base("/nonexistent/P9.toml", "xyf", "1");
    assert_eq!(missing.status.code(), Some(1));
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(err.contains("P9.toml"), "names the file: {err}");

    let bogus = base(&p1, "bogus", "1");
    assert_eq!(bogus.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bogus.stderr);
    assert!(
        err.contains("bogus") && err.contains("xy-low"),
        "says what is allowed: {err}"
    );

    let zero = base(&p1, "xyf", "0");
    assert_eq!(zero.status.code(), Some(2));
    let err = String::from_utf8_lossy(&zero.stderr);
    assert!(err.contains("--seeds"), "names the argument: {err}");

    let no_demos = sono_hil(&[
        "eval",
        "--demos",
        "/nonexistent/demos.csv",
        "--phantom",
        &p1,
        "--prior",
        "expert",
        "--quality",
        "segmentation",
        "--vars",
        "xyf",
    ]);
    assert_eq!(no_demos.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&no_demos.stderr).contains("demos.csv"));

    let no_model = sono_hil(&[
        "eval",
        "--model",
        "/nonexistent/net.onnx",
        "--phantom",
        &p1,
        "--prior",
        "zero",
        "--quality",
        "learned",
        "--vars",
        "xyf",
    ]);
    assert_eq!(no_model.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&no_model.stderr).contains("net.onnx"));
}

#[test]
fn table2_writes_the_table_the_runs_and_the_figures() {
    let dir = std::env::temp_dir().join(format!("sono-table2-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (p1, demos, out) = (phantom("P1"), demos(), dir.display().to_string());
    let o = sono_hil(&[
        "table2",
        "--out",
        &out,
        "--phantoms",
        &p1,
        "--qualities",
        "segmentation",
        "--demos",
        &demos,
        "--seeds",
        "1",
        "--max-evals",
        "4",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(dir.join("table2.md")).unwrap();
    assert!(
        md.contains("| Segmentation (q_S) | x, y, f | expert |"),
        "{md}"
    );
    assert!(
        md.contains("(0.799)"),
        "the paper's number beside ours: {md}"
    );
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("table2.json")).unwrap()).unwrap();
    assert_eq!(json["runs"].as_array().unwrap().len(), 6);
    assert!(dir.join("forces.png").exists());
    let maps = std::fs::read_dir(dir.join("maps")).unwrap().count();
    assert_eq!(maps, 6);
    let img = image::open(dir.join("maps/P1_segmentation_xyf_expert.png")).unwrap();
    assert_eq!((img.width(), img.height()), (2 * 248 + 12, 248));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_qstar_server_answers_each_line() {
    let p1 = phantom("P1");
    let truth = sono_hil(&["truth", "--phantom", &p1, "--json"]);
    let t: Value = serde_json::from_slice(&truth.stdout).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_sono-hil"))
        .args(["bench-bo", "qstar", "--phantom", &p1])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let line = format!("{} {} {}\n0 0 8\n", t["x_m"], t["y_m"], t["force_n"]);
    child
        .stdin
        .take()
        .unwrap()
        .write_all(line.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let qs: Vec<f64> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| l.parse().unwrap())
        .collect();
    assert_eq!(qs.len(), 2);
    assert!((qs[0] - t["q"].as_f64().unwrap()).abs() < 1e-12);
    assert!(qs[1] < qs[0]);
}

#[test]
fn with_the_planners_config_the_return_rule_follows_the_observed_quality() {
    // The shipped file says recommend = "auto": resolved for the quality this evaluation
    // observes (not the file's [scorer] method), and reported as the rule the scans used.
    let p1 = phantom("P1");
    let config = repo("config/sono.toml").display().to_string();
    let rule = |extra: &[&str]| {
        let mut args = vec![
            "--phantom",
            &p1,
            "--prior",
            "zero",
            "--vars",
            "xyf",
            "--max-evals",
            "4",
            "--seeds",
            "1",
            "--planner-config",
            &config,
        ];
        args.extend_from_slice(extra);
        let out = eval_json(&args);
        (out["returned_pose"].as_str().unwrap().to_owned(), out)
    };
    assert_eq!(rule(&["--quality", "segmentation"]).0, "plateau-centre");
    assert_eq!(rule(&["--quality", "truth"]).0, "plateau-force-peak");
    let (name, out) = rule(&["--quality", "truth", "--returned", "best-observed"]);
    assert_eq!(name, "best-observed");
    // And the scans used it: with q* itself observed, the best observation is the top quality.
    let run = &out["runs"][0];
    assert_eq!(run["returned_q_true"], run["top_quality"], "{run}");
}
