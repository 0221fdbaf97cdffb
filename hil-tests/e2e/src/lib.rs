//! The harness of the end-to-end tests: a [`Rig`] runs the real binaries (the HIL world, the
//! controller, the scorer, the planner, sonoctl) as separate processes in a private IPC
//! namespace, watches the controller's state from a thread of its own, and stops everything
//! (SIGTERM, then SIGKILL) and checks that no shared-memory file is left when it is dropped.
//!
//! The binaries are those of the same `cargo test --workspace --release` build, found next to
//! the test executable (`target/release/`). Cargo builds a package's binary only for that
//! package's own integration tests, so each package whose binary runs here has one
//! (`tests/command_line.rs` in sonoctl and sono-control, for example).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use sono_ipc::{Ipc, IpcSettings, Publisher, now_ns};
use sono_ipc_types::{
    CommandKind, ControlCommand, ControlMode, Header, Namespace, ProbeTarget, RobotState, topics,
};

/// Path of a workspace binary built by the same `cargo test --release` run.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/..");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: run the tests as `cargo test --workspace --release` (a package's binary is \
         built only for its own integration tests, so every binary run here needs one in its \
         package: see clients/sonoctl/tests/command_line.rs), or `cargo build --release --workspace` first",
        path.display()
    );
    path
}

/// What the state watcher saw since the rig started.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    /// Largest measured contact force.
    pub max_force_n: f64,
    /// Every state received, at most one per millisecond (the newest 60 s).
    pub states: Vec<RobotState>,
}

/// The test's own publishers (dropped before its node).
struct Link {
    commands: Publisher<ControlCommand>,
    targets: Publisher<ProbeTarget>,
    _ipc: Ipc,
}

/// Held by every live [`Rig`] of a test binary: one rig at a time. A deployment runs one
/// controller per machine; nine real-time controllers (SCHED_FIFO, all on the last CPU) and their
/// fake arms at once on a 2-core VM starve each other, and the controller then rightly latches
/// FeedbackStale (seen in a CI run: 'holds 16 N' timed out with fault 0x2).
static ONE_RIG_AT_A_TIME: Mutex<()> = Mutex::new(());

/// One running deployment in a private namespace.
pub struct Rig {
    /// The namespace.
    pub namespace: String,
    /// Private temporary directory: config, logs, reports.
    pub dir: PathBuf,
    /// The rig's deployment file (a copy of config/sono.toml pointing into `dir`).
    pub config: PathBuf,
    children: Vec<(String, Child)>,
    link: Option<Link>,
    trace: Arc<Mutex<Trace>>,
    stop_watch: Arc<AtomicBool>,
    watcher: Option<std::thread::JoinHandle<()>>,
    /// Released last, after `Drop` has stopped every process.
    _one_at_a_time: MutexGuard<'static, ()>,
}

/// The Python of the peers' virtual environment (python-can, python-canopen, iceoryx2's
/// bindings and our `clients/python` package, pinned in `hil-tests/peers/requirements.txt`):
/// `$SONO_PEERS_PYTHON`, else `.venv-peers/bin/python` in the repository, which `.ci/peers`
/// makes.
pub fn peers_python() -> PathBuf {
    let path = std::env::var_os("SONO_PEERS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv-peers/bin/python"));
    assert!(
        path.exists(),
        "{} is missing: the peer tests run python-canopen and python-can from a virtual \
         environment that `.ci/peers` makes (or set SONO_PEERS_PYTHON)",
        path.display()
    );
    path
}

/// The repository's root folder.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .expect("repository root")
}

