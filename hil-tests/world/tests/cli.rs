//! The `sono-hil` binary as a user runs it: each subcommand's output and its errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn sono_hil(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sono-hil"))
        .args(args)
        .output()
        .expect("the sono-hil binary runs")
}

fn phantom(name: &str) -> String {
    format!("{}/../phantoms/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// A fresh scratch directory under the target dir, unique per test.
fn scratch(test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("sono-hil-{test}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn truth_json_has_the_optimum_and_a_31_by_31_map_topped_by_q() {
    let out = sono_hil(&["truth", "--phantom", &phantom("P1.toml"), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    for key in ["x_m", "y_m", "force_n", "q", "map"] {
        assert!(v.get(key).is_some(), "missing key {key} in {v}");
    }
    let q = v["q"].as_f64().unwrap();
    let f = v["force_n"].as_f64().unwrap();
    assert!((8.0..=20.0).contains(&f), "best force {f}");
    let map = v["map"].as_array().unwrap();
    assert_eq!(map.len(), 31);
    let mut max = f64::MIN;
    for row in map {
        let row = row.as_array().unwrap();
        assert_eq!(row.len(), 31);
        for x in row {
            max = max.max(x.as_f64().unwrap());
        }
    }
    // P1's optimum lies on a grid point; in general the refined optimum may be a hair higher.
    assert!(max <= q + 1e-12, "map max {max} above the optimum {q}");
    assert!(q - max < 1e-3, "map max {max} vs optimum {q}");
}

#[test]
fn truth_map_rows_are_y_and_columns_are_x() {
    let out = sono_hil(&["truth", "--phantom", &phantom("P1.toml"), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (x, y) = (v["x_m"].as_f64().unwrap(), v["y_m"].as_f64().unwrap());
    let (ix, iy) = ((x / 0.15 * 30.0).round(), (y / 0.15 * 30.0).round());
    let at_optimum = v["map"][iy as usize][ix as usize].as_f64().unwrap();
    let transposed = v["map"][ix as usize][iy as usize].as_f64().unwrap();
    assert!((at_optimum - v["q"].as_f64().unwrap()).abs() < 0.02);
    // P1's bladder is not symmetric in x and y, so the transposed index is lower.
    assert!(transposed < at_optimum, "{transposed} vs {at_optimum}");
}

#[test]
fn truth_without_json_prints_a_summary() {
    let out = sono_hil(&["truth", "--phantom", &phantom("P0.toml")]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("optimum:"), "{text}");
}

#[test]
fn render_writes_a_decodable_png_of_the_asked_size() {
    let dir = scratch("render");
    let png = dir.join("frame.png");
    let out = sono_hil(&[
        "render",
        "--phantom",
        &phantom("P1.toml"),
        "--x",
        "0.08",
        "--y",
        "0.075",
        "--force",
        "16",
        "--seed",
        "7",
        "--width",
        "200",
        "--height",
        "120",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let img = image::open(&png).expect("a decodable PNG").to_luma8();
    assert_eq!(img.dimensions(), (200, 120));
    assert!(img.pixels().any(|p| p.0[0] > 0), "an all-black frame");
}

#[test]
fn dataset_writes_n_frames_and_balanced_labels() {
    let dir = scratch("dataset");
    let out = sono_hil(&[
        "dataset",
        "--n",
        "25",
        "--seed",
        "3",
        "--width",
        "64",
        "--height",
        "64",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let pngs: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
        .collect();
    assert_eq!(pngs.len(), 25);
    let csv = std::fs::read_to_string(dir.join("labels.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("file,x_m,y_m,force_n,q_true,label"));
    let mut counts = [0; 5];
    for line in lines {
        let cols: Vec<&str> = line.split(',').collect();
        assert_eq!(cols.len(), 6, "{line}");
        assert!(dir.join(cols[0]).is_file(), "{line}");
        let q: f64 = cols[4].parse().unwrap();
        let label: usize = cols[5].parse().unwrap();
        assert_eq!(label, 1 + (4.0 * q).round() as usize, "{line}");
        counts[label - 1] += 1;
    }
    assert_eq!(counts, [5; 5]);
}

#[test]
fn dataset_near_the_optimum_keeps_only_frames_above_the_floor() {
    let dir = scratch("dataset-near");
    let out = sono_hil(&[
        "dataset",
        "--n",
        "13",
        "--seed",
        "3",
        "--poses",
        "near-optimum",
        "--min-q",
        "0.7",
        "--frames-per-variant",
        "4",
        "--width",
        "32",
        "--height",
        "32",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let csv = std::fs::read_to_string(dir.join("labels.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 13, "N need not be a multiple of 5 here");
    for cols in &rows {
        assert!(dir.join(cols[0]).is_file(), "{cols:?}");
        let q: f64 = cols[4].parse().unwrap();
        assert!(q >= 0.7, "q* {q} below --min-q");
        assert!(cols[5] == "4" || cols[5] == "5", "{cols:?}");
    }
    // 4 variants: 4 + 4 + 4 + the 1 still missing.
    let variants: std::collections::BTreeSet<&str> = rows
        .iter()
        .map(|c| c[0].split('_').nth(1).unwrap())
        .collect();
    assert_eq!(variants.len(), 4);
    let manifest = std::fs::read_to_string(dir.join("dataset.json")).unwrap();
    assert!(manifest.contains("\"near-optimum\""), "{manifest}");

    let bad = sono_hil(&[
        "dataset",
        "--n",
        "5",
        "--seed",
        "3",
        "--poses",
        "near-optimum",
        "--min-q",
        "1.5",
        "--out",
        dir.to_str().unwrap(),
        "--overwrite",
    ]);
    assert!(!bad.status.success());
    assert!(stderr(&bad).contains("--min-q 1.5"), "{}", stderr(&bad));
}

#[test]
fn dataset_is_the_same_for_a_seed_whatever_the_thread_count() {
    let (a, b) = (scratch("dataset-a"), scratch("dataset-b"));
    for (dir, threads) in [(&a, "1"), (&b, "2")] {
        let out = sono_hil(&[
            "dataset",
            "--n",
            "10",
            "--seed",
            "5",
            "--width",
            "32",
            "--height",
            "32",
            "--threads",
            threads,
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let csv = |d: &Path| std::fs::read_to_string(d.join("labels.csv")).unwrap();
    assert_eq!(csv(&a), csv(&b));
    let first = csv(&a)
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .to_owned();
    assert_eq!(
        std::fs::read(a.join(&first)).unwrap(),
        std::fs::read(b.join(&first)).unwrap()
    );
}

#[test]
fn dataset_refuses_a_count_that_cannot_be_balanced() {
    let dir = scratch("dataset-7");
    let out = sono_hil(&[
        "dataset",
        "--n",
        "7",
        "--seed",
        "1",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("multiple of 5"), "{}", stderr(&out));
}

#[test]
fn dataset_refuses_a_non_empty_directory_without_overwrite() {
    let dir = scratch("dataset-busy");
    std::fs::write(dir.join("something.txt"), "x").unwrap();
    let out = sono_hil(&[
        "dataset",
        "--n",
        "5",
        "--seed",
        "1",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--overwrite"), "{}", stderr(&out));
}

#[test]
fn a_missing_phantom_file_is_a_clear_error() {
    let out = sono_hil(&["truth", "--phantom", "/nonexistent/P9.toml"]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains("/nonexistent/P9.toml") && err.contains("cannot read"),
        "{err}"
    );
}

#[test]
fn a_nan_force_is_rejected_before_rendering() {
    let dir = scratch("nan");
    let png = dir.join("frame.png");
    let out = sono_hil(&[
        "render",
        "--phantom",
        &phantom("P1.toml"),
        "--x",
        "0.08",
        "--y",
        "0.075",
        "--force",
        "NaN",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--force"), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("not a finite number"),
        "{}",
        stderr(&out)
    );
    assert!(!png.exists());
}

#[test]
fn a_negative_force_is_rejected() {
    let out = sono_hil(&[
        "render",
        "--phantom",
        &phantom("P1.toml"),
        "--x",
        "0.08",
        "--y",
        "0.075",
        "--force",
        "-3",
        "--out",
        "/tmp/never.png",
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains(">= 0 N"), "{}", stderr(&out));
}

#[test]
fn a_report_whose_reader_has_gone_ends_quietly_not_with_a_panic() {
    // `sono-hil truth ... | head -1`: the reader closes the pipe before the report is written
    // (the optimum search takes milliseconds; the read end is closed right after the spawn).
    let mut child = Command::new(env!("CARGO_BIN_EXE_sono-hil"))
        .args(["truth", "--phantom", &phantom("P1.toml")])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the sono-hil binary runs");
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("sono-hil ends");
    let err = stderr(&out);
    assert!(!err.contains("panicked"), "{err}");
    use std::os::unix::process::ExitStatusExt;
    assert!(
        out.status.success() || out.status.signal() == Some(libc::SIGPIPE),
        "{:?}: {err}",
        out.status
    );
}
