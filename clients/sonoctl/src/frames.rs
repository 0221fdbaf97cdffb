//! `frames save`: the next N frames of the frame source as PNGs, with their robot state.

use std::path::Path;
use std::time::{Duration, Instant};

use sono_ipc_types::topics;

use crate::exit::Exit;
use crate::link::Link;

/// Saves `count` frames to `dir` as `frame-<seq>.png` plus `frames.jsonl` (capture stamp, size,
/// spacing, gain, probe pose and force, settled).
pub fn save(
    link: &Link,
    count: usize,
    dir: &Path,
    timeout: Duration,
) -> Result<Vec<std::path::PathBuf>, Exit> {
    std::fs::create_dir_all(dir).map_err(|e| Exit::Failed(format!("{}: {e}", dir.display())))?;
    let frames = link.ipc.subscriber(topics::FRAMES)?;
    let mut saved = Vec::new();
    let mut meta = String::new();
    let start = Instant::now();
    while saved.len() < count {
        if start.elapsed() > timeout {
            return Err(Exit::Timeout(format!(
                "only {} of {count} frames within {timeout:?}: is a frame source running?",
                saved.len()
            )));
        }
        match frames.wait(&link.ipc, Duration::from_millis(100)) {
            sono_ipc::WaitOutcome::Interrupted => return Err(Exit::Failed("interrupted".into())),
            sono_ipc::WaitOutcome::TimedOut => continue,
            sono_ipc::WaitOutcome::Notified => {}
        }
        let Some(frame) = frames.receive_latest() else {
            continue;
        };
        if let Err(e) = frame.validate() {
            eprintln!("sonoctl: skipping invalid frame {}: {e}", frame.header.seq);
            continue;
        }
        let pixels = frame.image().expect("validated").to_vec();
        let path = dir.join(format!("frame-{:06}.png", frame.header.seq));
        image::GrayImage::from_raw(frame.width, frame.height, pixels)
            .expect("size checked")
            .save(&path)
            .map_err(|e| Exit::Failed(format!("{}: {e}", path.display())))?;
        let s = &frame.state;
        meta.push_str(&format!(
            "{}\n",
            serde_json::json!({
                "file": path.file_name().and_then(|n| n.to_str()), "seq": frame.header.seq, "capture_ns": frame.header.stamp_ns,
                "width": frame.width, "height": frame.height, "pixel_spacing_m": frame.pixel_spacing_m, "gain_db": frame.gain_db,
                "region_pos_m": s.region_pos_m, "contact_force_n": s.contact_force_n, "settled": s.settled == 1, "mode": s.mode,
            })
        ));
        saved.push(path);
    }
    std::fs::write(dir.join("frames.jsonl"), meta)
        .map_err(|e| Exit::Failed(format!("{}: {e}", dir.display())))?;
    Ok(saved)
}
