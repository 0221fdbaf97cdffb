//! The in-process bench shared by the controller's test binaries: a [`Controller`] and the HIL
//! fake arm it drives, in simulated time, with an allocation counter on the controller's share.
#![allow(dead_code, unused_imports)] // each test binary uses its own part of the bench

use std::alloc::{GlobalAlloc, Layout, System};
pub use std::cell::Cell;

pub use sono_canopen::cia402::DriveState;
pub use sono_canopen::ft_sensor::{FtHalf, FtHalfKind, FtStatus};
pub use sono_canopen::pdo::Tpdo1;
pub use sono_canopen::{CanFrame, CobKind, NodeId, PdoNum};
pub use sono_control::controller::faults;
pub use sono_control::events::{Event, EventSink};
pub use sono_control::{Controller, Settings};
pub use sono_fake_arm::{ArmParams, FakeArm, FlatSpring, NodeMask};
pub use sono_ipc_types::{
    CommandKind, ContactPhase, ControlCommand, ControlMode, Header, ProbeTarget, RejectReason,
    RobotState, SensorAxes,
};
pub use sono_rt_config::Config;

/// Counts each thread's allocations while that thread has armed it (tests run in parallel).
struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// This thread's counted allocations so far.
pub fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting touches only a
// const-initialised thread-local cell, which never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(Cell::get) {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `f` with this thread's allocations counted.
pub fn counted<T>(f: impl FnOnce() -> T) -> T {
    ARMED.with(|a| a.set(true));
    let out = f();
    ARMED.with(|a| a.set(false));
    out
}

pub const SENSOR_NODE: u8 = 16;

/// A controller and the fake arm it drives, one simulated tick at a time.
pub struct Bench {
    pub ctl: Controller,
    pub arm: FakeArm<FlatSpring>,
    pub period_ns: u64,
    pub now_ns: u64,
    pub seq: u64,
    pub allocations: usize,
    pub events: Vec<Event>,
    /// OR-ed into the status byte of every force frame of the sensor (a sensor reporting a
    /// fault or a saturated axis).
    pub sensor_status: u8,
    /// Frames taken in after the arm's at the next tick only.
    pub inject: Vec<CanFrame>,
    /// At the next tick only, drive 1's TPDO1 reports Quick stop active.
    pub drive_quick_stops_once: bool,
    pub frames: Vec<CanFrame>,
    /// Frames the arm sent while the controller was stalled, taken in at its next tick (as a
    /// bus queue holds them, at most [`BUS_QUEUE`] of the newest).
    pub backlog: Vec<CanFrame>,
    /// The largest contact force the fake arm really had (not a reading), N.
    pub max_force_n: f64,
}

/// Frames a receive queue holds (the shared-memory bus's subscriber buffer).
pub const BUS_QUEUE: usize = 512;

impl Bench {
    /// The shipped simulated rig's config, the sensor noise-free.
    pub fn new() -> Self {
        Self::mounted([0.0; 3], [0.0; 3])
    }

    /// As [`Bench::new`], the config saying the F/T sensor is mounted at `configured_rpy_deg`
    /// and the fake arm's really mounted at `true_rpy_deg`.
    pub fn mounted(configured_rpy_deg: [f64; 3], true_rpy_deg: [f64; 3]) -> Self {
        Self::configured(
            |cfg| cfg.kinematics.ft_sensor_rpy_deg = configured_rpy_deg,
            true_rpy_deg,
        )
    }

    /// The shipped simulated rig's config changed by `edit`, the fake arm's sensor really
    /// mounted at `true_rpy_deg`.
    pub fn configured(edit: impl FnOnce(&mut Config), true_rpy_deg: [f64; 3]) -> Self {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/sono.toml");
        let mut cfg = Config::load(path).unwrap();
        edit(&mut cfg);
        let settings = Settings::from_config(&cfg).unwrap();
        let period_ns = settings.period_ns;
        let mut params = ArmParams::from_config(&cfg).unwrap();
        params.ft_mount = sono_motion::sensor_axes::mounting(true_rpy_deg);
        params.ft.force_noise_n = 0.0;
        params.ft.torque_noise_nm = 0.0;
        Self {
            ctl: Controller::new(settings, EventSink::new(1024)),
            arm: FakeArm::new(params, FlatSpring::default()),
            period_ns,
            now_ns: 1_000_000_000,
            seq: 0,
            allocations: 0,
            events: Vec::new(),
            sensor_status: 0,
            inject: Vec::new(),
            drive_quick_stops_once: false,
            frames: Vec::with_capacity(4096),
            backlog: Vec::new(),
            max_force_n: 0.0,
        }
    }

