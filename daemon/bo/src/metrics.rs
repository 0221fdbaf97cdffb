//! The paper's Table II metrics, exactly as defined in DESIGN.md "Metrics", and the quality map
//! they compare.
//!
//! - GT map: the true quality `q*` on a uniform 31 x 31 grid over (x, y) at the best force `f*`;
//!   estimated map: the planner's posterior mean on the same grid ([`QualityMap`]).
//! - `D_n = sum_{i=1..n} |g_(i) - a_(i)|`, `g_(i)` the i-th largest GT-map value, `a_(i)` the
//!   i-th largest true quality among the acquired poses ([`d_n`]). **Fewer than n acquired
//!   poses**: the missing `a_(i)` count as quality 0 (as if the scan had acquired useless
//!   images), so a short scan is never rewarded for acquiring less. A GT map with fewer than `n`
//!   cells is an error.
//! - Top quality: the largest true quality among the acquired poses ([`top_quality`]).
//! - ZNCC between two maps of the same shape ([`zncc`]).
//! - Position accuracy `100 (1 - |xy_ret - xy*| / 0.15 m)` and force accuracy
//!   `100 (1 - |f_ret - f*| / f*)` ([`position_accuracy`], [`force_accuracy`]); they go negative
//!   for errors larger than the scale, and are not clipped.
//! - Evaluations needed to first acquire `q* >= 0.9` (1-based; `None` if never)
//!   ([`evaluations_to_quality`]).

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::space::{Pose, Region};

/// The length scale of the position accuracy, metres (the side of the paper's region A).
pub const POSITION_SCALE_M: f64 = 0.15;

/// The quality the "evaluations to target" metric waits for.
pub const TARGET_QUALITY: f64 = 0.9;

/// The grid size of the maps (31 x 31).
pub const MAP_RESOLUTION: usize = 31;

/// Errors of the metrics.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MetricsError {
    /// The two maps differ in size.
    #[error("maps differ in size: {a} vs {b} values")]
    SizeMismatch {
        /// Values in the first map.
        a: usize,
        /// Values in the second map.
        b: usize,
    },
    /// A map is constant, so ZNCC is undefined.
    #[error("a map is constant: ZNCC undefined")]
    ConstantMap,
    /// The GT map has fewer cells than `n`.
    #[error("the GT map has {cells} cells, fewer than n = {n}")]
    MapTooSmall {
        /// Cells in the map.
        cells: usize,
        /// The n asked for.
        n: usize,
    },
}

/// A quality map on a uniform grid over (x, y) at one force.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QualityMap {
    /// The force of the map, newtons.
    pub force_n: f64,
    /// Grid x coordinates, metres, ascending, both bounds included.
    pub xs_m: Vec<f64>,
    /// Grid y coordinates, metres, ascending, both bounds included.
    pub ys_m: Vec<f64>,
    /// Values row by row: `values[j * xs_m.len() + i]` is the quality at `(xs_m[i], ys_m[j])`.
    pub values: Vec<f64>,
}

impl QualityMap {
    /// Samples `f` on a `resolution x resolution` grid over the region's (x, y) at `force_n`
    /// (`resolution >= 2`; both bounds are grid lines).
    pub fn from_fn(
        region: &Region,
        force_n: f64,
        resolution: usize,
        mut f: impl FnMut(&Pose) -> f64,
    ) -> Self {
        let res = resolution.max(2);
        let axis = |lo: f64, hi: f64| -> Vec<f64> {
            (0..res)
                .map(|i| lo + (hi - lo) * i as f64 / (res - 1) as f64)
                .collect()
        };
        let xs_m = axis(region.x_m.lo, region.x_m.hi);
        let ys_m = axis(region.y_m.lo, region.y_m.hi);
        let mut values = Vec::with_capacity(res * res);
        for &y in &ys_m {
            for &x in &xs_m {
                values.push(f(&Pose::new(x, y, force_n)));
            }
        }
        Self {
            force_n,
            xs_m,
            ys_m,
            values,
        }
    }

