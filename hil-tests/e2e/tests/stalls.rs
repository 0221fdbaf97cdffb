//! Stalls and stops in real processes: the controller (or the fake arm) stopped by SIGSTOP
//! while pressing 16 N, then continued; an EStop with the command topic full and eight status
//! watchers connected. The fake arm's own world topic says what the probe really did while the
//! controller published nothing.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use sono_canbus::CanBus;
use sono_canopen::cia402::DriveState;
use sono_fake_arm::ipc::{WORLD_TOPIC, WorldState};
use sono_hil_e2e::{Rig, summary};
use sono_ipc::Ipc;
use sono_ipc_types::{CommandKind, ControlMode, topics};

const FORCE_BOUND_N: f64 = 22.0;
const ESTOP: u32 = 1 << 4;
const CONTROL_TIMEOUT: u32 = 1 << 7;
const FEEDBACK_STALE: u32 = 1 << 1;
const LOOP_STALLED: u32 = 1 << 23;
/// CiA 402 Quick stop active, as the world topic gives a drive's state (the statusword's
/// state pattern).
const QUICK_STOP_ACTIVE: u32 = (DriveState::QuickStopActive.statusword_bits() & 0x6F) as u32;

/// What the fake arm reports of itself, from a thread of the test: the largest true contact
/// force, the newest world state, and the drives' RPDO-timeout emergencies read off the bus
/// itself (drained every millisecond, so none is lost however long the controller stops).
struct World {
    max_force_n: Arc<Mutex<f64>>,
    last: Arc<Mutex<Option<WorldState>>>,
    rpdo_timeouts: Arc<Mutex<Vec<u16>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl World {
    fn watch(rig: &Rig) -> Self {
        let (max_force_n, last, stop) = (
            Arc::new(Mutex::new(0.0f64)),
            Arc::new(Mutex::new(None)),
            Arc::new(AtomicBool::new(false)),
        );
        let rpdo_timeouts = Arc::new(Mutex::new(Vec::new()));
        let settings = rig.ipc_settings();
        let cfg = sono_rt_config::Config::load(&rig.config).unwrap();
        let thread = {
            let (max_force_n, last, stop) = (max_force_n.clone(), last.clone(), stop.clone());
            let rpdo_timeouts = rpdo_timeouts.clone();
            std::thread::spawn(move || {
                let ipc = Ipc::open(&settings, "e2e-world").unwrap();
                let world = ipc.subscriber(WORLD_TOPIC).unwrap();
                // Every bus of the plan: the drives are on three of them.
                let mut bus = sono_fake_arm::process::open_buses(&ipc, &cfg, false).unwrap();
                while !stop.load(Ordering::Relaxed) {
                    while let Ok(Some(f)) = bus.recv_timeout(Duration::ZERO) {
                        // EMCY (0x081-0x0FF) with error code 0x8250.
                        if (0x81..0x100).contains(&f.id()) && f.data().starts_with(&[0x50, 0x82]) {
                            rpdo_timeouts.lock().unwrap().push(f.id() - 0x80);
                        }
                    }
                    while let Some(w) = world.receive() {
                        let mut m = max_force_n.lock().unwrap();
                        *m = m.max(w.contact_force_n);
                        *last.lock().unwrap() = Some(*w);
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
            })
        };
        Self {
            max_force_n,
            last,
            rpdo_timeouts,
            stop,
            thread: Some(thread),
        }
    }

    fn max_force_n(&self) -> f64 {
        *self.max_force_n.lock().unwrap()
    }

    fn reset_max(&self) {
        *self.max_force_n.lock().unwrap() = 0.0;
    }

    /// Nodes that sent an RPDO-timeout EMCY so far.
    fn rpdo_timeouts(&self) -> Vec<u16> {
        let mut nodes = self.rpdo_timeouts.lock().unwrap().clone();
        nodes.sort_unstable();
        nodes.dedup();
        nodes
    }

    fn last(&self) -> WorldState {
        self.last
            .lock()
            .unwrap()
            .expect("the fake arm publishes its world")
    }
}

impl Drop for World {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d: f64 = (0..3).map(|i| (a[i] - b[i]).powi(2)).sum();
    d.sqrt()
}

/// A rig pressing 16 N, its stall limit at 30 ms (the shipped simulated rig's is widened for
/// this VM's own stalls; a 50 ms stop must count).
fn pressing_rig(name: &str) -> (Rig, World) {
    let mut rig = Rig::new(name, |c| {
        c.replace("stall_limit_ms = 100.0", "stall_limit_ms = 30.0")
    });
    rig.start_controller_on_flat_surface();
    let world = World::watch(&rig);
    rig.enable_and_settle(0.075, 0.075, 16.0);
    (rig, world)
}

fn sigstop_controller_while_pressing(ms: u64) {
    let (rig, world) = pressing_rig(&format!("sigstop{ms}"));
    world.reset_max();
    rig.signal("sono-control", libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(ms));
    rig.signal("sono-control", libc::SIGCONT);
    let woke = rig.wait_for("the stall latched", Duration::from_secs(3), |s| {
        s.fault_bits & LOOP_STALLED != 0
    });
    assert_eq!(woke.mode, ControlMode::Faulted as u32, "{}", summary(&woke));
    // Where the stall outlasted the drives' RPDO deadline (arm.rpdo_timeout_ms = 100), they
    // had stopped by themselves before the controller woke: each said so (EMCY 0x8250, RPDO
    // timeout) on the bus. Shorter, they went on and the controller stopped them on waking.
    // (The fake arm publishes its world once per SYNC, so it shows nothing of the stall.)
    let own_stops = world.rpdo_timeouts();
    if ms >= 200 {
        assert_eq!(own_stops, [1, 2, 3, 4, 5, 6], "{ms} ms\n{}", rig.logs());
    } else {
        assert!(own_stops.is_empty(), "{ms} ms: {own_stops:?}");
    }
    // Nothing moves until ClearFault.
    std::thread::sleep(Duration::from_millis(300));
    let settled = world.last();
    std::thread::sleep(Duration::from_millis(700));
    let later = world.last();
    assert!(
        distance(settled.tip_region_m, later.tip_region_m) < 0.0005,
        "{ms} ms: moved after waking: {:?} -> {:?}",
        settled.tip_region_m,
        later.tip_region_m
    );
    assert!(
        later.drive_states.iter().all(|s| *s == QUICK_STOP_ACTIVE),
        "{ms} ms: the drives hold: {:?}",
        later.drive_states
    );
    assert_eq!(rig.state().unwrap().mode, ControlMode::Faulted as u32);
    assert!(
        world.max_force_n() <= FORCE_BOUND_N,
        "{ms} ms: the probe pressed {:.2} N",
        world.max_force_n()
    );
    rig.command(CommandKind::ClearFault);
    rig.wait_for("cleared", Duration::from_secs(5), |s| {
        s.fault_bits == 0 && s.mode == ControlMode::Disabled as u32
    });
}

#[test]
fn sigstop_of_the_controller_for_50_ms_while_pressing() {
    sigstop_controller_while_pressing(50);
}

#[test]
fn sigstop_of_the_controller_for_200_ms_while_pressing() {
    sigstop_controller_while_pressing(200);
}

#[test]
fn sigstop_of_the_controller_for_2_s_while_pressing() {
    sigstop_controller_while_pressing(2000);
}

#[test]
fn sigstop_of_the_fake_arm_for_2_s_while_pressing() {
    let (rig, world) = pressing_rig("sigstop-arm");
    world.reset_max();
    rig.signal("sono-fake-arm", libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(2000));
    rig.signal("sono-fake-arm", libc::SIGCONT);
    // No feedback for longer than the simulated rig's quick-stop time (250 ms): the controller
    // has latched lost control, and it holds until ClearFault.
    let s = rig.wait_for("lost control latched", Duration::from_secs(3), |s| {
        s.fault_bits & (CONTROL_TIMEOUT | FEEDBACK_STALE) != 0
    });
    assert_eq!(s.mode, ControlMode::Faulted as u32, "{}", summary(&s));
    std::thread::sleep(Duration::from_millis(1000));
    let later = rig.state().unwrap();
    assert_eq!(
        later.mode,
        ControlMode::Faulted as u32,
        "{}",
        summary(&later)
    );
    assert!(
        world.max_force_n() <= FORCE_BOUND_N,
        "the probe pressed {:.2} N",
        world.max_force_n()
    );
}

#[test]
fn estop_gets_through_with_the_command_topic_full_and_eight_watchers() {
    let (mut rig, world) = pressing_rig("estop-crowd");
    let config = rig.config.display().to_string();
    for _ in 0..8 {
        rig.spawn("sonoctl", &["--config", &config, "status", "--watch"]);
    }
    // Every command publisher the topic allows taken: the rig's own and three more (the
    // planner and two clients sending commands, say).
    let ipc = Ipc::open(&rig.ipc_settings(), "e2e-crowd").unwrap();
    let held: Vec<_> = (0..3)
        .map(|_| ipc.publisher(topics::COMMAND).unwrap())
        .collect();
    assert!(
        ipc.publisher(topics::COMMAND).is_err(),
        "the command topic is full"
    );
    std::thread::sleep(Duration::from_millis(500));
    let (code, out, err) = rig.run("sonoctl", &["--config", &config, "estop"]);
    assert_eq!(code, 0, "sonoctl estop: {out}{err}");
    let stopped = rig.wait_for("EStopped", Duration::from_secs(2), |s| {
        s.mode == ControlMode::EStopped as u32
    });
    assert_ne!(stopped.fault_bits & ESTOP, 0);
    // The probe retracts off the body, then the drives hold it.
    rig.wait_for("retracted", Duration::from_secs(10), |s| {
        s.region_pos_m[2] > 0.025
    });
    assert!(world.max_force_n() <= FORCE_BOUND_N);
    drop(held);
    drop(ipc);
}
