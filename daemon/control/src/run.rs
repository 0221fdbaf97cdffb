//! The process: a real-time loop thread that owns the bus and the controller, a client bridge
//! thread that owns the client-facing IPC ports ([`crate::bridge`]), and the main thread as
//! supervisor (log output, fault reports, systemd readiness and watchdog).
//!
//! One cycle of the loop, at each absolute deadline on the period grid:
//! 1. SYNC, at wake: on the batching shared-memory bus one sample carries the set-points of the
//!    last tick and then the SYNC, on every bus of the plan; on SocketCAN the set-points went
//!    out at the end of the last tick. Either way the drives apply them at this SYNC, and its
//!    jitter is the wake-up's only.
//! 2. Read: every frame waiting (the devices' answers to the last SYNC), then the clients'
//!    messages from the bridge.
//! 3. [`Controller::step`]: estimate, law, shaping, IK, set-points.
//! 4. Write: the set-points (queued for the next SYNC), the state to the bridge.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use anyhow::Context;
use sono_canbus::{CanBus, RouteTable, Router};
use sono_ipc::{Ipc, IpcSettings, now_ns};
use sono_rt_config::rt::{RtPolicy, set_affinity, set_fifo_priority, setup_current_thread};
use sono_rt_config::{BusKind, Config};
use tracing::{Level, debug, error, info, warn};

use crate::bridge::{self, BridgeEnd, ClientMessage, LoopEnd, StopHandle};
use crate::controller::Controller;
use crate::events::{Event, EventSink};
use crate::fault_report::{Handoff, Ring};
use crate::settings::Settings;
use crate::signals;
use crate::stats::LoopTimer;

/// How the process runs.
#[derive(Clone, Debug)]
pub struct Options {
    /// What to do about SCHED_FIFO, affinity, mlockall, stack prefault and timer slack.
    pub rt: RtMode,
    /// Overrides `ipc.namespace` (tests run many deployments side by side).
    pub namespace: Option<String>,
    /// Overrides `ipc.root_dir`.
    pub ipc_root_dir: Option<String>,
}

/// How the loop thread is set up for real time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RtMode {
    /// Every guarantee must be granted, or the process refuses to run (production).
    Required,
    /// Take what can be had and report the rest (development, tests as non-root).
    BestEffort,
    /// Do not ask: a plain process (the baseline of the loop benchmark).
    Off,
}

/// What the loop shares with the supervisor.
struct Shared {
    ticks: AtomicU64,
    configured: AtomicBool,
    finished: AtomicBool,
    handoff: Handoff,
    fault_reason: AtomicU64,
}

/// Runs the controller until SIGTERM/SIGINT (then retracts and disables the drives) or a fatal
/// error.
pub fn run(config: &Config, options: &Options) -> anyhow::Result<()> {
    let settings = Settings::from_config(config)?;
    let mut ipc_settings = IpcSettings {
        namespace: config.namespace(),
        root_dir: config.ipc.root_dir.clone(),
    };
    if let Some(ns) = &options.namespace {
        ipc_settings.namespace = sono_ipc_types::Namespace::new(ns)?;
    }
    if let Some(root) = &options.ipc_root_dir {
        ipc_settings.root_dir = Some(root.clone());
    }
    signals::install().context("installing SIGTERM/SIGINT handlers")?;
    let events = EventSink::new(4096);
    let shared = Arc::new(Shared {
        ticks: AtomicU64::new(0),
        configured: AtomicBool::new(false),
        finished: AtomicBool::new(false),
        handoff: Handoff::new(),
        fault_reason: AtomicU64::new(0),
    });
    let policy = match options.rt {
        RtMode::Required => Some(RtPolicy::Required),
        RtMode::BestEffort => Some(RtPolicy::BestEffort),
        RtMode::Off => None,
    };
    let rt = config.control.realtime.clone();
    let (loop_end, bridge_end, stop_bridge) = bridge::channels();
    let bridge = start_bridge(
        &ipc_settings,
        bridge_end,
        policy.map(|_| (rt.priority, rt.cpus.clone())),
    )?;
    // However the loop ends (a panic included), the bridge is told to end too.
    let _stop_bridge_on_exit = StopOnDrop(stop_bridge.clone());
    let bus_kind = config.arm.bus;
    let interfaces = config.arm.interfaces.clone();
    let node_buses = config.node_buses();
    let bitrate_bps = config.arm.bitrate_bps;
    let loop_events = events.clone();
    let loop_shared = shared.clone();
    let loop_ports = loop_end;
    let stack = rt.prefault_stack_bytes + (1 << 20);
    let rt_thread = std::thread::Builder::new()
        .name("sono-rt".into())
        .stack_size(stack)
        .spawn(move || {
            // Set on every way out, a panic included: the supervisor waits for it, and a
            // panicking loop must end the process with an error, not leave it hanging.
            let _finished = MarkFinished(&loop_shared.finished);
            rt_loop(
                settings,
                ipc_settings,
                bus_kind,
                &interfaces,
                &node_buses,
                bitrate_bps,
                &rt,
                policy,
                loop_events,
                &loop_shared,
                loop_ports,
            )
        })?;
    supervise(config, &events, &shared, &|| !bridge.is_finished());
    let result = rt_thread
        .join()
        .map_err(|_| anyhow::anyhow!("the real-time thread panicked"))?;
    // The last states (the shutdown's) are published before the bridge ends.
    stop_bridge.stop();
    let bridged = bridge
        .join()
        .map_err(|_| anyhow::anyhow!("the client bridge thread panicked"))?;
    result.and(bridged)
}

