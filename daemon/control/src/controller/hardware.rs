//! The hardware boundary: everything the controller knows of CAN and CANopen. Frames come in
//! through [`Hardware::on_frame`]; [`Hardware::read`] turns what they said into [`Feedback`]
//! (joint positions and velocities in radians, the wrench in tool axes, freshness) and
//! [`Hardware::write`] turns a [`DriveCommand`] into the cycle's frames. Inside: the drives'
//! SDO start-up, their CiA 402 state machines, the heartbeats (ours and theirs), the
//! force/torque sensor's PDOs and its tare SDO, PDO packing in counts.
//!
//! Nothing above this module decodes or builds a frame. RT-safe after [`Hardware::new`].

use nalgebra::Vector3;
use sono_canopen::cia402::{DriveMaster, DriveState, Goal};
use sono_canopen::frame::{CobKind, NodeId};
use sono_canopen::ft_sensor::FtReceiver;
use sono_canopen::heartbeat::{HeartbeatConsumer, HeartbeatEvent, HeartbeatProducer};
use sono_canopen::message::{BusEvent, NodeRoles};
use sono_canopen::nmt::{NmtState, Sync};
use sono_canopen::sdo::{SdoClient, SdoError, SdoEvent};
use sono_canopen::startup::{StartupDriver, StartupStatus};
use sono_canopen::{CanFrame, Message};
use sono_motion::kinematics::{JOINTS, JointVector};

use super::faults;
use crate::events::{Event, EventSink};
use crate::settings::{CONTROLLER_NODE_ID, Settings};

/// Ticks a drive start-up may take before it counts as failed (10 s at 1 kHz).
const STARTUP_TIMEOUT_TICKS: u64 = 10_000;
/// Start-up attempts per drive after the first fails (e.g. an SDO lost to a VM stall).
const STARTUP_RETRIES: u8 = 3;
/// The F/T sensor's force range, N: a saturated axis reads at least this.
const FT_FORCE_RANGE_N: f64 = i16::MAX as f64 * sono_canopen::ft_sensor::FORCE_N_PER_LSB;
/// Index and sub-index of the force/torque sensor's tare object (see `sono-canopen`).
const TARE_OBJECT: (u16, u8) = (0x2100, 1);

/// Frames to send after a tick: at most one per drive, the sensor, start-up traffic, heartbeat.
#[derive(Debug, Clone, Copy)]
pub struct Outbox {
    frames: [Option<CanFrame>; 32],
    len: usize,
}

impl Outbox {
    const fn new() -> Self {
        Self {
            frames: [None; 32],
            len: 0,
        }
    }

    fn push(&mut self, frame: CanFrame) {
        if let Some(slot) = self.frames.get_mut(self.len) {
            *slot = Some(frame);
            self.len += 1;
        }
    }

    /// The frames, in send order.
    pub fn iter(&self) -> impl Iterator<Item = &CanFrame> {
        self.frames[..self.len].iter().flatten()
    }
}

/// Where the controller's life is, as far as the hardware must know it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The drives are being configured (SDO start-up).
    Configuring,
    /// Configured and in use.
    Running,
    /// Shutting down (or shut down): configured, but a drive's reboot is no longer a fault.
    Stopping,
}

/// What the hardware read: the cycle's feedback in SI units, nothing of CAN.
#[derive(Debug, Clone, Copy)]
pub struct Feedback {
    /// Joint positions, rad (the configured home until a drive is heard).
    pub q_rad: JointVector,
    /// Joint velocities, rad/s (as the drives last reported them).
    pub qd_rad_s: JointVector,
    /// Each joint's position was reported since the last cycle.
    pub joint_fresh: [bool; JOINTS],
    /// Every joint has reported its position at least once.
    pub joints_seen: bool,
    /// Force and torque in tool axes (the sensor's reading turned by the configured
    /// mounting; a saturated axis reads the full range on its side).
    pub force_n: [f64; 3],
    /// Torque in tool axes, N m.
    pub torque_nm: [f64; 3],
    /// A healthy, finite wrench was read since the last cycle.
    pub wrench_fresh: bool,
}

/// What a frame, a cycle's poll or a node re-check found that the controller must act on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[must_use]
pub struct News {
    /// Controller fault bits raised ([`faults`]: start-up, drive fault, reboot, sensor, drive
    /// stopped).
    pub faults: u32,
    /// A drive sent an emergency (it may no longer follow).
    pub drive_emcy: bool,
    /// A drive's heartbeat was lost.
    pub heartbeat_lost: bool,
    /// The force/torque sensor is lost (its heartbeat, an emergency).
    pub sensor_lost: bool,
    /// The drives finished their start-up this cycle.
    pub configured: bool,
}

