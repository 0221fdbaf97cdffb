//! Replay of PNG directories and recordings, with time passed in: pacing, looping, cropping,
//! the recording round trip and bad inputs.

mod common;

use common::{TempDir, expected, write_png, write_pngs};
use sono_imaging::{
    Crop, FrameSource, Next, RecordedState, Recording, ReplayOptions, ReplaySource, SourceError,
    boxed_frame,
};
use sono_ipc_types::{ContactPhase, ControlMode, FrameSource as SourceKind, Header, RobotState};

const MS: u64 = 1_000_000;

fn options(rate_hz: f64, looping: bool, crop: Option<[u32; 4]>) -> ReplayOptions {
    ReplayOptions {
        rate_hz,
        looping,
        crop: crop.map(Crop::from_px),
    }
}

/// Polls at `now_ns` and returns the frame's pixels and capture stamp, if one came.
fn poll(source: &mut ReplaySource, now_ns: u64) -> Option<(Vec<u8>, u32, u32, u64)> {
    match source.next_frame(now_ns).unwrap() {
        Next::Frame(g) => Some((g.pixels.to_vec(), g.width, g.height, g.capture_ns)),
        Next::Pending => None,
        Next::Finished => panic!("finished early"),
    }
}

#[test]
fn replays_pngs_in_file_name_order_at_the_rate_then_finishes() {
    let dir = TempDir::new("order");
    // Written out of order: name order decides.
    write_png(dir.path(), "b.png", 1, 8, 6);
    write_png(dir.path(), "a.png", 0, 8, 6);
    write_png(dir.path(), "c.png", 2, 8, 6);
    let mut source = ReplaySource::open(dir.path(), options(10.0, false, None)).unwrap();
    assert_eq!(source.len(), 3);
    assert_eq!(source.kind(), SourceKind::Replay);
    let t0 = 5_000 * MS;
    for (i, due) in [t0, t0 + 100 * MS, t0 + 200 * MS].into_iter().enumerate() {
        if i > 0 {
            assert!(poll(&mut source, due - 1).is_none(), "frame {i} early");
        }
        let (pixels, w, h, stamp) = poll(&mut source, due).expect("frame due");
        assert_eq!((w, h, stamp), (8, 6, due));
        assert_eq!(pixels, expected(i, [0, 0, 8, 6]));
    }
    assert!(matches!(
        source.next_frame(t0 + 300 * MS).unwrap(),
        Next::Finished
    ));
}

#[test]
fn loops_back_to_the_first_frame_when_asked() {
    let dir = TempDir::new("loop");
    write_pngs(dir.path(), 2);
    let mut source = ReplaySource::open(dir.path(), options(50.0, true, None)).unwrap();
    for k in 0..5u64 {
        let (pixels, ..) = poll(&mut source, k * 20 * MS).expect("frame due");
        assert_eq!(pixels, expected(k as usize % 2, [0, 0, 8, 6]), "frame {k}");
    }
}

#[test]
fn a_late_poll_resumes_at_the_rate_instead_of_bursting() {
    let dir = TempDir::new("late");
    write_pngs(dir.path(), 3);
    let mut source = ReplaySource::open(dir.path(), options(10.0, true, None)).unwrap();
    assert!(poll(&mut source, 0).is_some());
    // Half a second late: one frame now, the next a period later.
    assert!(poll(&mut source, 500 * MS).is_some());
    assert!(poll(&mut source, 500 * MS + 1).is_none());
    assert!(poll(&mut source, 600 * MS).is_some());
}

#[test]
fn crops_every_png_to_the_region() {
    let dir = TempDir::new("crop");
    write_pngs(dir.path(), 2);
    let crop = [2, 1, 5, 3];
    let mut source = ReplaySource::open(dir.path(), options(10.0, false, Some(crop))).unwrap();
    for i in 0..2 {
        let (pixels, w, h, _) = poll(&mut source, i as u64 * 100 * MS).unwrap();
        assert_eq!((w, h), (5, 3));
        assert_eq!(pixels, expected(i, crop));
    }
}

