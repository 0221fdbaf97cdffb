//! `map export`: a scan's estimated quality map with the acquired points and the returned pose,
//! drawn like the paper's Fig. 4, from the planner's scan log.

use std::path::Path;

use image::{Rgb, RgbImage};
use serde_json::Value;

use crate::exit::Exit;

/// What a scan log holds for the map.
pub struct ScanMap {
    /// Region x of each map column, m.
    pub xs_m: Vec<f64>,
    /// Region y of each map row, m.
    pub ys_m: Vec<f64>,
    /// Posterior mean, row-major by y.
    pub values: Vec<f64>,
    /// Force the map was taken at, N.
    pub force_n: f64,
    /// Acquired poses (x, y, force) with their observed quality, in order.
    pub points: Vec<([f64; 3], f64)>,
    /// The pose the scan returned (its best observation in logs of older scans).
    pub best: [f64; 3],
}

fn num(v: &Value, key: &str) -> Option<f64> {
    v.get(key)?.as_f64()
}

fn pose(v: &Value) -> Option<[f64; 3]> {
    Some([num(v, "x_m")?, num(v, "y_m")?, num(v, "force_n")?])
}

/// Reads a finished scan's log (`scan-<id>.jsonl`); `scan` is a path or an id looked up in
/// `log_dir`.
pub fn read(scan: &str, log_dir: &str) -> Result<ScanMap, Exit> {
    let path = if Path::new(scan).exists() {
        scan.to_owned()
    } else {
        format!("{log_dir}/scan-{scan}.jsonl")
    };
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Exit::BadInput(format!("scan log {path}: {e}")))?;
    let mut points = Vec::new();
    let mut done = None;
    let lines: Vec<&str> = text.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        let v = match serde_json::from_str::<Value>(line) {
            Ok(v) => v,
            // Only the last line may be unreadable (a planner killed mid-write; the planner's
            // own log reader tolerates the same); anything else is damage to report.
            Err(_) if i + 1 == lines.len() => continue,
            Err(e) => {
                return Err(Exit::BadInput(format!(
                    "{path}:{}: not a scan-log line: {e}",
                    i + 1
                )));
            }
        };
        if let Some(obs) = v.get("observation") {
            let p = obs.get("pose").and_then(pose).ok_or_else(|| {
                Exit::BadInput(format!("{path}:{}: observation without a pose", i + 1))
            })?;
            let q = num(obs, "quality").ok_or_else(|| {
                Exit::BadInput(format!("{path}:{}: observation without a quality", i + 1))
            })?;
            points.push((p, q));
        } else if let Some(d) = v.get("done") {
            done = Some(d.clone());
        }
    }
    let done = done.ok_or_else(|| {
        Exit::BadInput(format!(
            "{path}: the scan has not finished (no \"done\" line)"
        ))
    })?;
    let result = &done["result"];
    let map = &result["map"];
    let floats = |v: &Value| -> Vec<f64> {
        v.as_array()
            .map(|a| a.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default()
    };
    let (xs_m, ys_m, values) = (
        floats(&map["xs_m"]),
        floats(&map["ys_m"]),
        floats(&map["values"]),
    );
    if xs_m.is_empty() || ys_m.is_empty() || values.len() != xs_m.len() * ys_m.len() {
        return Err(Exit::BadInput(format!(
            "{path}: the final map is malformed"
        )));
    }
    // The returned pose (logs of older scans have none: their best observation).
    let best = result
        .get("recommendation")
        .and_then(|r| r.get("pose"))
        .and_then(pose)
        .or_else(|| {
            result["top"]
                .get(0)
                .and_then(|t| t.get("pose"))
                .and_then(pose)
        })
        .ok_or_else(|| Exit::BadInput(format!("{path}: no returned pose")))?;
    Ok(ScanMap {
        xs_m,
        ys_m,
        values,
        force_n: num(map, "force_n").unwrap_or(f64::NAN),
        points,
        best,
    })
}

