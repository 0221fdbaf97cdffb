//! The planner's process tests' harness: a private namespace and scan-log directory ([`Rig`]),
//! a planner process ([`Planner`]), a fake controller and scorer in one thread
//! ([`fake_world`], scoring with a synthetic quality [`Bump`]), a scan client ([`Client`]) and
//! the checks of a finished log ([`check_log`]). Each test binary uses what it needs.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use sono_bo::Pose;
use sono_ipc::types::*;
use sono_ipc::{Ipc, IpcSettings, Publisher, Subscriber, now_ns};
use sono_planner::log;

pub const DEADLINE: Duration = Duration::from_secs(600);

/// A synthetic quality: a Gaussian bump of the pose.
#[derive(Clone, Copy)]
pub struct Bump {
    pub centre: Pose,
    pub sigma_m: f64,
    pub sigma_n: f64,
    pub peak: f64,
}

impl Bump {
    pub fn q(&self, p: &Pose) -> f64 {
        let c = self.centre;
        let r2 = (p.x_m - c.x_m).powi(2) + (p.y_m - c.y_m).powi(2);
        let z = r2 / (2.0 * self.sigma_m.powi(2))
            + (p.force_n - c.force_n).powi(2) / (2.0 * self.sigma_n.powi(2));
        (self.peak * (-z).exp()).clamp(0.0, 1.0)
    }
}

pub const BUMP: Bump = Bump {
    centre: Pose {
        x_m: 0.11,
        y_m: 0.04,
        force_n: 15.0,
    },
    sigma_m: 0.02,
    sigma_n: 3.0,
    peak: 1.0,
};

pub struct Rig {
    pub settings: IpcSettings,
    pub dir: PathBuf,
}

impl Rig {
    pub fn new(name: &str) -> Self {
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

    pub fn logs(&self) -> PathBuf {
        self.dir.join("scans")
    }

    pub fn demos(&self) -> PathBuf {
        self.dir.join("demos.csv")
    }

    /// The shipped config with this rig's log directory, demonstrations file and K = `k`.
    pub fn config_with_k(&self, k: usize) -> PathBuf {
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

    pub fn planner(&self, run: usize) -> Planner {
        self.planner_with_k(run, 3)
    }

    /// A planner with K = `k`.
    pub fn planner_with_k(&self, run: usize, k: usize) -> Planner {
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

pub struct Planner {
    pub child: Child,
    pub stderr: PathBuf,
}

impl Planner {
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// Waits for the process to exit by itself.
    pub fn wait(&mut self) -> std::process::ExitStatus {
        self.child.wait().unwrap()
    }

    pub fn signal(&mut self, signal: i32) -> std::process::ExitStatus {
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
pub struct WorldLog {
    pub targets: AtomicU64,
    pub holds: AtomicU64,
    /// Set by a test: the controller reports a latched force trip.
    pub fault: AtomicBool,
    /// Stamp of the newest state published without a fault (0: none yet).
    pub clean_state_ns: AtomicU64,
    /// `model_id` of the scores (set by a test: the scorer restarted with another model).
    pub model_id: AtomicU64,
}

/// The fake controller and scorer, until `stop`.
pub fn fake_world(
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

pub struct Client {
    pub ipc: Ipc,
    pub commands: Publisher<ScanCommand>,
    pub status: Subscriber<ScanStatus>,
    pub seq: u64,
}

impl Client {
    pub fn new(rig: &Rig) -> Self {
        let ipc = Ipc::open(&rig.settings, "test-client").unwrap();
        Self {
            commands: ipc.publisher(topics::SCAN_COMMAND).unwrap(),
            status: ipc.subscriber(topics::SCAN_STATUS).unwrap(),
            ipc,
            seq: 0,
        }
    }

    pub fn send(&mut self, mut c: ScanCommand) {
        self.seq += 1;
        c.header = Header::new(self.seq, now_ns());
        self.commands.publish(&c).unwrap();
    }

    /// The newest valid status waiting, if any.
    pub fn latest(&self) -> Option<ScanStatus> {
        let mut newest = None;
        self.status.receive_all(|s| {
            if s.validate().is_ok() {
                newest = Some(*s);
            }
        });
        newest
    }

    /// Waits for a status that satisfies `done`, and returns it.
    pub fn wait_for(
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
pub fn eventually(what: &str, cond: impl Fn() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(start.elapsed() < DEADLINE, "never: {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

pub fn start(prior: PriorKind, vars: SearchVars, max_evals: u32) -> ScanCommand {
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

pub fn reason(s: &ScanStatus) -> &str {
    s.reason.as_str().unwrap_or("")
}

/// Demonstrations from "other patients": bumps shifted by about a centimetre and a newton.
pub fn write_demos(path: &Path) {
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
pub fn check_log(rig: &Rig, id: u64) -> log::Contents {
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
