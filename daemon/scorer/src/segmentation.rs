//! The segmentation baseline q_S (Goel et al.): how much of the image a classical segmentation
//! calls bladder, relative to a reference area.
//!
//! The frame is area-resampled to a small square working image (which also averages the
//! speckle down), then:
//!
//! 1. **Imaged sector.** Per row, the span between the first and last non-black pixel, shrunk by
//!    a margin: outside the fan the scanner shows pure black, and so does the bladder's fluid,
//!    so the sector must be found from its edges, not from the grey levels inside.
//! 2. **Smoothing** with a small box filter (residual speckle).
//! 3. **Otsu threshold** over the sector's grey-level histogram: dark (fluid) vs bright (tissue).
//! 4. **Morphology** on the dark mask: opening removes speckle-sized dark specks, closing fills
//!    small bright holes inside the bladder.
//! 5. **Largest dark connected component** (4-connected) whose centroid lies in the expected
//!    depth band (below the probe face and gel, above the bottom of the sector) and that is
//!    clearly darker than the tissue around it (a contrast test, so that the dark half of plain
//!    speckle does not count as bladder).
//! 6. `q_S = min(1, area / reference area)`.
//!
//! Pure: a function of the pixels and the parameters. All buffers live in [`Segmentation`] and
//! are reused; only a change of working size allocates.

use crate::model::{ScoreError, check_image};
use crate::resize::AreaResize;

/// Parameters of the classical segmentation. [`Default`] is calibrated on the HIL phantoms'
/// 256 x 256 frames: the reference area (5.5 % of the working image) is a little below the
/// bladder's segmented cross-section at P1's optimum (6.6 %), so that views that good score 1.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentationParams {
    /// Side of the square working image, pixels (default 128).
    pub work_size: usize,
    /// Box-filter radius at working resolution, pixels (default 1).
    pub smooth_radius: usize,
    /// Opening radius (square element), pixels (default 1).
    pub open_radius: usize,
    /// Closing radius (square element), pixels (default 2).
    pub close_radius: usize,
    /// Pixels dropped at each side of the imaged sector (default 2).
    pub edge_margin_px: usize,
    /// Depth band for the component's centroid, as fractions of the imaged rows from the
    /// first to the last (default [0.12, 0.95]).
    pub depth_band: [f64; 2],
    /// Smallest accepted contrast `1 - mean(component) / mean(tissue)` (default 0.5).
    pub min_contrast: f64,
    /// Area that scores 1, as a fraction of the working image (default 0.055).
    pub reference_area_fraction: f64,
}

impl Default for SegmentationParams {
    fn default() -> Self {
        Self {
            work_size: 128,
            smooth_radius: 1,
            open_radius: 1,
            close_radius: 2,
            edge_margin_px: 2,
            depth_band: [0.12, 0.95],
            min_contrast: 0.5,
            reference_area_fraction: 0.055,
        }
    }
}

/// What the segmentation found in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segmented {
    /// q_S in [0, 1].
    pub q: f64,
    /// Area of the chosen component, working pixels (0 when none qualified).
    pub area_px: usize,
    /// Otsu threshold, grey level.
    pub threshold: f32,
    /// Contrast of the chosen component (0 when none).
    pub contrast: f64,
}

/// One connected dark component's statistics.
#[derive(Clone, Copy, Debug, Default)]
struct Component {
    area: usize,
    row_sum: usize,
    grey_sum: f64,
}

/// The q_S scorer with its reusable buffers.
#[derive(Clone, Debug)]
pub struct Segmentation {
    params: SegmentationParams,
    resize: AreaResize,
    grey: Vec<f32>,
    smooth: Vec<f32>,
    tmp: Vec<f32>,
    valid: Vec<bool>,
    mask: Vec<bool>,
    scratch: Vec<bool>,
    labels: Vec<u32>,
    stack: Vec<u32>,
    components: Vec<Component>,
    chosen: Option<u32>,
}