/// The state every drive is to be in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveGoal {
    /// Operation enabled, following the set-points.
    Enabled,
    /// Switched on, voltage off the motors.
    Disabled,
    /// Quick stop: braked on the drive's own ramp, then held.
    QuickStop,
}

/// What the drives are to do this cycle.
#[derive(Debug, Clone, Copy)]
pub struct DriveCommand {
    /// The state every drive is to be in (a fault reset in progress finishes first).
    pub goal: DriveGoal,
    /// Joint set-points, rad; `None` (or a joint out of the encoder's range) holds each drive
    /// where it is measured.
    pub q_rad: Option<JointVector>,
}

/// The outcome of a tare.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tare {
    /// The sensor took the tare.
    Done,
    /// The transfer failed (aborted or timed out).
    Failed,
}

/// The drives, the sensor and the heartbeats of one arm, on the bus.
pub struct Hardware {
    s: Settings,
    roles: NodeRoles<JOINTS>,
    stage: Stage,
    startup: [StartupDriver; JOINTS],
    startup_attempts: [u8; JOINTS],
    startup_ticks: u64,
    watching: bool,
    masters: [DriveMaster; JOINTS],
    heartbeats: HeartbeatConsumer<8>,
    producer: HeartbeatProducer,
    ft: FtReceiver,
    sensor_sdo: SdoClient<8>,
    feedback: Feedback,
    /// Which joints have reported their position at least once.
    seen: [bool; JOINTS],
    /// Fault bits raised here since the last [`Hardware::clear_faults`]: the events of a drive
    /// fault, a stopped drive and a failed start-up are logged when their bit is new (a
    /// reboot's every time).
    latched: u32,
    /// Tares finished since the last [`Hardware::take_tare`].
    tare: Option<Tare>,
    /// Frames of this cycle so far (SDO answers produced while taking in frames first).
    outbox: Outbox,
    events: EventSink,
}

impl Hardware {
    /// The hardware of `settings`' arm, configuring the drives from the first cycles on.
    pub fn new(settings: &Settings, events: EventSink) -> Self {
        let controller_node = NodeId::new(CONTROLLER_NODE_ID).expect("constant node id is valid");
        Self {
            roles: NodeRoles {
                drives: settings.drives,
                ft_sensor: settings.ft_sensor,
            },
            stage: Stage::Configuring,
            startup: settings.drive_configs.map(|cfg| StartupDriver::new(&cfg)),
            startup_attempts: [0; JOINTS],
            startup_ticks: 0,
            watching: false,
            masters: core::array::from_fn(|_| DriveMaster::new()),
            heartbeats: HeartbeatConsumer::new(),
            producer: HeartbeatProducer::new(controller_node, settings.heartbeat_producer_ms),
            ft: FtReceiver::new(settings.ft_sensor),
            sensor_sdo: SdoClient::new(
                settings.ft_sensor,
                settings.drive_configs[0].sdo_timeout_us,
            ),
            feedback: Feedback {
                q_rad: settings.home_q_rad,
                qd_rad_s: JointVector::zeros(),
                joint_fresh: [false; JOINTS],
                joints_seen: false,
                force_n: [0.0; 3],
                torque_nm: [0.0; 3],
                wrench_fresh: false,
            },
            seen: [false; JOINTS],
            latched: 0,
            tare: None,
            outbox: Outbox::new(),
            s: settings.clone(),
            events,
        }
    }

    /// Tells the hardware where the controller's life is. (Configuring ends here by itself,
    /// when the drives are configured; a shutdown during it ends it too.)
    pub fn set_stage(&mut self, stage: Stage) {
        self.stage = stage;
    }

    /// The feedback taken in so far (the configured home before any drive reported).
    pub fn feedback(&self) -> Feedback {
        self.feedback
    }

    /// Whether the drives' start-up is done.
    pub fn configured(&self) -> bool {
        self.stage != Stage::Configuring
    }

    /// Every drive is in Operation enabled.
    pub fn drives_enabled(&self) -> bool {
        self.masters
            .iter()
            .all(|m| m.state() == Some(DriveState::OperationEnabled))
    }