/// Starts the client bridge thread and waits until its ports are open (or it failed). With the
/// loop's priority and CPUs, the bridge asks for SCHED_FIFO ten below it and for the CPUs
/// the loop does not use (best effort: refused, it runs as an ordinary thread, and says so).
fn start_bridge(
    settings: &IpcSettings,
    end: BridgeEnd,
    loop_rt: Option<(i32, Vec<usize>)>,
) -> anyhow::Result<std::thread::JoinHandle<anyhow::Result<()>>> {
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let settings = settings.clone();
    let handle = std::thread::Builder::new()
        .name("sono-clients".into())
        .spawn(move || {
            if let Some((priority, loop_cpus)) = loop_rt {
                match set_fifo_priority((priority - 10).max(1)) {
                    Ok(p) => info!("client bridge at SCHED_FIFO {p}"),
                    Err(e) => warn!("client bridge without SCHED_FIFO: {e}"),
                }
                // Off the loop's CPUs where there are others: its port work never evicts the
                // loop's cache nor waits for the loop.
                let online = std::thread::available_parallelism().map_or(1, usize::from);
                let others: Vec<usize> = (0..online).filter(|c| !loop_cpus.contains(c)).collect();
                if !others.is_empty()
                    && let Err(e) = set_affinity(&others)
                {
                    warn!("client bridge on any CPU: {e}");
                }
            }
            bridge::run(&settings, end, || {
                let _ = ready_tx.send(());
            })
        })?;
    if ready_rx.recv().is_err() {
        // The bridge ended before its ports were open: its error says why.
        return Err(handle
            .join()
            .map_err(|_| anyhow::anyhow!("the client bridge thread panicked"))?
            .err()
            .unwrap_or_else(|| anyhow::anyhow!("the client bridge ended at start-up")));
    }
    Ok(handle)
}

/// Tells the bridge to end when dropped (on return or unwind).
struct StopOnDrop(StopHandle);

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        self.0.stop();
    }
}

/// Marks the real-time loop finished when dropped (on return or unwind).
struct MarkFinished<'a>(&'a AtomicBool);

impl Drop for MarkFinished<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

/// The bus plan's buses behind one router: each node's frames on its bus, SYNC and the
/// controller's heartbeat on every one.
fn open_bus(
    ipc: &Ipc,
    kind: BusKind,
    interfaces: &[String],
    node_buses: &[(u8, usize)],
    bitrate_bps: u32,
) -> anyhow::Result<Router> {
    let table = RouteTable::new(node_buses);
    Ok(match kind {
        // The master's side, timed as CAN wires, batched: one sample per cycle, all buses.
        BusKind::Shm => sono_canbus::shm::open_plan(
            ipc,
            interfaces.len(),
            sono_canbus::Side::Master,
            table,
            Some(bitrate_bps),
            true,
        )
        .map_err(|e| anyhow::anyhow!("shared-memory CAN buses {interfaces:?}: {e}"))?,
        BusKind::Socketcan => {
            let mut buses: Vec<Box<dyn CanBus>> = Vec::with_capacity(interfaces.len());
            for iface in interfaces {
                buses.push(Box::new(sono_canbus::SocketCanBus::open(iface).map_err(
                    |e| anyhow::anyhow!("SocketCAN interface {iface:?}: {e}"),
                )?));
            }
            Router::new(buses, table)
        }
    })
}

