//! Area (box) resampling of 8-bit grey images to the network's input size.
//!
//! Each output pixel is the mean of the source area it covers: with source width `w` and output
//! width `W`, output column `i` covers source columns `[i w / W, (i + 1) w / W)`, and a source
//! pixel counts with the fraction of it that lies inside (the same for rows). For integer factors
//! (`w = k W`) that is the exact mean of a `k x k` block, computed with integer sums; otherwise
//! the separable fractional weights (as PIL's `BOX` filter and OpenCV's `INTER_AREA` for
//! down-scaling). Up-scaling with the same rule repeats source pixels, blending at the seams.

/// The weights of one axis: for output index `i`, source indices `first[i]..first[i] + len[i]`
/// with `weights[offset[i]..offset[i] + len[i]]`.
#[derive(Debug, Clone, Default)]
struct AxisTaps {
    first: Vec<u32>,
    len: Vec<u32>,
    offset: Vec<u32>,
    weights: Vec<f32>,
}

impl AxisTaps {
    fn build(&mut self, src: usize, dst: usize) {
        self.first.clear();
        self.len.clear();
        self.offset.clear();
        self.weights.clear();
        let scale = src as f64 / dst as f64;
        for i in 0..dst {
            let x0 = i as f64 * scale;
            let x1 = ((i + 1) as f64 * scale).min(src as f64);
            let j0 = x0.floor() as usize;
            let j1 = (x1.ceil() as usize).clamp(j0 + 1, src);
            self.first.push(j0 as u32);
            self.offset.push(self.weights.len() as u32);
            for j in j0..j1 {
                // Positive for every j in range (up to rounding at the ends).
                let overlap = (x1.min((j + 1) as f64) - x0.max(j as f64)).max(0.0);
                self.weights.push((overlap / (x1 - x0)) as f32);
            }
            let n = (j1 - j0) as u32;
            self.len.push(n);
        }
    }
}

/// Area resampling from one source size to a fixed output size. Keeps its weight tables and
/// scratch row buffer, so resizing many frames of the same size allocates nothing.
#[derive(Debug, Clone)]
pub struct AreaResize {
    out_width: usize,
    out_height: usize,
    src: Option<(usize, usize)>,
    cols: AxisTaps,
    rows: AxisTaps,
    tmp: Vec<f32>,
}

impl AreaResize {
    /// A resampler to `out_width x out_height` (each at least 1).
    pub fn new(out_width: usize, out_height: usize) -> Self {
        Self {
            out_width: out_width.max(1),
            out_height: out_height.max(1),
            src: None,
            cols: AxisTaps::default(),
            rows: AxisTaps::default(),
            tmp: Vec::new(),
        }
    }

    /// Output width, pixels.
    pub fn out_width(&self) -> usize {
        self.out_width
    }

    /// Output height, pixels.
    pub fn out_height(&self) -> usize {
        self.out_height
    }

    /// Resamples `pixels` (`width x height`, row-major, `width * height` bytes, both sides at
    /// least 1; checked by the caller) into `out` (`out_width * out_height` values, grey levels
    /// 0..=255 as f32). Allocates only when the source size changes.
    ///
    /// # Panics
    /// If `pixels` or `out` has the wrong length.
    pub fn run(&mut self, pixels: &[u8], width: usize, height: usize, out: &mut [f32]) {
        assert_eq!(
            pixels.len(),
            width * height,
            "pixels must be width * height"
        );
        assert_eq!(
            out.len(),
            self.out_width * self.out_height,
            "out must be out_width * out_height"
        );
        let (ow, oh) = (self.out_width, self.out_height);
        if width.is_multiple_of(ow) && height.is_multiple_of(oh) {
            Self::integer_factor(pixels, width, width / ow, height / oh, ow, oh, out);
            return;
        }
        if self.src != Some((width, height)) {
            self.cols.build(width, ow);
            self.rows.build(height, oh);
            self.tmp.resize(height * ow, 0.0);
            self.src = Some((width, height));
        }
        // Horizontal pass: every source row to `ow` columns.
        for (row, tmp_row) in pixels
            .chunks_exact(width)
            .zip(self.tmp.chunks_exact_mut(ow))
        {
            for (i, t) in tmp_row.iter_mut().enumerate() {
                let (first, len) = (self.cols.first[i] as usize, self.cols.len[i] as usize);
                let off = self.cols.offset[i] as usize;
                let src = &row[first..first + len];
                let w = &self.cols.weights[off..off + len];
                *t = src.iter().zip(w).map(|(&p, &w)| f32::from(p) * w).sum();
            }
        }
        // Vertical pass.
        for (r, out_row) in out.chunks_exact_mut(ow).enumerate() {
            let (first, len) = (self.rows.first[r] as usize, self.rows.len[r] as usize);
            let off = self.rows.offset[r] as usize;
            out_row.fill(0.0);
            for k in 0..len {
                let w = self.rows.weights[off + k];
                let src = &self.tmp[(first + k) * ow..(first + k + 1) * ow];
                for (o, &s) in out_row.iter_mut().zip(src) {
                    *o += w * s;
                }
            }
        }
    }

