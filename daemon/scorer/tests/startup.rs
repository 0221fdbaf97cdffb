//! Model start-up: every bad model or sidecar is a typed error naming the file and what was
//! expected; a good one loads with its id and its fixed input shape; preprocessing follows the
//! sidecar.

mod common;

use std::path::{Path, PathBuf};

use common::{fixture, temp_dir};
use sono_scorer::model::{ModelError, model_id, sha256_hex, softmax};
use sono_scorer::{Model, Score};

/// Copies a fixture model and writes a sidecar for it with `edit` applied to the fixture's.
fn with_sidecar(dir: &Path, model: &str, edit: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let onnx = dir.join(model);
    std::fs::copy(fixture(model), &onnx).unwrap();
    let json = fixture(model).with_extension("json");
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    edit(&mut meta);
    std::fs::write(onnx.with_extension("json"), meta.to_string()).unwrap();
    onnx
}

fn load_err(path: &Path) -> (ModelError, String) {
    let e = Model::load(path, 1).expect_err("must not load");
    let text = e.to_string();
    (e, text)
}

#[test]
fn the_tiny_fixture_loads_with_its_checksum_id_and_input_size() {
    let path = fixture("tiny.onnx");
    let model = Model::load(&path, 1).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(model.id(), model_id(&bytes));
    assert_eq!(
        format!("{:016x}", model.id()),
        sha256_hex(&bytes)[..16],
        "the id is the checksum's first 8 bytes"
    );
    assert_eq!(model.input_size(), (128, 128));
    assert_eq!(model.sidecar().input_name, "frame");
}

#[test]
fn a_model_with_symbolic_input_dimensions_is_fixed_to_the_sidecar_size() {
    // symbolic.onnx is tiny.onnx (same weights) with its input declared [batch, 1, height,
    // width]: loaded, it takes the sidecar's 128 x 128 and computes what the fixed one does.
    let mut symbolic = Model::load(fixture("symbolic.onnx"), 1).unwrap();
    let mut fixed = Model::load(fixture("tiny.onnx"), 1).unwrap();
    assert_eq!(symbolic.input_size(), (128, 128));
    // A frame with structure (a diagonal ramp and a bright square), so that mean and max pooling
    // both see something that depends on the resize.
    let (w, h) = (256, 200);
    let pixels: Vec<u8> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            if (40..90).contains(&x) && (120..170).contains(&y) {
                250
            } else {
                ((x + y) / 2 % 256) as u8
            }
        })
        .collect();
    let a = symbolic.score_pixels(&pixels, w, h).unwrap();
    let b = fixed.score_pixels(&pixels, w, h).unwrap();
    for (p, q) in a.probs.iter().zip(&b.probs) {
        assert!((p - q).abs() < 1e-6, "{:?} vs {:?}", a.probs, b.probs);
    }
    assert!((a.q - b.q).abs() < 1e-6);
    // An input of another size is refused, not run at that size.
    let other = vec![0.0f32; 64 * 64];
    assert!(symbolic.logits_of_input(&other).is_err());
}

#[test]
fn a_missing_model_file_is_named() {
    let path = temp_dir("missing").join("nope.onnx");
    let (e, text) = load_err(&path);
    assert!(matches!(e, ModelError::Missing { .. }), "{e:?}");
    assert!(
        text.contains("nope.onnx") && text.contains("does not exist"),
        "{text}"
    );
}

#[test]
fn a_file_that_is_not_onnx_is_rejected_after_its_checksum_matches() {
    let dir = temp_dir("garbage");
    let onnx = dir.join("garbage.onnx");
    let bytes = b"this is not a protobuf, just text pretending to be a model".repeat(10);
    std::fs::write(&onnx, &bytes).unwrap();
    let meta = std::fs::read_to_string(fixture("tiny.json"))
        .unwrap()
        .replace(
            &sha256_hex(&std::fs::read(fixture("tiny.onnx")).unwrap()),
            &sha256_hex(&bytes),
        );
    std::fs::write(onnx.with_extension("json"), meta).unwrap();
    let (e, text) = load_err(&onnx);
    assert!(matches!(e, ModelError::NotOnnx { .. }), "{e:?}");
    assert!(
        text.contains("garbage.onnx") && text.contains("not a loadable ONNX model"),
        "{text}"
    );
}

