//! `[imaging]`: where frames come from, their rate, crop and pixel size.

use super::Checker;
use crate::schema::*;

/// Largest grabbed picture side, pixels (8K video): a crop must lie within it.
pub(crate) const MAX_PICTURE_SIDE_PX: u64 = 8192;

/// `[imaging]`: the source's own keys, the frame rate, the crop and the pixel size.
pub(super) fn check_imaging(k: &mut Checker, im: &Imaging) {
    match im.source {
        FrameSourceKind::V4l2 if im.device.as_deref().is_none_or(str::is_empty) => k.fail(
            "imaging.device",
            "(missing)",
            "must name the V4L2 device (e.g. \"/dev/video0\") when imaging.source = \"v4l2\"",
        ),
        FrameSourceKind::Replay if im.replay_path.as_deref().is_none_or(str::is_empty) => k.fail(
            "imaging.replay_path",
            "(missing)",
            "must name the directory or recording to replay when imaging.source = \"replay\"",
        ),
        _ => {}
    }
    k.range("imaging.frame_rate_hz", im.frame_rate_hz, 0.1, 240.0);
    let [x, y, w, h] = im.crop_px;
    if !(1..=sono_ipc_types::FRAME_MAX_SIDE).contains(&w)
        || !(1..=sono_ipc_types::FRAME_MAX_SIDE).contains(&h)
    {
        k.fail(
            "imaging.crop_px",
            format!("{:?}", im.crop_px),
            format!(
                "width and height must be within 1..={}",
                sono_ipc_types::FRAME_MAX_SIDE
            ),
        );
    }
    if u64::from(x) + u64::from(w) > MAX_PICTURE_SIDE_PX
        || u64::from(y) + u64::from(h) > MAX_PICTURE_SIDE_PX
    {
        k.fail(
            "imaging.crop_px",
            format!("{:?}", im.crop_px),
            format!(
                "must lie within a grabbed picture: x + width and y + height at most \
                 {MAX_PICTURE_SIDE_PX} pixels (8K video)"
            ),
        );
    }
    // 1 um to 1 cm a pixel: an ultrasound image spans millimetres to centimetres.
    for (i, v) in im.pixel_spacing_m.iter().enumerate() {
        k.range(&format!("imaging.pixel_spacing_m[{i}]"), *v, 1e-6, 1e-2);
    }
}