impl Segmentation {
    /// A segmenter with these parameters (work size at least 8).
    pub fn new(mut params: SegmentationParams) -> Self {
        params.work_size = params.work_size.max(8);
        let s = params.work_size;
        let n = s * s;
        Self {
            resize: AreaResize::new(s, s),
            grey: vec![0.0; n],
            smooth: vec![0.0; n],
            tmp: vec![0.0; n],
            valid: vec![false; n],
            mask: vec![false; n],
            scratch: vec![false; n],
            labels: vec![0; n],
            stack: Vec::with_capacity(n),
            components: Vec::with_capacity(256),
            chosen: None,
            params,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &SegmentationParams {
        &self.params
    }

    /// Side of the working image.
    pub fn work_size(&self) -> usize {
        self.params.work_size
    }

    /// Segments an 8-bit grey image (`width x height`, row-major).
    pub fn segment(
        &mut self,
        pixels: &[u8],
        width: usize,
        height: usize,
    ) -> Result<Segmented, ScoreError> {
        check_image(pixels, width, height)?;
        let s = self.params.work_size;
        self.resize.run(pixels, width, height, &mut self.grey);
        let (first_row, last_row) = self.find_sector();
        box_blur(
            &self.grey,
            &mut self.smooth,
            &mut self.tmp,
            s,
            self.params.smooth_radius,
        );
        let threshold = otsu(&self.smooth, &self.valid);
        for ((m, &v), &g) in self.mask.iter_mut().zip(&self.valid).zip(&self.smooth) {
            *m = v && g <= threshold;
        }
        // Opening then closing, kept inside the sector.
        let (ro, rc) = (self.params.open_radius, self.params.close_radius);
        morph(&mut self.mask, &mut self.scratch, s, ro, Morph::Erode);
        morph(&mut self.mask, &mut self.scratch, s, ro, Morph::Dilate);
        morph(&mut self.mask, &mut self.scratch, s, rc, Morph::Dilate);
        morph(&mut self.mask, &mut self.scratch, s, rc, Morph::Erode);
        for (m, &v) in self.mask.iter_mut().zip(&self.valid) {
            *m &= v;
        }
        let tissue = {
            let (mut sum, mut n) = (0.0f64, 0usize);
            for ((&v, &m), &g) in self.valid.iter().zip(&self.mask).zip(&self.smooth) {
                if v && !m {
                    sum += f64::from(g);
                    n += 1;
                }
            }
            if n > 0 { sum / n as f64 } else { 0.0 }
        };
        self.label();
        self.chosen = None;
        let mut best = Segmented {
            q: 0.0,
            area_px: 0,
            threshold,
            contrast: 0.0,
        };
        let Some((first_row, last_row)) = first_row.zip(last_row) else {
            return Ok(best);
        };
        let span = (last_row - first_row) as f64;
        let band = [
            first_row as f64 + self.params.depth_band[0] * span,
            first_row as f64 + self.params.depth_band[1] * span,
        ];
        for (i, c) in self.components.iter().enumerate() {
            if c.area <= best.area_px {
                continue;
            }
            let centroid = c.row_sum as f64 / c.area as f64;
            let mean = c.grey_sum / c.area as f64;
            let contrast = if tissue > 0.0 {
                1.0 - mean / tissue
            } else {
                0.0
            };
            if centroid >= band[0] && centroid <= band[1] && contrast >= self.params.min_contrast {
                best.area_px = c.area;
                best.contrast = contrast;
                self.chosen = Some(i as u32 + 1);
            }
        }
        let reference = self.params.reference_area_fraction * (s * s) as f64;
        best.q = if reference > 0.0 {
            (best.area_px as f64 / reference).clamp(0.0, 1.0)
        } else {
            0.0
        };
        Ok(best)
    }

    /// The last segmentation's bladder mask at working resolution (`work_size^2`, row-major).
    pub fn bladder_mask(&self) -> impl Iterator<Item = bool> + '_ {
        let chosen = self.chosen;
        self.labels
            .iter()
            .map(move |&l| chosen.is_some_and(|c| l == c))
    }

    /// Per row, the imaged span (first to last non-black pixel, minus the margin); returns the
    /// first and last rows that have one.
    fn find_sector(&mut self) -> (Option<usize>, Option<usize>) {
        let s = self.params.work_size;
        let m = self.params.edge_margin_px;
        let (mut first_row, mut last_row) = (None, None);
        for r in 0..s {
            let row = &self.grey[r * s..(r + 1) * s];
            let valid = &mut self.valid[r * s..(r + 1) * s];
            valid.fill(false);
            let lit = |g: &f32| *g > 0.5;
            let (Some(a), Some(b)) = (row.iter().position(lit), row.iter().rposition(lit)) else {
                continue;
            };
            let (a, b) = (a + m, b.saturating_sub(m));
            if a > b {
                continue;
            }
            valid[a..=b].fill(true);
            first_row.get_or_insert(r);
            last_row = Some(r);
        }
        (first_row, last_row)
    }

    /// Labels the 4-connected components of `mask` (labels from 1) and collects their stats.
    fn label(&mut self) {
        let s = self.params.work_size;
        self.labels.fill(0);
        self.components.clear();
        for start in 0..s * s {
            if !self.mask[start] || self.labels[start] != 0 {
                continue;
            }
            let id = self.components.len() as u32 + 1;
            let mut c = Component::default();
            self.stack.clear();
            self.stack.push(start as u32);
            self.labels[start] = id;
            while let Some(p) = self.stack.pop() {
                let p = p as usize;
                let (r, col) = (p / s, p % s);
                c.area += 1;
                c.row_sum += r;
                c.grey_sum += f64::from(self.smooth[p]);
                let mut visit = |q: usize| {
                    if self.mask[q] && self.labels[q] == 0 {
                        self.labels[q] = id;
                        self.stack.push(q as u32);
                    }
                };
                if col > 0 {
                    visit(p - 1);
                }
                if col + 1 < s {
                    visit(p + 1);
                }
                if r > 0 {
                    visit(p - s);
                }
                if r + 1 < s {
                    visit(p + s);
                }
            }
            self.components.push(c);
        }
    }
}

/// Box filter of radius `r` over an `s x s` image (edges use the available neighbours).
fn box_blur(src: &[f32], dst: &mut [f32], tmp: &mut [f32], s: usize, r: usize) {
    if r == 0 {
        dst.copy_from_slice(src);
        return;
    }
    let window = |i: usize| (i.saturating_sub(r), (i + r).min(s - 1));
    for row in 0..s {
        let line = &src[row * s..(row + 1) * s];
        for c in 0..s {
            let (a, b) = window(c);
            tmp[row * s + c] = line[a..=b].iter().sum::<f32>() / (b - a + 1) as f32;
        }
    }
    for row in 0..s {
        let (a, b) = window(row);
        for c in 0..s {
            let sum: f32 = (a..=b).map(|k| tmp[k * s + c]).sum();
            dst[row * s + c] = sum / (b - a + 1) as f32;
        }
    }
}

/// Otsu's threshold (grey level maximising the between-class variance) over the pixels where
/// `valid` is set; 0 when there are none.
fn otsu(grey: &[f32], valid: &[bool]) -> f32 {
    let mut hist = [0u32; 256];
    let mut total = 0u64;
    for (&g, &v) in grey.iter().zip(valid) {
        if v {
            hist[g.clamp(0.0, 255.0) as usize] += 1;
            total += 1;
        }
    }
    if total == 0 {
        return 0.0;
    }
    let sum_all: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, &h)| i as f64 * f64::from(h))
        .sum();
    let (mut w0, mut sum0) = (0.0f64, 0.0f64);
    let (mut best, mut best_t) = (-1.0f64, 0usize);
    for (t, &h) in hist.iter().enumerate() {
        w0 += f64::from(h);
        sum0 += t as f64 * f64::from(h);
        let w1 = total as f64 - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (sum0 / w0, (sum_all - sum0) / w1);
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best {
            best = between;
            best_t = t;
        }
    }
    // Bin t holds grey levels in [t, t + 1): the dark class is everything below t + 1.
    best_t as f32 + 0.999
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Morph {
    Erode,
    Dilate,
}

