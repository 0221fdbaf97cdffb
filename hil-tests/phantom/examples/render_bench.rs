//! Measures the render time of 256 x 256 frames on one core: median and p99 over frames at
//! random poses and forces on P1, with a reused [`Renderer`] and with the one-shot
//! [`render`](sono_phantom::render()) (which also builds the scan-conversion table), plus the
//! cost of one q* evaluation and of `optimum()`.
//!
//! `cargo run -p sono-phantom --release --example render_bench [FRAMES]`

use std::hint::black_box;
use std::time::Instant;

use sono_phantom::{Phantom, Pose, RenderConfig, Renderer, q_star, render};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

fn main() {
    let frames: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(500);
    let p = Phantom::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../phantoms/P1.toml"))
        .expect("P1 loads");
    let config = RenderConfig::default();
    let poses: Vec<(Pose, f64)> = (0..frames)
        .map(|i| {
            let t = i as f64 / frames as f64;
            (
                Pose::new(0.02 + 0.11 * t, 0.04 + 0.07 * (7.0 * t).fract()),
                8.0 + 12.0 * (3.0 * t).fract(),
            )
        })
        .collect();

    let mut renderer = Renderer::new(config.clone());
    renderer.render(&p, poses[0].0, poses[0].1, 0); // warm-up: builds the table
    let mut reused = Vec::with_capacity(frames);
    for (i, &(pose, f)) in poses.iter().enumerate() {
        let t0 = Instant::now();
        black_box(renderer.render(&p, pose, f, i as u64));
        reused.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let mut one_shot = Vec::with_capacity(frames);
    for (i, &(pose, f)) in poses.iter().enumerate().take(frames / 4 + 1) {
        let t0 = Instant::now();
        black_box(render(&p, pose, f, &config, i as u64));
        one_shot.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let n_q = 200_000;
    let t0 = Instant::now();
    let mut acc = 0.0;
    for i in 0..n_q {
        let t = i as f64 / n_q as f64;
        acc += q_star(
            &p,
            0.15 * t,
            0.15 * (13.0 * t).fract(),
            8.0 + 12.0 * (5.0 * t).fract(),
        );
    }
    black_box(acc);
    let q_ns = t0.elapsed().as_secs_f64() * 1e9 / n_q as f64;

    let t0 = Instant::now();
    black_box(sono_phantom::optimum(&p));
    let optimum_ms = t0.elapsed().as_secs_f64() * 1e3;

    reused.sort_by(f64::total_cmp);
    one_shot.sort_by(f64::total_cmp);
    println!(
        "{}x{} frames, {} beams x {} samples, one thread",
        config.width, config.height, config.beams, config.samples
    );
    println!(
        "Renderer::render (reused), {} frames: median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        reused.len(),
        percentile(&reused, 0.5),
        percentile(&reused, 0.99),
        reused[reused.len() - 1]
    );
    println!(
        "render() one-shot, {} frames: median {:.2} ms, p99 {:.2} ms",
        one_shot.len(),
        percentile(&one_shot, 0.5),
        percentile(&one_shot, 0.99)
    );
    println!("q_star: {q_ns:.0} ns per evaluation; optimum(): {optimum_ms:.1} ms");
}
