//! The shipped model `models/usqnet.onnx`: tract reproduces PyTorch's logits, and the model
//! grades a fresh rendered set (phantom variants and seeds never used in training) well.
//! Skipped, with the reason printed, only while the model is not in `models/` yet.

mod common;

use common::{models_dir, real_model, spearman};
use serde::Deserialize;
use sono_phantom::{Pose, RenderConfig, Renderer, label};
use sono_scorer::offline::load_luma;
use sono_scorer::{Model, Segmentation, SegmentationParams};

/// Phantom variants and render seeds of the fresh set: consecutive small seeds from here, never
/// drawn by `sono-hil dataset` (which mixes its seeds through a hash).
const FIRST_SEED: u64 = 910_000;
const VARIANTS: usize = 20;
/// Poses per label and variant (5 labels x 3 x 20 variants = 300 frames).
const PER_LABEL: usize = 3;
/// Thresholds a broken model fails; set from what the shipped model achieves, minus a margin.
/// A model trained on the first 10 epochs scored 0.82 and 0.976 here; chance is 0.2 and 0.
const MIN_ACCURACY: f64 = 0.7;
const MIN_SPEARMAN: f64 = 0.93;

/// `models/usqnet-reference.json`, written by `models/usqnet/export.py`.
#[derive(Deserialize)]
struct Reference {
    /// Preprocessed held-out inputs, H * W each.
    inputs: Vec<Vec<f32>>,
    /// PyTorch's logits of `usqnet.onnx` for them.
    logits: Vec<Vec<f32>>,
    /// The same for the "ResNet + BP" ablation `usqnet-bp.onnx`.
    logits_bp: Option<Vec<Vec<f32>>>,
    /// The raw frames the inputs came from, relative to `models/`.
    files: Option<Vec<String>>,
    /// The parity tolerance the export promises.
    tolerance: Option<f32>,
}

fn reference() -> Reference {
    let path = models_dir().join("usqnet-reference.json");
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The worst absolute logit difference of `model` over the reference inputs.
fn worst_logit_difference(model: &mut Model, inputs: &[Vec<f32>], logits: &[Vec<f32>]) -> f32 {
    assert!(!inputs.is_empty());
    assert_eq!(inputs.len(), logits.len());
    let mut worst = 0.0f32;
    for (input, want) in inputs.iter().zip(logits) {
        let got = model.logits_of_input(input).unwrap();
        assert_eq!(want.len(), 5);
        for (g, w) in got.iter().zip(want) {
            worst = worst.max((g - w).abs());
        }
    }
    worst
}

#[test]
fn tract_reproduces_the_pytorch_logits_of_the_reference_inputs() {
    let path = real_model();
    let r = reference();
    let tolerance = r.tolerance.unwrap_or(1e-4).min(1e-4);
    let worst = worst_logit_difference(&mut Model::load(&path, 1).unwrap(), &r.inputs, &r.logits);
    println!(
        "parity usqnet.onnx: {} reference inputs, worst |tract - PyTorch| logit difference {worst:.2e}",
        r.inputs.len()
    );
    assert!(worst <= tolerance, "worst logit difference {worst:e}");
    // The ablation ships beside it for the paper's comparison; hold it to the same standard.
    let bp = models_dir().join("usqnet-bp.onnx");
    let logits = r
        .logits_bp
        .as_ref()
        .expect("usqnet-reference.json holds the ablation's logits (logits_bp)");
    let worst = worst_logit_difference(&mut Model::load(&bp, 1).unwrap(), &r.inputs, logits);
    println!("parity usqnet-bp.onnx: worst logit difference {worst:.2e}");
    assert!(
        worst <= tolerance,
        "usqnet-bp: worst logit difference {worst:e}"
    );
}

#[test]
fn preprocessing_reproduces_the_training_inputs_from_the_raw_frames() {
    let path = real_model();
    let r = reference();
    let Some(files) = &r.files else {
        println!("SKIPPED: the reference file lists no raw frames");
        return;
    };
    let mut model = Model::load(&path, 1).unwrap();
    let mut worst = 0.0f32;
    for (file, want) in files.iter().zip(&r.inputs) {
        let image = load_luma(&models_dir().join(file)).unwrap();
        let input = model
            .preprocess(&image.pixels, image.width, image.height)
            .unwrap();
        let got = input.to_plain_array_view::<f32>().unwrap();
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            worst = worst.max((g - w).abs());
        }
    }
    println!(
        "preprocessing: {} raw frames, worst |Rust - Python| input difference {worst:.2e}",
        files.len()
    );
    assert!(worst <= 1e-5, "worst input difference {worst:e}");
}

#[test]
fn the_model_grades_a_fresh_rendered_set() {
    let path = real_model();
    let mut model = Model::load(&path, 1).unwrap();
    let mut renderer = Renderer::new(RenderConfig::default());
    let mut segmentation = Segmentation::new(SegmentationParams::default());
    let mut q_s = Vec::new();
    let (mut q, mut truth, mut hits, mut near) = (Vec::new(), Vec::new(), 0usize, 0usize);
    let mut confusion = [[0usize; 5]; 5];
    for (seed, phantom, poses) in common::balanced_variants(FIRST_SEED, VARIANTS, PER_LABEL) {
        for (i, p) in poses.iter().enumerate() {
            let frame = renderer.render(
                &phantom,
                Pose::new(p.x_m, p.y_m),
                p.force_n,
                seed * 1000 + i as u64,
            );
            let s = model
                .score_pixels(&frame.pixels, frame.width, frame.height)
                .unwrap();
            let predicted = 1 + s
                .probs
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .unwrap()
                .0 as u8;
            let want = label(p.q);
            confusion[usize::from(want - 1)][usize::from(predicted - 1)] += 1;
            hits += usize::from(predicted == want);
            near += usize::from(predicted.abs_diff(want) <= 1);
            q.push(s.q);
            truth.push(p.q);
            q_s.push(
                segmentation
                    .segment(&frame.pixels, frame.width, frame.height)
                    .unwrap()
                    .q,
            );
        }
    }
    let n = q.len() as f64;
    let accuracy = hits as f64 / n;
    let rho = spearman(&q, &truth);
    println!(
        "fresh set: {} frames, label accuracy {accuracy:.3}, within one class {:.3}, Spearman(q, q*) {rho:.3}",
        q.len(),
        near as f64 / n
    );
    let rho_s = spearman(&q_s, &truth);
    println!("confusion (rows true label 1..5, columns predicted): {confusion:?}");
    println!("the segmentation baseline on the same frames: Spearman(q_S, q*) {rho_s:.3}");
    assert!(
        accuracy >= MIN_ACCURACY,
        "accuracy {accuracy:.3} < {MIN_ACCURACY}"
    );
    assert!(rho >= MIN_SPEARMAN, "Spearman {rho:.3} < {MIN_SPEARMAN}");
    assert!(
        rho > rho_s,
        "the learned q_E ({rho:.3}) must rank frames better than q_S ({rho_s:.3})"
    );
}