#[test]
fn colour_and_16_bit_pngs_are_replayed_as_grey() {
    let dir = TempDir::new("colour");
    let rgb = image::RgbImage::from_pixel(4, 2, image::Rgb([90, 90, 90]));
    rgb.save(dir.path().join("a.png")).unwrap();
    let grey16 = image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(4, 2, image::Luma([65535]));
    grey16.save(dir.path().join("b.png")).unwrap();
    let mut source = ReplaySource::open(dir.path(), options(10.0, false, None)).unwrap();
    assert_eq!(poll(&mut source, 0).unwrap().0, vec![90; 8]);
    assert_eq!(poll(&mut source, 100 * MS).unwrap().0, vec![255; 8]);
}

fn open_error(dir: &std::path::Path, crop: Option<[u32; 4]>) -> String {
    let err = ReplaySource::open(dir, options(10.0, false, crop)).unwrap_err();
    err.to_string()
}

#[test]
fn a_missing_directory_is_named() {
    let dir = TempDir::new("missing");
    let missing = dir.path().join("nope");
    let text = open_error(&missing, None);
    assert!(
        text.contains("nope") && text.contains("no such file"),
        "{text}"
    );
}

#[test]
fn a_file_that_is_not_a_png_is_named() {
    let dir = TempDir::new("notpng");
    write_pngs(dir.path(), 1);
    std::fs::write(dir.path().join("notes.txt"), "hello").unwrap();
    let text = open_error(dir.path(), None);
    assert!(
        text.contains("notes.txt") && text.contains("not a PNG"),
        "{text}"
    );
}

#[test]
fn a_corrupt_png_is_named() {
    let dir = TempDir::new("corrupt");
    write_pngs(dir.path(), 1);
    std::fs::write(dir.path().join("img-999.png"), "not really a png").unwrap();
    let text = open_error(dir.path(), None);
    assert!(
        text.contains("img-999.png") && text.contains("cannot decode"),
        "{text}"
    );
}

#[test]
fn a_png_that_passes_the_header_check_but_does_not_decode_is_skipped_in_its_slot() {
    let dir = TempDir::new("torn");
    write_pngs(dir.path(), 3);
    // Frame 1 lacks its end (a partly copied file): its header reads, its pixels do not.
    let torn = dir.path().join("img-001.png");
    let bytes = std::fs::read(&torn).unwrap();
    std::fs::write(&torn, &bytes[..bytes.len() - 20]).unwrap();
    let mut source = ReplaySource::open(dir.path(), options(10.0, false, None)).unwrap();
    let t0 = 1_000 * MS;
    assert_eq!(poll(&mut source, t0).unwrap().0, expected(0, [0, 0, 8, 6]));
    assert!(
        poll(&mut source, t0 + 100 * MS).is_none(),
        "frame 1 is skipped"
    );
    let (pixels, .., stamp) = poll(&mut source, t0 + 200 * MS).unwrap();
    assert_eq!((pixels, stamp), (expected(2, [0, 0, 8, 6]), t0 + 200 * MS));
    assert_eq!(source.skipped(), 1);
    assert!(matches!(
        source.next_frame(t0 + 300 * MS).unwrap(),
        Next::Finished
    ));
    // A replay of which nothing decodes is an error, naming the file.
    let only = TempDir::new("torn-only");
    write_pngs(only.path(), 1);
    let path = only.path().join("img-000.png");
    std::fs::write(&path, &bytes[..bytes.len() - 20]).unwrap();
    let mut source = ReplaySource::open(only.path(), options(10.0, true, None)).unwrap();
    let err = source.next_frame(t0).unwrap_err();
    assert!(err.to_string().contains("img-000.png"), "{err}");
}

