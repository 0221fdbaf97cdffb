//! The shipped model `models/usqnet.onnx`: tract reproduces PyTorch's logits, and the model
//! grades a fresh rendered set (phantom variants and seeds never used in training) well.
//! Skipped, with the reason printed, only while the model is not in `models/` yet.

mod common;

use common::{real_model, repo_root, spearman};
use serde::Deserialize;
use sono_phantom::{Pose, RenderConfig, Renderer, label};
use sono_scorer::Model;

/// Phantom variants and render seeds of the fresh set: consecutive small seeds from here, never
/// drawn by `sono-hil dataset` (which mixes its seeds through a hash).
const FIRST_SEED: u64 = 910_000;
const VARIANTS: usize = 20;
/// Poses per label and variant (5 labels x 3 x 20 variants = 300 frames).
const PER_LABEL: usize = 3;
/// Thresholds a broken model fails; set from what the shipped model achieves, minus a margin.
const MIN_ACCURACY: f64 = 0.6;
const MIN_SPEARMAN: f64 = 0.8;

#[derive(Deserialize)]
struct Reference {
    inputs: Vec<Vec<f32>>,
    logits: Vec<Vec<f32>>,
}

#[test]
fn tract_reproduces_the_pytorch_logits_of_the_reference_inputs() {
    let Some(path) = real_model("tract_reproduces_the_pytorch_logits_of_the_reference_inputs")
    else {
        return;
    };
    let reference: Reference = serde_json::from_str(
        &std::fs::read_to_string(repo_root().join("models/usqnet-reference.json")).unwrap(),
    )
    .unwrap();
    assert!(!reference.inputs.is_empty());
    assert_eq!(reference.inputs.len(), reference.logits.len());
    let mut model = Model::load(&path, 1).unwrap();
    let mut worst = 0.0f32;
    for (input, want) in reference.inputs.iter().zip(&reference.logits) {
        let got = model.logits_of_input(input).unwrap();
        for (g, w) in got.iter().zip(want) {
            worst = worst.max((g - w).abs());
        }
    }
    println!(
        "parity: {} reference inputs, worst |tract - PyTorch| logit difference {worst:.2e}",
        reference.inputs.len()
    );
    assert!(worst <= 1e-4, "worst logit difference {worst:e}");
}

#[test]
fn the_model_grades_a_fresh_rendered_set() {
    let Some(path) = real_model("the_model_grades_a_fresh_rendered_set") else {
        return;
    };
    let mut model = Model::load(&path, 1).unwrap();
    let mut renderer = Renderer::new(RenderConfig::default());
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
    println!("confusion (rows true label 1..5, columns predicted): {confusion:?}");
    assert!(
        accuracy >= MIN_ACCURACY,
        "accuracy {accuracy:.3} < {MIN_ACCURACY}"
    );
    assert!(rho >= MIN_SPEARMAN, "Spearman {rho:.3} < {MIN_SPEARMAN}");
}