    /// One tick; the controller's share (frames in, step) is counted for allocations.
    pub fn tick(&mut self) -> RobotState {
        self.now_ns += self.period_ns;
        self.seq += 1;
        let now_us = self.now_ns / 1000;
        self.arm.poll(now_us);
        self.max_force_n = self.max_force_n.max(self.arm.contact_force_n());
        // The cycle starts with the SYNC: the arm applies the last tick's set-points and
        // answers with its feedback, which the controller reads in this tick (the bench's wire
        // takes no time).
        let sync = self.ctl.sync();
        self.arm.on_frame(&sync, now_us);
        self.frames.clear();
        self.frames.append(&mut self.backlog);
        self.frames.extend(self.arm.drain_outbox());
        for f in &mut self.frames {
            if self.sensor_status != 0
                && f.kind() == CobKind::Tpdo(PdoNum::Pdo1, NodeId::new(SENSOR_NODE).unwrap())
            {
                let mut half = FtHalf::decode(f).unwrap();
                assert_eq!(half.kind, FtHalfKind::Force);
                half.status = FtStatus(half.status.0 | self.sensor_status);
                *f = half.encode(NodeId::new(SENSOR_NODE).unwrap());
            }
            if self.drive_quick_stops_once
                && f.kind() == CobKind::Tpdo(PdoNum::Pdo1, NodeId::new(1).unwrap())
            {
                let mut tpdo = Tpdo1::decode(f).unwrap();
                tpdo.statusword = DriveState::QuickStopActive.statusword_bits();
                *f = tpdo.encode(NodeId::new(1).unwrap());
                self.drive_quick_stops_once = false;
            }
        }
        self.frames.append(&mut self.inject);
        let before = allocations();
        let (ctl, frames, now_ns, seq) = (&mut self.ctl, &self.frames, self.now_ns, self.seq);
        let (out, state) = counted(|| {
            for f in frames {
                ctl.on_frame(f, now_ns);
            }
            let (out, state) = ctl.step(now_ns, seq);
            (out, *state)
        });
        self.allocations += allocations() - before;
        for f in out.iter() {
            self.arm.on_frame(f, now_us);
        }
        while let Some(e) = self.ctl.events().pop() {
            self.events.push(e);
        }
        state
    }

    /// The controller process stops for `seconds` (SIGSTOP, a scheduler or hypervisor stall)
    /// while the arm goes on: the arm's frames queue up for the controller's next tick.
    pub fn stall_controller(&mut self, seconds: f64) {
        let ticks = (seconds * 1e9 / self.period_ns as f64).round() as usize;
        for _ in 0..ticks {
            self.now_ns += self.period_ns;
            self.arm.poll(self.now_ns / 1000);
            self.max_force_n = self.max_force_n.max(self.arm.contact_force_n());
            self.backlog.extend(self.arm.drain_outbox());
        }
        let excess = self.backlog.len().saturating_sub(BUS_QUEUE);
        self.backlog.drain(..excess);
    }

    /// The arm (drives and sensor together) stops for `seconds` while the controller goes on:
    /// nothing comes from it, and what the controller sends it meanwhile is lost.
    pub fn stall_arm(&mut self, seconds: f64) {
        let ticks = (seconds * 1e9 / self.period_ns as f64).round() as usize;
        for _ in 0..ticks {
            self.now_ns += self.period_ns;
            self.seq += 1;
            let (ctl, now_ns, seq) = (&mut self.ctl, self.now_ns, self.seq);
            ctl.step(now_ns, seq);
            while let Some(e) = self.ctl.events().pop() {
                self.events.push(e);
            }
        }
    }

    /// An EStop on the controller's own EStop topic, taken in at this tick.
    pub fn estop(&mut self) {
        let cmd = ControlCommand::new(Header::new(self.seq, self.now_ns), CommandKind::EStop);
        self.ctl.on_estop(&cmd, self.now_ns);
    }