    /// Some drive is in Operation enabled.
    pub fn any_drive_enabled(&self) -> bool {
        self.masters
            .iter()
            .any(|m| m.state() == Some(DriveState::OperationEnabled))
    }

    /// The SYNC that starts a cycle: the drives apply the set-points sent before it and
    /// sample their feedback.
    pub fn sync(&self) -> CanFrame {
        Sync { counter: None }.encode()
    }

    fn raise(&mut self, bits: u32, news: &mut News) -> bool {
        let new = self.latched & bits == 0;
        self.latched |= bits;
        news.faults |= bits;
        new
    }

    /// Takes in one received frame. RT-safe.
    pub fn on_frame(&mut self, frame: &CanFrame, now_ns: u64) -> News {
        let now_us = now_ns / 1000;
        let mut news = News::default();
        if self.stage == Stage::Configuring {
            for driver in &mut self.startup {
                if let Some(reply) = driver.on_frame(frame, now_us) {
                    self.outbox.push(reply);
                }
            }
        }
        if let Some(event) = self.sensor_sdo.on_frame(frame, now_us) {
            match event {
                SdoEvent::Send(f) => self.outbox.push(f),
                SdoEvent::Downloaded { .. } => {
                    self.events.push(Event::SensorTared);
                    self.tare = Some(Tare::Done);
                }
                SdoEvent::Failed { .. } => {
                    self.events.push(Event::SensorTareFailed);
                    self.tare = Some(Tare::Failed);
                }
                SdoEvent::Uploaded { .. } => {}
            }
        }
        if let Some(result) = self.ft.on_frame(frame) {
            match result {
                Ok(w) => {
                    let mount = self.s.ft_mount;
                    let mut force = w.force_n;
                    for (axis, f) in force.iter_mut().enumerate() {
                        if w.status.force_saturated(axis) {
                            *f = FT_FORCE_RANGE_N.copysign(*f);
                        }
                    }
                    let fb = &mut self.feedback;
                    fb.force_n = (mount * Vector3::from(force)).into();
                    fb.torque_nm = (mount * Vector3::from(w.torque_nm)).into();
                    // A saturated axis reads "at least this much": taken as the full range on
                    // its side (for the force trip) and latched as a sensor fault.
                    let faulted = w.status.fault();
                    fb.wrench_fresh = !faulted && w.force_n.iter().all(|f| f.is_finite());
                    if faulted || w.status.any_saturated() {
                        self.raise(faults::SENSOR_FAULT, &mut news);
                    }
                }
                Err(_) => self.events.push(Event::BadFrame { can_id: frame.id() }),
            }
            return news;
        }
        if let Some(hb) = self.heartbeats.on_frame(frame, now_us) {
            match hb {
                HeartbeatEvent::BootUp { .. } if self.stage == Stage::Running => {
                    self.raise(faults::DRIVE_REBOOTED, &mut news);
                    self.events
                        .push(Event::DriveRebooted { can_id: frame.id() });
                }
                HeartbeatEvent::StateChanged { node, state }
                | HeartbeatEvent::Recovered { node, state }
                    if state != NmtState::Operational && self.stage != Stage::Configuring =>
                {
                    self.not_operational(node, &mut news);
                }
                _ => {}
            }
            return news;
        }
        match self.roles.decode(frame) {
            Ok(BusEvent::DriveStatus { joint, tpdo1 }) => {
                let fb = &mut self.feedback;
                fb.q_rad[joint] = self.s.scale.to_rad(tpdo1.position_actual);
                fb.joint_fresh[joint] = true;
                self.mark_seen(joint);
                let was = self.masters[joint].state();
                match self.masters[joint].on_statusword(tpdo1.statusword) {
                    Ok(DriveState::Fault | DriveState::FaultReactionActive) => {
                        if self.raise(faults::DRIVE_FAULT, &mut news) {
                            self.events.push(Event::DriveFault { joint: joint as u8 });
                        }
                    }
                    // Out of Operation enabled while this controller still wants it there: the
                    // drive stopped by itself (re-enabling it would resume the move unasked).
                    Ok(now)
                        if was == Some(DriveState::OperationEnabled)
                            && now != DriveState::OperationEnabled
                            && self.masters[joint].goal() == Goal::Enabled
                            && self.stage != Stage::Configuring =>
                    {
                        self.drive_stopped(self.roles.drives[joint], &mut news);
                    }
                    Ok(_) => {}
                    Err(_) => self.events.push(Event::BadFrame { can_id: frame.id() }),
                }
            }
            Ok(BusEvent::DriveVelocity { joint, tpdo2 }) => {
                self.feedback.qd_rad_s[joint] = self.s.scale.to_rad_per_s(tpdo2.velocity_actual);
            }
            Ok(BusEvent::Other(Message::Emcy { node, emcy })) if emcy.error_code != 0 => {
                self.on_emcy(node, &mut news);
                self.events.push(Event::Emcy {
                    node: node.get(),
                    code: emcy.error_code,
                });
            }
            Ok(_) => {}
            Err(_) => {
                // An emergency that cannot be read (a short frame) is still an emergency.
                if let CobKind::Emcy(node) = frame.kind() {
                    self.on_emcy(node, &mut news);
                    self.events.push(Event::UnreadableEmcy { node: node.get() });
                }
                self.events.push(Event::BadFrame { can_id: frame.id() });
            }
        }
        news
    }

