//! Rendering: deterministic for a seed, configurable size, dark without contact, and a
//! measurable image statistic (bladder contrast times visible size) that rises with q*.

use std::path::Path;

use sono_phantom::{Phantom, Pose, RenderConfig, Renderer, optimum, q_star, render};

fn shipped(name: &str) -> Phantom {
    Phantom::load(Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../phantoms/{name}.toml")))
        .expect("shipped phantom loads")
}

/// Bladder visibility of a frame: (mean grey of a 12-pixel ring around the true bladder mask
/// minus mean grey inside it) / 255, times the mask's size relative to `full` pixels. Zero when
/// the plane shows no bladder.
fn visibility(
    renderer: &mut Renderer,
    p: &Phantom,
    pose: Pose,
    f: f64,
    seed: u64,
    full: usize,
) -> f64 {
    let frame = renderer.render(p, pose, f, seed);
    let mask = renderer.bladder_mask(p, pose, f);
    let (w, h) = (frame.width, frame.height);
    let inside: Vec<usize> = (0..w * h).filter(|&i| mask[i]).collect();
    if inside.len() < 10 {
        return 0.0;
    }
    // Ring: pixels within 12 px (box) of the mask but outside it, inside the image sector.
    let r = 12i64;
    let mut near = vec![false; w * h];
    for &i in &inside {
        let (x, y) = ((i % w) as i64, (i / w) as i64);
        for yy in (y - r).max(0)..=(y + r).min(h as i64 - 1) {
            for xx in [(x - r).max(0), (x + r).min(w as i64 - 1)] {
                near[yy as usize * w + xx as usize] = true;
            }
        }
        for xx in (x - r).max(0)..=(x + r).min(w as i64 - 1) {
            for yy in [(y - r).max(0), (y + r).min(h as i64 - 1)] {
                near[yy as usize * w + xx as usize] = true;
            }
        }
    }
    let ring: Vec<f64> = (0..w * h)
        .filter(|&i| near[i] && !mask[i] && frame.pixels[i] > 0)
        .map(|i| f64::from(frame.pixels[i]))
        .collect();
    if ring.is_empty() {
        return 0.0;
    }
    let mean_in = inside
        .iter()
        .map(|&i| f64::from(frame.pixels[i]))
        .sum::<f64>()
        / inside.len() as f64;
    let mean_ring = ring.iter().sum::<f64>() / ring.len() as f64;
    ((mean_ring - mean_in) / 255.0).max(0.0) * (inside.len() as f64 / full as f64).min(1.0)
}

fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    for (rank, &i) in idx.iter().enumerate() {
        r[i] = rank as f64;
    }
    r
}

fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[test]
fn rendering_is_deterministic_for_a_seed_and_varies_with_it() {
    let p = shipped("P1");
    let cfg = RenderConfig::default();
    let pose = Pose::new(0.08, 0.075);
    let a = render(&p, pose, 16.0, &cfg, 42);
    let b = render(&p, pose, 16.0, &cfg, 42);
    let c = render(&p, pose, 16.0, &cfg, 43);
    assert_eq!(a, b);
    assert_ne!(a.pixels, c.pixels);
    // A reused renderer gives the same frame as a fresh one.
    let mut r = Renderer::new(cfg);
    r.render(&p, Pose::new(0.02, 0.02), 9.0, 1);
    assert_eq!(r.render(&p, pose, 16.0, 42), a);
}

#[test]
fn frame_size_is_configurable() {
    let p = shipped("P0");
    let cfg = RenderConfig {
        width: 160,
        height: 120,
        ..RenderConfig::default()
    };
    let f = render(&p, Pose::new(0.08, 0.075), 14.0, &cfg, 0);
    assert_eq!((f.width, f.height, f.pixels.len()), (160, 120, 160 * 120));
    assert!(f.pixel_spacing_m > 0.0);
}

#[test]
fn frame_goes_dark_without_contact() {
    let p = shipped("P1");
    let cfg = RenderConfig::default();
    let best = optimum(&p);
    let pose = Pose::new(best.x_m, best.y_m);
    let good = render(&p, pose, best.force_n, &cfg, 5);
    let lost = render(&p, pose, 2.0, &cfg, 5);
    assert!(
        lost.mean() < 0.5 * good.mean(),
        "{} vs {}",
        lost.mean(),
        good.mean()
    );
}

