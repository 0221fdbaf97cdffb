//! The `sono-planner` process end to end, over real iceoryx2, against a fake controller and a
//! fake scorer written here (one thread: it echoes each target's sequence number, reports
//! settled 20 ms after a target arrives, and scores frames with a synthetic quality bump of the
//! pose). Full scans with both priors find the bump; a planner killed with SIGKILL mid-scan and
//! restarted resumes without losing or repeating an observation; SIGTERM exits 0 with a
//! consistent log; bad commands are rejected with a reason; CaptureDemo appends to the file;
//! nothing of the test's namespace stays in /dev/shm. No wall-clock time is asserted: the
//! deadlines below only turn a hang into a failure.

mod harness;

use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use harness::*;
use sono_bo::Pose;
use sono_ipc::now_ns;
use sono_ipc::types::*;
use sono_planner::log::{self, Line};

fn full_scan(name: &str, prior: PriorKind, vars: SearchVars) {
    let rig = Rig::new(name);
    write_demos(&rig.demos());
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(WorldLog::default());
    let world = fake_world(
        rig.settings.clone(),
        BUMP,
        false,
        stop.clone(),
        seen.clone(),
    );
    {
        let mut planner = rig.planner(0);
        let mut client = Client::new(&rig);
        client.wait_for(&planner, "from a live planner", |_| true);
        client.send(start(prior, vars, 30));
        let done = client.wait_for(&planner, "Done", |s| {
            s.state == ScanState::Done as u32 || s.state == ScanState::Aborted as u32
        });
        assert_eq!(done.state, ScanState::Done as u32, "{}", reason(&done));
        assert!(
            done.best_q >= 0.9,
            "best {} ({})",
            done.best_q,
            reason(&done)
        );
        assert!(
            reason(&done).contains("holding the returned (plateau-force-peak) pose"),
            "{}",
            reason(&done)
        );
        // The returned pose is the posterior-mean maximum (config/sono.toml's rule), and its
        // true quality is high.
        let [x_m, y_m, force_n] = done.current_target;
        let returned_q = BUMP.q(&Pose { x_m, y_m, force_n });
        assert!(
            returned_q >= 0.85,
            "returned {:?}: q {returned_q}",
            done.current_target
        );
        let c = check_log(&rig, done.scan_id);
        assert_eq!(c.evaluations.len(), done.iteration as usize);
        let Some(Line::Done(d)) = &c.end else {
            panic!("no done line")
        };
        assert_eq!(d.result.evaluations, c.evaluations.len());
        assert_eq!(d.result.map.values.len(), 31 * 31);
        assert!(d.result.top[0].quality >= 0.9);
        assert_eq!(d.result.theta.is_some(), prior == PriorKind::Expert);
        eprintln!(
            "{name}: best q {:.3} after {} evaluations ({})",
            done.best_q,
            done.iteration,
            reason(&done)
        );
        assert_eq!(planner.signal(libc::SIGTERM).code(), Some(0));
    }
    stop.store(true, Ordering::Relaxed);
    world.join().unwrap();
    assert_eq!(
        seen.holds.load(Ordering::Relaxed),
        0,
        "no Hold in a good scan"
    );
}

#[test]
fn a_zero_prior_xy_scan_finds_the_bump_and_holds_the_best_pose() {
    full_scan("zero-xy", PriorKind::Zero, SearchVars::Xy);
}

#[test]
fn an_expert_prior_xyf_scan_finds_the_bump_and_holds_the_best_pose() {
    full_scan("expert-xyf", PriorKind::Expert, SearchVars::Xyf);
}