/// A perceptual blue-to-yellow ramp for q in [0, 1].
fn colour(q: f64) -> Rgb<u8> {
    let t = q.clamp(0.0, 1.0);
    let r = (255.0 * (1.5 * t - 0.25).clamp(0.0, 1.0)) as u8;
    let g = (255.0 * (1.2 * t).clamp(0.0, 1.0).powf(0.8)) as u8;
    let b = (255.0 * (0.6 - 0.8 * t).clamp(0.0, 1.0) + 60.0 * (1.0 - t)) as u8;
    Rgb([r, g, b])
}

/// Draws the map (512 x 512, x to the right, y up) with acquired points (white, numbered by
/// order through their brightness) and the returned pose (red cross).
pub fn draw(map: &ScanMap) -> RgbImage {
    const SIZE: u32 = 512;
    let (nx, ny) = (map.xs_m.len(), map.ys_m.len());
    let (x0, x1) = (map.xs_m[0], map.xs_m[nx - 1]);
    let (y0, y1) = (map.ys_m[0], map.ys_m[ny - 1]);
    let mut img = RgbImage::new(SIZE, SIZE);
    for py in 0..SIZE {
        for px in 0..SIZE {
            let i = (px as usize * nx / SIZE as usize).min(nx - 1);
            let j = ((SIZE - 1 - py) as usize * ny / SIZE as usize).min(ny - 1);
            img.put_pixel(px, py, colour(map.values[j * nx + i]));
        }
    }
    let to_px = |x: f64, y: f64| -> (i64, i64) {
        let u = ((x - x0) / (x1 - x0) * f64::from(SIZE - 1)).round() as i64;
        let v = (f64::from(SIZE - 1) - (y - y0) / (y1 - y0) * f64::from(SIZE - 1)).round() as i64;
        (u, v)
    };
    let put = |img: &mut RgbImage, u: i64, v: i64, c: Rgb<u8>| {
        if (0..SIZE as i64).contains(&u) && (0..SIZE as i64).contains(&v) {
            img.put_pixel(u as u32, v as u32, c);
        }
    };
    for (k, (p, _)) in map.points.iter().enumerate() {
        let (u, v) = to_px(p[0], p[1]);
        let shade = (255 - (k * 120 / map.points.len().max(1)) as u8).max(120);
        for du in -3..=3i64 {
            for dv in -3..=3i64 {
                if du * du + dv * dv <= 9 {
                    let c = if du * du + dv * dv >= 6 {
                        Rgb([0, 0, 0])
                    } else {
                        Rgb([shade, shade, shade])
                    };
                    put(&mut img, u + du, v + dv, c);
                }
            }
        }
    }
    let (u, v) = to_px(map.best[0], map.best[1]);
    for d in -9..=9i64 {
        for w in -1..=1i64 {
            put(&mut img, u + d, v + d + w, Rgb([230, 20, 20]));
            put(&mut img, u + d, v - d + w, Rgb([230, 20, 20]));
        }
    }
    img
}

/// `map export`.
pub fn export(
    scan: &str,
    log_dir: &str,
    png: Option<&Path>,
    csv: Option<&Path>,
) -> Result<(), Exit> {
    if png.is_none() && csv.is_none() {
        return Err(Exit::BadInput(
            "map export needs --png FILE and/or --csv FILE".into(),
        ));
    }
    let map = read(scan, log_dir)?;
    if let Some(png) = png {
        draw(&map)
            .save(png)
            .map_err(|e| Exit::Failed(format!("{}: {e}", png.display())))?;
        println!(
            "{}: {}x{} map at {:.2} N, {} acquired poses",
            png.display(),
            map.xs_m.len(),
            map.ys_m.len(),
            map.force_n,
            map.points.len()
        );
    }
    if let Some(csv) = csv {
        let mut out = String::from("x_m,y_m,q_estimated\n");
        for (j, y) in map.ys_m.iter().enumerate() {
            for (i, x) in map.xs_m.iter().enumerate() {
                out.push_str(&format!(
                    "{x:.6},{y:.6},{:.6}\n",
                    map.values[j * map.xs_m.len() + i]
                ));
            }
        }
        std::fs::write(csv, out).map_err(|e| Exit::Failed(format!("{}: {e}", csv.display())))?;
        println!("{}: {} rows", csv.display(), map.values.len());
    }
    Ok(())
}
