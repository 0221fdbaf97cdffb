//! Crash consistency of the planner's scan log: scans whose planner is killed (SIGKILL) at
//! random moments, restarted and told to start again, until each scan is done. Whatever moment
//! the kill hit (fitting the prior, creating the log, between evaluations, mid-write, mid-fsync),
//! no evaluation that was logged is lost or changed, none is counted twice, every log stays
//! readable, and the scan resumes to its end.
//!
//! `SONO_CRASH_SCANS` scans (4 by default, what CI runs); the campaign in RELIABILITY.md runs
//! 100 (`SONO_CRASH_SCANS=100 cargo test --release -p sono-planner --test crash_campaign --
//! --nocapture`). Kill moments come from a seeded generator (`SONO_CRASH_SEED`, default 1), so
//! a run can be repeated.

mod harness;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use harness::*;
use rand::{Rng, SeedableRng};
use sono_ipc::types::*;
use sono_planner::log::{self, Line};

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[test]
fn killed_planners_lose_no_evaluation_and_count_none_twice() {
    let scans = env_u64("SONO_CRASH_SCANS", 4);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(env_u64("SONO_CRASH_SEED", 1));
    let rig = Rig::new("crash");
    write_demos(&rig.demos());
    let dim = Bump { peak: 0.8, ..BUMP };
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(WorldLog::default());
    let world = fake_world(rig.settings.clone(), dim, false, stop.clone(), seen.clone());
    let (mut kills, mut runs, mut lost, mut twice, mut evaluations) =
        (0u64, 0usize, 0usize, 0usize, 0usize);
    let started = Instant::now();
    {
        let mut client = Client::new(&rig);
        let mut last_done = 0;
        for scan in 0..scans {
            let prior = if scan % 2 == 0 {
                PriorKind::Zero
            } else {
                PriorKind::Expert
            };
            let budget = 10;
            let mut id = None;
            // Every snapshot of the log taken at a kill: what must still be there at the end.
            let mut snapshots: Vec<Vec<sono_planner::machine::Evaluation>> = Vec::new();
            let id = loop {
                let spawned = sono_ipc::now_ns();
                let planner = rig.planner(runs);
                runs += 1;
                // A status of this planner, not one the killed one left in the queue: a Start
                // sent before the new planner listens would be lost.
                client.wait_for(&planner, "from the new planner", |s| {
                    s.header.stamp_ns > spawned
                });
                client.send(start(prior, SearchVars::Xyf, budget));
                // Where to kill: one run in five while it starts (fitting the prior, opening or
                // creating the log), the others once the next evaluation is logged and a random
                // 0-50 ms later (mid-move, mid-score, mid-write); at most 6 kills a scan.
                let logged = snapshots.last().map_or(0, Vec::len) as u32;
                let early = rng.random_range(0..5) == 0;
                let delay =
                    Duration::from_millis(rng.random_range(0..if early { 200 } else { 50 }));
                let spare = snapshots.len() >= 6;
                let t0 = Instant::now();
                let mut reached: Option<Instant> = None;
                let mut finished = None;
                loop {
                    if let Some(s) = client.latest() {
                        // This scan's id: the first newer than the last one done (a short scan
                        // may be Running and Done between two looks).
                        if id.is_none()
                            && s.scan_id > last_done
                            && s.state != ScanState::Idle as u32
                        {
                            id = Some(s.scan_id);
                        }
                        if Some(s.scan_id) == id && s.state == ScanState::Done as u32 {
                            finished = Some(s);
                            break;
                        }
                        if reached.is_none() && Some(s.scan_id) == id && s.iteration > logged {
                            reached = Some(Instant::now());
                        }
                    }
                    let due = if early {
                        t0.elapsed() >= delay
                    } else {
                        reached.is_some_and(|r| r.elapsed() >= delay)
                    };
                    if due && !spare {
                        break;
                    }
                    assert!(
                        t0.elapsed() < Duration::from_secs(120),
                        "scan {scan} made no progress in 120 s; the planner said:\n{}",
                        planner.stderr()
                    );
                    std::thread::sleep(Duration::from_millis(1));
                }
                if let Some(s) = finished {
                    drop(planner);
                    break s.scan_id;
                }
                let mut planner = planner;
                planner.signal(libc::SIGKILL);
                kills += 1;
                if let Some(id) = id {
                    // Readable after any kill: a torn last line is passed over, never an error.
                    let c = log::read(&log::path_of(&rig.logs(), id))
                        .unwrap_or_else(|e| panic!("scan {id} unreadable after a kill: {e}"));
                    let closed = matches!(c.end, Some(Line::Done(_)));
                    snapshots.push(c.evaluations);
                    // Killed after it wrote its Done line, before the status said so: done.
                    if closed {
                        break id;
                    }
                }
            };
            last_done = id;
            let c = check_log(&rig, id);
            let Some(Line::Done(d)) = &c.end else {
                panic!("scan {id} has no done line")
            };
            assert_eq!(d.result.evaluations, c.evaluations.len());
            assert!(c.evaluations.len() <= budget as usize);
            for snap in &snapshots {
                lost += snap
                    .iter()
                    .filter(|e| c.evaluations.get(e.index) != Some(e))
                    .count();
            }
            let mut indices: Vec<usize> = c.evaluations.iter().map(|e| e.index).collect();
            indices.dedup();
            twice += c.evaluations.len() - indices.len();
            evaluations += c.evaluations.len();
        }
    }
    stop.store(true, Ordering::Relaxed);
    world.join().unwrap();
    eprintln!(
        "crash campaign: {scans} scans, {runs} planner runs, {kills} SIGKILLs, {evaluations} \
         evaluations, {lost} lost, {twice} counted twice, {:.0} s",
        started.elapsed().as_secs_f64()
    );
    assert_eq!((lost, twice), (0, 0));
}