#[allow(clippy::too_many_arguments)]
fn rt_loop(
    settings: Settings,
    ipc_settings: IpcSettings,
    bus_kind: BusKind,
    interfaces: &[String],
    node_buses: &[(u8, usize)],
    bitrate_bps: u32,
    rt: &sono_rt_config::Realtime,
    policy: Option<RtPolicy>,
    events: EventSink,
    shared: &Shared,
    mut ports: LoopEnd,
) -> anyhow::Result<()> {
    // Start-up: everything that may allocate, block or fail happens before the first tick.
    match policy {
        Some(policy) => info!("real-time set-up: {}", setup_current_thread(rt, policy)?),
        None => info!("real-time set-up skipped (--rt off)"),
    }
    for cfg in &settings.drive_configs {
        let plan = cfg.plan();
        let writes: Vec<String> = plan.as_slice().iter().map(|w| w.to_string()).collect();
        info!(
            "start-up plan of drive node {}: NMT pre-operational, {} SDO downloads [{}], NMT start",
            cfg.node.get(),
            writes.len(),
            writes.join(", ")
        );
    }
    let ipc = Ipc::open(&ipc_settings, "sono-control")?;
    let mut bus = open_bus(&ipc, bus_kind, interfaces, node_buses, bitrate_bps)?;
    // Connect to the peers already on the buses now, not in the first tick (what they sent
    // meanwhile joins the wire models and is read at the first tick).
    bus.drain(0, &mut |_| {});
    let mut bus_load = BusLoad::new(now_ns(), bitrate_bps);
    let period_ns = settings.period_ns;
    let mut controller = Controller::new(settings, events.clone());
    let mut timer = LoopTimer::new(period_ns);
    let mut ring = Ring::new();
    let mut faulted = false;
    let mut deadline = now_ns() + period_ns;
    let mut seq = 0u64;
    let spin_ns = rt.spin_us * 1000;
    crate::rt_alloc::enter_real_time();
    let heap_before = crate::rt_alloc::heap_allocations();

    // The 1 kHz loop: no allocation, lock or log line from here on, and on the shared-memory
    // bus no system call but the sleep (SocketCAN's reads and writes are system calls).
    loop {
        sleep_until(deadline.saturating_sub(spin_ns));
        let mut woke = now_ns();
        while woke < deadline {
            core::hint::spin_loop();
            woke = now_ns();
        }
        seq += 1;
        // 1. SYNC at wake, behind the last tick's set-points.
        if let Err(e) = bus.send(&controller.sync()) {
            controller.on_bus_error(&e);
        }
        if let Err(e) = bus.flush() {
            controller.on_bus_error(&e);
        }
        // 2. Read.
        // (A closed bus or an OS error ends its drain: it will say the same again next tick.)
        bus.drain(256, &mut |received| match received {
            Ok((frame, _)) => controller.on_frame(&frame, woke),
            Err(e) => controller.on_bus_error(&e),
        });
        while let Some(message) = ports.pop_client() {
            match message {
                ClientMessage::EStop(estop) => controller.on_estop(&estop, woke),
                ClientMessage::Command(command) => controller.on_command(&command, woke),
                ClientMessage::Target(target) => controller.on_target(&target, woke),
            }
        }
        if signals::shutdown_requested() {
            controller.request_shutdown();
        }
        // 3. The cycle's computation.
        let (out, _) = controller.step(woke, seq);
        // 4. Write: set-points for the next SYNC, the state for the clients.
        for frame in out.iter() {
            if let Err(e) = bus.send(frame) {
                controller.on_bus_error(&e);
            }
        }
        if seq.is_multiple_of(1000) {
            bus_load.measure(woke, bus.bits());
        }
        let state = controller.state_mut();
        state.loop_stats = timer.stats();
        state.loop_stats.heap_allocations = crate::rt_alloc::heap_allocations() - heap_before;
        state.loop_stats.states_dropped = ports.states_dropped();
        state.bus_load_permille = bus_load.permille;
        ports.push_state(state);
        ring.push(state);
        let fault_now = state.fault_bits != 0;
        if fault_now && !faulted {
            shared
                .fault_reason
                .store(u64::from(state.fault_bits), Ordering::Relaxed);
            // The report holds the ticks up to the fault; later ticks follow in the next one.
            shared.handoff.offer(&ring);
        }
        faulted = fault_now;
        if state.mode != sono_ipc_types::ControlMode::Starting as u32 {
            shared.configured.store(true, Ordering::Relaxed);
        }
        let done = now_ns();
        if timer.record(deadline, woke, done) {
            events.push(Event::LateTick {
                late_us: ((done - deadline - period_ns) / 1000).min(u64::from(u32::MAX)) as u32,
            });
        }
        if seq.is_multiple_of(250) {
            timer.refresh_percentiles();
        }
        shared.ticks.store(seq, Ordering::Relaxed);
        if controller.finished() {
            // The last set-points (the disable) go out with a SYNC, so that the drives apply
            // them, then the bridge may stop.
            let _ = bus.send(&controller.sync());
            let _ = bus.flush();
            break;
        }
        // Absolute deadlines on the period grid: a late tick never shifts the grid; ticks
        // missed entirely are skipped, not bunched.
        deadline += period_ns;
        let now = now_ns();
        if now > deadline + period_ns {
            deadline += (now - deadline) / period_ns * period_ns;
        }
    }
    Ok(())
}