/// Binary erosion or dilation with a `(2r + 1)^2` square, separable, in place (`scratch` is
/// the intermediate). Outside the image counts as background.
fn morph(mask: &mut [bool], scratch: &mut [bool], s: usize, r: usize, op: Morph) {
    if r == 0 {
        return;
    }
    let full = 2 * r + 1;
    // Horizontal: mask -> scratch; vertical: scratch -> mask. Running count of set pixels.
    let pass = |get: &dyn Fn(usize) -> bool, put: &mut dyn FnMut(usize, bool)| {
        let mut count = 0usize;
        for i in 0..s + r {
            if i < s && get(i) {
                count += 1;
            }
            if i >= full && get(i - full) {
                count -= 1;
            }
            if i >= r {
                let centre = i - r;
                let set = match op {
                    Morph::Erode => count == full,
                    Morph::Dilate => count > 0,
                };
                put(centre, set);
            }
        }
    };
    for row in 0..s {
        let src = &mask[row * s..(row + 1) * s];
        let dst = &mut scratch[row * s..(row + 1) * s];
        pass(&|i| src[i], &mut |i, v| dst[i] = v);
    }
    for c in 0..s {
        pass(&|i| scratch[i * s + c], &mut |i, v| mask[i * s + c] = v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(s: usize, set: &[(usize, usize)]) -> Vec<bool> {
        let mut m = vec![false; s * s];
        for &(r, c) in set {
            m[r * s + c] = true;
        }
        m
    }

    #[test]
    fn erosion_removes_a_single_pixel_and_dilation_grows_it_to_a_square() {
        let s = 7;
        let mut m = grid(s, &[(3, 3)]);
        let mut scratch = vec![false; s * s];
        morph(&mut m, &mut scratch, s, 1, Morph::Dilate);
        let set: Vec<usize> = (0..s * s).filter(|&i| m[i]).collect();
        assert_eq!(set, vec![16, 17, 18, 23, 24, 25, 30, 31, 32]);
        morph(&mut m, &mut scratch, s, 1, Morph::Erode);
        assert_eq!(m, grid(s, &[(3, 3)]));
        morph(&mut m, &mut scratch, s, 1, Morph::Erode);
        assert!(m.iter().all(|&v| !v));
    }

    #[test]
    fn otsu_splits_two_grey_levels_between_them() {
        let grey: Vec<f32> = (0..100)
            .map(|i| if i < 40 { 20.0 } else { 180.0 })
            .collect();
        let t = otsu(&grey, &[true; 100]);
        assert!((20.0..180.0).contains(&t), "{t}");
    }

    /// A synthetic frame: a bright sector-less square of tissue with a dark ellipse.
    fn synthetic(s: usize, radius: f64) -> Vec<u8> {
        let mut px = vec![0u8; s * s];
        for r in 0..s {
            for c in 0..s {
                let (dy, dx) = (r as f64 - 0.5 * s as f64, (c as f64 - 0.5 * s as f64) * 0.6);
                let speck = ((r * 31 + c * 17) % 23) as u8;
                px[r * s + c] = if (dx * dx + dy * dy).sqrt() < radius {
                    speck / 4
                } else {
                    140 + speck
                };
            }
        }
        px
    }

    #[test]
    fn a_larger_dark_ellipse_scores_higher_and_saturates_at_one() {
        let mut seg = Segmentation::new(SegmentationParams::default());
        let qs: Vec<f64> = [0.0, 10.0, 20.0, 35.0, 70.0]
            .iter()
            .map(|&r| seg.segment(&synthetic(256, r), 256, 256).unwrap().q)
            .collect();
        assert_eq!(qs[0], 0.0, "{qs:?}");
        assert!(qs[1] > 0.0 && qs[1] < qs[2] && qs[2] < qs[3], "{qs:?}");
        assert_eq!(qs[4], 1.0, "{qs:?}");
    }

    #[test]
    fn a_black_frame_scores_zero_and_a_bad_buffer_is_an_error() {
        let mut seg = Segmentation::new(SegmentationParams::default());
        assert_eq!(seg.segment(&[0; 64 * 48], 64, 48).unwrap().q, 0.0);
        assert!(seg.segment(&[0; 10], 4, 4).is_err());
        assert!(seg.segment(&[], 0, 0).is_err());
    }
}
