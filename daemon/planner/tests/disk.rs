//! The scan log on a disk that fills up or turns read-only (a small tmpfs, mounted for the
//! test: needs root, as CI runs): the planner never crashes or moves on without its log; a scan
//! whose evaluation cannot be written stops with the reason and the probe held, and resumes
//! with every evaluation written before once there is room again; a log directory it cannot
//! write refuses the Start before anything moves.

mod harness;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use harness::*;
use sono_ipc::types::*;
use sono_planner::log::{self, Line};

/// A tmpfs of `kib` KiB mounted on `at` for as long as the value lives.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, kib: u32) -> Self {
        std::fs::create_dir_all(at).unwrap();
        let ok = Command::new("mount")
            .args([
                "-t",
                "tmpfs",
                "-o",
                &format!("size={kib}k,mode=0755"),
                "tmpfs",
            ])
            .arg(at)
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok,
            "mounting a tmpfs on {} needs root (CI runs as root)",
            at.display()
        );
        Self(at.to_path_buf())
    }

    fn remount(&self, option: &str) {
        let ok = Command::new("mount")
            .args(["-o", &format!("remount,{option}")])
            .arg(&self.0)
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "remount {option}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// Fills the file system of `dir` until at most `room` bytes are left.
fn fill(dir: &Path, room: u64) -> PathBuf {
    let filler = dir.join("filler");
    let mut size = 0u64;
    let chunk = vec![0u8; 512];
    use std::io::Write;
    let mut f = std::fs::File::create(&filler).unwrap();
    loop {
        let free = free_bytes(dir);
        if free <= room {
            break;
        }
        let n = (free - room).min(512) as usize;
        if f.write_all(&chunk[..n])
            .and_then(|()| f.sync_all())
            .is_err()
        {
            break;
        }
        size += n as u64;
    }
    assert!(size > 0);
    filler
}

fn free_bytes(dir: &Path) -> u64 {
    let out = Command::new("df")
        .args(["-B1", "--output=avail"])
        .arg(dir)
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .nth(1)
        .and_then(|l| l.trim().parse().ok())
        .unwrap()
}

#[test]
fn a_full_disk_stops_the_scan_held_and_it_resumes_when_there_is_room() {
    let rig = Rig::new("diskfull");
    let fs = Tmpfs::mount(&rig.logs(), 256);
    let dim = Bump { peak: 0.8, ..BUMP };
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(WorldLog::default());
    let world = fake_world(rig.settings.clone(), dim, false, stop.clone(), seen.clone());
    {
        let mut client = Client::new(&rig);
        let planner = rig.planner(0);
        client.wait_for(&planner, "from a live planner", |_| true);
        // A first scan to learn how much a header and an evaluation take.
        client.send(start(PriorKind::Zero, SearchVars::Xy, 2));
        let first = client.wait_for(&planner, "the first Done", |s| {
            s.state == ScanState::Done as u32
        });
        let text = std::fs::read_to_string(log::path_of(&rig.logs(), first.scan_id)).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let (header, evaluation) = (lines[0].len() as u64 + 1, lines[1].len() as u64 + 1);
        // tmpfs counts whole pages: room for the next scan's header and at least one
        // evaluation, at most a page more, far from the 40 of its budget.
        let room = (header + evaluation).div_ceil(4096) * 4096;
        let filler = fill(&rig.logs(), room);
        let holds = seen.holds.load(Ordering::Relaxed);
        client.send(start(PriorKind::Zero, SearchVars::Xyf, 40));
        let stopped = client.wait_for(&planner, "the scan stopped by the full disk", |s| {
            s.scan_id == first.scan_id + 1 && s.state == ScanState::Aborted as u32
        });
        let why = reason(&stopped).to_owned();
        assert!(
            why.contains("No space left") || why.to_lowercase().contains("space"),
            "{why}"
        );
        eventually("the probe held", || {
            seen.holds.load(Ordering::Relaxed) > holds
        });
        let at_stop = log::read(&log::path_of(&rig.logs(), stopped.scan_id)).unwrap();
        assert!(at_stop.end.is_none());
        assert!(!at_stop.evaluations.is_empty(), "{why}");
        // Room again: the next Start resumes the scan with everything written before.
        std::fs::remove_file(filler).unwrap();
        client.send(start(PriorKind::Zero, SearchVars::Xyf, 40));
        let done = client.wait_for(&planner, "the resumed scan's Done", |s| {
            s.scan_id == stopped.scan_id && s.state == ScanState::Done as u32
        });
        let c = check_log(&rig, done.scan_id);
        assert_eq!(
            c.evaluations[..at_stop.evaluations.len()],
            at_stop.evaluations[..],
            "nothing written before the disk filled up was lost"
        );
        assert!(matches!(c.end, Some(Line::Done(_))));
        // A log directory that turned read-only (the planner holds its lock file open there, so
        // the file system only remounts with the planner stopped): a planner started on it
        // refuses the Start with the reason, and nothing moves.
        drop(planner);
        fs.remount("ro");
        let targets = seen.targets.load(Ordering::Relaxed);
        let spawned = sono_ipc::now_ns();
        let second = rig.planner(1);
        client.wait_for(&second, "from the new planner", |s| {
            s.header.stamp_ns > spawned
        });
        client.send(start(PriorKind::Zero, SearchVars::Xy, 5));
        let refused = client.wait_for(&second, "the refused Start", |s| {
            reason(s).starts_with("Start rejected") || s.state == ScanState::Aborted as u32
        });
        let why = reason(&refused).to_owned();
        assert!(why.contains("Read-only file system"), "{why}");
        assert_ne!(refused.state, ScanState::Running as u32);
        assert_eq!(
            seen.targets.load(Ordering::Relaxed),
            targets,
            "a target was sent"
        );
        drop(second);
        fs.remount("rw");
    }
    stop.store(true, Ordering::Relaxed);
    world.join().unwrap();
    drop(fs);
}