    /// The value at grid cell `(i, j)` (x index, y index).
    pub fn at(&self, i: usize, j: usize) -> f64 {
        self.values[j * self.xs_m.len() + i]
    }
}

fn sorted_desc(v: &[f64]) -> Vec<f64> {
    let mut s = v.to_vec();
    s.sort_by(|a, b| b.total_cmp(a));
    s
}

/// `D_n` between the GT map values and the true qualities of the acquired poses (missing
/// acquisitions count as quality 0; see the module doc).
pub fn d_n(gt_map: &[f64], acquired_true: &[f64], n: usize) -> Result<f64, MetricsError> {
    if gt_map.len() < n {
        return Err(MetricsError::MapTooSmall {
            cells: gt_map.len(),
            n,
        });
    }
    let g = sorted_desc(gt_map);
    let a = sorted_desc(acquired_true);
    Ok((0..n)
        .map(|i| (g[i] - a.get(i).copied().unwrap_or(0.0)).abs())
        .sum())
}

/// The largest true quality among the acquired poses (`None` if none).
pub fn top_quality(acquired_true: &[f64]) -> Option<f64> {
    acquired_true.iter().copied().max_by(f64::total_cmp)
}

/// Zero-normalised cross-correlation of two equally sized maps, in `[-1, 1]`.
pub fn zncc(a: &[f64], b: &[f64]) -> Result<f64, MetricsError> {
    if a.len() != b.len() || a.is_empty() {
        return Err(MetricsError::SizeMismatch {
            a: a.len(),
            b: b.len(),
        });
    }
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return Err(MetricsError::ConstantMap);
    }
    Ok(sab / (saa * sbb).sqrt())
}

/// `100 (1 - |xy_ret - xy*| / 0.15 m)`.
pub fn position_accuracy(returned: &Pose, optimum: &Pose) -> f64 {
    let d = (returned.x_m - optimum.x_m).hypot(returned.y_m - optimum.y_m);
    100.0 * (1.0 - d / POSITION_SCALE_M)
}

/// `100 (1 - |f_ret - f*| / f*)`.
pub fn force_accuracy(returned: &Pose, optimum: &Pose) -> f64 {
    100.0 * (1.0 - (returned.force_n - optimum.force_n).abs() / optimum.force_n)
}

/// The 1-based number of evaluations until the first true quality `>= threshold`, in acquisition
/// order; `None` if never.
pub fn evaluations_to_quality(acquired_true_in_order: &[f64], threshold: f64) -> Option<usize> {
    acquired_true_in_order
        .iter()
        .position(|&q| q >= threshold)
        .map(|i| i + 1)
}

/// One row of Table II for one scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanMetrics {
    /// `D_1, D_5, D_10, D_20`.
    pub d: [f64; 4],
    /// Largest true quality among acquired poses.
    pub top_quality: f64,
    /// True quality of the pose the scan returned as best.
    pub returned_quality: f64,
    /// ZNCC between the GT map and the estimated map.
    pub zncc: f64,
    /// Position accuracy, percent.
    pub position_accuracy: f64,
    /// Force accuracy, percent.
    pub force_accuracy: f64,
    /// Evaluations to the first `q* >= 0.9`.
    pub evaluations_to_target: Option<usize>,
}