    /// Exact block means for integer factors `kx x ky`.
    fn integer_factor(
        pixels: &[u8],
        width: usize,
        kx: usize,
        ky: usize,
        ow: usize,
        oh: usize,
        out: &mut [f32],
    ) {
        let inv = 1.0 / (kx * ky) as f32;
        for r in 0..oh {
            let out_row = &mut out[r * ow..(r + 1) * ow];
            for (c, o) in out_row.iter_mut().enumerate() {
                let mut sum: u32 = 0;
                for y in r * ky..(r + 1) * ky {
                    let row = &pixels[y * width + c * kx..y * width + (c + 1) * kx];
                    sum += row.iter().map(|&p| u32::from(p)).sum::<u32>();
                }
                *o = sum as f32 * inv;
            }
        }
    }
}

/// One-shot area resize of `pixels` (`width x height`) to `out_width x out_height` grey levels.
///
/// # Panics
/// If `pixels.len() != width * height`.
pub fn area_resize(
    pixels: &[u8],
    width: usize,
    height: usize,
    out_width: usize,
    out_height: usize,
) -> Vec<f32> {
    let mut resize = AreaResize::new(out_width, out_height);
    let mut out = vec![0.0; resize.out_width() * resize.out_height()];
    resize.run(pixels, width, height, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len());
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() < 1e-4, "at {i}: {x} vs {y}\n{a:?}\n{b:?}");
        }
    }

    #[test]
    fn halving_averages_two_by_two_blocks_exactly() {
        // 4 x 2 -> 2 x 1.
        let px = [0, 10, 100, 101, 20, 30, 200, 255];
        close(
            &area_resize(&px, 4, 2, 2, 1),
            &[15.0, (100.0 + 101.0 + 200.0 + 255.0) / 4.0],
        );
    }

    #[test]
    fn same_size_is_the_identity() {
        let px: Vec<u8> = (0..12).map(|i| i * 20).collect();
        let want: Vec<f32> = px.iter().map(|&p| f32::from(p)).collect();
        close(&area_resize(&px, 4, 3, 4, 3), &want);
    }

    #[test]
    fn three_to_two_weights_the_middle_pixel_half_to_each_side() {
        // Output 0 covers [0, 1.5): p0 + 0.5 p1 over 1.5; output 1 covers [1.5, 3).
        let px = [30, 60, 90];
        close(
            &area_resize(&px, 3, 1, 2, 1),
            &[(30.0 + 0.5 * 60.0) / 1.5, (0.5 * 60.0 + 90.0) / 1.5],
        );
    }

    #[test]
    fn five_to_two_in_both_axes_matches_the_separable_hand_computation() {
        // Columns: out 0 covers [0, 2.5) = p0 + p1 + 0.5 p2 over 2.5; out 1 = 0.5 p2 + p3 + p4.
        let px: Vec<u8> = (0..25).map(|i| (i * 10) as u8).collect();
        let colw = [[0.4, 0.4, 0.2, 0.0, 0.0], [0.0, 0.0, 0.2, 0.4, 0.4]];
        let mut want = [0.0f32; 4];
        for (r, rw) in colw.iter().enumerate() {
            for (c, cw) in colw.iter().enumerate() {
                let mut v = 0.0;
                for y in 0..5 {
                    for x in 0..5 {
                        v += rw[y] * cw[x] * f32::from(px[y * 5 + x]);
                    }
                }
                want[r * 2 + c] = v;
            }
        }
        close(&area_resize(&px, 5, 5, 2, 2), &want);
    }

    #[test]
    fn upscaling_repeats_pixels_and_blends_at_the_seams() {
        // 2 -> 3: out 0 covers [0, 2/3) of p0, out 1 covers [2/3, 4/3): half each.
        close(&area_resize(&[0, 90], 2, 1, 3, 1), &[0.0, 45.0, 90.0]);
    }

    #[test]
    fn a_constant_image_stays_constant_at_any_size() {
        let px = vec![77u8; 37 * 23];
        for (w, h) in [(128, 128), (16, 9), (5, 40), (37, 23)] {
            let out = area_resize(&px, 37, 23, w, h);
            assert!(out.iter().all(|&v| (v - 77.0).abs() < 1e-3), "{w}x{h}");
        }
    }

    #[test]
    fn a_reused_resizer_follows_a_change_of_source_size() {
        let mut r = AreaResize::new(2, 1);
        let mut out = [0.0; 2];
        r.run(&[30, 60, 90], 3, 1, &mut out);
        close(&out, &[40.0, 80.0]);
        r.run(&[10, 20, 30, 40, 50], 5, 1, &mut out);
        close(
            &out,
            &[(10.0 + 20.0 + 15.0) / 2.5, (15.0 + 40.0 + 50.0) / 2.5],
        );
    }
}