/// Each bus's measured load over the last interval, per mille of its bit rate. RT-safe.
struct BusLoad {
    since_ns: u64,
    bits: [u64; 4],
    bitrate_bps: u32,
    permille: [u16; 4],
}

impl BusLoad {
    fn new(now_ns: u64, bitrate_bps: u32) -> Self {
        Self {
            since_ns: now_ns,
            bits: [0; 4],
            bitrate_bps,
            permille: [0; 4],
        }
    }

    /// Closes the interval at `now_ns` with the buses' bit counters so far.
    fn measure(&mut self, now_ns: u64, bits: &[u64]) {
        let seconds = now_ns.saturating_sub(self.since_ns) as f64 * 1e-9;
        for (i, total) in bits.iter().enumerate().take(4) {
            let carried = total.saturating_sub(self.bits[i]) as f64;
            let capacity = f64::from(self.bitrate_bps) * seconds;
            self.permille[i] = if capacity > 0.0 {
                (1000.0 * carried / capacity)
                    .round()
                    .min(f64::from(u16::MAX)) as u16
            } else {
                0
            };
            self.bits[i] = *total;
        }
        self.since_ns = now_ns;
    }
}

/// Sleeps until `deadline_ns` on CLOCK_MONOTONIC (absolute, so the loop never drifts). RT-safe.
fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: valid timespec; EINTR simply returns early and the loop carries on.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            core::ptr::null_mut(),
        )
    };
}

/// The main thread: prints the loop's events, writes fault reports, tells systemd.
fn supervise(
    config: &Config,
    events: &EventSink,
    shared: &Shared,
    bridge_alive: &dyn Fn() -> bool,
) {
    let mut bridge_lost = false;
    let report_dir = PathBuf::from(&config.logging.fault_report_dir);
    let watchdog = sd_notify_watchdog_period();
    let mut ready_sent = false;
    let mut last_ticks = 0;
    let mut last_ping = std::time::Instant::now();
    let mut dropped = 0;
    loop {
        while let Some(event) = events.pop() {
            log_event(&event);
        }
        if events.dropped() > dropped {
            warn!(
                "{} events of the loop dropped (their queue was full)",
                events.dropped() - dropped
            );
            dropped = events.dropped();
        }
        let reason = format!(
            "fault bits {:#x}",
            shared.fault_reason.load(Ordering::Relaxed)
        );
        match shared.handoff.write_pending(&report_dir, &reason) {
            Ok(Some(path)) => warn!("fault report written to {}", path.display()),
            Ok(None) => {}
            Err(e) => error!(
                "cannot write the fault report in {}: {e}",
                report_dir.display()
            ),
        }
        if !ready_sent && shared.configured.load(Ordering::Relaxed) {
            ready_sent = true;
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
            info!("ready");
        }
        // Without the bridge no EStop, command or target reaches the loop, and no state leaves
        // it: retract and disable, as on SIGTERM.
        if !bridge_lost && !bridge_alive() && !shared.finished.load(Ordering::SeqCst) {
            bridge_lost = true;
            error!("the client bridge thread ended: shutting down (retract, disable)");
            signals::request_shutdown();
        }
        // The watchdog is fed only while the loop makes progress.
        let ticks = shared.ticks.load(Ordering::Relaxed);
        if let Some(period) = watchdog
            && ticks != last_ticks
            && last_ping.elapsed() >= period / 2
        {
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
            last_ping = std::time::Instant::now();
        }
        last_ticks = ticks;
        if shared.finished.load(Ordering::SeqCst) {
            while let Some(event) = events.pop() {
                log_event(&event);
            }
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn sd_notify_watchdog_period() -> Option<Duration> {
    sd_notify::watchdog_enabled()
}

fn log_event(event: &Event) {
    match event.level() {
        Level::ERROR => error!("{event}"),
        Level::WARN => warn!("{event}"),
        Level::INFO => info!("{event}"),
        _ => debug!("{event}"),
    }
}