#[test]
fn a_missing_sidecar_is_named() {
    let dir = temp_dir("no-sidecar");
    let onnx = dir.join("tiny.onnx");
    std::fs::copy(fixture("tiny.onnx"), &onnx).unwrap();
    let (e, text) = load_err(&onnx);
    assert!(matches!(e, ModelError::SidecarMissing { .. }), "{e:?}");
    assert!(text.contains("tiny.json"), "{text}");
}

#[test]
fn a_sidecar_that_is_not_json_or_lacks_a_field_is_invalid() {
    let dir = temp_dir("bad-json");
    let onnx = dir.join("tiny.onnx");
    std::fs::copy(fixture("tiny.onnx"), &onnx).unwrap();
    std::fs::write(onnx.with_extension("json"), "{ not json").unwrap();
    let (e, text) = load_err(&onnx);
    assert!(matches!(e, ModelError::SidecarInvalid { .. }), "{e:?}");
    assert!(text.contains("tiny.json"), "{text}");

    let onnx = with_sidecar(&dir, "tiny.onnx", |m| {
        m.as_object_mut().unwrap().remove("std");
    });
    let (e, text) = load_err(&onnx);
    assert!(matches!(e, ModelError::SidecarInvalid { .. }), "{e:?}");
    assert!(text.contains("missing field `std`"), "{text}");
}

#[test]
fn a_sidecar_for_another_file_is_a_checksum_mismatch() {
    let dir = temp_dir("sha");
    let onnx = with_sidecar(&dir, "tiny.onnx", |m| m["sha256"] = "ab".repeat(32).into());
    let (e, text) = load_err(&onnx);
    assert!(matches!(e, ModelError::ChecksumMismatch { .. }), "{e:?}");
    assert!(
        text.contains("tiny.onnx") && text.contains("tiny.json") && text.contains(&"ab".repeat(32)),
        "{text}"
    );
}

#[test]
fn unsupported_sidecar_values_name_the_field_and_what_is_supported() {
    let dir = temp_dir("unsupported");
    let cases: [(&str, serde_json::Value, &str); 6] = [
        ("resize", "bilinear".into(), "\"area\""),
        ("classes", 4.into(), "5"),
        ("input_width", 0.into(), "1..=1024"),
        ("input_height", 4096.into(), "1..=1024"),
        ("std", 0.0.into(), "> 0"),
        ("sha256", "xyz".into(), "64 hex digits"),
    ];
    for (field, value, expected) in cases {
        let onnx = with_sidecar(&dir, "tiny.onnx", |m| m[field] = value.clone());
        let (e, text) = load_err(&onnx);
        assert!(
            matches!(e, ModelError::SidecarUnsupported { .. }),
            "{field}: {e:?}"
        );
        assert!(
            text.contains("tiny.json") && text.contains(field) && text.contains(expected),
            "{text}"
        );
    }
}

#[test]
fn a_colour_input_is_the_wrong_input_shape() {
    let (e, text) = load_err(&fixture("rgb.onnx"));
    assert!(matches!(e, ModelError::InputShape { .. }), "{e:?}");
    assert!(
        text.contains("rgb.onnx")
            && text.contains("[1, 3, 128, 128]")
            && text.contains("[1, 1, 128, 128]"),
        "{text}"
    );
}

#[test]
fn a_sidecar_size_the_network_does_not_declare_is_the_wrong_input_shape() {
    let dir = temp_dir("size");
    let onnx = with_sidecar(&dir, "tiny.onnx", |m| {
        m["input_width"] = 224.into();
        m["input_height"] = 224.into();
    });
    let (e, text) = load_err(&onnx);
    assert!(matches!(e, ModelError::InputShape { .. }), "{e:?}");
    assert!(
        text.contains("[1, 1, 224, 224]") && text.contains("128"),
        "{text}"
    );
}

#[test]
fn a_network_with_four_classes_is_the_wrong_output_shape() {
    let (e, text) = load_err(&fixture("four-classes.onnx"));
    assert!(matches!(e, ModelError::OutputShape { .. }), "{e:?}");
    assert!(
        text.contains("four-classes.onnx") && text.contains("[1, 5]") && text.contains("4"),
        "{text}"
    );
}

