//! Figures drawn with the `image` crate: quality maps with the acquired points (the paper's
//! Fig. 4) and box plots of the acquired forces (Fig. 5). No text is drawn; the markdown that
//! links a figure says what its panels and columns are.

use std::path::Path;

use anyhow::Context;
use image::{Rgb, RgbImage};
use sono_bo::{Pose, QualityMap};

use super::scan::{Acquired, Returned};

/// Pixels per map cell.
const CELL_PX: u32 = 8;
/// Gap between panels, pixels.
const GAP_PX: u32 = 12;

/// The "jet" colour of a quality in [0, 1] (blue low, red high, as in the paper's maps).
pub fn jet(q: f64) -> Rgb<u8> {
    let v = q.clamp(0.0, 1.0);
    let ch = |c: f64| (255.0 * (1.5 - (4.0 * v - c).abs()).clamp(0.0, 1.0)) as u8;
    Rgb([ch(3.0), ch(2.0), ch(1.0)])
}

/// Bilinear value of a map at fractional cell coordinates.
fn sample(map: &QualityMap, fx: f64, fy: f64) -> f64 {
    let n = map.xs_m.len();
    let (fx, fy) = (
        fx.clamp(0.0, (n - 1) as f64),
        fy.clamp(0.0, (map.ys_m.len() - 1) as f64),
    );
    let (i, j) = (
        (fx as usize).min(n - 2),
        (fy as usize).min(map.ys_m.len() - 2),
    );
    let (a, b) = (fx - i as f64, fy - j as f64);
    let top = map.at(i, j) * (1.0 - a) + map.at(i + 1, j) * a;
    let bottom = map.at(i, j + 1) * (1.0 - a) + map.at(i + 1, j + 1) * a;
    top * (1.0 - b) + bottom * b
}

struct Panel {
    x0: u32,
    size: u32,
    x_range: (f64, f64),
    y_range: (f64, f64),
}