    fn mark_seen(&mut self, joint: usize) {
        self.seen[joint] = true;
        self.feedback.joints_seen = self.seen.iter().all(|s| *s);
    }

    /// An emergency from `node`. A drive's may mean it no longer follows; the sensor's leaves
    /// the drives following, but no force reading to trust.
    fn on_emcy(&mut self, node: NodeId, news: &mut News) {
        if node == self.roles.ft_sensor {
            self.sensor_lost(news);
        } else {
            news.drive_emcy = true;
        }
    }

    fn sensor_lost(&mut self, news: &mut News) {
        self.raise(faults::SENSOR_FAULT, news);
        news.sensor_lost = true;
    }

    /// `node`'s heartbeat reports it out of NMT Operational while in use.
    fn not_operational(&mut self, node: NodeId, news: &mut News) {
        if node == self.roles.ft_sensor {
            self.raise(faults::SENSOR_FAULT, news);
        } else if self.roles.joint_of(node).is_some() {
            self.drive_stopped(node, news);
        }
    }

    fn drive_stopped(&mut self, node: NodeId, news: &mut News) {
        if self.raise(faults::DRIVE_STOPPED, news) {
            self.events.push(Event::DriveStopped { node: node.get() });
        }
    }

    /// The cycle's read: polls the timers (a tare's SDO, our heartbeat, the drives' start-up or
    /// the nodes' heartbeats) and returns the feedback taken in since the last cycle, with
    /// what the polls found. RT-safe.
    pub fn read(&mut self, now_ns: u64) -> (Feedback, News) {
        let now_us = now_ns / 1000;
        let mut news = News::default();
        if let Some(SdoEvent::Failed { abort, .. }) = self.sensor_sdo.poll(now_us) {
            self.events.push(Event::SensorTareFailed);
            self.tare = Some(Tare::Failed);
            if let Some(f) = abort {
                self.outbox.push(f);
            }
        }
        if let Some(hb) = self.producer.poll(now_us, NmtState::Operational) {
            self.outbox.push(hb);
        }
        if self.stage == Stage::Configuring {
            self.startup_ticks += 1;
            self.poll_startup(now_us, &mut news);
        } else {
            while let Some(lost) = self.heartbeats.poll(now_us) {
                if lost.node == self.roles.ft_sensor {
                    self.sensor_lost(&mut news);
                } else {
                    news.heartbeat_lost = true;
                }
                self.events.push(Event::HeartbeatLost {
                    node: lost.node.get(),
                });
            }
        }
        (self.feedback, news)
    }

    fn poll_startup(&mut self, now_us: u64, news: &mut News) {
        if !self.watching {
            // Heartbeats tell which nodes are up; loss is judged only once running.
            self.watch_all(now_us);
            self.watching = true;
        }
        let mut done = 0;
        for joint in 0..JOINTS {
            // Configure a drive only once it is heard on the bus (its boot-up or heartbeat): a
            // request sent before it listens would be lost.
            if self.heartbeats.state(self.s.drives[joint]).is_none() {
                continue;
            }
            if let Some(frame) = self.startup[joint].poll(now_us) {
                self.outbox.push(frame);
            }
            match self.startup[joint].status() {
                StartupStatus::Done => done += 1,
                StartupStatus::Failed(_) if self.startup_attempts[joint] < STARTUP_RETRIES => {
                    self.startup_attempts[joint] += 1;
                    if let Some(abort) = self.startup[joint].restart() {
                        self.outbox.push(abort);
                    }
                }
                // Raised on every cycle it stays failed; logged the first time.
                StartupStatus::Failed(e) if self.raise(faults::STARTUP_FAILED, news) => {
                    self.events.push(Event::StartupFailed(e));
                }
                _ => {}
            }
        }
        if done == JOINTS {
            // Restart every timer now that the nodes run with their configured heartbeat.
            self.watch_all(now_us);
            self.stage = Stage::Running;
            news.configured = true;
            self.events.push(Event::DrivesConfigured);
        } else if self.startup_ticks > STARTUP_TIMEOUT_TICKS
            && self.raise(faults::STARTUP_FAILED, news)
        {
            self.events.push(Event::StartupTimedOut);
        }
    }