#[test]
fn a_planner_killed_mid_scan_resumes_on_start_without_losing_or_repeating_an_observation() {
    let rig = Rig::new("kill");
    // A dim bump: the scan never reaches the quality threshold and runs to its budget.
    let dim = Bump { peak: 0.8, ..BUMP };
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(WorldLog::default());
    let world = fake_world(rig.settings.clone(), dim, false, stop.clone(), seen.clone());
    {
        let mut client = Client::new(&rig);
        let mut first = rig.planner(0);
        client.wait_for(&first, "from a live planner", |_| true);
        client.send(start(PriorKind::Zero, SearchVars::Xy, 12));
        let s = client.wait_for(&first, "4 observations", |s| s.iteration >= 4);
        let id = s.scan_id;
        let killed = first.signal(libc::SIGKILL);
        assert!(!killed.success());
        let at_kill = log::read(&log::path_of(&rig.logs(), id)).unwrap();
        assert!(at_kill.end.is_none());
        let logged = at_kill.evaluations.len();
        assert!(logged >= 4);

        let second = rig.planner(1);
        let idle = client.wait_for(&second, "announcing the unfinished scan", |s| {
            reason(s).contains("unfinished")
        });
        assert_eq!((idle.scan_id, idle.state), (id, ScanState::Idle as u32));
        assert_eq!(idle.iteration as usize, logged);
        client.send(start(PriorKind::Zero, SearchVars::Xy, 12));
        let done = client.wait_for(&second, "Done", |s| s.state == ScanState::Done as u32);
        assert_eq!(done.scan_id, id, "resumed, not restarted");
        let c = check_log(&rig, id);
        // Runs on to its end (the budget of 12, or EI negligible on the dim bump).
        assert!(c.evaluations.len() > logged && c.evaluations.len() <= 12);
        assert_eq!(c.evaluations.len(), done.iteration as usize);
        assert_eq!(
            c.evaluations[..logged],
            at_kill.evaluations[..],
            "nothing logged was lost"
        );
        let Some(Line::Done(d)) = &c.end else {
            panic!("no done line")
        };
        assert_eq!(d.result.evaluations, c.evaluations.len());
        eprintln!(
            "killed after {logged} logged evaluations; done after {}",
            c.evaluations.len()
        );
        assert_eq!(log::scan_ids(&rig.logs()).unwrap(), vec![id]);
        // The same scan without the kill: a new log, and the very same evaluations.
        client.send(start(PriorKind::Zero, SearchVars::Xy, 12));
        let again = client.wait_for(&second, "the second Done", |s| {
            s.scan_id == id + 1 && s.state == ScanState::Done as u32
        });
        let uninterrupted = check_log(&rig, again.scan_id);
        let poses = |c: &log::Contents| -> Vec<(Pose, f64)> {
            c.evaluations.iter().map(|e| (e.pose, e.quality)).collect()
        };
        assert_eq!(poses(&c), poses(&uninterrupted));
        drop(second);
    }
    stop.store(true, Ordering::Relaxed);
    world.join().unwrap();
}

/// Starts planner 0, a zero-prior (x, y) scan of 12, and kills the planner (SIGKILL) after 3
/// observations; returns the scan's id.
fn scan_then_kill(rig: &Rig, client: &mut Client) -> u64 {
    let mut first = rig.planner(0);
    client.wait_for(&first, "from a live planner", |_| true);
    client.send(start(PriorKind::Zero, SearchVars::Xy, 12));
    let id = client
        .wait_for(&first, "3 observations", |s| s.iteration >= 3)
        .scan_id;
    first.signal(libc::SIGKILL);
    id
}

#[test]
fn a_start_is_refused_while_the_newest_log_is_unreadable_and_a_changed_config_starts_anew() {
    let rig = Rig::new("unreadable");
    let dim = Bump { peak: 0.8, ..BUMP };
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(WorldLog::default());
    let world = fake_world(rig.settings.clone(), dim, false, stop.clone(), seen.clone());
    {
        let mut client = Client::new(&rig);
        let id = scan_then_kill(&rig, &mut client);
        let path = log::path_of(&rig.logs(), id);
        let whole = std::fs::read(&path).unwrap();
        let text = String::from_utf8(whole.clone()).unwrap();
        let mut lines: Vec<&str> = text.lines().collect();
        lines[2] = "{\"observation\": garbled}";
        std::fs::write(&path, lines.join("\n") + "\n").unwrap();

        let second = rig.planner(1);
        let idle = client.wait_for(&second, "announcing the unreadable log", |s| {
            reason(s).contains("unreadable")
        });
        assert!(reason(&idle).contains("line 3"), "{}", reason(&idle));
        let targets = seen.targets.load(Ordering::Relaxed);
        client.send(start(PriorKind::Zero, SearchVars::Xy, 12));
        let refused = client.wait_for(&second, "the Start refused", |s| {
            reason(s).starts_with("Start rejected")
        });
        let why = reason(&refused);
        assert!(
            why.contains(&path.display().to_string())
                && why.contains("line 3")
                && why.contains("move aside"),
            "{why}"
        );
        std::thread::sleep(Duration::from_millis(300));
        assert_eq!(
            seen.targets.load(Ordering::Relaxed),
            targets,
            "no target after a refused Start"
        );
        assert_eq!(
            log::scan_ids(&rig.logs()).unwrap(),
            vec![id],
            "no new scan over the old one"
        );
        drop(second);

        // Mended, but the planner now takes 4 scores per evaluation: the old scan's are 3 each,
        // so it is not resumed; it is closed and a new scan starts.
        std::fs::write(&path, &whole).unwrap();
        let third = rig.planner_with_k(2, 4);
        client.wait_for(&third, "announcing the unfinished scan", |s| {
            reason(s).contains("unfinished")
        });
        client.send(start(PriorKind::Zero, SearchVars::Xy, 12));
        client.wait_for(&third, "a new scan observing", |s| {
            s.scan_id == id + 1 && s.iteration >= 1
        });
        match log::read(&path).unwrap().end {
            Some(Line::Abandoned(e)) => {
                assert!(e.reason.contains("scores per evaluation"), "{}", e.reason)
            }
            other => panic!("{other:?}"),
        }
        drop(third);
    }
    stop.store(true, Ordering::Relaxed);
    world.join().unwrap();
}