#[test]
fn an_empty_directory_is_refused() {
    let dir = TempDir::new("empty");
    let err = ReplaySource::open(dir.path(), options(10.0, false, None)).unwrap_err();
    assert!(matches!(err, SourceError::Empty { .. }), "{err}");
    assert!(err.to_string().contains("no frames"), "{err}");
}

#[test]
fn a_frame_too_large_after_crop_is_named() {
    let dir = TempDir::new("large");
    write_png(dir.path(), "small.png", 0, 8, 6);
    write_png(dir.path(), "wide.png", 0, 1100, 4);
    let text = open_error(dir.path(), None);
    assert!(
        text.contains("wide.png") && text.contains("1100x4") && text.contains("1024x1024"),
        "{text}"
    );
    // Cropped to the picture inside, the same file is fine.
    assert!(ReplaySource::open(dir.path(), options(10.0, false, Some([0, 0, 8, 4]))).is_ok());
}

#[test]
fn a_crop_outside_a_picture_is_named() {
    let dir = TempDir::new("outside");
    write_pngs(dir.path(), 1);
    let text = open_error(dir.path(), Some([4, 0, 8, 6]));
    assert!(
        text.contains("img-000.png") && text.contains("8x6") && text.contains("[4, 0, 8, 6]"),
        "{text}"
    );
}

fn state_at(seq: u64, force_n: f64) -> RobotState {
    let mut s = RobotState::new(Header::new(seq, 1_000 + seq));
    s.mode = ControlMode::Enabled as u32;
    s.phase = ContactPhase::Hold as u32;
    s.settled = 1;
    s.tool_pos_m = [0.4, 0.1, 0.2];
    s.region_pos_m = [0.05, 0.07, 0.0];
    s.force_n = [0.1, -0.2, force_n];
    s.contact_force_n = force_n;
    s.target_force_n = 16.0;
    s
}

fn write_recording(dir: &std::path::Path, count: usize) {
    let mut rec = Recording::create(dir).unwrap();
    let mut frame = boxed_frame();
    for i in 0..count {
        let (w, h) = (6 + i as u32, 4);
        frame.header = Header::new(10 + i as u64, 2_000_000 + i as u64 * 33);
        frame.width = w;
        frame.height = h;
        frame.source = SourceKind::Hil as u32;
        frame.pixel_spacing_m = [0.0002, 0.0003 + i as f64 * 1e-5];
        frame.gain_db = 12.5 + i as f64;
        frame.state = state_at(100 + i as u64, 15.0 + i as f64);
        frame.pixels[..(w * h) as usize].copy_from_slice(&expected(i, [0, 0, w, h]));
        rec.append(&frame).unwrap();
    }
    assert_eq!(rec.finish().unwrap(), count as u64);
}

#[test]
fn a_recording_replays_the_same_pixels_and_metadata() {
    let dir = TempDir::new("roundtrip");
    let rec_dir = dir.path().join("scan-1");
    write_recording(&rec_dir, 3);
    assert!(rec_dir.join("frames/000002.png").is_file());
    // The crop applies to plain PNGs only: recorded frames are already the picture.
    let mut source =
        ReplaySource::open(&rec_dir, options(30.0, false, Some([0, 0, 1, 1]))).unwrap();
    assert!(source.is_recording());
    for i in 0..3usize {
        let now = i as u64 * 40 * MS;
        let Next::Frame(g) = source.next_frame(now).unwrap() else {
            panic!("frame {i} due")
        };
        let w = 6 + i as u32;
        assert_eq!((g.width, g.height), (w, 4));
        assert_eq!(g.pixels, expected(i, [0, 0, w, 4]).as_slice());
        assert_eq!(g.pixel_spacing_m, Some([0.0002, 0.0003 + i as f64 * 1e-5]));
        assert_eq!(g.gain_db, Some(12.5 + i as f64));
        let rec = g.recorded.unwrap();
        assert_eq!(rec.file, format!("frames/{i:06}.png"));
        assert_eq!(
            (rec.seq, rec.capture_ns),
            (10 + i as u64, 2_000_000 + i as u64 * 33)
        );
        assert_eq!(rec.source, "Hil");
        let want = state_at(100 + i as u64, 15.0 + i as f64);
        assert_eq!(rec.state, RecordedState::from_state(&want));
        assert_eq!(rec.state.mode, "Enabled");
        assert!(rec.state.settled);
        assert_eq!(rec.state.to_state().unwrap(), want);
    }
    assert!(matches!(
        source.next_frame(MS * 1000).unwrap(),
        Next::Finished
    ));
}

