//! Ground truth: the true image quality q*(x, y, f) in [0, 1], its maps and its optimum.
//!
//! This module owns the quality model, scored on the scene of [`crate::scene`] (compression,
//! coupling, deformation and the cross-sections in the imaging plane, the x-z plane through the
//! probe). For the bladder's cross-section:
//!
//! ```text
//! q_b = T * D * V * S * I * C * A * (1 - O)
//! ```
//!
//! - `T` two-way transmission through the probe face and the gel interfaces (loss of contact at
//!   low force, air between layers), `D` the deformation factor (high force);
//! - `V = sigmoid((snr_budget - path_loss) / 6 dB)`, the echo from the posterior wall above the
//!   noise floor, with the two-way attenuation of the (compressed) gel and tissue above it;
//! - `S = 1 - (1 - rho^2)^2`, how much of the bladder the plane shows (`rho` = 1 through the
//!   middle; grazing cuts are small, oblique and blurred);
//! - `I` the fraction of the cross-section inside the field of view (the sector, narrowed by a
//!   poorly coupled face, and the imaging depth), `C = 1 - 0.35 u_c^2` a mild preference for a
//!   centred bladder (`u_c` its centre in beam coordinates, -1..1 across the fan);
//! - `A = 1 - exp(-area / 2 cm^2)`, a tiny cross-section is worth little whatever its shape;
//! - `O` the fraction of its beams hidden behind a shadowing distractor above it.
//!
//! Each distractor scores the same way without `D` and `O`, scaled by its `resemblance`, and the
//! total is `q* = 1 - (1 - q_b) * prod (1 - q_d)`: a distractor alone gives a local maximum well
//! below the bladder's. With the default contact calibration the best force is 14, 16 and 18 N
//! for 0, 1 and 2 gel layers of 10 mm (the paper's P0, P1, P2).

use crate::phantom::Phantom;
use crate::scene::{Beams, Scene, Section};

/// Force range of the search space (the paper's and the planner's), N.
pub const FORCE_RANGE_N: (f64, f64) = (8.0, 20.0);

/// Reference cross-section area for the size term `A`, m^2 (2 cm^2).
const AREA_REF_M2: f64 = 2e-4;
/// Width of the visibility sigmoid, dB.
const SNR_WIDTH_DB: f64 = 6.0;
/// Strength of the centring preference.
const CENTERING: f64 = 0.25;
/// Linear share of the section term `S = 1 - k Q - (1 - k) Q^2`, `Q = 1 - rho^2`: gives the
/// optimum a definite peak at the bladder's middle.
const SECTION_LINEAR: f64 = 0.3;

/// The factors of q* at one pose, for explanations and tests.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QualityBreakdown {
    /// q* itself.
    pub q: f64,
    /// The bladder's score `q_b`.
    pub bladder: f64,
    /// The best distractor score `q_d`.
    pub distractor: f64,
    /// Two-way interface transmission `T`.
    pub transmission: f64,
    /// Deformation factor `D`.
    pub deformation: f64,
    /// Visibility above the noise floor `V` of the bladder (0 when not cut).
    pub visibility: f64,
    /// Section term `S` (0 when not cut).
    pub section: f64,
    /// In-view fraction `I` (0 when not cut).
    pub in_view: f64,
    /// Centring term `C`.
    pub centering: f64,
    /// Occluded fraction `O`.
    pub occlusion: f64,
}

/// True image quality q* in [0, 1] of a probe at region (x, y) m pressing with `force_n` N.
/// Non-finite inputs score 0. Pure and allocation-free (about 0.15 us on this project's VMs).
pub fn q_star(phantom: &Phantom, x_m: f64, y_m: f64, force_n: f64) -> f64 {
    breakdown(phantom, x_m, y_m, force_n).q
}

/// q* with its factors.
pub fn breakdown(phantom: &Phantom, x_m: f64, y_m: f64, force_n: f64) -> QualityBreakdown {
    if !(x_m.is_finite() && y_m.is_finite() && force_n.is_finite()) {
        return QualityBreakdown::default();
    }
    quality_of_scene(phantom, &Scene::new(phantom, x_m, y_m, force_n))
}

/// Fraction of an ellipse (centre `c`, half-extent `hw` along one axis) between `lo` and `hi`.
#[inline]
pub(crate) fn ellipse_fraction(c: f64, hw: f64, lo: f64, hi: f64) -> f64 {
    #[inline]
    fn cdf(v: f64) -> f64 {
        let v = v.clamp(-1.0, 1.0);
        (v * (1.0 - v * v).sqrt() + v.asin()) / std::f64::consts::PI + 0.5
    }
    if hw <= 0.0 {
        return if c >= lo && c <= hi { 1.0 } else { 0.0 };
    }
    (cdf((hi - c) / hw) - cdf((lo - c) / hw)).max(0.0)
}

