//! The `sono-planner` process end to end, over real iceoryx2, against a fake controller and a
//! fake scorer written here (one thread: it echoes each target's sequence number, reports
//! settled 20 ms after a target arrives, and scores frames with a synthetic quality bump of the
//! pose). Full scans with both priors find the bump; a planner killed with SIGKILL mid-scan and
//! restarted resumes without losing or repeating an observation; SIGTERM exits 0 with a
//! consistent log; bad commands are rejected with a reason; CaptureDemo appends to the file;
//! nothing of the test's namespace stays in /dev/shm. No wall-clock time is asserted: the
//! deadlines below only turn a hang into a failure.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use sono_bo::Pose;
use sono_ipc::types::*;
use sono_ipc::{Ipc, IpcSettings, Publisher, Subscriber, now_ns};
use sono_planner::log::{self, Line};

const DEADLINE: Duration = Duration::from_secs(600);

/// A synthetic quality: a Gaussian bump of the pose.
#[derive(Clone, Copy)]
struct Bump {
    centre: Pose,
    sigma_m: f64,
    sigma_n: f64,
    peak: f64,
}

impl Bump {
    fn q(&self, p: &Pose) -> f64 {
        let c = self.centre;
        let r2 = (p.x_m - c.x_m).powi(2) + (p.y_m - c.y_m).powi(2);
        let z = r2 / (2.0 * self.sigma_m.powi(2))
            + (p.force_n - c.force_n).powi(2) / (2.0 * self.sigma_n.powi(2));
        (self.peak * (-z).exp()).clamp(0.0, 1.0)
    }
}

const BUMP: Bump = Bump {
    centre: Pose {
        x_m: 0.11,
        y_m: 0.04,
        force_n: 15.0,
    },
    sigma_m: 0.02,
    sigma_n: 3.0,
    peak: 1.0,
};

struct Rig {
    settings: IpcSettings,
    dir: PathBuf,
}