impl Rig {
    /// A rig named `name` (unique per test), with the shipped config adapted by `edit`.
    pub fn new(name: &str, edit: impl FnOnce(String) -> String) -> Self {
        // A test that failed (panicked) with its rig still frees the lock for the next one.
        let one_at_a_time = ONE_RIG_AT_A_TIME
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        let namespace = format!("e{}-{name}", std::process::id());
        let dir = std::env::temp_dir().join(format!("sono-e2e-{namespace}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let shipped = std::fs::read_to_string(repo_root().join("config/sono.toml")).unwrap();
        // The rig's own demonstrations file: the planner writes captures only beside it.
        let demos = dir.join("demos.csv");
        std::fs::copy(repo_root().join("config/demos.csv"), &demos).unwrap();
        let text = shipped
            .replace(
                "demos_path = \"config/demos.csv\"",
                &format!("demos_path = \"{}\"", demos.display()),
            )
            .replace(
                "fault_report_dir = \"/tmp/sono/faults\"",
                &format!("fault_report_dir = \"{}/faults\"", dir.display()),
            )
            .replace(
                "scan_log_dir = \"/tmp/sono/scans\"",
                &format!("scan_log_dir = \"{}/scans\"", dir.display()),
            )
            .replace(
                "namespace = \"sono\"",
                &format!("namespace = \"{namespace}\""),
            );
        let config = dir.join("sono.toml");
        std::fs::write(&config, edit(text)).unwrap();
        let settings = IpcSettings {
            namespace: Namespace::new(&namespace).unwrap(),
            root_dir: None,
        };
        let ipc = Ipc::open(&settings, "e2e-test").unwrap();
        let link = Link {
            commands: ipc.publisher(topics::COMMAND).unwrap(),
            targets: ipc.publisher(topics::TARGET).unwrap(),
            _ipc: ipc,
        };
        let trace = Arc::new(Mutex::new(Trace::default()));
        let stop_watch = Arc::new(AtomicBool::new(false));
        let watcher = {
            let (trace, stop, settings) = (trace.clone(), stop_watch.clone(), settings.clone());
            Some(std::thread::spawn(move || {
                watch_states(&settings, &trace, &stop)
            }))
        };
        Self {
            namespace,
            dir,
            config,
            children: Vec::new(),
            link: Some(link),
            trace,
            stop_watch,
            watcher,
            _one_at_a_time: one_at_a_time,
        }
    }

    fn link(&self) -> &Link {
        self.link.as_ref().expect("link lives until drop")
    }

    /// Starts a workspace binary with `args`; its output goes to `<dir>/<name>.log`.
    pub fn spawn(&mut self, name: &str, args: &[&str]) {
        let log = std::fs::File::create(self.dir.join(format!("{name}.log"))).unwrap();
        let child = Command::new(binary(name))
            .args(args)
            // Tests read INFO lines of these logs: the shell's own filter must not hide them.
            .env_remove("SONO_LOG")
            .current_dir(repo_root())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        self.children.push((name.to_owned(), child));
    }

    /// Starts a program that is not ours (a peer: python-canopen, ...) with `args`, as
    /// [`Rig::spawn`] does: output to `<dir>/<name>.log`, stopped with the rig.
    pub fn spawn_program(&mut self, name: &str, program: &Path, args: &[&str]) {
        let log = std::fs::File::create(self.dir.join(format!("{name}.log"))).unwrap();
        let child = Command::new(program)
            .args(args)
            .current_dir(repo_root())
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name} ({}): {e}", program.display()));
        self.children.push((name.to_owned(), child));
    }

    /// Waits until a started process exits by itself and returns its exit code (`None`: still
    /// running after `timeout`, then killed).
    pub fn wait_exit(&mut self, name: &str, timeout: Duration) -> Option<i32> {
        let index = self
            .children
            .iter()
            .position(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no process {name}"));
        let (_, mut child) = self.children.remove(index);
        exit_within(&mut child, timeout)
    }

    /// The whole log of a started process so far.
    pub fn log(&self, name: &str) -> String {
        std::fs::read_to_string(self.dir.join(format!("{name}.log"))).unwrap_or_default()
    }

    /// Waits until the log of `name` has a line containing `needle`; panics with the logs after
    /// `timeout`.
    pub fn wait_for_log(&self, name: &str, needle: &str, timeout: Duration) {
        let start = Instant::now();
        while !self.log(name).contains(needle) {
            assert!(
                start.elapsed() < timeout,
                "{name} did not log {needle:?} within {timeout:?}\n{}",
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Runs a workspace binary to completion and returns (exit code, stdout, stderr).
    pub fn run(&self, name: &str, args: &[&str]) -> (i32, String, String) {
        let out = Command::new(binary(name))
            .args(args)
            .current_dir(repo_root())
            .env_remove("SONO_LOG")
            .stdin(Stdio::null())
            .output()
            .unwrap();
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into(),
            String::from_utf8_lossy(&out.stderr).into(),
        )
    }

    /// Kills a started process with SIGKILL (no clean-up of its own).
    pub fn kill(&mut self, name: &str) {
        let (_, child) = self
            .children
            .iter_mut()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no process {name}"));
        child.kill().unwrap();
        child.wait().unwrap();
    }

    /// Sends `signal` (SIGSTOP, SIGCONT, ...) to a started process.
    pub fn signal(&self, name: &str, signal: i32) {
        let (_, child) = self
            .children
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no process {name}"));
        // SAFETY: kill(2) on our own child's pid.
        let rc = unsafe { libc::kill(child.id() as i32, signal) };
        assert_eq!(rc, 0, "signal {signal} to {name}");
    }

    /// The process id of a started process.
    pub fn pid(&self, name: &str) -> u32 {
        self.children
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no process {name}"))
            .1
            .id()
    }

    /// Sends SIGTERM to a started process and returns its exit code.
    pub fn terminate(&mut self, name: &str, timeout: Duration) -> Option<i32> {
        let index = self
            .children
            .iter()
            .position(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no process {name}"));
        let (_, mut child) = self.children.remove(index);
        terminate(&mut child, timeout)
    }

    /// The process logs so far, for failure messages.
    pub fn logs(&self) -> String {
        let mut text = String::new();
        for (name, _) in &self.children {
            let mut s = String::new();
            if let Ok(mut f) = std::fs::File::open(self.dir.join(format!("{name}.log"))) {
                let _ = f.read_to_string(&mut s);
            }
            let tail: String = s
                .lines()
                .rev()
                .take(40)
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect::<Vec<_>>()
                .join("\n");
            text.push_str(&format!("--- {name} (last 40 lines)\n{tail}\n"));
        }
        text
    }

    /// The newest state seen.
    pub fn state(&self) -> Option<RobotState> {
        self.trace.lock().unwrap().states.last().copied()
    }

    /// A copy of what the watcher saw.
    pub fn trace(&self) -> Trace {
        self.trace.lock().unwrap().clone()
    }

    /// Waits until a state satisfies `done`, or panics with the last state and the logs.
    pub fn wait_for(
        &self,
        what: &str,
        timeout: Duration,
        done: impl Fn(&RobotState) -> bool,
    ) -> RobotState {
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Some(state) = self.state()
                && done(&state)
            {
                return state;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        panic!(
            "timed out after {timeout:?} waiting for {what}; last state: {:?}\n{}",
            self.state().map(|s| summary(&s)),
            self.logs()
        );
    }

    /// Sends a command to the controller.
    pub fn command(&self, kind: CommandKind) {
        self.link()
            .commands
            .publish(&ControlCommand::new(Header::new(now_ns(), now_ns()), kind))
            .unwrap();
    }

    /// Sends a target to the controller; returns its sequence number.
    pub fn target(&self, x_m: f64, y_m: f64, force_n: f64) -> u64 {
        let seq = now_ns();
        self.link()
            .targets
            .publish(&ProbeTarget::new(
                Header::new(seq, now_ns()),
                x_m,
                y_m,
                force_n,
            ))
            .unwrap();
        seq
    }

    /// Sends an arbitrary (possibly invalid) target.
    pub fn raw_target(&self, target: &ProbeTarget) {
        self.link().targets.publish(target).unwrap();
    }

    /// Starts world + controller and waits until the controller has configured the drives.
    pub fn start_controller_on_flat_surface(&mut self) {
        self.start_controller_on_flat_surface_with(&[]);
    }

    /// As [`Rig::start_controller_on_flat_surface`], with more arguments for `sono-fake-arm`
    /// (e.g. `--ft-mount-rpy-deg`, a sensor mounted otherwise than the config says).
    pub fn start_controller_on_flat_surface_with(&mut self, arm_args: &[&str]) {
        let config = self.config.display().to_string();
        let mut args = vec!["--config", &config];
        args.extend_from_slice(arm_args);
        self.spawn("sono-fake-arm", &args);
        self.spawn(
            "sono-control",
            &["--config", &config, "--rt", "best-effort"],
        );
        self.wait_for(
            "the drives to be configured",
            Duration::from_secs(20),
            |s| s.mode == ControlMode::Disabled as u32,
        );
    }

    /// Starts the HIL world on `phantom` (a file under hil-tests/phantoms/) and the controller,
    /// and waits until the controller has configured the drives.
    pub fn start_world_and_controller(&mut self, phantom: &str) {
        let config = self.config.display().to_string();
        let phantom = repo_root()
            .join("hil-tests/phantoms")
            .join(phantom)
            .display()
            .to_string();
        self.spawn(
            "sono-hil",
            &["world", "--phantom", &phantom, "--config", &config],
        );
        self.spawn(
            "sono-control",
            &["--config", &config, "--rt", "best-effort"],
        );
        self.wait_for(
            "the drives to be configured",
            Duration::from_secs(20),
            |s| s.mode == ControlMode::Disabled as u32,
        );
    }

    /// The test's IPC settings (to open subscribers of its own).
    pub fn ipc_settings(&self) -> IpcSettings {
        IpcSettings {
            namespace: Namespace::new(&self.namespace).unwrap(),
            root_dir: None,
        }
    }

    /// Enables the drives, sends a target and waits until the controller has settled on it.
    pub fn enable_and_settle(&self, x_m: f64, y_m: f64, force_n: f64) -> RobotState {
        self.command(CommandKind::Enable);
        self.wait_for("enable", Duration::from_secs(10), |s| {
            s.mode == ControlMode::Enabled as u32
        });
        let seq = self.target(x_m, y_m, force_n);
        self.wait_for("settled at the target", Duration::from_secs(30), |s| {
            s.target_seq == seq && s.settled == 1
        })
    }
}

/// One line about a state, for messages.
pub fn summary(s: &RobotState) -> String {
    format!(
        "mode {} phase {} settled {} faults {:#x} pos [{:.4}, {:.4}, {:.4}] force {:.2} target [{:.4}, {:.4}, {:.2}] rejected {:?}",
        s.mode,
        s.phase,
        s.settled,
        s.fault_bits,
        s.region_pos_m[0],
        s.region_pos_m[1],
        s.region_pos_m[2],
        s.contact_force_n,
        s.target_x_m,
        s.target_y_m,
        s.target_force_n,
        s.rejected
    )
}

fn watch_states(settings: &IpcSettings, trace: &Mutex<Trace>, stop: &AtomicBool) {
    let ipc = Ipc::open(settings, "e2e-watch").unwrap();
    let states = ipc.subscriber(topics::STATE).unwrap();
    while !stop.load(Ordering::Relaxed) {
        let batch: Vec<RobotState> = std::iter::from_fn(|| states.receive().map(|s| *s)).collect();
        if !batch.is_empty() {
            let mut t = trace.lock().unwrap();
            for s in batch {
                t.max_force_n = t.max_force_n.max(s.contact_force_n);
                t.states.push(s);
            }
            let excess = t.states.len().saturating_sub(60_000);
            t.states.drain(..excess);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn terminate(child: &mut Child, timeout: Duration) -> Option<i32> {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    exit_within(child, timeout)
}

/// The child's exit code once it exits within `timeout`; `None` (and SIGKILL) otherwise.
fn exit_within(child: &mut Child, timeout: Duration) -> Option<i32> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Ok(Some(status)) = child.try_wait() {
            return status.code();
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.stop_watch.store(true, Ordering::Relaxed);
        if let Some(w) = self.watcher.take() {
            let _ = w.join();
        }
        // Controller first, so that it retracts while the world still answers.
        self.children
            .sort_by_key(|(name, _)| if name == "sono-control" { 0 } else { 1 });
        for (_, child) in &mut self.children {
            terminate(child, Duration::from_secs(10));
        }
        let settings = IpcSettings {
            namespace: Namespace::new(&self.namespace).unwrap(),
            root_dir: None,
        };
        // Our own node has to go before the namespace can be cleaned.
        drop(self.link.take());
        if !std::thread::panicking() {
            let left = Ipc::end_namespace(&settings).unwrap();
            assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}