/// Posterior-wall visibility above the noise floor for a structure whose far side is at
/// depth `bottom` below the face.
#[inline]
fn visibility(p: &Phantom, scene: &Scene, bottom: f64) -> f64 {
    let gel = scene.gel_total();
    let tissue_cm = 100.0 * (bottom - gel).max(0.0);
    let gel_cm = 100.0 * gel;
    let a = &p.acoustics;
    let path_db =
        2.0 * (a.tissue_attenuation_db_per_cm * tissue_cm + a.gel_attenuation_db_per_cm * gel_cm);
    1.0 / (1.0 + (-(a.snr_budget_db - path_db) / SNR_WIDTH_DB).exp())
}

/// Spatial terms of a section: (S, I, C, A) and its beam extent (u_c, u_w).
#[inline]
fn section_terms(beams: &Beams, footprint: f64, sec: &Section) -> ([f64; 4], (f64, f64)) {
    let q_min = 1.0 - sec.rho * sec.rho;
    let s = 1.0 - SECTION_LINEAR * q_min - (1.0 - SECTION_LINEAR) * q_min * q_min;
    let (uc, uw) = beams.lateral_extent(sec);
    let lateral = ellipse_fraction(uc, uw, -footprint, footprint);
    let vertical = ellipse_fraction(sec.z, sec.h, 0.0, beams.depth);
    let c = (1.0 - CENTERING * uc * uc).max(0.0);
    let area = std::f64::consts::PI * sec.w * sec.h;
    let a = 1.0 - (-area / AREA_REF_M2).exp();
    ([s, lateral * vertical, c, a], (uc, uw))
}

pub(crate) fn quality_of_scene(p: &Phantom, scene: &Scene) -> QualityBreakdown {
    let mut out = QualityBreakdown {
        transmission: scene.transmission,
        deformation: scene.deformation,
        ..Default::default()
    };
    let beams = &scene.beams;
    let mut not_distractor = 1.0;
    for d in scene.distractor_sections() {
        let ([s, i, c, a], _) = section_terms(beams, scene.footprint, &d.sec);
        let v = visibility(p, scene, d.sec.z + d.sec.h);
        let qd = d.resemblance * scene.transmission * v * s * i * c * a;
        out.distractor = out.distractor.max(qd);
        not_distractor *= 1.0 - qd;
    }
    if let Some(b) = &scene.bladder {
        let ([s, i, c, a], (uc, uw)) = section_terms(beams, scene.footprint, b);
        let v = visibility(p, scene, b.z + b.h);
        let mut hidden = 0.0_f64;
        for d in scene.distractor_sections().filter(|d| d.shadowing) {
            if d.sec.z < b.z {
                let (dc, dw) = beams.lateral_extent(&d.sec);
                let overlap = ((uc + uw).min(dc + dw) - (uc - uw).max(dc - dw)).max(0.0);
                hidden = hidden.max(overlap / (2.0 * uw).max(1e-9));
            }
        }
        let occlusion = hidden.min(1.0);
        out.bladder =
            scene.transmission * scene.deformation * v * s * i * c * a * (1.0 - occlusion);
        out.visibility = v;
        out.section = s;
        out.in_view = i;
        out.centering = c;
        out.occlusion = occlusion;
    }
    out.q = (1.0 - (1.0 - out.bladder) * not_distractor).clamp(0.0, 1.0);
    out
}

/// q* on an `n x n` grid over the region at one force.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Points per axis.
    pub n: usize,
    /// The force of the map, N.
    pub force_n: f64,
    /// Grid x coordinates, m (from 0 to the region size, inclusive).
    pub x_m: Vec<f64>,
    /// Grid y coordinates, m.
    pub y_m: Vec<f64>,
    /// q* values, row-major by y: `q[iy * n + ix]`.
    pub q: Vec<f64>,
}

impl Grid {
    /// q* at grid indices (ix along x, iy along y).
    pub fn at(&self, ix: usize, iy: usize) -> f64 {
        self.q[iy * self.n + ix]
    }

    /// Largest value and its indices (ix, iy).
    pub fn max(&self) -> (f64, usize, usize) {
        let (i, q) = self
            .q
            .iter()
            .copied()
            .enumerate()
            .fold((0, f64::MIN), |b, (i, q)| if q > b.1 { (i, q) } else { b });
        (q, i % self.n, i / self.n)
    }

    /// Fraction of grid points with q* above `threshold`.
    pub fn fraction_above(&self, threshold: f64) -> f64 {
        self.q.iter().filter(|&&q| q > threshold).count() as f64 / self.q.len() as f64
    }
}

/// The ground-truth map: q* on an `n x n` grid over the region at `force_n` (the metrics use
/// `n = 31` at the best force).
pub fn truth_map(phantom: &Phantom, force_n: f64, n: usize) -> Grid {
    let n = n.max(2);
    let axis = |len: f64| -> Vec<f64> { (0..n).map(|i| len * i as f64 / (n - 1) as f64).collect() };
    let x_m = axis(phantom.region_m[0]);
    let y_m = axis(phantom.region_m[1]);
    let mut q = Vec::with_capacity(n * n);
    for &y in &y_m {
        for &x in &x_m {
            q.push(q_star(phantom, x, y, force_n));
        }
    }
    Grid {
        n,
        force_n,
        x_m,
        y_m,
        q,
    }
}