#[test]
fn a_scan_is_scored_by_one_scorer_across_a_restart_and_within_a_run() {
    let rig = Rig::new("scorer");
    let dim = Bump { peak: 0.8, ..BUMP };
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(WorldLog::default());
    let world = fake_world(rig.settings.clone(), dim, false, stop.clone(), seen.clone());
    {
        let mut client = Client::new(&rig);
        let id = scan_then_kill(&rig, &mut client);
        // While the planner was down, the scorer came back with another model.
        seen.model_id.store(7, Ordering::Relaxed);
        let second = rig.planner(1);
        client.wait_for(&second, "announcing the unfinished scan", |s| {
            reason(s).contains("unfinished")
        });
        std::thread::sleep(Duration::from_millis(300));
        client.send(start(PriorKind::Zero, SearchVars::Xy, 12));
        client.wait_for(&second, "a new scan observing", |s| {
            s.scan_id == id + 1 && s.iteration >= 1
        });
        match log::read(&log::path_of(&rig.logs(), id)).unwrap().end {
            Some(Line::Abandoned(e)) => assert!(e.reason.contains("the scorer"), "{}", e.reason),
            other => panic!("{other:?}"),
        }
        // And mid-scan: its scores are model 7's; a score of another ends it, held.
        let holds = seen.holds.load(Ordering::Relaxed);
        seen.model_id.store(9, Ordering::Relaxed);
        let aborted = client.wait_for(&second, "the scan aborted", |s| {
            s.scan_id == id + 1 && s.state == ScanState::Aborted as u32
        });
        assert!(
            reason(&aborted).contains("a score of"),
            "{}",
            reason(&aborted)
        );
        eventually("the Hold", || seen.holds.load(Ordering::Relaxed) > holds);
        let c = log::read(&log::path_of(&rig.logs(), id + 1)).unwrap();
        assert!(
            c.evaluations
                .iter()
                .all(|e| e.scorer.is_some_and(|s| s.model_id == 7)),
            "{:?}",
            c.evaluations.iter().map(|e| e.scorer).collect::<Vec<_>>()
        );
        drop(second);
    }
    stop.store(true, Ordering::Relaxed);
    world.join().unwrap();
}

