//! `sono-scorer score FILE...`: PNG and JPEG, grey and colour; a bad file is named and the
//! others are still scored.

mod common;

use std::process::Command;

use common::{fixture, repo_root, temp_dir};
use sono_phantom::{Phantom, Pose, RenderConfig, Renderer};

fn write_frames(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let phantom = Phantom::load(repo_root().join("hil-tests/phantoms/P1.toml")).unwrap();
    let mut renderer = Renderer::new(RenderConfig::default());
    let good = renderer.render(&phantom, Pose::new(0.08, 0.075), 16.0, 1);
    let poor = renderer.render(&phantom, Pose::new(0.02, 0.13), 9.0, 2);
    let png = dir.join("good.png");
    good.save_png(&png).unwrap();
    // The poor frame as an RGB JPEG (grey replicated over the channels).
    let rgb: Vec<u8> = poor.pixels.iter().flat_map(|&p| [p, p, p]).collect();
    let jpg = dir.join("poor.jpg");
    image::save_buffer(&jpg, &rgb, 256, 256, image::ExtendedColorType::Rgb8).unwrap();
    let bad = dir.join("broken.png");
    std::fs::write(&bad, b"\x89PNG\r\n\x1a\n truncated").unwrap();
    vec![png, jpg, bad]
}

#[test]
fn json_output_lists_the_good_files_and_the_bad_one_is_named_with_a_failing_exit() {
    let dir = temp_dir("offline-json");
    let files = write_frames(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_sono-scorer"))
        .args(["score", "--method", "segmentation", "--json"])
        .args(&files)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "a file that cannot be scored is bad input"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("broken.png") && err.contains("1 of 3"),
        "{err}"
    );
    let scores: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let scores = scores.as_array().unwrap();
    assert_eq!(scores.len(), 2);
    assert!(scores[0]["file"].as_str().unwrap().ends_with("good.png"));
    assert!(scores[1]["file"].as_str().unwrap().ends_with("poor.jpg"));
    let q = |i: usize| scores[i]["q"].as_f64().unwrap();
    assert!(
        q(0) > q(1),
        "the optimum segments better than a poor pose: {scores:?}"
    );
    assert_eq!(scores[0]["probs"].as_array().unwrap().len(), 5);
}

#[test]
fn text_output_gives_q_and_five_probabilities_per_file_with_the_learned_model() {
    let dir = temp_dir("offline-text");
    let files = write_frames(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_sono-scorer"))
        .arg("score")
        .arg("--model")
        .arg(fixture("tiny.onnx"))
        .args(&files[..2])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2, "{text}");
    for line in lines {
        let fields: Vec<&str> = line.split('\t').collect();
        assert!(fields[1].starts_with("q "), "{line}");
        let probs: Vec<f64> = fields[2]
            .trim_start_matches("probs ")
            .split(' ')
            .map(|p| p.parse().unwrap())
            .collect();
        assert_eq!(probs.len(), 5);
        assert!((probs.iter().sum::<f64>() - 1.0).abs() < 1e-3, "{line}");
    }
}

#[test]
fn the_learned_method_without_a_model_is_a_usage_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_sono-scorer"))
        .args(["score", "x.png"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--model"));
}

#[test]
fn a_truncated_jpeg_is_refused_and_the_whole_one_is_scored() {
    let dir = temp_dir("offline-truncated-jpeg");
    let jpg = write_frames(&dir).remove(1);
    let whole = std::fs::read(&jpg).unwrap();
    assert!(sono_scorer::offline::load_luma(&jpg).is_ok());
    // Cut anywhere before its end-of-image marker (the decoder would fill the rest with grey
    // and the image would be scored: q 0.22-0.60 where the whole one scores 0.94).
    for percent in [5, 20, 33, 60, 90, 99] {
        let cut = dir.join(format!("cut-{percent}.jpg"));
        std::fs::write(&cut, &whole[..whole.len() * percent / 100]).unwrap();
        let e = sono_scorer::offline::load_luma(&cut).unwrap_err();
        assert!(e.reason.contains("truncated"), "{percent} %: {}", e.reason);
    }
    let cut = dir.join("cut-eoi.jpg");
    std::fs::write(&cut, &whole[..whole.len() - 2]).unwrap();
    assert!(sono_scorer::offline::load_luma(&cut).is_err());
    // Bytes after the end-of-image marker (some cameras append data) do not matter.
    let padded = dir.join("padded.jpg");
    std::fs::write(&padded, [whole.as_slice(), b"trailer"].concat()).unwrap();
    assert!(sono_scorer::offline::load_luma(&padded).is_ok());
    let _ = std::fs::remove_dir_all(&dir);
}