/// A pose and its true quality.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Optimum {
    /// x in region coordinates, m.
    pub x_m: f64,
    /// y in region coordinates, m.
    pub y_m: f64,
    /// Contact force, N.
    pub force_n: f64,
    /// q* there.
    pub q: f64,
}

/// The best pose over the region and [`FORCE_RANGE_N`]: a 31 x 31 x 25 grid search, then a
/// compass search from the two best distinct grid points.
pub fn optimum(phantom: &Phantom) -> Optimum {
    search(phantom, FORCE_RANGE_N)
}

/// The best (x, y) at a fixed force.
pub fn optimum_at_force(phantom: &Phantom, force_n: f64) -> Optimum {
    search(phantom, (force_n, force_n))
}

/// The local maximum of q* at a fixed force reached by climbing from (x, y): what a purely local
/// search started there would find (used to check that distractors make local maxima).
pub fn local_maximum(phantom: &Phantom, x_m: f64, y_m: f64, force_n: f64) -> Optimum {
    // Climb on a fine 1 mm lattice first (so that flat zero regions do not stall it far away),
    // then polish with the compass search.
    let start = Optimum {
        x_m,
        y_m,
        force_n,
        q: q_star(phantom, x_m, y_m, force_n),
    };
    refine(phantom, start, [0.004, 0.004, 0.0], (force_n, force_n))
}

fn search(phantom: &Phantom, force_range: (f64, f64)) -> Optimum {
    const N_XY: usize = 31;
    let n_f = if force_range.1 > force_range.0 { 25 } else { 1 };
    let (rx, ry) = (phantom.region_m[0], phantom.region_m[1]);
    let mut coarse = Vec::with_capacity(N_XY * N_XY * n_f);
    for k in 0..n_f {
        let f = if n_f == 1 {
            force_range.0
        } else {
            force_range.0 + (force_range.1 - force_range.0) * k as f64 / (n_f - 1) as f64
        };
        for j in 0..N_XY {
            for i in 0..N_XY {
                let x = rx * i as f64 / (N_XY - 1) as f64;
                let y = ry * j as f64 / (N_XY - 1) as f64;
                coarse.push(Optimum {
                    x_m: x,
                    y_m: y,
                    force_n: f,
                    q: q_star(phantom, x, y, f),
                });
            }
        }
    }
    coarse.sort_by(|a, b| b.q.total_cmp(&a.q));
    let first = coarse[0];
    let far = |o: &Optimum| {
        (o.x_m - first.x_m).abs() > 0.02 * rx.max(ry) || (o.y_m - first.y_m).abs() > 0.02
    };
    let mut best = refine(phantom, first, [rx / 60.0, ry / 60.0, 0.25], force_range);
    if let Some(second) = coarse.iter().find(|o| far(o)) {
        let other = refine(phantom, *second, [rx / 60.0, ry / 60.0, 0.25], force_range);
        if other.q > best.q {
            best = other;
        }
    }
    best
}

/// Compass (pattern) search from `start`, steps halved until below 10 um / 0.005 N.
fn refine(
    phantom: &Phantom,
    start: Optimum,
    mut step: [f64; 3],
    force_range: (f64, f64),
) -> Optimum {
    let (rx, ry) = (phantom.region_m[0], phantom.region_m[1]);
    let mut best = start;
    for _ in 0..200 {
        let mut moved = false;
        for axis in 0..3 {
            if step[axis] == 0.0 {
                continue;
            }
            for sign in [1.0, -1.0] {
                let mut c = [best.x_m, best.y_m, best.force_n];
                c[axis] += sign * step[axis];
                c[0] = c[0].clamp(0.0, rx);
                c[1] = c[1].clamp(0.0, ry);
                c[2] = c[2].clamp(force_range.0, force_range.1);
                let q = q_star(phantom, c[0], c[1], c[2]);
                if q > best.q {
                    best = Optimum {
                        x_m: c[0],
                        y_m: c[1],
                        force_n: c[2],
                        q,
                    };
                    moved = true;
                }
            }
        }
        if !moved {
            for s in &mut step {
                *s *= 0.5;
            }
            if step[0] < 1e-5 && step[1] < 1e-5 && step[2] < 0.005 {
                break;
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_fraction_is_one_inside_half_at_the_centre_line_and_zero_outside() {
        assert!((ellipse_fraction(0.0, 1.0, -2.0, 2.0) - 1.0).abs() < 1e-12);
        assert!((ellipse_fraction(0.0, 1.0, 0.0, 2.0) - 0.5).abs() < 1e-12);
        assert_eq!(ellipse_fraction(5.0, 1.0, -2.0, 2.0), 0.0);
    }
}