#[test]
fn a_second_planner_on_the_same_scan_log_directory_exits_with_a_clear_error() {
    let rig = Rig::new("dirlock");
    let first = rig.planner(0);
    eventually("the first planner is ready", || {
        first.stderr().contains("ready in namespace")
    });
    // Another namespace, the same config: it would append to the first one's logs.
    let out = Command::new(env!("CARGO_BIN_EXE_sono-planner"))
        .env_remove("SONO_LOG")
        .arg("--config")
        .arg(rig.dir.join("sono.toml"))
        .args([
            "--namespace",
            &format!("{}-other", rig.settings.namespace.as_str()),
        ])
        .arg("--ipc-root-dir")
        .arg(rig.dir.join("ipc"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("is in use by another sono-planner") && stderr.contains("planner.lock"),
        "{stderr}"
    );
    drop(first);
}

#[test]
fn sigterm_mid_scan_exits_zero_and_leaves_a_resumable_log() {
    let rig = Rig::new("term");
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(WorldLog::default());
    let world = fake_world(
        rig.settings.clone(),
        BUMP,
        false,
        stop.clone(),
        seen.clone(),
    );
    {
        let mut client = Client::new(&rig);
        let mut planner = rig.planner(0);
        client.wait_for(&planner, "from a live planner", |_| true);
        client.send(start(PriorKind::Zero, SearchVars::Xy, 30));
        let s = client.wait_for(&planner, "2 observations", |s| s.iteration >= 2);
        let targets_before = seen.targets.load(Ordering::Relaxed);
        let status = planner.signal(libc::SIGTERM);
        assert_eq!(status.code(), Some(0), "{}", planner.stderr());
        assert!(planner.stderr().contains("the controller keeps holding"));
        let (_, c) = log::newest_unfinished(&rig.logs()).unwrap().unwrap();
        assert_eq!(c.header.scan_id, s.scan_id);
        assert_eq!(c.warning, None, "every line whole");
        assert!(seen.targets.load(Ordering::Relaxed) <= targets_before + 1);
        assert_eq!(
            seen.holds.load(Ordering::Relaxed),
            0,
            "exit sends nothing to the robot"
        );
    }
    stop.store(true, Ordering::Relaxed);
    world.join().unwrap();
}

#[test]
fn rejects_bad_commands_with_a_reason_and_captures_a_demonstration_while_settled() {
    let rig = Rig::new("cmds");
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(WorldLog::default());
    let world = fake_world(rig.settings.clone(), BUMP, true, stop.clone(), seen.clone());
    {
        let mut client = Client::new(&rig);
        let planner = rig.planner(0);
        client.wait_for(&planner, "from a live planner", |_| true);
        // An unknown command kind.
        client.send(ScanCommand {
            kind: 9,
            ..start(PriorKind::Zero, SearchVars::Xy, 5)
        });
        client.wait_for(&planner, "rejecting kind 9", |s| {
            reason(s).contains("command rejected: kind = 9")
        });
        // Demonstrations sent with a bad number on line 3, named after the client's file.
        client.send(ScanCommand {
            demos_path: FixedStr::new("/home/someone/bad.csv"),
            demos_csv: FixedStr::new(
                "x_m,y_m,force_n,quality,subject\n0.1,0.1,14,0.5,a\n0.1,x,14,0.5,a\n",
            ),
            ..start(PriorKind::Expert, SearchVars::Xy, 5)
        });
        let s = client.wait_for(&planner, "rejecting the demos", |s| {
            reason(s).contains("line 3")
        });
        assert!(reason(&s).contains("bad.csv"), "{}", reason(&s));
        // A file the client names without sending it is never opened: the configured one is
        // fitted (here absent: refused, naming it, never the client's file).
        let secret = rig.dir.join("secret.csv");
        std::fs::write(&secret, "root:x:0:0:root:/root:/bin/bash\n").unwrap();
        client.send(ScanCommand {
            demos_path: FixedStr::new(&secret.display().to_string()),
            ..start(PriorKind::Expert, SearchVars::Xy, 5)
        });
        let s = client.wait_for(&planner, "refusing without the configured file", |s| {
            reason(s).starts_with("Start rejected") && reason(s).contains("demos.csv")
        });
        assert!(!reason(&s).contains("root"), "{}", reason(&s));
        // A Start past its deadline (its client gave up) is refused and never runs.
        client.send(ScanCommand {
            deadline_ns: now_ns() - 1_000_000,
            ..start(PriorKind::Zero, SearchVars::Xy, 5)
        });
        let s = client.wait_for(&planner, "refusing the expired Start", |s| {
            reason(s).contains("expired")
        });
        assert_ne!(s.state, ScanState::Running as u32);
        std::thread::sleep(Duration::from_millis(300));
        let s = client.wait_for(&planner, "a later status", |_| true);
        assert_ne!(s.state, ScanState::Running as u32, "{}", reason(&s));
        // A fixed force outside the region's force range.
        client.send(ScanCommand {
            fixed_force_n: 30.0,
            ..start(PriorKind::Zero, SearchVars::Xy, 5)
        });
        client.wait_for(&planner, "rejecting the force", |s| {
            reason(s).contains("fixed force")
        });
        // CaptureDemo outside the configured file's directory, or to a file not .csv.
        for outside in [
            "/etc/cron.d/demos.csv".to_string(),
            rig.dir.join("x.sh").display().to_string(),
        ] {
            client.send(ScanCommand {
                kind: ScanCommandKind::CaptureDemo as u32,
                subject: FixedStr::new("tester"),
                demos_path: FixedStr::new(&outside),
                ..start(PriorKind::Zero, SearchVars::Xy, 5)
            });
            let tag = format!("{} rejected", capture_reply(client.seq));
            let s = client.wait_for(&planner, "refusing the capture file", |s| {
                reason(s).starts_with(&tag)
            });
            assert!(
                reason(&s).contains("written only to .csv files in"),
                "{}",
                reason(&s)
            );
        }
        // CaptureDemo without a subject, then with one.
        client.send(ScanCommand {
            kind: ScanCommandKind::CaptureDemo as u32,
            ..start(PriorKind::Zero, SearchVars::Xy, 5)
        });
        client.wait_for(&planner, "rejecting no subject", |s| {
            reason(s).contains("a subject label is needed")
        });
        let capture = ScanCommand {
            kind: ScanCommandKind::CaptureDemo as u32,
            subject: FixedStr::new("tester"),
            ..start(PriorKind::Zero, SearchVars::Xy, 5)
        };
        // Retried while the planner has seen fewer than K settled scores since it started; each
        // answer is found by its command's number (a status may still carry the last one).
        let s = loop {
            client.send(capture);
            let tag = format!("{} ", capture_reply(client.seq));
            let s = client.wait_for(&planner, "a capture outcome", |s| {
                reason(s).starts_with(&tag)
            });
            if reason(&s).starts_with(&format!("{tag}ok: ")) {
                break s;
            }
            assert!(reason(&s).ends_with("wait and retry"), "{}", reason(&s));
            std::thread::sleep(Duration::from_millis(20));
        };
        assert!(reason(&s).contains(",tester in "), "{}", reason(&s));
        let text = std::fs::read_to_string(rig.demos()).unwrap();
        let demos = sono_bo::parse_demonstrations(&text).unwrap();
        assert_eq!(demos.len(), 1);
        assert_eq!(demos[0].subject, "tester");
        assert!(
            (demos[0].pose.x_m - 0.075).abs() < 1e-4 && (demos[0].pose.force_n - 14.0).abs() < 1e-3
        );
        assert!((demos[0].quality - BUMP.q(&Pose::new(0.075, 0.075, 14.0))).abs() < 1e-3);
        drop(planner);
    }
    stop.store(true, Ordering::Relaxed);
    world.join().unwrap();
}

#[test]
fn a_controller_fault_aborts_with_hold_and_the_next_start_resumes_the_scan() {
    let rig = Rig::new("fault");
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(WorldLog::default());
    let world = fake_world(
        rig.settings.clone(),
        BUMP,
        false,
        stop.clone(),
        seen.clone(),
    );
    {
        let mut client = Client::new(&rig);
        let planner = rig.planner(0);
        client.wait_for(&planner, "from a live planner", |_| true);
        client.send(start(PriorKind::Zero, SearchVars::Xy, 30));
        let running = client.wait_for(&planner, "1 observation", |s| s.iteration >= 1);
        seen.fault.store(true, Ordering::Relaxed);
        let aborted = client.wait_for(&planner, "Aborted", |s| {
            s.state == ScanState::Aborted as u32
        });
        assert!(
            reason(&aborted).contains("ForceTrip"),
            "{}",
            reason(&aborted)
        );
        assert!(
            reason(&aborted).starts_with("aborted, holding"),
            "{}",
            reason(&aborted)
        );
        eventually("Hold reaches the controller", || {
            seen.holds.load(Ordering::Relaxed) >= 1
        });
        let targets = seen.targets.load(Ordering::Relaxed);
        client.send(start(PriorKind::Zero, SearchVars::Xy, 30));
        // Refused at once: a second Hold, and no target for the faulted controller.
        eventually("a second Hold", || seen.holds.load(Ordering::Relaxed) >= 2);
        let refused = client.wait_for(&planner, "Aborted again", |s| {
            s.state == ScanState::Aborted as u32 && s.header.seq > aborted.header.seq
        });
        assert!(
            reason(&refused).contains("ForceTrip"),
            "{}",
            reason(&refused)
        );
        assert_eq!(
            seen.targets.load(Ordering::Relaxed),
            targets,
            "no target while faulted"
        );
        seen.fault.store(false, Ordering::Relaxed);
        // The planner reads commands before states in each poll, so a Start sent too early
        // meets the old fault and is refused again. Its status is published only right after a
        // poll (on a change, or every half second): two statuses stamped after a fault-free
        // state was published bracket a poll that took that state in, so a Start sent after
        // them meets the cleared fault.
        let before = seen.clean_state_ns.load(Ordering::Relaxed);
        eventually("a fault-free state", || {
            seen.clean_state_ns.load(Ordering::Relaxed) > before
        });
        let clean_at = seen.clean_state_ns.load(Ordering::Relaxed);
        let first = client.wait_for(&planner, "a status after the cleared fault", |s| {
            s.header.stamp_ns > clean_at
        });
        client.wait_for(&planner, "the status after that", |s| {
            s.header.seq > first.header.seq
        });
        client.send(start(PriorKind::Zero, SearchVars::Xy, 30));
        let done = client.wait_for(&planner, "Done", |s| s.state == ScanState::Done as u32);
        assert_eq!(
            done.scan_id, running.scan_id,
            "the aborted scan was resumed"
        );
        check_log(&rig, done.scan_id);
        drop(planner);
    }
    stop.store(true, Ordering::Relaxed);
    world.join().unwrap();
}