#[test]
fn bladder_visibility_in_the_image_rises_with_true_quality() {
    for name in ["P0", "P1", "P2"] {
        let p = shipped(name);
        let best = optimum(&p);
        let mut r = Renderer::new(RenderConfig::default());
        let full = r
            .bladder_mask(&p, Pose::new(best.x_m, best.y_m), best.force_n)
            .iter()
            .filter(|&&m| m)
            .count();
        let (mut qs, mut vs) = (Vec::new(), Vec::new());
        // Poses around the bladder at forces across the range: every way of losing quality.
        for i in 0..120u64 {
            let t = i as f64 / 120.0;
            let x = best.x_m + 0.06 * ((7.0 * t).fract() - 0.5) * 2.0;
            let y = best.y_m + 0.035 * ((11.0 * t).fract() - 0.5) * 2.0;
            let f = 6.0 + 16.0 * (3.0 * t).fract();
            qs.push(q_star(&p, x, y, f));
            vs.push(visibility(&mut r, &p, Pose::new(x, y), f, i, full));
        }
        let rho = spearman(&qs, &vs);
        println!("{name}: Spearman(q*, visibility) = {rho:.3}");
        assert!(rho > 0.8, "{name}: Spearman(q*, visibility) = {rho:.3}");
        // Binned means increase from q* < 0.2 through q* > 0.8.
        let bins = [(0.0, 0.2), (0.2, 0.5), (0.5, 0.8), (0.8, 1.01)];
        let means: Vec<f64> = bins
            .iter()
            .map(|&(lo, hi)| {
                let v: Vec<f64> = qs
                    .iter()
                    .zip(&vs)
                    .filter(|(q, _)| **q >= lo && **q < hi)
                    .map(|(_, v)| *v)
                    .collect();
                assert!(!v.is_empty(), "{name}: no pose with q* in [{lo}, {hi})");
                v.iter().sum::<f64>() / v.len() as f64
            })
            .collect();
        println!("{name}: visibility by q* bin {means:.3?}");
        assert!(
            means.windows(2).all(|w| w[0] < w[1]),
            "{name}: binned visibility {means:?}"
        );
    }
}

#[test]
fn a_q09_frame_shows_the_bladder_much_better_than_a_q03_frame() {
    let p = shipped("P1");
    let best = optimum(&p);
    let mut r = Renderer::new(RenderConfig::default());
    let full = r
        .bladder_mask(&p, Pose::new(best.x_m, best.y_m), best.force_n)
        .iter()
        .filter(|&&m| m)
        .count();
    // Find q* = 0.9 and q* = 0.3 by lowering the force at the best (x, y).
    let at = |target: f64| {
        let (mut lo, mut hi) = (2.0, best.force_n);
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if q_star(&p, best.x_m, best.y_m, mid) > target {
                hi = mid
            } else {
                lo = mid
            }
        }
        hi
    };
    let pose = Pose::new(best.x_m, best.y_m);
    let v9 = visibility(&mut r, &p, pose, at(0.9), 3, full);
    let v3 = visibility(&mut r, &p, pose, at(0.3), 3, full);
    assert!(
        v9 > 2.0 * v3,
        "visibility {v9:.3} at q* 0.9 vs {v3:.3} at q* 0.3"
    );
}

#[test]
fn mask_is_empty_when_the_plane_misses_the_bladder() {
    let p = shipped("P1");
    let mut r = Renderer::new(RenderConfig::default());
    assert!(
        !r.bladder_mask(&p, Pose::new(0.08, 0.14), 16.0)
            .iter()
            .any(|&m| m)
    );
    assert!(
        r.bladder_mask(&p, Pose::new(0.08, 0.075), 16.0)
            .iter()
            .any(|&m| m)
    );
}

#[test]
fn frame_saves_as_a_readable_png() {
    let p = shipped("P2");
    let f = render(
        &p,
        Pose::new(0.08, 0.075),
        18.0,
        &RenderConfig::default(),
        9,
    );
    let path = std::env::temp_dir().join(format!("sono-phantom-test-{}.png", std::process::id()));
    f.save_png(&path).expect("png written");
    let img = image::open(&path).expect("png decodes").to_luma8();
    std::fs::remove_file(&path).ok();
    assert_eq!(
        (img.width() as usize, img.height() as usize),
        (f.width, f.height)
    );
    assert_eq!(img.as_raw(), &f.pixels);
}

#[test]
fn linear_probe_renders_and_scores() {
    let mut p = shipped("P0");
    p.probe.kind = sono_phantom::ProbeKind::Linear;
    p.validate().unwrap();
    let f = render(
        &p,
        Pose::new(0.08, 0.075),
        14.0,
        &RenderConfig::default(),
        1,
    );
    assert!(f.mean() > 10.0);
    assert!(q_star(&p, 0.08, 0.075, 14.0) > 0.3);
}