#[test]
fn a_recording_cut_mid_line_replays_its_complete_frames() {
    let dir = TempDir::new("cut");
    write_recording(dir.path(), 2);
    let index = dir.path().join("frames.jsonl");
    let mut text = std::fs::read_to_string(&index).unwrap();
    text.push_str("{\"file\":\"frames/000002.png\",\"se");
    std::fs::write(&index, text).unwrap();
    let source = ReplaySource::open(dir.path(), options(30.0, false, None)).unwrap();
    assert_eq!(source.len(), 2);
}

#[test]
fn a_bad_recording_line_is_named_and_nothing_is_overwritten() {
    let dir = TempDir::new("badline");
    write_recording(dir.path(), 1);
    let err = Recording::create(dir.path()).unwrap_err();
    assert!(err.to_string().contains("already"), "{err}");
    let index = dir.path().join("frames.jsonl");
    let mut text = std::fs::read_to_string(&index).unwrap();
    text.push_str("{\"file\": 3}\n");
    std::fs::write(&index, text).unwrap();
    let text = open_error(dir.path(), None);
    assert!(text.contains("frames.jsonl:2"), "{text}");
}

#[test]
fn a_recorded_line_with_an_impossible_pixel_spacing_is_named_at_open() {
    let dir = TempDir::new("spacing");
    write_recording(dir.path(), 2);
    let index = dir.path().join("frames.jsonl");
    let text = std::fs::read_to_string(&index).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let mut line: serde_json::Value = serde_json::from_str(lines[1]).unwrap();
    line["pixel_spacing_m"] = serde_json::json!([0.0, 0.0]);
    let zeroed = line.to_string();
    std::fs::write(&index, format!("{}\n{zeroed}\n", lines[0])).unwrap();
    let text = open_error(dir.path(), None);
    assert!(
        text.contains("frames.jsonl:2") && text.contains("pixel_spacing_m[0]"),
        "{text}"
    );
}

#[test]
fn a_frame_whose_png_cannot_be_written_is_not_indexed() {
    let dir = TempDir::new("full");
    let mut rec = Recording::create(dir.path()).unwrap();
    // The disk is full where the first PNG goes.
    std::os::unix::fs::symlink("/dev/full", dir.path().join("frames/000000.png")).unwrap();
    let mut frame = boxed_frame();
    frame.header = Header::new(1, 1);
    frame.width = 6;
    frame.height = 4;
    frame.pixel_spacing_m = [0.0002, 0.0003];
    frame.state = RobotState::new(Header::new(0, 1));
    let err = rec.append(&frame).unwrap_err();
    assert!(err.to_string().contains("000000.png"), "{err}");
    assert_eq!(rec.frames(), 0);
    assert_eq!(
        std::fs::read_to_string(dir.path().join("frames.jsonl")).unwrap(),
        ""
    );
}

#[test]
fn an_invalid_frame_is_not_recorded() {
    let dir = TempDir::new("invalid");
    let mut rec = Recording::create(dir.path()).unwrap();
    let mut frame = boxed_frame();
    frame.header = Header::new(1, 1);
    frame.width = 0;
    frame.height = 4;
    frame.pixel_spacing_m = [0.0002, 0.0003];
    frame.state = RobotState::new(Header::new(0, 1));
    assert!(rec.append(&frame).is_err());
    assert_eq!(rec.frames(), 0);
}