#[test]
fn a_network_with_two_outputs_is_rejected() {
    let (e, text) = load_err(&fixture("two-outputs.onnx"));
    assert!(
        matches!(
            e,
            ModelError::PortCount {
                what: "outputs",
                found: 2,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        text.contains("two-outputs.onnx") && text.contains("expected exactly 1"),
        "{text}"
    );
}

#[test]
fn port_names_must_match_the_sidecar() {
    let dir = temp_dir("names");
    let onnx = with_sidecar(&dir, "tiny.onnx", |m| m["input_name"] = "image".into());
    let (e, text) = load_err(&onnx);
    assert!(
        matches!(e, ModelError::PortName { what: "input", .. }),
        "{e:?}"
    );
    assert!(
        text.contains("\"frame\"") && text.contains("\"image\""),
        "{text}"
    );
    let onnx = with_sidecar(&dir, "tiny.onnx", |m| m["output_name"] = "probs".into());
    let (e, _) = load_err(&onnx);
    assert!(
        matches!(e, ModelError::PortName { what: "output", .. }),
        "{e:?}"
    );
}

#[test]
fn thread_counts_outside_one_to_sixteen_are_refused() {
    for threads in [0, 17] {
        let e = Model::load(fixture("tiny.onnx"), threads).unwrap_err();
        assert!(matches!(e, ModelError::Threads { .. }), "{e:?}");
    }
    // Two threads is a valid (multi-threaded) plan.
    let mut model = Model::load(fixture("tiny.onnx"), 2).unwrap();
    model.score_pixels(&[100; 64], 8, 8).unwrap();
}

#[test]
fn preprocessing_is_the_area_resize_then_the_sidecar_normalisation() {
    // Fixture sidecar: mean 0.25, std 0.5. A 256 x 256 frame of 2 x 2 blocks (a, b; c, d)
    // gives each input pixel (a + b + c + d) / 4 / 255, normalised.
    let mut model = Model::load(fixture("tiny.onnx"), 1).unwrap();
    let mut px = vec![0u8; 256 * 256];
    for r in 0..256 {
        for c in 0..256 {
            px[r * 256 + c] = match (r % 2, c % 2) {
                (0, 0) => 10,
                (0, 1) => 20,
                (1, 0) => 30,
                _ => (c / 2) as u8,
            };
        }
    }
    let t = model.preprocess(&px, 256, 256).unwrap();
    assert_eq!(t.shape(), &[1, 1, 128, 128]);
    let x = t.to_plain_array_view::<f32>().unwrap();
    for (i, &v) in x.iter().enumerate() {
        let col = i % 128;
        let mean = (10.0 + 20.0 + 30.0 + col as f32) / 4.0;
        let want = (mean / 255.0 - 0.25) / 0.5;
        assert!((v - want).abs() < 1e-6, "at {i}: {v} vs {want}");
    }
    // A 3 x 1 frame up to 128 x 128 is the fractional-area case; a constant frame stays
    // constant: (200 / 255 - 0.25) / 0.5.
    let t = model.preprocess(&[200; 300 * 170], 300, 170).unwrap();
    let want = (200.0 / 255.0 - 0.25) / 0.5;
    assert!(
        t.to_plain_array_view::<f32>()
            .unwrap()
            .iter()
            .all(|v| (v - want).abs() < 1e-5)
    );
}

#[test]
fn the_tiny_network_matches_its_hand_computed_logits() {
    // tiny.onnx: logits = [mean, max] . W + b with W = linspace(-1, 1, 10) as 2 x 5 and
    // b = linspace(0.5, -0.5, 5). A constant input x gives mean = max = x.
    let mut model = Model::load(fixture("tiny.onnx"), 1).unwrap();
    let x = 0.3f32;
    let logits = model.logits_of_input(&vec![x; 128 * 128]).unwrap();
    let w: Vec<f32> = (0..10).map(|i| -1.0 + 2.0 * i as f32 / 9.0).collect();
    for k in 0..5 {
        let b = 0.5 - 0.25 * k as f32;
        let want = x * w[k] + x * w[5 + k] + b;
        assert!(
            (logits[k] - want).abs() < 1e-5,
            "{k}: {} vs {want}",
            logits[k]
        );
    }
    let score = Score::from_logits(&logits);
    let probs = softmax(&logits);
    assert_eq!(score.probs, probs);
    assert!((probs.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let expected: f64 = probs
        .iter()
        .enumerate()
        .map(|(k, p)| (k + 1) as f64 * p)
        .sum();
    assert!((score.q - (expected - 1.0) / 4.0).abs() < 1e-12);
}

#[test]
fn a_wrong_sized_buffer_is_an_error_not_a_panic() {
    let mut model = Model::load(fixture("tiny.onnx"), 1).unwrap();
    assert!(model.score_pixels(&[0; 10], 4, 4).is_err());
    assert!(model.score_pixels(&[], 0, 4).is_err());
    assert!(model.logits_of_input(&[0.0; 5]).is_err());
}