impl Panel {
    /// Pixel of a region position (largest y at the top, as a plan view).
    fn pixel(&self, x_m: f64, y_m: f64) -> (i64, i64) {
        let u = (x_m - self.x_range.0) / (self.x_range.1 - self.x_range.0);
        let v = (y_m - self.y_range.0) / (self.y_range.1 - self.y_range.0);
        (
            self.x0 as i64 + (u * (self.size - 1) as f64).round() as i64,
            ((1.0 - v) * (self.size - 1) as f64).round() as i64,
        )
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn disc(img: &mut RgbImage, (cx, cy): (i64, i64), r: i64, c: Rgb<u8>) {
    for dy in -r..=r {
        for dx in -r..=r {
            if dx * dx + dy * dy <= r * r {
                put(img, cx + dx, cy + dy, c);
            }
        }
    }
}

fn cross(img: &mut RgbImage, (cx, cy): (i64, i64), r: i64, c: Rgb<u8>) {
    for d in -r..=r {
        for w in -1..=1 {
            put(img, cx + d, cy + d + w, c);
            put(img, cx + d, cy - d + w, c);
        }
    }
}

fn draw_map(img: &mut RgbImage, panel: &Panel, map: &QualityMap) {
    let n = map.xs_m.len() as f64;
    for py in 0..panel.size {
        for px in 0..panel.size {
            let fx = px as f64 / (panel.size - 1) as f64 * (n - 1.0);
            let fy = (1.0 - py as f64 / (panel.size - 1) as f64) * (map.ys_m.len() as f64 - 1.0);
            img.put_pixel(panel.x0 + px, py, jet(sample(map, fx, fy)));
        }
    }
}

/// The paper's Fig. 4 for one scan: the GT map (left) and the estimated map (right) on the same
/// colour scale (jet, q 0..1), the acquired points as black dots on both, the returned pose as a
/// white disc with a black centre, the true optimum as a white cross on the GT map.
pub fn map_figure(
    path: &Path,
    gt: &QualityMap,
    estimated: &QualityMap,
    acquired: &[Acquired],
    returned: &Returned,
    optimum: &Pose,
) -> anyhow::Result<()> {
    let size = CELL_PX * (gt.xs_m.len() as u32);
    let mut img = RgbImage::from_pixel(2 * size + GAP_PX, size, Rgb([255, 255, 255]));
    let x_range = (gt.xs_m[0], *gt.xs_m.last().expect("non-empty map"));
    let y_range = (gt.ys_m[0], *gt.ys_m.last().expect("non-empty map"));
    let panels = [
        Panel {
            x0: 0,
            size,
            x_range,
            y_range,
        },
        Panel {
            x0: size + GAP_PX,
            size,
            x_range,
            y_range,
        },
    ];
    draw_map(&mut img, &panels[0], gt);
    draw_map(&mut img, &panels[1], estimated);
    for panel in &panels {
        for a in acquired {
            disc(&mut img, panel.pixel(a.x_m, a.y_m), 3, Rgb([0, 0, 0]));
        }
        let r = panel.pixel(returned.x_m, returned.y_m);
        disc(&mut img, r, 6, Rgb([255, 255, 255]));
        disc(&mut img, r, 3, Rgb([0, 0, 0]));
    }
    cross(
        &mut img,
        panels[0].pixel(optimum.x_m, optimum.y_m),
        6,
        Rgb([255, 255, 255]),
    );
    img.save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Quartiles (min, q1, median, q3, max) of `v` by linear interpolation; `None` when empty.
pub fn five_numbers(v: &[f64]) -> Option<[f64; 5]> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let x = p * (s.len() - 1) as f64;
        let i = x.floor() as usize;
        let j = (i + 1).min(s.len() - 1);
        s[i] + (s[j] - s[i]) * (x - i as f64)
    };
    Some([s[0], q(0.25), q(0.5), q(0.75), s[s.len() - 1]])
}

/// One box of a force plot: the forces and the phantom's best force.
pub struct ForceGroup {
    /// The acquired forces, N.
    pub forces_n: Vec<f64>,
    /// The best force f*, N (a red line across the box's column).
    pub best_n: f64,
}

/// The paper's Fig. 5: one box plot per group, left to right, on a force axis 8 N (bottom) to
/// 20 N (top) with a grey line every 2 N; whiskers min to max, box q1 to q3, black median, the
/// group's f* as a red line, the forces themselves as small grey dots.
pub fn force_figure(path: &Path, groups: &[ForceGroup], range_n: (f64, f64)) -> anyhow::Result<()> {
    let (col, h, pad) = (48u32, 300u32, 10u32);
    let w = pad * 2 + col * groups.len().max(1) as u32;
    let mut img = RgbImage::from_pixel(w, h + 2 * pad, Rgb([255, 255, 255]));
    let y_of = |f: f64| -> i64 {
        let v = ((f - range_n.0) / (range_n.1 - range_n.0)).clamp(0.0, 1.0);
        (pad as f64 + (1.0 - v) * h as f64).round() as i64
    };
    let mut f = range_n.0;
    while f <= range_n.1 + 1e-9 {
        let y = y_of(f);
        for x in 0..w as i64 {
            put(&mut img, x, y, Rgb([220, 220, 220]));
        }
        f += 2.0;
    }
    for (g, group) in groups.iter().enumerate() {
        let x0 = (pad + col * g as u32) as i64;
        let cx = x0 + col as i64 / 2;
        let ybest = y_of(group.best_n);
        for x in x0 + 2..x0 + col as i64 - 2 {
            put(&mut img, x, ybest, Rgb([220, 0, 0]));
        }
        let Some([lo, q1, md, q3, hi]) = five_numbers(&group.forces_n) else {
            continue;
        };
        for y in y_of(hi)..=y_of(lo) {
            put(&mut img, cx, y, Rgb([0, 0, 0]));
        }
        for x in cx - 6..=cx + 6 {
            put(&mut img, x, y_of(hi), Rgb([0, 0, 0]));
            put(&mut img, x, y_of(lo), Rgb([0, 0, 0]));
        }
        let (bx0, bx1) = (cx - 12, cx + 12);
        for y in y_of(q3)..=y_of(q1) {
            for x in bx0..=bx1 {
                let edge = x == bx0 || x == bx1 || y == y_of(q3) || y == y_of(q1);
                put(
                    &mut img,
                    x,
                    y,
                    if edge {
                        Rgb([0, 0, 0])
                    } else {
                        Rgb([120, 160, 230])
                    },
                );
            }
        }
        for x in bx0..=bx1 {
            put(&mut img, x, y_of(md), Rgb([0, 0, 0]));
            put(&mut img, x, y_of(md) + 1, Rgb([0, 0, 0]));
        }
        for (i, &f) in group.forces_n.iter().enumerate() {
            let dx = (i as i64 * 7) % 9 - 4;
            put(&mut img, cx + 16 + dx / 2, y_of(f), Rgb([90, 90, 90]));
        }
    }
    img.save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}
