//! The segmentation baseline q_S on rendered phantom frames: it rises with the true quality q*
//! and it finds the bladder where the renderer put it.

mod common;

use common::spearman;
use sono_phantom::{Phantom, Pose, RenderConfig, Renderer};
use sono_scorer::{Segmentation, SegmentationParams};

/// Phantom variants (training draws hashed seeds; these small ones are not among them).
const FIRST_SEED: u64 = 700_000;
const VARIANTS: usize = 12;

#[test]
fn q_s_correlates_positively_with_q_star_on_rendered_frames() {
    let mut renderer = Renderer::new(RenderConfig::default());
    let mut seg = Segmentation::new(SegmentationParams::default());
    let (mut qs, mut truth) = (Vec::new(), Vec::new());
    for (seed, phantom, poses) in common::balanced_variants(FIRST_SEED, VARIANTS, 4) {
        for (i, p) in poses.iter().enumerate() {
            let frame = renderer.render(
                &phantom,
                Pose::new(p.x_m, p.y_m),
                p.force_n,
                seed * 100 + i as u64,
            );
            let s = seg
                .segment(&frame.pixels, frame.width, frame.height)
                .unwrap();
            assert!((0.0..=1.0).contains(&s.q));
            qs.push(s.q);
            truth.push(p.q);
        }
    }
    let rho = spearman(&qs, &truth);
    let mean_by_label: Vec<f64> = (1..=5)
        .map(|l| {
            let v: Vec<f64> = qs
                .iter()
                .zip(&truth)
                .filter(|(_, t)| sono_phantom::label(**t) == l)
                .map(|(q, _)| *q)
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        })
        .collect();
    println!(
        "q_S vs q*: Spearman {rho:.3} over {} frames; mean q_S by label 1..5: {mean_by_label:.3?}",
        qs.len()
    );
    // Achieved 0.85 when written; a segmentation that ignores the bladder gets about 0.
    assert!(rho >= 0.7, "Spearman(q_S, q*) = {rho:.3}");
}

#[test]
fn the_segmented_region_overlaps_the_true_bladder_at_the_optimum() {
    let phantom = Phantom::load(common::repo_root().join("hil-tests/phantoms/P1.toml")).unwrap();
    let best = sono_phantom::optimum(&phantom);
    let mut renderer = Renderer::new(RenderConfig::default());
    let pose = Pose::new(best.x_m, best.y_m);
    let frame = renderer.render(&phantom, pose, best.force_n, 7);
    let truth = renderer.bladder_mask(&phantom, pose, best.force_n);
    let mut seg = Segmentation::new(SegmentationParams::default());
    let s = seg
        .segment(&frame.pixels, frame.width, frame.height)
        .unwrap();
    // Compare at working resolution: a working pixel is bladder when most of its 2 x 2 block is.
    let k = frame.width / seg.work_size();
    let n = seg.work_size();
    let (mut both, mut either) = (0usize, 0usize);
    for (i, got) in seg.bladder_mask().enumerate() {
        let (r, c) = (i / n, i % n);
        let votes = (0..k * k)
            .filter(|j| truth[(r * k + j / k) * frame.width + c * k + j % k])
            .count();
        let want = 2 * votes > k * k;
        both += usize::from(got && want);
        either += usize::from(got || want);
    }
    let iou = both as f64 / either as f64;
    println!(
        "P1 optimum: q_S {:.3}, area {} px, IoU with the true bladder {iou:.3}",
        s.q, s.area_px
    );
    assert!(iou > 0.6, "IoU {iou:.3}");
    assert!(s.q > 0.8, "q_S at the optimum {:.3}", s.q);
}
