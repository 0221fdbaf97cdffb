//! The real-time loop of the `sono-fake-arm` process, as a function tests can call.
//!
//! [`run`] waits for frames on the bus (up to 1 ms), processes every frame waiting, polls the
//! nodes (heartbeats and watchdogs on the arm's own clock, so they run even when no SYNC comes),
//! sends what they produced, applies fault commands from `<ns>/hil/fault`, publishes the world
//! on `<ns>/hil/world` after each SYNC, and returns when `ipc.shutdown_requested()` (SIGINT,
//! SIGTERM) or `stop()` says so. Time is `CLOCK_MONOTONIC` microseconds.

use core::time::Duration;

use sono_canbus::{BusError, CanBus};
use sono_ipc::{Ipc, IpcError};

use crate::arm::FakeArm;
use crate::contact::Contact;
use crate::ipc::{FAULT_TOPIC, WORLD_TOPIC, WorldState};

/// How long one wait for a frame lasts at most: the poll period of heartbeats and watchdogs.
pub const WAIT: Duration = Duration::from_millis(1);

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RunReport {
    /// Frames received.
    pub received: u64,
    /// Frames sent.
    pub sent: u64,
    /// SYNCs received.
    pub syncs: u64,
    /// Bus errors that only reported a loss.
    pub bus_reports: u64,
    /// Fault commands applied.
    pub faults_applied: u64,
    /// Fault commands refused (bad version, kind or value).
    pub faults_refused: u64,
}

/// Why the loop stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A port could not be opened.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The bus failed persistently.
    #[error("CAN bus: {0}")]
    Bus(#[from] BusError),
}

/// `CLOCK_MONOTONIC` in microseconds.
pub fn now_us() -> u64 {
    sono_ipc::now_ns() / 1000
}

/// The deployment's bus plan on the shared-memory buses of `ipc`'s namespace, on the devices'
/// side: one endpoint carrying every `[arm] interfaces` bus behind a router, each node on its
/// bus. `timed`: each bus a CAN wire at `arm.bitrate_bps` (what the arm and the controller
/// see), and sends batched until [`CanBus::flush`] (what [`FakeArm::step`] does: one sample
/// per step for all buses); untimed, each frame published at once, for an observer or a test
/// that must see every frame at once. Not RT-safe.
pub fn open_buses(
    ipc: &Ipc,
    cfg: &sono_rt_config::Config,
    timed: bool,
) -> Result<sono_canbus::Router, IpcError> {
    sono_canbus::shm::open_plan(
        ipc,
        cfg.arm.interfaces.len(),
        sono_canbus::Side::Device,
        sono_canbus::RouteTable::new(&cfg.node_buses()),
        timed.then_some(cfg.arm.bitrate_bps),
        timed,
    )
}

/// Runs `arm` on `bus` until a termination signal or `stop()`. Opens the fault subscriber and
/// the world publisher on `ipc` first (not RT-safe); the loop itself does not allocate.
pub fn run<C: Contact, B: CanBus + ?Sized>(
    arm: &mut FakeArm<C>,
    bus: &mut B,
    ipc: &Ipc,
    mut stop: impl FnMut() -> bool,
    mut on_refused: impl FnMut(&crate::ipc::FaultCommandError),
) -> Result<RunReport, RunError> {
    let faults = ipc.subscriber(FAULT_TOPIC)?;
    let world = ipc.publisher(WORLD_TOPIC)?;
    let mut report = RunReport::default();
    let mut seq = 0u64;
    while !ipc.shutdown_requested() && !stop() {
        // Block for the first frame; the step takes the rest of what is waiting.
        let first = match bus.recv_from(WAIT) {
            Ok(f) => f,
            Err(e) if e.is_report() => {
                report.bus_reports += 1;
                None
            }
            Err(e) => return Err(e.into()),
        };
        let now = now_us();
        let mut syncs = 0;
        if let Some((f, on)) = first {
            report.received += 1;
            syncs += usize::from(f.kind() == sono_canopen::CobKind::Sync && arm.is_cycle_bus(on));
            arm.on_frame_from(&f, on, now);
        }
        let step = arm.step(now, bus)?;
        syncs += step.syncs;
        report.received += step.received as u64;
        report.sent += step.sent as u64;
        report.bus_reports += step.bus_reports as u64;
        report.syncs += syncs as u64;
        faults.receive_all(|cmd| match cmd.apply(arm, now) {
            Ok(_) => report.faults_applied += 1,
            Err(e) => {
                report.faults_refused += 1;
                on_refused(&e);
            }
        });
        if syncs > 0 {
            seq += 1;
            // A full subscriber buffer only means nobody reads the world: keep going.
            let _ = world.publish(&WorldState::from_view(
                &arm.world(),
                seq,
                sono_ipc::now_ns(),
            ));
        }
    }
    Ok(report)
}