impl Rig {
    fn new(name: &str) -> Self {
        let ns = format!("pl{}-{name}", std::process::id());
        let dir = std::env::temp_dir().join(format!("sono-planner-e2e-{ns}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("ipc")).unwrap();
        Self {
            settings: IpcSettings {
                namespace: Namespace::new(&ns).unwrap(),
                root_dir: Some(dir.join("ipc").display().to_string()),
            },
            dir,
        }
    }

    fn logs(&self) -> PathBuf {
        self.dir.join("scans")
    }

    fn demos(&self) -> PathBuf {
        self.dir.join("demos.csv")
    }

    /// The shipped config with this rig's log directory, demonstrations file and K = `k`.
    fn config_with_k(&self, k: usize) -> PathBuf {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/sono.toml");
        let text = std::fs::read_to_string(shipped).unwrap();
        let mut out = String::new();
        for line in text.lines() {
            let key = line.split('=').next().unwrap_or("").trim();
            let replaced = match key {
                "scan_log_dir" => format!("scan_log_dir = {:?}", self.logs().display().to_string()),
                "demos_path" => format!("demos_path = {:?}", self.demos().display().to_string()),
                "samples_per_eval" => format!("samples_per_eval = {k}"),
                _ => line.to_string(),
            };
            out.push_str(&replaced);
            out.push('\n');
        }
        let path = self.dir.join("sono.toml");
        std::fs::write(&path, out).unwrap();
        path
    }

    fn planner(&self, run: usize) -> Planner {
        self.planner_with_k(run, 3)
    }

    /// A planner with K = `k`.
    fn planner_with_k(&self, run: usize, k: usize) -> Planner {
        let stderr = self.dir.join(format!("planner-{run}.stderr"));
        let child = Command::new(env!("CARGO_BIN_EXE_sono-planner"))
            // The test reads INFO lines: the shell's own log filter must not hide them.
            .env_remove("SONO_LOG")
            .arg("--config")
            .arg(self.config_with_k(k))
            .args(["--namespace", self.settings.namespace.as_str()])
            .arg("--ipc-root-dir")
            .arg(self.dir.join("ipc"))
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap();
        Planner { child, stderr }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let left = Ipc::end_namespace(&self.settings).unwrap();
            assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

struct Planner {
    child: Child,
    stderr: PathBuf,
}

impl Planner {
    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    fn signal(&mut self, signal: i32) -> std::process::ExitStatus {
        // SAFETY: kill(2) on our own child's pid; no memory is involved.
        assert_eq!(unsafe { libc::kill(self.child.id() as i32, signal) }, 0);
        self.child.wait().unwrap()
    }
}

impl Drop for Planner {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            self.signal(libc::SIGTERM);
        }
    }
}

/// What the fake world did.
#[derive(Default)]
struct WorldLog {
    targets: AtomicU64,
    holds: AtomicU64,
    /// Set by a test: the controller reports a latched force trip.
    fault: AtomicBool,
    /// Stamp of the newest state published without a fault (0: none yet).
    clean_state_ns: AtomicU64,
    /// `model_id` of the scores (set by a test: the scorer restarted with another model).
    model_id: AtomicU64,
}

/// The fake controller and scorer, until `stop`.
fn fake_world(
    settings: IpcSettings,
    bump: Bump,
    settled_at_start: bool,
    stop: Arc<AtomicBool>,
    seen: Arc<WorldLog>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let ipc = Ipc::open(&settings, "fake-world").unwrap();
        let states = ipc.publisher(topics::STATE).unwrap();
        let scores = ipc.publisher(topics::QUALITY).unwrap();
        let targets = ipc.subscriber(topics::TARGET).unwrap();
        let commands = ipc.subscriber(topics::COMMAND).unwrap();
        let mut pose = Pose::new(0.075, 0.075, 14.0);
        let mut target_seq = u64::from(settled_at_start);
        let mut moved_at = 0;
        let (mut seq, mut frame) = (0u64, 0u64);
        while !stop.load(Ordering::Relaxed) {
            let now = now_ns();
            targets.receive_all(|t| {
                if [t.x_m, t.y_m, t.force_n].iter().all(|v| v.is_finite()) {
                    pose = Pose::new(t.x_m, t.y_m, t.force_n);
                    target_seq = t.header.seq;
                    moved_at = now;
                    seen.targets.fetch_add(1, Ordering::Relaxed);
                }
            });
            commands.receive_all(|c| {
                if c.kind == CommandKind::Hold as u32 {
                    seen.holds.fetch_add(1, Ordering::Relaxed);
                }
            });
            let settled = target_seq != 0 && now - moved_at > 20_000_000;
            seq += 1;
            let mut s = RobotState::new(Header::new(seq, now));
            s.mode = ControlMode::Enabled as u32;
            if seen.fault.load(Ordering::Relaxed) {
                s.mode = ControlMode::Faulted as u32;
                s.fault_bits = 1;
            }
            let clean = s.fault_bits == 0;
            s.phase = ContactPhase::Hold as u32;
            s.settled = u32::from(settled);
            s.target_seq = target_seq;
            s.region_pos_m = [pose.x_m, pose.y_m, 0.0];
            s.contact_force_n = pose.force_n;
            s.target_x_m = pose.x_m;
            s.target_y_m = pose.y_m;
            s.target_force_n = pose.force_n;
            if states.publish(&s).is_ok() && clean {
                // Read after publishing: a status stamped later was published after the state.
                seen.clean_state_ns.store(now_ns(), Ordering::Relaxed);
            }
            if seq % 4 == 0 {
                frame += 1;
                let score = QualityScore {
                    header: Header::new(frame, now),
                    frame_seq: frame,
                    frame_stamp_ns: now,
                    q: bump.q(&pose),
                    probs: [0.0; QUALITY_CLASSES],
                    latency_ns: 0,
                    model_id: seen.model_id.load(Ordering::Relaxed),
                    method: QualityMethod::Segmentation as u32,
                    settled_at_capture: u32::from(settled),
                    region_pos_m: [pose.x_m, pose.y_m, 0.0],
                    contact_force_n: pose.force_n,
                };
                let _ = scores.publish(&score);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    })
}

struct Client {
    ipc: Ipc,
    commands: Publisher<ScanCommand>,
    status: Subscriber<ScanStatus>,
    seq: u64,
}

impl Client {
    fn new(rig: &Rig) -> Self {
        let ipc = Ipc::open(&rig.settings, "test-client").unwrap();
        Self {
            commands: ipc.publisher(topics::SCAN_COMMAND).unwrap(),
            status: ipc.subscriber(topics::SCAN_STATUS).unwrap(),
            ipc,
            seq: 0,
        }
    }

    fn send(&mut self, mut c: ScanCommand) {
        self.seq += 1;
        c.header = Header::new(self.seq, now_ns());
        self.commands.publish(&c).unwrap();
    }

    /// Waits for a status that satisfies `done`, and returns it.
    fn wait_for(
        &self,
        planner: &Planner,
        what: &str,
        done: impl Fn(&ScanStatus) -> bool,
    ) -> ScanStatus {
        let start = Instant::now();
        loop {
            let mut hit = None;
            self.status.receive_all(|s| {
                if hit.is_none() && s.validate().is_ok() && done(s) {
                    hit = Some(*s);
                }
            });
            if let Some(s) = hit {
                return s;
            }
            assert!(
                start.elapsed() < DEADLINE,
                "no status {what}; planner said:\n{}",
                planner.stderr()
            );
            self.status.wait(&self.ipc, Duration::from_millis(50));
        }
    }
}

/// Waits until `cond` holds (the fake world runs in its own thread).
fn eventually(what: &str, cond: impl Fn() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(start.elapsed() < DEADLINE, "never: {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn start(prior: PriorKind, vars: SearchVars, max_evals: u32) -> ScanCommand {
    ScanCommand {
        header: Header::new(0, 0),
        kind: ScanCommandKind::Start as u32,
        prior: prior as u32,
        vars: vars as u32,
        max_evals,
        fixed_force_n: BUMP.centre.force_n,
        deadline_ns: 0,
        demos_path: FixedStr::EMPTY,
        demos_csv: FixedStr::EMPTY,
        subject: FixedStr::EMPTY,
        reserved: 0,
    }
}

fn reason(s: &ScanStatus) -> &str {
    s.reason.as_str().unwrap_or("")
}

/// Demonstrations from "other patients": bumps shifted by about a centimetre and a newton.
fn write_demos(path: &Path) {
    let mut text = String::from("# test demos\nx_m,y_m,force_n,quality,subject\n");
    for (i, (dx, dy, df)) in [(0.012, -0.008, 1.0), (-0.01, 0.01, -1.0)]
        .iter()
        .enumerate()
    {
        let shifted = Bump {
            centre: Pose::new(
                BUMP.centre.x_m + dx,
                BUMP.centre.y_m + dy,
                BUMP.centre.force_n + df,
            ),
            ..BUMP
        };
        for (ox, oy, of) in [
            (0.0, 0.0, 0.0),
            (0.01, 0.005, 1.0),
            (-0.008, 0.01, -1.5),
            (0.004, -0.012, 0.5),
            (-0.012, -0.006, 2.0),
        ] {
            let p = Pose::new(
                shifted.centre.x_m + ox,
                shifted.centre.y_m + oy,
                shifted.centre.force_n + of,
            );
            text.push_str(&format!(
                "{},{},{},{:.4},s{i}\n",
                p.x_m,
                p.y_m,
                p.force_n,
                shifted.q(&p)
            ));
        }
    }
    std::fs::write(path, text).unwrap();
}

/// The log of scan `id`: its evaluations are 0, 1, ... with no pose twice, and it is finished.
fn check_log(rig: &Rig, id: u64) -> log::Contents {
    let c = log::read(&log::path_of(&rig.logs(), id)).unwrap();
    assert_eq!(c.warning, None);
    for (i, e) in c.evaluations.iter().enumerate() {
        assert_eq!(e.index, i);
        assert_eq!(e.scores.len(), 3);
    }
    for (i, a) in c.evaluations.iter().enumerate() {
        for b in &c.evaluations[..i] {
            assert_ne!(
                a.pose, b.pose,
                "evaluation {} repeats evaluation {}",
                a.index, b.index
            );
        }
    }
    c
}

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