impl ScanMetrics {
    /// All metrics of one scan: the GT and estimated maps, the true qualities of the acquired
    /// poses in acquisition order, the returned pose with its true quality, and the optimum.
    pub fn compute(
        gt_map: &QualityMap,
        estimated_map: &QualityMap,
        acquired_true_in_order: &[f64],
        returned: (&Pose, f64),
        optimum: &Pose,
    ) -> Result<Self, MetricsError> {
        let mut d = [0.0; 4];
        for (slot, n) in d.iter_mut().zip([1, 5, 10, 20]) {
            *slot = d_n(&gt_map.values, acquired_true_in_order, n)?;
        }
        Ok(Self {
            d,
            top_quality: top_quality(acquired_true_in_order).unwrap_or(0.0),
            returned_quality: returned.1,
            zncc: zncc(&gt_map.values, &estimated_map.values)?,
            position_accuracy: position_accuracy(returned.0, optimum),
            force_accuracy: force_accuracy(returned.0, optimum),
            evaluations_to_target: evaluations_to_quality(acquired_true_in_order, TARGET_QUALITY),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d_n_sums_sorted_differences_on_a_tiny_map() {
        let gt = [0.1, 0.9, 0.5, 0.7];
        let acquired = [0.6, 0.8];
        // g sorted: 0.9 0.7 0.5 0.1; a sorted: 0.8 0.6.
        assert!((d_n(&gt, &acquired, 1).unwrap() - 0.1).abs() < 1e-12);
        assert!((d_n(&gt, &acquired, 2).unwrap() - 0.2).abs() < 1e-12);
        // Missing acquisitions count as 0: 0.1 + 0.1 + 0.5 + 0.1.
        assert!((d_n(&gt, &acquired, 4).unwrap() - 0.8).abs() < 1e-12);
        assert!(d_n(&gt, &acquired, 5).is_err());
    }

    #[test]
    fn zncc_is_one_for_affine_copies_and_minus_one_for_negatives() {
        let a = [0.0, 1.0, 2.0, 5.0];
        let b: Vec<f64> = a.iter().map(|v| 3.0 * v + 1.0).collect();
        let c: Vec<f64> = a.iter().map(|v| -v).collect();
        assert!((zncc(&a, &b).unwrap() - 1.0).abs() < 1e-12);
        assert!((zncc(&a, &c).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(zncc(&a, &[1.0; 4]), Err(MetricsError::ConstantMap));
        assert!(zncc(&a, &[1.0]).is_err());
        // Hand-computed: a = [1, 2, 3], b = [1, 3, 2], both of mean 2:
        // sab = (-1)(-1) + (0)(1) + (1)(0) = 1, saa = sbb = 2, ZNCC = 1 / 2.
        assert!((zncc(&[1.0, 2.0, 3.0], &[1.0, 3.0, 2.0]).unwrap() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn accuracies_and_evaluation_counts_follow_the_definitions() {
        let opt = Pose::new(0.07, 0.08, 14.0);
        let ret = Pose::new(0.07 + 0.009, 0.08 + 0.012, 14.7);
        assert!((position_accuracy(&ret, &opt) - 90.0).abs() < 1e-9);
        assert!((force_accuracy(&ret, &opt) - 95.0).abs() < 1e-9);
        assert_eq!(
            evaluations_to_quality(&[0.2, 0.85, 0.9, 0.95], 0.9),
            Some(3)
        );
        assert_eq!(evaluations_to_quality(&[0.2, 0.85], 0.9), None);
        assert_eq!(top_quality(&[0.2, 0.85]), Some(0.85));
        assert_eq!(top_quality(&[]), None);
    }

    #[test]
    fn map_grid_includes_both_bounds_and_is_row_major_in_y() {
        let region = crate::SearchSpace::paper_region();
        let m = QualityMap::from_fn(&region, 14.0, MAP_RESOLUTION, |p| p.x_m + 10.0 * p.y_m);
        assert_eq!(m.values.len(), 961);
        assert_eq!(m.xs_m[30], 0.15);
        assert!((m.at(30, 0) - 0.15).abs() < 1e-12);
        assert!((m.at(0, 30) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn scan_metrics_combine_the_parts() {
        let region = crate::SearchSpace::paper_region();
        let gt = QualityMap::from_fn(&region, 14.0, 5, |p| 1.0 - p.x_m);
        let est = QualityMap::from_fn(&region, 14.0, 5, |p| 0.5 - 2.0 * p.x_m);
        let opt = Pose::new(0.0, 0.0, 14.0);
        let m = ScanMetrics::compute(&gt, &est, &[0.5, 1.0], (&opt, 1.0), &opt).unwrap();
        assert!((m.zncc - 1.0).abs() < 1e-12);
        assert_eq!(m.d[0], 0.0);
        assert_eq!(m.evaluations_to_target, Some(2));
        assert_eq!(m.position_accuracy, 100.0);
    }
}
