//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// A checked-in tiny fixture (not a trained model).
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Where the shipped model files are: `models/` of the repository, or `SONO_SCORER_MODELS`
/// (to test a candidate model before it is shipped).
pub fn models_dir() -> PathBuf {
    std::env::var_os("SONO_SCORER_MODELS").map_or_else(|| repo_root().join("models"), PathBuf::from)
}

/// The shipped model `models/usqnet.onnx` (it is in git: a missing file is a failure, not a
/// reason to skip).
pub fn real_model() -> PathBuf {
    let path = models_dir().join("usqnet.onnx");
    assert!(
        path.exists(),
        "{} is missing: the shipped model is part of the repository",
        path.display()
    );
    path
}

/// A fresh private directory for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sono-scorer-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Ranks with ties averaged (1-based).
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for k in i..=j {
            r[idx[k]] = avg;
        }
        i = j + 1;
    }
    r
}

/// Pearson correlation.
pub fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt()
}

/// Spearman rank correlation.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    pearson(&ranks(a), &ranks(b))
}

/// `count` phantom variants from seed `first` on whose labels can be balanced with
/// `per_label` poses each (the others are skipped, as the training set's generator does),
/// with their poses.
pub fn balanced_variants(
    first: u64,
    count: usize,
    per_label: usize,
) -> Vec<(u64, sono_phantom::Phantom, Vec<sono_phantom::LabelledPose>)> {
    let mut out = Vec::with_capacity(count);
    let mut seed = first;
    while out.len() < count {
        let phantom = sono_phantom::Phantom::random_variant(seed);
        if let Ok(poses) =
            sono_phantom::balanced_dataset(&phantom, per_label, sono_phantom::FORCE_RANGE_N, seed)
        {
            out.push((seed, phantom, poses));
        }
        seed += 1;
        assert!(
            seed < first + 10 * count as u64 + 100,
            "too few balanced variants"
        );
    }
    out
}