    fn watch_all(&mut self, now_us: u64) {
        for node in self
            .s
            .drives
            .iter()
            .chain(core::iter::once(&self.s.ft_sensor))
        {
            let _ = self
                .heartbeats
                .watch(*node, self.s.heartbeat_timeout_ms, now_us);
        }
    }

    /// The cycle's write: every drive's controlword toward `command.goal` and its set-point
    /// (once configured), after whatever the cycle produced before. Returns the frames and
    /// what each drive was sent, rad (its measured position where it holds). Ends the cycle:
    /// the next read's feedback is fresh only where a new report came. RT-safe.
    pub fn write(&mut self, command: &DriveCommand) -> (Outbox, JointVector) {
        let mut sent = self.feedback.q_rad;
        if self.stage != Stage::Configuring {
            let goal = match command.goal {
                DriveGoal::Enabled => Goal::Enabled,
                DriveGoal::Disabled => Goal::Disabled,
                DriveGoal::QuickStop => Goal::QuickStop,
            };
            for (joint, master) in self.masters.iter_mut().enumerate() {
                // A fault reset runs until the drive has left Fault; then the normal goal applies.
                if master.goal() != Goal::FaultReset || master.goal_reached() {
                    master.set_goal(goal);
                }
                let measured = self.feedback.q_rad[joint];
                let hold = self.s.scale.to_counts(measured).unwrap_or(0);
                let commanded = command
                    .q_rad
                    .and_then(|q| self.s.scale.to_counts(q[joint]).ok().map(|c| (c, q[joint])));
                if let Some((_, rad)) = commanded {
                    sent[joint] = rad;
                }
                let counts = commanded.map_or(hold, |(c, _)| c);
                self.outbox
                    .push(master.command(counts, hold).encode(self.s.drives[joint]));
            }
        }
        self.feedback.joint_fresh = [false; JOINTS];
        self.feedback.wrench_fresh = false;
        (core::mem::replace(&mut self.outbox, Outbox::new()), sent)
    }

    /// Starts taring the force/torque sensor (an SDO download; refused while one is on its
    /// way). RT-safe.
    pub fn start_tare(&mut self, now_ns: u64) -> Result<(), SdoError> {
        let frame =
            self.sensor_sdo
                .start_download(TARE_OBJECT.0, TARE_OBJECT.1, &[1], now_ns / 1000)?;
        self.outbox.push(frame);
        Ok(())
    }

    /// How the last tare ended, once (if one ended since the last call).
    pub fn take_tare(&mut self) -> Option<Tare> {
        self.tare.take()
    }

    /// Forgets the fault bits raised here (but a failed start-up, which stays), so that each
    /// is logged again when it comes again; a faulted drive starts its fault reset (its first
    /// controlword disables the voltage, so only a faulted one). Then re-checks the nodes: one
    /// still out of Operational, or still silent, is reported again (its heartbeat will not
    /// change again, and a loss is reported once).
    pub fn clear_faults(&mut self) -> News {
        self.latched &= faults::STARTUP_FAILED;
        for master in &mut self.masters {
            if matches!(
                master.state(),
                Some(DriveState::Fault | DriveState::FaultReactionActive)
            ) {
                master.set_goal(Goal::FaultReset);
            }
        }
        let mut news = News::default();
        if self.stage != Stage::Configuring {
            let nodes = self.roles.drives;
            for node in nodes.into_iter().chain([self.roles.ft_sensor]) {
                if self
                    .heartbeats
                    .state(node)
                    .is_some_and(|s| s != NmtState::Operational)
                {
                    self.not_operational(node, &mut news);
                }
                if self.heartbeats.is_lost(node) {
                    news.heartbeat_lost = true;
                }
            }
        }
        news
    }
}