    /// Ticks until `done`, at most `seconds` of simulated time.
    pub fn run_until(
        &mut self,
        what: &str,
        seconds: f64,
        done: impl Fn(&RobotState) -> bool,
    ) -> RobotState {
        let ticks = (seconds * 1e9 / self.period_ns as f64) as usize;
        let mut last = None;
        for _ in 0..ticks {
            let s = self.tick();
            if done(&s) {
                return s;
            }
            last = Some(s);
        }
        let s = last.unwrap();
        panic!(
            "{what}: not within {seconds} s; mode {} phase {} faults {:#x} pos {:?} force {:.2}",
            s.mode, s.phase, s.fault_bits, s.region_pos_m, s.contact_force_n
        );
    }

    /// Ticks `seconds` of simulated time; returns the last state.
    pub fn run_for(&mut self, seconds: f64) -> RobotState {
        let ticks = (seconds * 1e9 / self.period_ns as f64) as usize;
        let mut last = self.tick();
        for _ in 1..ticks {
            last = self.tick();
        }
        last
    }

    pub fn command(&mut self, kind: CommandKind) {
        let cmd = ControlCommand::new(Header::new(self.seq, self.now_ns), kind);
        let (ctl, now) = (&mut self.ctl, self.now_ns);
        let before = allocations();
        counted(|| ctl.on_command(&cmd, now));
        self.allocations += allocations() - before;
    }

    pub fn target(&mut self, x_m: f64, y_m: f64, force_n: f64) -> u64 {
        self.target_stamped(x_m, y_m, force_n, self.now_ns)
    }

    /// A target stamped at `stamp_ns` (its sender's clock), taken in at this tick.
    pub fn target_stamped(&mut self, x_m: f64, y_m: f64, force_n: f64, stamp_ns: u64) -> u64 {
        let seq = stamp_ns;
        let target = ProbeTarget::new(Header::new(seq, stamp_ns), x_m, y_m, force_n);
        let (ctl, now) = (&mut self.ctl, self.now_ns);
        let before = allocations();
        counted(|| ctl.on_target(&target, now));
        self.allocations += allocations() - before;
        seq
    }

    pub fn settle_at(&mut self, x_m: f64, y_m: f64, force_n: f64) -> RobotState {
        let seq = self.target(x_m, y_m, force_n);
        self.run_until("settled at the target", 15.0, |s| {
            s.target_seq == seq && s.settled == 1
        })
    }

    /// Started, enabled, pressing 14 N at the centre of the region.
    pub fn pressing() -> Self {
        Self::new().press()
    }

    /// Starts, enables and presses 14 N at the centre of the region.
    pub fn press(self) -> Self {
        self.press_at(14.0)
    }

    /// Starts, enables and presses `force_n` at the centre of the region.
    pub fn press_at(self, force_n: f64) -> Self {
        let mut b = self;
        b.run_until("drives configured", 10.0, |s| {
            s.mode == ControlMode::Disabled as u32
        });
        b.command(CommandKind::Enable);
        b.run_until("enabled", 5.0, |s| s.mode == ControlMode::Enabled as u32);
        b.settle_at(0.075, 0.075, force_n);
        b
    }

    /// Gives the fake sensor a constant offset (in its axes), as an untared or drifting one.
    pub fn arm_mut_ft_offset(&mut self, offset_n: [f64; 3]) {
        let mut params = self.arm.params().clone();
        params.ft.force_offset_n = offset_n;
        self.arm = FakeArm::new(params, FlatSpring::default());
    }

    pub fn hand_guided(&mut self) -> RobotState {
        self.command(CommandKind::HandGuide);
        self.run_until("hand guiding", 0.1, |s| {
            s.phase == ContactPhase::HandGuide as u32
        })
    }
}

pub fn lateral(a: &RobotState, b: &RobotState) -> f64 {
    (a.region_pos_m[0] - b.region_pos_m[0]).hypot(a.region_pos_m[1] - b.region_pos_m[1])
}

/// Distance between two probe-tip positions (the fake arm's own, not a reading), m.
pub fn tip_moved(a: [f64; 3], b: [f64; 3]) -> f64 {
    nalgebra::Vector3::from(a).metric_distance(&nalgebra::Vector3::from(b))
}
