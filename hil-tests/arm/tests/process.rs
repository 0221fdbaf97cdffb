//! The `sono-fake-arm` process on a private shared-memory bus: it boots its nodes, answers
//! NMT and SYNC, obeys `inject`, publishes the world and exits cleanly on SIGTERM leaving
//! nothing in /dev/shm. Waits are generous deadlines, never timing assertions.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use sono_canbus::CanBus;
use sono_canopen::CanFrame;
use sono_canopen::frame::CobKind;
use sono_canopen::heartbeat::Heartbeat;
use sono_canopen::nmt::{NmtCommand, NmtRequest, NmtState, NmtTarget, Sync};
use sono_fake_arm::ipc::WORLD_TOPIC;
use sono_ipc::{Ipc, IpcSettings};
use sono_ipc_types::Namespace;

const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/sono.toml");

struct Rig {
    settings: IpcSettings,
    dir: std::path::PathBuf,
}

impl Rig {
    fn new() -> Self {
        let ns = format!("arm{}", std::process::id());
        let dir = std::env::temp_dir().join(format!("sono-fake-arm-test-{ns}"));
        std::fs::create_dir_all(&dir).unwrap();
        Self {
            settings: IpcSettings {
                namespace: Namespace::new(&ns).unwrap(),
                root_dir: Some(dir.display().to_string()),
            },
            dir,
        }
    }

    fn command(&self) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_sono-fake-arm"));
        c.args(["--config", CONFIG])
            .args(["--namespace", self.settings.namespace.as_str()])
            .arg("--root-dir")
            .arg(&self.dir);
        c
    }

    fn inject(&self, args: &[&str]) {
        let status = self.command().arg("inject").args(args).status().unwrap();
        assert!(status.success(), "inject {args:?}: {status}");
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let left = Ipc::end_namespace(&self.settings).unwrap();
            assert!(left.is_empty(), "left in /dev/shm: {left:?}");
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Sends a SYNC every millisecond and collects frames until `done` or the deadline.
fn run_until(bus: &mut impl CanBus, secs: u64, mut done: impl FnMut(&[CanFrame]) -> bool) -> bool {
    let deadline = Instant::now() + Duration::from_secs(secs);
    let mut seen = Vec::new();
    while Instant::now() < deadline {
        bus.send(&Sync { counter: None }.encode()).unwrap();
        while let Some(f) = bus.recv_timeout(Duration::from_millis(1)).unwrap() {
            seen.push(f);
        }
        if done(&seen) {
            return true;
        }
    }
    false
}

/// Kills the process under test if the test fails before it stops it.
struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn sigterm(child: &Child) {
    // SAFETY: kill(2) with a pid of a child this test spawned and has not reaped yet.
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
}

#[test]
fn the_process_runs_the_arm_obeys_inject_and_stops_cleanly_on_sigterm() {
    let rig = Rig::new();
    // The controller's side of the shipped bus plan: every bus, each node on its own.
    let ipc = Ipc::open(&rig.settings, "test-controller").unwrap();
    let cfg = sono_rt_config::Config::load(CONFIG).unwrap();
    let mut bus = sono_fake_arm::process::open_buses(&ipc, &cfg, false).unwrap();
    let world = ipc.subscriber(WORLD_TOPIC).unwrap();
    let mut child = KillOnDrop(rig.command().stderr(Stdio::piped()).spawn().unwrap());
    let mut err = BufReader::new(child.0.stderr.take().unwrap());
    let mut banner = String::new();
    err.read_line(&mut banner).unwrap();
    assert!(banner.starts_with("sono-fake-arm: drives"), "{banner:?}");

    // Heartbeats of all seven nodes (pre-operational drives, the self-started sensor).
    let all_heard = run_until(&mut bus, 10, |seen| {
        let states: Vec<_> = seen
            .iter()
            .filter_map(|f| Heartbeat::decode(f).ok())
            .collect();
        (1..=6).all(|n| {
            states
                .iter()
                .any(|h| h.node.get() == n && h.state == NmtState::PreOperational)
        }) && states
            .iter()
            .any(|h| h.node.get() == 16 && h.state == NmtState::Operational)
    });
    assert!(all_heard, "not every node sent heartbeats");

    let start = NmtRequest {
        command: NmtCommand::Start,
        target: NmtTarget::All,
    };
    bus.send(&start.encode()).unwrap();
    let tpdo = |f: &CanFrame| matches!(f.kind(), CobKind::Tpdo(..));
    assert!(
        run_until(&mut bus, 10, |seen| seen.iter().filter(|f| tpdo(f)).count()
            >= 14),
        "no feedback after NMT start"
    );
    let w = world.receive_latest().expect("world state published");
    w.validate().unwrap();
    assert_eq!(w.drive_nmt, [0x05; 6]);

    rig.inject(&["mute"]);
    // Silence: 100 SYNCs in a row without any frame back.
    let (mut quiet, mut last_len) = (0, 0);
    assert!(
        run_until(&mut bus, 10, |seen| {
            quiet = if seen.len() == last_len { quiet + 1 } else { 0 };
            last_len = seen.len();
            quiet >= 100
        }),
        "still talking after mute"
    );
    rig.inject(&["clear"]);
    assert!(
        run_until(&mut bus, 10, |seen| seen.iter().any(tpdo)),
        "no feedback after clear"
    );

    sigterm(&child.0);
    assert!(child.0.wait().unwrap().success());
    let mut rest = String::new();
    while err.read_line(&mut rest).unwrap() > 0 {}
    assert!(rest.contains("stopped"), "{rest}");
    drop(world);
    drop(bus);
}
