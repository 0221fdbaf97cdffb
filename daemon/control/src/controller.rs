//! The controller's per-tick logic, without I/O: frames in ([`Controller::on_frame`]), targets
//! and commands in ([`Controller::on_target`], [`Controller::on_command`]), then one
//! [`Controller::step`] that runs estimate -> law -> safety shaping -> IK -> set-points and
//! returns the frames to send (the set-points, applied at the next [`Controller::sync`]) and
//! the [`RobotState`] to publish.
//!
//! Everything here is RT-safe after [`Controller::new`]: fixed-size state, no allocation, no
//! lock, no clock (time is passed in), no logging (events go out through [`Controller::events`]).

use nalgebra::{Isometry3, Translation3, Vector2, Vector3};
use sono_canbus::BusError;
use sono_canopen::cia402::{DriveMaster, DriveState, Goal};
use sono_canopen::frame::{CobKind, NodeId};
use sono_canopen::ft_sensor::FtReceiver;
use sono_canopen::heartbeat::{HeartbeatConsumer, HeartbeatEvent, HeartbeatProducer};
use sono_canopen::message::{BusEvent, NodeRoles};
use sono_canopen::nmt::{NmtState, Sync};
use sono_canopen::sdo::{SdoClient, SdoEvent};
use sono_canopen::startup::{StartupDriver, StartupStatus};
use sono_canopen::{CanFrame, Message};
use sono_ipc_types::{
    CommandKind, ContactPhase, ControlCommand, ControlMode, Header, MAX_JOINTS, ProbeTarget,
    REJECT_REASONS, RejectReason, RobotState, SensorAxes,
};
use sono_motion::kinematics::{JOINTS, JointVector, pose_error};
use sono_motion::law::{LawInput, LawTarget, Phase};
use sono_motion::safety::{SafetyAction, SafetyEvents, ShaperInput, TargetRequest};
use sono_motion::{
    AxesVerdict, FaultBits, HybridController, LawCommand, SafetyShaper, SensorAxesCheck,
};

use crate::events::{Event, EventSink};
use crate::settings::{CONTROLLER_NODE_ID, Settings};

/// Controller-level fault bits, above the 16 bits `sono-motion`'s `FaultBits` may use.
pub mod faults {
    /// A drive failed its SDO start-up configuration.
    pub const STARTUP_FAILED: u32 = 1 << 16;
    /// A drive reports the CiA 402 Fault state.
    pub const DRIVE_FAULT: u32 = 1 << 17;
    /// A drive rebooted (boot-up heartbeat) while in use.
    pub const DRIVE_REBOOTED: u32 = 1 << 18;
    /// The force/torque sensor reports a fault or a saturated axis, or left NMT Operational
    /// while in use.
    pub const SENSOR_FAULT: u32 = 1 << 19;
    /// The probe-axis force read while pressing down is clearly negative: the sensor's sign or
    /// its configured mounting (`ft_sensor_rpy_deg`, a roll or pitch) is wrong. Retracts.
    pub const SENSOR_IMPLAUSIBLE: u32 = 1 << 20;
    /// A drive stopped following set-points by itself while in use: it left Operation enabled
    /// (e.g. its own quick stop on a lost heartbeat) or NMT Operational (stopped or
    /// pre-operational, ignoring its RPDOs). Quick stop; ClearFault re-enables a drive that is
    /// Operational again.
    pub const DRIVE_STOPPED: u32 = 1 << 21;
    /// A joint stayed further than `arm.following_error_rad` from every one of its last
    /// commands for `arm.following_error_ms`: blocked, overloaded, or its position feedback is
    /// wrong (frozen, say) while the arm moves. Quick stop.
    pub const FOLLOWING_ERROR: u32 = 1 << 22;
    /// The loop itself stalled (woke more than `safety.stall_limit_ms` after its last tick)
    /// while the drives were enabled: whatever it knew is that old. Quick stop and hold.
    pub const LOOP_STALLED: u32 = 1 << 23;
}

/// Controller faults that quick-stop the drives.
const QUICK_STOP_FAULTS: u32 = faults::DRIVE_FAULT
    | faults::DRIVE_REBOOTED
    | faults::DRIVE_STOPPED
    | faults::FOLLOWING_ERROR
    | faults::LOOP_STALLED;

/// Commands kept for the following-error check: a drive's reading lags the command it follows
/// by the transport (sent at one tick, applied at the SYNC, read back at the next tick).
const FOLLOWING_LAG_TICKS: usize = 3;

/// Ticks a drive start-up may take before it counts as failed (10 s at 1 kHz).
const STARTUP_TIMEOUT_TICKS: u64 = 10_000;
/// Start-up attempts per drive after the first fails (e.g. an SDO lost to a VM stall).
const STARTUP_RETRIES: u8 = 3;
/// Ticks a shutdown may take to retract and disable before giving up (5 s at 1 kHz).
const SHUTDOWN_TIMEOUT_TICKS: u64 = 5_000;
/// How long after hand guiding a hand may still be on the probe, s: its push is then not a
/// force on the patient, and no reference for the sensor check.
const GUIDE_TAIL_S: f64 = 1.0;
/// The F/T sensor's force range, N: a saturated axis reads at least this.
const FT_FORCE_RANGE_N: f64 = i16::MAX as f64 * sono_canopen::ft_sensor::FORCE_N_PER_LSB;
/// Index and sub-index of the force/torque sensor's tare object (see `sono-canopen`).
const TARE_OBJECT: (u16, u8) = (0x2100, 1);

/// Frames to send after a tick: at most one per drive, the sensor, start-up traffic, heartbeat
/// and SYNC.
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

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Lifecycle {
    /// SDO start-up of the drives.
    Starting,
    /// Configured; drives follow the goal in `drive_goal`.
    Running,
    /// Shutting down: retract, then disable, then done.
    ShuttingDown,
    /// Shut down: drives disabled (or the timeout passed).
    Finished,
}

/// The controller state machine for one arm.
pub struct Controller {
    s: Settings,
    roles: NodeRoles<JOINTS>,
    startup: [StartupDriver; JOINTS],
    masters: [DriveMaster; JOINTS],
    heartbeats: HeartbeatConsumer<8>,
    producer: HeartbeatProducer,
    ft: FtReceiver,
    sensor_sdo: SdoClient<8>,
    law: HybridController,
    shaper: SafetyShaper,
    lifecycle: Lifecycle,
    lifecycle_ticks: u64,
    /// When the last tick ran (its `now_ns`), for the measured time between ticks.
    last_tick_ns: Option<u64>,
    /// The joint steps commanded at the last tick (for the joint acceleration limit), rad.
    last_dq: JointVector,
    /// The drives were sent a quick stop at the last tick (statuswords lag it by a tick or two).
    quick_stopping: bool,
    watching: bool,
    startup_attempts: [u8; JOINTS],
    // Feedback of the current tick.
    q_meas: JointVector,
    qd_meas: JointVector,
    joint_fresh: [bool; JOINTS],
    joint_seen: [bool; JOINTS],
    /// Force and torque in tool axes (the sensor's reading turned by the configured mounting).
    force_n: [f64; 3],
    torque_nm: [f64; 3],
    wrench_fresh: bool,
    wrench_seen: bool,
    /// The sensor's mounting judged by the friction of sliding in contact.
    axes: SensorAxesCheck,
    /// Ticks since the law last guided (saturating), and how many count as "a hand may still
    /// be on the probe" after it.
    ticks_since_guided: u32,
    guide_tail_ticks: u32,
    // Events of the current tick.
    emcy: bool,
    heartbeat_lost: bool,
    estop: bool,
    // Commanding.
    enable_requested: bool,
    disable_after_retract: bool,
    pending_law: Option<LawCommand>,
    /// When the last Hold, Retract, Disable or EStop was taken (the tick's time): a target or
    /// Goto stamped at or before it was decided before the stop and is refused as stale.
    stopped_at_ns: u64,
    target: Option<(LawTarget, u64)>,
    q_cmd: JointVector,
    q_cmd_valid: bool,
    /// The joint commands sent at the last ticks, newest first; `sent_len` of them are valid
    /// (the ticks since the drives last got something else: a hold, a quick stop).
    sent_q: [JointVector; FOLLOWING_LAG_TICKS],
    sent_len: usize,
    /// Consecutive fresh readings outside the following-error window, per joint.
    following_ticks: [u32; JOINTS],
    controller_faults: u32,
    reject_base: [u32; REJECT_REASONS],
    rejected: [u32; REJECT_REASONS],
    last_reject: u32,
    held: bool,
    target_follows_setpoint: bool,
    /// A target was taken since the last tick.
    target_this_tick: bool,
    /// The bus reported an error this tick, and the tick before (see `on_bus_error`).
    bus_errors_this_tick: bool,
    bus_errors_last_tick: bool,
    /// The CAN controller's last error report logged (classes and status; see `on_bus_error`).
    last_controller_report: Option<(u32, u8)>,
    /// Frames produced while taking in frames (SDO answers), sent with the next tick's.
    pending_out: Outbox,
    // Output.
    state: RobotState,
    events: EventSink,
}

fn region_to_base(s: &Settings, pos_region_m: &Vector3<f64>) -> Vector3<f64> {
    pos_region_m + s.region_origin_m
}

impl Controller {
    /// A controller for `settings`, configuring the drives from its first ticks on. Allocates
    /// nothing afterwards.
    pub fn new(settings: Settings, events: EventSink) -> Self {
        let startup = settings.drive_configs.map(|cfg| StartupDriver::new(&cfg));
        let home_region = settings
            .arm
            .forward(&settings.home_q_rad)
            .translation
            .vector
            - settings.region_origin_m;
        let controller_node = NodeId::new(CONTROLLER_NODE_ID).expect("constant node id is valid");
        Self {
            roles: NodeRoles {
                drives: settings.drives,
                ft_sensor: settings.ft_sensor,
            },
            startup,
            masters: core::array::from_fn(|_| DriveMaster::new()),
            heartbeats: HeartbeatConsumer::new(),
            producer: HeartbeatProducer::new(controller_node, settings.heartbeat_producer_ms),
            ft: FtReceiver::new(settings.ft_sensor),
            sensor_sdo: SdoClient::new(
                settings.ft_sensor,
                settings.drive_configs[0].sdo_timeout_us,
            ),
            law: HybridController::new(settings.law),
            shaper: SafetyShaper::new(settings.safety, home_region),
            lifecycle: Lifecycle::Starting,
            lifecycle_ticks: 0,
            last_tick_ns: None,
            last_dq: JointVector::zeros(),
            quick_stopping: false,
            watching: false,
            startup_attempts: [0; JOINTS],
            q_meas: settings.home_q_rad,
            qd_meas: JointVector::zeros(),
            joint_fresh: [false; JOINTS],
            joint_seen: [false; JOINTS],
            force_n: [0.0; 3],
            torque_nm: [0.0; 3],
            wrench_fresh: false,
            wrench_seen: false,
            axes: SensorAxesCheck::new(),
            ticks_since_guided: u32::MAX,
            guide_tail_ticks: (GUIDE_TAIL_S / settings.period_s).ceil() as u32,
            emcy: false,
            heartbeat_lost: false,
            estop: false,
            enable_requested: false,
            disable_after_retract: false,
            pending_law: None,
            stopped_at_ns: 0,
            target: None,
            q_cmd: settings.home_q_rad,
            q_cmd_valid: false,
            sent_q: [settings.home_q_rad; FOLLOWING_LAG_TICKS],
            sent_len: 0,
            following_ticks: [0; JOINTS],
            controller_faults: 0,
            reject_base: [0; REJECT_REASONS],
            rejected: [0; REJECT_REASONS],
            last_reject: u32::MAX,
            held: false,
            target_follows_setpoint: false,
            target_this_tick: false,
            bus_errors_this_tick: false,
            bus_errors_last_tick: false,
            last_controller_report: None,
            pending_out: Outbox::new(),
            state: RobotState::new(Header::new(0, 0)),
            s: settings,
            events,
        }
    }

    /// Where this controller's log events go (drained by a non-real-time thread).
    pub fn events(&self) -> &EventSink {
        &self.events
    }

    /// True once a requested shutdown has retracted and disabled the drives (or timed out).
    pub fn finished(&self) -> bool {
        self.lifecycle == Lifecycle::Finished
    }

    /// Starts a clean shutdown: retract, then disable the drives. RT-safe.
    pub fn request_shutdown(&mut self) {
        if matches!(self.lifecycle, Lifecycle::Running | Lifecycle::Starting) {
            self.lifecycle = Lifecycle::ShuttingDown;
            self.lifecycle_ticks = 0;
            self.pending_law = Some(LawCommand::Retract);
            self.events.push(Event::ShutdownRequested);
        }
    }

    /// Takes in one received frame. RT-safe.
    pub fn on_frame(&mut self, frame: &CanFrame, now_ns: u64) {
        let now_us = now_ns / 1000;
        if self.lifecycle == Lifecycle::Starting {
            for driver in &mut self.startup {
                if let Some(reply) = driver.on_frame(frame, now_us) {
                    self.pending_out.push(reply);
                }
            }
        }
        if let Some(event) = self.sensor_sdo.on_frame(frame, now_us) {
            match event {
                SdoEvent::Send(f) => self.pending_out.push(f),
                SdoEvent::Downloaded { .. } => {
                    self.events.push(Event::SensorTared);
                    self.state.sensor_tares = self.state.sensor_tares.wrapping_add(1);
                    // The lateral bias the check fitted is gone with the offset.
                    self.axes.restart_evidence();
                }
                SdoEvent::Failed { .. } => {
                    self.events.push(Event::SensorTareFailed);
                    self.state.sensor_tare_failures =
                        self.state.sensor_tare_failures.wrapping_add(1);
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
                    self.force_n = (mount * Vector3::from(force)).into();
                    self.torque_nm = (mount * Vector3::from(w.torque_nm)).into();
                    // A saturated axis reads "at least this much": taken as the full range on
                    // its side (for the force trip) and latched as a sensor fault.
                    let faulted = w.status.fault();
                    self.wrench_fresh = !faulted && w.force_n.iter().all(|f| f.is_finite());
                    self.wrench_seen = true;
                    if faulted || w.status.any_saturated() {
                        self.controller_faults |= faults::SENSOR_FAULT;
                    }
                }
                Err(_) => self.events.push(Event::BadFrame { can_id: frame.id() }),
            }
            return;
        }
        if let Some(hb) = self.heartbeats.on_frame(frame, now_us) {
            match hb {
                HeartbeatEvent::BootUp { .. } if self.lifecycle == Lifecycle::Running => {
                    self.controller_faults |= faults::DRIVE_REBOOTED;
                    self.events
                        .push(Event::DriveRebooted { can_id: frame.id() });
                }
                HeartbeatEvent::StateChanged { node, state }
                | HeartbeatEvent::Recovered { node, state }
                    if state != NmtState::Operational && self.lifecycle != Lifecycle::Starting =>
                {
                    self.not_operational(node);
                }
                _ => {}
            }
            return;
        }
        match self.roles.decode(frame) {
            Ok(BusEvent::DriveStatus { joint, tpdo1 }) => {
                self.q_meas[joint] = self.s.scale.to_rad(tpdo1.position_actual);
                self.joint_fresh[joint] = true;
                self.joint_seen[joint] = true;
                let was = self.masters[joint].state();
                match self.masters[joint].on_statusword(tpdo1.statusword) {
                    Ok(DriveState::Fault | DriveState::FaultReactionActive) => {
                        if self.controller_faults & faults::DRIVE_FAULT == 0 {
                            self.events.push(Event::DriveFault { joint: joint as u8 });
                        }
                        self.controller_faults |= faults::DRIVE_FAULT;
                    }
                    // Out of Operation enabled while this controller still wants it there: the
                    // drive stopped by itself (re-enabling it would resume the move unasked).
                    Ok(now)
                        if was == Some(DriveState::OperationEnabled)
                            && now != DriveState::OperationEnabled
                            && self.masters[joint].goal() == Goal::Enabled
                            && self.lifecycle != Lifecycle::Starting =>
                    {
                        self.drive_stopped(self.roles.drives[joint]);
                    }
                    Ok(_) => {}
                    Err(_) => self.events.push(Event::BadFrame { can_id: frame.id() }),
                }
            }
            Ok(BusEvent::DriveVelocity { joint, tpdo2 }) => {
                self.qd_meas[joint] = self.s.scale.to_rad_per_s(tpdo2.velocity_actual);
            }
            Ok(BusEvent::Other(Message::Emcy { node, emcy })) if emcy.error_code != 0 => {
                self.on_emcy(node);
                self.events.push(Event::Emcy {
                    node: node.get(),
                    code: emcy.error_code,
                });
            }
            Ok(_) => {}
            Err(_) => {
                // An emergency that cannot be read (a short frame) is still an emergency.
                if let CobKind::Emcy(node) = frame.kind() {
                    self.on_emcy(node);
                    self.events.push(Event::UnreadableEmcy { node: node.get() });
                }
                self.events.push(Event::BadFrame { can_id: frame.id() });
            }
        }
    }

    /// Whether the measured tool position lies in the workspace box (within 1 mm).
    fn inside_workspace(&self) -> bool {
        let limits = &self.s.safety.setpoint;
        let p = self.state.region_pos_m;
        (0..3).all(|i| {
            p[i] >= limits.workspace_min_m[i] - 1e-3 && p[i] <= limits.workspace_max_m[i] + 1e-3
        })
    }

    /// An emergency from `node`. A drive's may mean it no longer follows: quick stop. The
    /// sensor's leaves the drives following, but no force reading to trust: a sensor fault,
    /// and the probe retracts along its axis under position control.
    fn on_emcy(&mut self, node: NodeId) {
        if node == self.roles.ft_sensor {
            self.sensor_lost();
        } else {
            self.emcy = true;
        }
    }

    /// The force/torque sensor is lost (its heartbeat, an emergency): a sensor fault and a
    /// controlled retract.
    fn sensor_lost(&mut self) {
        self.controller_faults |= faults::SENSOR_FAULT;
        if self.lifecycle == Lifecycle::Running && !matches!(self.law.phase(), Phase::Idle) {
            self.pending_law = Some(LawCommand::Retract);
        }
    }

    /// `node`'s heartbeat reports it out of NMT Operational while in use.
    fn not_operational(&mut self, node: NodeId) {
        if node == self.roles.ft_sensor {
            self.controller_faults |= faults::SENSOR_FAULT;
        } else if self.roles.joint_of(node).is_some() {
            self.drive_stopped(node);
        }
    }

    fn drive_stopped(&mut self, node: NodeId) {
        if self.controller_faults & faults::DRIVE_STOPPED == 0 {
            self.events.push(Event::DriveStopped { node: node.get() });
        }
        self.controller_faults |= faults::DRIVE_STOPPED;
    }

    fn reject(&mut self, reason: RejectReason) {
        self.rejected[reason as usize] += 1;
        self.last_reject = reason as u32;
        self.events.push(Event::Rejected {
            reason: reason as u8,
        });
    }

    fn reject_validation(&mut self, error: &sono_ipc_types::ValidationError) {
        use sono_ipc_types::ValidationError as V;
        let reason = match error {
            V::WrongVersion { .. } => RejectReason::WrongVersion,
            V::NonFinite { .. } => RejectReason::NonFinite,
            V::OutOfRange {
                field: "x_m" | "y_m",
                ..
            } => RejectReason::OutsideWorkspace,
            V::OutOfRange {
                field: "force_n", ..
            } => RejectReason::ForceOutOfRange,
            V::Stale { .. } => RejectReason::Stale,
            V::UnknownCode { .. } => RejectReason::UnknownCode,
            _ => RejectReason::OtherInvalid,
        };
        self.reject(reason);
    }

    /// Takes in what the bus said instead of a frame (a receive) or of sending one: a loss of
    /// frames, a closed bus or a full transmit queue is an event, once per stretch of ticks
    /// with errors (lost feedback itself is the staleness policy's). RT-safe.
    pub fn on_bus_error(&mut self, error: &BusError) {
        let quiet = !self.bus_errors_this_tick && !self.bus_errors_last_tick;
        // A CAN controller's report of another state (error passive, then bus-off) is logged
        // even inside a stretch of errors (a failing bus fills every tick with failed sends);
        // the same report again (one per unacknowledged frame, say) is not.
        let news = match error {
            BusError::Controller(r) => {
                self.last_controller_report
                    .replace((r.classes, r.controller))
                    != Some((r.classes, r.controller))
            }
            _ => false,
        };
        if quiet || news {
            self.events.push(Event::BusError(*error));
        }
        self.bus_errors_this_tick = true;
    }

    /// Takes in a target from IPC: validated, then followed (only while enabled). RT-safe.
    pub fn on_target(&mut self, target: &ProbeTarget, now_ns: u64) {
        if let Err(e) = target
            .validate(&self.s.target_limits)
            .and_then(|()| target.header.check_age(now_ns, self.s.target_max_age_ns))
        {
            return self.reject_validation(&e);
        }
        if target.has_orientation != 0 {
            // Valid on the wire, but this controller holds the probe along the surface normal:
            // refused rather than followed at another orientation than asked.
            return self.reject(RejectReason::OtherInvalid);
        }
        let request = TargetRequest {
            x_m: target.x_m,
            y_m: target.y_m,
            force_n: target.force_n,
            max_speed_m_s: speed_limit(target.max_speed_m_s),
            stamp_ns: target.header.stamp_ns,
        };
        self.accept_target(request, target.header.seq, now_ns);
    }

    /// `request` (a target or a Goto; its speed limit already mapped from the wire's 0 for
    /// "configured") as the law's next target, if the controller is enabled and the shaper
    /// accepts it.
    fn accept_target(&mut self, request: TargetRequest, seq: u64, now_ns: u64) {
        // Leaving is not enabled for new moves: the target must not replace the retract.
        if self.mode() != ControlMode::Enabled || self.leaving() {
            return self.reject(RejectReason::NotEnabled);
        }
        // A move sent before a stop reached us (the planner's next target, published in the
        // millisecond an operator held or retracted) must not undo the stop.
        if request.stamp_ns <= self.stopped_at_ns {
            return self.reject(RejectReason::Stale);
        }
        match self.shaper.validate_target(&request, now_ns) {
            Ok(law_target) => {
                self.target = Some((law_target, seq));
                self.target_follows_setpoint = false;
                self.target_this_tick = true;
                // A new target starts the approach from Idle, resumes a held law and ends hand
                // guiding.
                if matches!(self.law.phase(), Phase::Idle)
                    || self.held
                    || self.law.guided()
                    || self.pending_law == Some(LawCommand::HandGuide)
                {
                    self.pending_law = Some(LawCommand::Enable);
                }
            }
            // The shaper counted it already.
            Err(reason) => {
                self.last_reject = map_reason(reason) as u32;
                self.events.push(Event::Rejected {
                    reason: reason as u8,
                });
            }
        }
    }

    /// Takes in a message of the EStop topic: whatever it says, malformed or stale, it is an
    /// EStop (stopping is always safe). RT-safe.
    pub fn on_estop(&mut self, _command: &ControlCommand, now_ns: u64) {
        self.events.push(Event::Command {
            kind: CommandKind::EStop as u8,
        });
        self.stopped_at_ns = self.stopped_at_ns.max(now_ns);
        self.estop = true;
    }

    /// Takes in a command from IPC. RT-safe.
    pub fn on_command(&mut self, command: &ControlCommand, now_ns: u64) {
        let (kind, taken_at_ns) = match command.validate(&self.s.target_limits).and_then(|kind| {
            command
                .header
                .check_age(now_ns, self.s.command_max_age_ns)
                .map(|()| kind)
        }) {
            // Taken now, or when it was sent if that is later (in this tick's drain).
            Ok(kind) => (kind, now_ns.max(command.header.stamp_ns)),
            // An EStop is obeyed even when it is malformed or stale: stopping is always safe.
            Err(_) if command.kind == CommandKind::EStop as u32 => (CommandKind::EStop, now_ns),
            Err(e) => return self.reject_validation(&e),
        };
        self.events.push(Event::Command { kind: kind as u8 });
        if matches!(
            kind,
            CommandKind::EStop | CommandKind::Disable | CommandKind::Hold | CommandKind::Retract
        ) {
            self.stopped_at_ns = self.stopped_at_ns.max(taken_at_ns);
        }
        match kind {
            CommandKind::EStop => self.estop = true,
            CommandKind::Enable => {
                if self.mode() == ControlMode::Disabled && !self.inside_workspace() {
                    // Enabled there, the shaper would pull the probe into the box on its own
                    // (from above: down towards the patient).
                    self.reject(RejectReason::OutsideWorkspace);
                } else if self.mode() == ControlMode::Disabled {
                    self.enable_requested = true;
                    self.disable_after_retract = false;
                } else if self.mode() != ControlMode::Enabled {
                    self.reject(RejectReason::NotEnabled);
                }
            }
            CommandKind::Disable => {
                self.disable_after_retract = true;
                self.pending_law = Some(LawCommand::Retract);
            }
            // A Hold never pauses a retract on its way (a client's, a Disable's or the safety
            // layer's): the planner's abort sends one exactly when a fault appears.
            CommandKind::Hold if self.leaving() => {}
            CommandKind::Hold => self.pending_law = Some(LawCommand::Hold),
            CommandKind::Retract => self.pending_law = Some(LawCommand::Retract),
            CommandKind::ClearFault => self.clear_faults(),
            CommandKind::Goto => {
                let request = TargetRequest {
                    x_m: command.x_m,
                    y_m: command.y_m,
                    force_n: command.force_n,
                    max_speed_m_s: speed_limit(command.max_speed_m_s),
                    stamp_ns: command.header.stamp_ns,
                };
                self.accept_target(request, command.header.seq, now_ns);
            }
            CommandKind::TareForceSensor => {
                // Idle, and reading no contact or well above the surface (an offset to be
                // tared away may read as a contact force).
                let phases = &self.s.law.phases;
                let out_of_contact = matches!(self.law.phase(), Phase::Idle)
                    && (self.state.contact_force_n.abs() < phases.contact_force_n
                        || self.state.region_pos_m[2] >= 0.5 * phases.retract_height_m);
                if !out_of_contact {
                    // Checked before the SDO transfer starts: a started one would time out
                    // later and report a tare failure for a command already refused.
                    return self.reject(RejectReason::OtherInvalid);
                }
                match self.sensor_sdo.start_download(
                    TARE_OBJECT.0,
                    TARE_OBJECT.1,
                    &[1],
                    now_ns / 1000,
                ) {
                    Ok(frame) => self.pending_out.push(frame),
                    Err(_) => self.reject(RejectReason::OtherInvalid),
                }
            }
            CommandKind::HandGuide => {
                if self.mode() != ControlMode::Enabled {
                    return self.reject(RejectReason::NotEnabled);
                }
                // Never in place of a retract that has not reached the law yet, nor of a target
                // taken this tick (its client waits for it). Whether there is a held contact to
                // guide, the law decides on this tick's reading (refused after its step if not).
                if self.leaving() || self.target_this_tick {
                    return self.reject(RejectReason::OtherInvalid);
                }
                // A sensor turned from its configured mounting would move the probe off the
                // hand's push, or (from 90 degrees) let friction push it on by itself; a
                // standing lateral reading (fitted apart from the friction while sliding: a
                // sloped surface, a tilted sensor, drift since the tare) would move a released
                // probe with nobody touching it. (Out of a held contact the law refuses it
                // anyway, for that reason.)
                let verdict = self.axes.verdict();
                let unconfirmed = self.s.hand_guide_requires_sensor_check && !verdict.agrees();
                let half_deadband = 0.5 * self.s.law.hand_guide.deadband_n;
                let standing = self
                    .axes
                    .last_fit()
                    .is_some_and(|fit| fit.bias_n.norm() > half_deadband);
                let holding = matches!(self.law.phase(), Phase::Hold);
                if holding && (verdict.disagrees() || unconfirmed || standing) {
                    return self.reject(RejectReason::SensorAxes);
                }
                self.pending_law = Some(LawCommand::HandGuide);
            }
        }
    }

    /// A retract is on its way that no new move may replace: a Disable's, a shutdown's, or one
    /// asked this tick (by a client or the safety layer).
    fn leaving(&self) -> bool {
        self.disable_after_retract
            || self.lifecycle != Lifecycle::Running
            || self.pending_law == Some(LawCommand::Retract)
    }

    fn clear_faults(&mut self) {
        // Every drive still enabled with the probe down (a latched sensor fault, say, that
        // stopped nothing): disabling them now would take the torque off a pressing arm. Not
        // after a fault that quick-stopped the drives: their statuswords may still say enabled
        // (a frozen feed does), and they must not be walked back into following unasked.
        let quick_stopped = self.controller_faults & QUICK_STOP_FAULTS != 0 || self.quick_stopping;
        // An EStop's retract still on its way (the drives follow it): cleared, it goes on up,
        // and the drives are disabled at the top; an EStop never ends in an enabled arm.
        let estopped = self.shaper.latched().contains(FaultBits::ESTOP);
        let all_enabled = self
            .masters
            .iter()
            .all(|m| m.state() == Some(DriveState::OperationEnabled));
        let estop_retracting = estopped
            && !quick_stopped
            && self.lifecycle == Lifecycle::Running
            && self.enable_requested
            && all_enabled;
        let in_use = !quick_stopped
            && !estopped
            && self.lifecycle == Lifecycle::Running
            && self.enable_requested
            && !matches!(self.law.phase(), Phase::Idle)
            && all_enabled;
        self.shaper.clear_faults();
        self.controller_faults &= faults::STARTUP_FAILED;
        // A node still out of Operational, or still silent, stays a fault (its heartbeat
        // will not change again, and a loss is reported once).
        if self.lifecycle != Lifecycle::Starting {
            let nodes = self.roles.drives;
            for node in nodes.into_iter().chain([self.roles.ft_sensor]) {
                if self
                    .heartbeats
                    .state(node)
                    .is_some_and(|s| s != NmtState::Operational)
                {
                    self.not_operational(node);
                }
                if self.heartbeats.is_lost(node) {
                    self.heartbeat_lost = true;
                }
            }
        }
        if estop_retracting {
            self.disable_after_retract = true;
            self.pending_law = Some(LawCommand::Retract);
            self.target = None;
        } else if in_use {
            // Cleared, still enabled, held where it is (a retract on its way goes on): the
            // operator retracts or sends a target (the old one is not resumed).
            if !self.leaving() {
                self.pending_law = Some(LawCommand::Hold);
            }
        } else {
            self.enable_requested = false;
            self.target = None;
        }
        // Only a faulted drive is reset: the reset's first controlword disables the voltage.
        for master in &mut self.masters {
            if matches!(
                master.state(),
                Some(DriveState::Fault | DriveState::FaultReactionActive)
            ) {
                master.set_goal(Goal::FaultReset);
            }
        }
        self.events.push(Event::FaultsCleared);
    }

    /// The mode as published.
    pub fn mode(&self) -> ControlMode {
        let latched = self.shaper.latched();
        if latched.contains(FaultBits::ESTOP) {
            ControlMode::EStopped
        } else if !latched.is_empty() || self.controller_faults != 0 {
            ControlMode::Faulted
        } else if self.lifecycle == Lifecycle::Starting {
            ControlMode::Starting
        } else if self.enable_requested
            && self
                .masters
                .iter()
                .all(|m| m.state() == Some(DriveState::OperationEnabled))
        {
            ControlMode::Enabled
        } else {
            ControlMode::Disabled
        }
    }

    /// The time since the last tick, and whether it was a stall: longer than
    /// `safety.stall_limit_ms` while a drive was enabled. A stalled tick's readings are not
    /// fresh (frames queued before the stall would read as new), and the stall latches
    /// `LOOP_STALLED`. RT-safe.
    fn check_stall(&mut self, now_ns: u64) -> u64 {
        let elapsed = self
            .last_tick_ns
            .map_or(0, |last| now_ns.saturating_sub(last));
        self.last_tick_ns = Some(now_ns);
        let enabled = self
            .masters
            .iter()
            .any(|m| m.state() == Some(DriveState::OperationEnabled));
        if elapsed > self.s.stall_limit_ns && self.lifecycle != Lifecycle::Starting && enabled {
            self.joint_fresh = [false; JOINTS];
            self.wrench_fresh = false;
            if self.controller_faults & faults::LOOP_STALLED == 0 {
                self.events.push(Event::LoopStalled {
                    gap_ms: (elapsed / 1_000_000).min(u64::from(u32::MAX)) as u32,
                });
            }
            self.controller_faults |= faults::LOOP_STALLED;
        }
        elapsed
    }

    /// The SYNC that starts a cycle, to be sent at wake-up before anything else: the drives
    /// apply the set-points sent before it and sample their feedback. RT-safe.
    pub fn sync(&self) -> CanFrame {
        Sync { counter: None }.encode()
    }

    /// One tick: estimate, law, shaping, IK, set-points. Returns the frames to send in order and
    /// the state to publish. RT-safe.
    pub fn step(&mut self, now_ns: u64, seq: u64) -> (Outbox, &RobotState) {
        let now_us = now_ns / 1000;
        let mut out = Outbox::new();
        self.lifecycle_ticks += 1;
        let elapsed_ns = self.check_stall(now_ns);
        self.bus_errors_last_tick = core::mem::take(&mut self.bus_errors_this_tick);
        for frame in self.pending_out.iter() {
            out.push(*frame);
        }
        self.pending_out = Outbox::new();
        if let Some(SdoEvent::Failed { abort, .. }) = self.sensor_sdo.poll(now_us) {
            self.events.push(Event::SensorTareFailed);
            self.state.sensor_tare_failures = self.state.sensor_tare_failures.wrapping_add(1);
            if let Some(f) = abort {
                out.push(f);
            }
        }
        if let Some(hb) = self.producer.poll(now_us, NmtState::Operational) {
            out.push(hb);
        }
        if self.lifecycle == Lifecycle::Starting {
            self.step_startup(now_us, &mut out);
        } else {
            while let Some(lost) = self.heartbeats.poll(now_us) {
                if lost.node == self.roles.ft_sensor {
                    self.sensor_lost();
                } else {
                    self.heartbeat_lost = true;
                }
                self.events.push(Event::HeartbeatLost {
                    node: lost.node.get(),
                });
            }
        }

        let joints_fresh = self.joint_fresh.iter().all(|f| *f);
        let tool = self.s.arm.forward(&self.q_meas);
        let region_pos = tool.translation.vector - self.s.region_origin_m;
        let contact_force = self.force_n[2];
        // The sensor reads the force the probe exerts (in tool axes, once turned by the
        // mounting): the drag on the surface of a sliding probe reads along its motion, a hand
        // pushing the probe along +x reads -x. The push is that in region axes (parallel to the
        // base's), sign flipped.
        let drag = (tool.rotation * Vector3::from(self.force_n)).xy();
        let push = -drag;
        let mode_before = self.mode();
        // Only a fresh reading of a healthy sensor while enabled moves a guided probe: a stale
        // one would repeat the last push, a faulted one push with nonsense.
        let push = if mode_before == ControlMode::Enabled
            && self.wrench_fresh
            && push.iter().all(|v| v.is_finite())
        {
            push
        } else {
            Vector2::zeros()
        };

        // The law and the shaper run on every tick once configured, so staleness, trips and
        // events are judged whatever the mode. Until the drives are enabled the law holds and
        // the commanded joints track the measured ones.
        let active = mode_before == ControlMode::Enabled
            || (matches!(mode_before, ControlMode::Faulted | ControlMode::EStopped)
                && self.q_cmd_valid);
        if !active {
            self.reset_motion(&region_pos);
        }
        let target = self.target.map_or(
            LawTarget::new(region_pos.x, region_pos.y, self.s.safety.force.force_min_n),
            |(t, _)| t,
        );
        let setpoint_before = self.shaper.last_setpoint_m();
        let mut command = self.pending_law.take();
        if self.law.guided()
            && mode_before != ControlMode::Enabled
            && command != Some(LawCommand::Retract)
        {
            // A fault (e.g. the sensor's) ends hand guiding: held where it is.
            command = Some(LawCommand::Hold);
        }
        let law_out = self.law.step(
            &LawInput {
                measured_pos_m: region_pos,
                measured_force_n: contact_force,
                last_setpoint_m: self.shaper.last_setpoint_m(),
                target,
                push_n: push,
                command,
            },
            self.s.period_s,
        );
        self.held = law_out.held;
        self.target_this_tick = false;
        if law_out.input_rejected {
            // The law drops the command of a tick it cannot use (a non-finite reading): a
            // Retract or Hold (never lost: they only ever stop things) waits for the next one,
            // and so does the Enable of a new target (else a held law would stay held, and
            // show `held` with the new target's number).
            if matches!(
                command,
                Some(LawCommand::Retract | LawCommand::Hold | LawCommand::Enable)
            ) {
                self.pending_law = self.pending_law.or(command);
            }
        } else if command == Some(LawCommand::HandGuide) && !law_out.guided {
            // The law found no contact to guide (checked on this tick's reading): say so.
            self.reject(RejectReason::OtherInvalid);
        }
        let drives_following = self.enable_requested
            && self
                .masters
                .iter()
                .all(|m| m.state() == Some(DriveState::OperationEnabled));
        let shaped = self.shaper.shape(
            &ShaperInput {
                joints_fresh: joints_fresh || self.lifecycle == Lifecycle::Starting,
                wrench_fresh: self.wrench_fresh || self.lifecycle == Lifecycle::Starting,
                // The trip judges the whole force (the norm, which no mounting error can turn
                // away from the probe axis), not only its probe-axis part; but not while a hand
                // may be on the probe (guided, and a while after), whose push is the arm's to
                // bear, not the patient's.
                measured_force_n: if !contact_force.is_finite() {
                    f64::NAN
                } else if law_out.guided || self.ticks_since_guided < self.guide_tail_ticks {
                    contact_force
                } else {
                    Vector3::from(self.force_n).norm()
                },
                setpoint_m: law_out.setpoint_m,
                elapsed_ns,
                drives_following,
                events: SafetyEvents {
                    estop: core::mem::take(&mut self.estop),
                    heartbeat_lost: core::mem::take(&mut self.heartbeat_lost),
                    emcy: core::mem::take(&mut self.emcy),
                },
            },
            self.s.period_s,
        );
        self.check_following();
        let quick_stop = shaped.action == SafetyAction::QuickStop
            || self.controller_faults & QUICK_STOP_FAULTS != 0;
        self.quick_stopping = quick_stop;
        match shaped.action {
            SafetyAction::Retract => self.pending_law = Some(LawCommand::Retract),
            SafetyAction::QuickStop => self.law.stop(),
            SafetyAction::Pass | SafetyAction::Hold => {}
        }
        // Pressing down reads a clearly negative probe-axis force: the sign or the configured
        // mounting is wrong, and the approach would never see the contact it makes.
        if self.wrench_fresh
            && matches!(law_out.phase, Phase::Approach | Phase::ForceRamp)
            && contact_force < -2.0 * self.s.law.phases.contact_force_n
            && self.controller_faults & faults::SENSOR_IMPLAUSIBLE == 0
        {
            self.controller_faults |= faults::SENSOR_IMPLAUSIBLE;
            self.pending_law = Some(LawCommand::Retract);
        }
        self.ticks_since_guided = if law_out.guided {
            0
        } else {
            self.ticks_since_guided.saturating_add(1)
        };
        // Sliding under position control only: not while a hand may be on the probe (guided,
        // and for a while after, when it brakes with the hand still pushing) nor while held.
        // A reading that is not fresh (a frame late) leaves the tick out, not the slide.
        let fresh_drag = if self.wrench_fresh {
            drag
        } else {
            Vector2::repeat(f64::NAN)
        };
        self.check_sensor_axes(
            fresh_drag,
            (shaped.setpoint_m - setpoint_before).xy() / self.s.period_s,
            mode_before == ControlMode::Enabled
                && !quick_stop
                && !law_out.held
                && self.ticks_since_guided >= self.guide_tail_ticks
                && matches!(law_out.phase, Phase::Hold | Phase::ForceRamp)
                && contact_force >= self.s.law.phases.contact_force_n,
        );
        // From hand guiding until a new target or Enable, through the Hold that ends it and the
        // braking after it, the target follows the set-point: so the probe settles where the
        // hand left it, and the state shows where it is.
        if law_out.guided {
            self.target_follows_setpoint = true;
        } else if !law_out.held {
            self.target_follows_setpoint = false;
        }
        if self.target_follows_setpoint
            && let Some((target, seq)) = &mut self.target
        {
            // No client's target any more: the hand's (0 on the wire), so that a client
            // waiting for its own target to settle does not take the hand's pose for it.
            *seq = 0;
            target.x_m = shaped.setpoint_m.x;
            target.y_m = shaped.setpoint_m.y;
            target.max_speed_m_s = None;
        }
        let latched = self.shaper.latched().bits() | self.controller_faults;
        if latched != 0 && self.state.fault_bits == 0 {
            self.events.push(Event::FaultLatched { bits: latched });
        }

        // Differential IK from the commanded joints toward the shaped set-point, each joint's
        // step then bounded by its speed and acceleration limits.
        let mut dq = JointVector::zeros();
        if active && !quick_stop {
            let desired = Isometry3::from_parts(
                Translation3::from(region_to_base(&self.s, &shaped.setpoint_m)),
                law_out.orientation,
            );
            let current = self.s.arm.forward(&self.q_cmd);
            let twist = pose_error(&desired, &current);
            match self.s.arm.dls_step(&self.q_cmd, &twist, self.s.ik.damping) {
                Ok(step) if step.clamped.any() => {
                    self.shaper.reject_last(FaultBits::JOINT_LIMIT);
                }
                Ok(step) if (step.q_rad - self.q_cmd).amax() > self.s.ik.max_step_rad => {
                    self.shaper.reject_last(FaultBits::IK_FAILURE);
                }
                Ok(step) => {
                    let wanted = step.q_rad - self.q_cmd;
                    dq = self
                        .s
                        .joint_motion
                        .limit_step(&wanted, &self.last_dq, self.s.period_s)
                        .dq_rad;
                    self.q_cmd += dq;
                }
                Err(_) => {
                    self.shaper.reject_last(FaultBits::IK_FAILURE);
                }
            }
        }
        self.last_dq = dq;

        // Drive goals and set-points.
        if self.lifecycle != Lifecycle::Starting {
            let goal = self.drive_goal(quick_stop);
            // What each drive is sent, in radians, for the following-error check.
            let mut sent = self.q_meas;
            for (joint, master) in self.masters.iter_mut().enumerate() {
                // A fault reset runs until the drive has left Fault; then the normal goal applies.
                if master.goal() != Goal::FaultReset || master.goal_reached() {
                    master.set_goal(goal);
                }
                let hold = self.s.scale.to_counts(self.q_meas[joint]).unwrap_or(0);
                let commanded = if active && !quick_stop {
                    self.s.scale.to_counts(self.q_cmd[joint]).ok()
                } else {
                    None
                };
                if commanded.is_some() {
                    sent[joint] = self.q_cmd[joint];
                }
                let cmd = commanded.unwrap_or(hold);
                out.push(master.command(cmd, hold).encode(self.s.drives[joint]));
            }
            if active && !quick_stop {
                self.sent_q.rotate_right(1);
                self.sent_q[0] = sent;
                self.sent_len = (self.sent_len + 1).min(FOLLOWING_LAG_TICKS);
            } else {
                self.sent_len = 0;
            }
        }
        self.step_lifecycle();

        self.publish_state(
            now_ns,
            seq,
            &region_pos,
            &tool,
            contact_force,
            law_out.phase,
            law_out.settled,
        );
        self.joint_fresh = [false; JOINTS];
        self.wrench_fresh = false;
        (out, &self.state)
    }

    /// The following-error check, on this tick's readings: a joint whose fresh reading is
    /// further than the window (`arm.following_error_rad`, widened by the distance the commanded
    /// speed covers in the transport lag) from each of its last commands, on enough ticks in a row, latches
    /// `FOLLOWING_ERROR`. Judged only while every drive is in Operation enabled and has been
    /// sent commands (not holds) for the whole lag. RT-safe.
    fn check_following(&mut self) {
        let following = self.sent_len == FOLLOWING_LAG_TICKS
            && self
                .masters
                .iter()
                .all(|m| m.state() == Some(DriveState::OperationEnabled));
        if !following {
            self.following_ticks = [0; JOINTS];
            return;
        }
        for joint in 0..JOINTS {
            if !self.joint_fresh[joint] {
                continue;
            }
            let error = self
                .sent_q
                .iter()
                .map(|q| (self.q_meas[joint] - q[joint]).abs())
                .fold(f64::INFINITY, f64::min);
            // A joint trails its commands by its own dynamics too, more the faster it is
            // commanded to move: the window grows by the distance the lag covers at the
            // commanded speed.
            let step = (self.sent_q[0][joint] - self.sent_q[1][joint]).abs();
            let window = self.s.following_error_rad + step * FOLLOWING_LAG_TICKS as f64;
            // A NaN reading counts as outside.
            if error <= window {
                self.following_ticks[joint] = 0;
                continue;
            }
            self.following_ticks[joint] = self.following_ticks[joint].saturating_add(1);
            if self.following_ticks[joint] >= self.s.following_error_ticks
                && self.controller_faults & faults::FOLLOWING_ERROR == 0
            {
                self.controller_faults |= faults::FOLLOWING_ERROR;
                let mrad = if error.is_finite() {
                    (error * 1e3).round().min(f64::from(u32::MAX)) as u32
                } else {
                    u32::MAX
                };
                self.events.push(Event::FollowingError {
                    joint: joint as u8,
                    error_mrad: mrad,
                });
            }
        }
    }

    /// Feeds the sensor mounting check one tick and reports a changed verdict. RT-safe.
    fn check_sensor_axes(&mut self, drag: Vector2<f64>, velocity: Vector2<f64>, sliding: bool) {
        let before = self.axes.verdict();
        let verdict = self.axes.observe(drag, velocity, sliding, self.s.period_s);
        let (code, angle) = match verdict {
            AxesVerdict::Unknown => (SensorAxes::Unchecked, 0.0),
            AxesVerdict::Agrees { angle_rad } => (SensorAxes::Agrees, angle_rad),
            AxesVerdict::Disagrees { angle_rad } => (SensorAxes::Disagrees, angle_rad),
        };
        if core::mem::discriminant(&verdict) != core::mem::discriminant(&before)
            && let Some(fit) = self.axes.fit()
        {
            let tenths = |n: f64| (n * 10.0).round().clamp(0.0, f64::from(u16::MAX)) as u16;
            self.events.push(Event::SensorAxes {
                verdict: code as u8,
                angle_deg: fit.angle_rad.to_degrees().round() as i16,
                friction_dn: tenths(fit.friction_n),
                bias_dn: tenths(fit.bias_n.norm()),
            });
        }
        self.state.sensor_axes = code as u32;
        self.state.sensor_axes_angle_deg = angle.to_degrees();
    }

    fn drive_goal(&self, quick_stop: bool) -> Goal {
        // While shutting down, `enable_requested` stays set until the retract is done.
        if quick_stop {
            Goal::QuickStop
        } else if self.enable_requested
            && matches!(self.lifecycle, Lifecycle::Running | Lifecycle::ShuttingDown)
        {
            Goal::Enabled
        } else {
            Goal::Disabled
        }
    }

    fn reset_motion(&mut self, region_pos: &Vector3<f64>) {
        self.q_cmd = self.q_meas;
        self.q_cmd_valid = self.joint_seen.iter().all(|s| *s);
        if self.q_cmd_valid
            && self.shaper.last_setpoint_m() != *region_pos
            && self.shaper.latched().is_empty()
        {
            // Re-anchor law and shaper at the measured pose so that enabling never jumps.
            for (base, count) in self
                .reject_base
                .iter_mut()
                .zip(self.shaper.rejects().counts)
            {
                *base += count;
            }
            self.shaper = SafetyShaper::new(self.s.safety, *region_pos);
            self.law = HybridController::new(self.s.law);
        }
    }

    fn step_startup(&mut self, now_us: u64, out: &mut Outbox) {
        if !self.watching {
            // Heartbeats tell which nodes are up; loss is judged only once running.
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
            self.watching = true;
        }
        let mut done = 0;
        for (joint, driver) in self.startup.iter_mut().enumerate() {
            // Configure a drive only once it is heard on the bus (its boot-up or heartbeat): a
            // request sent before it listens would be lost.
            if self.heartbeats.state(self.s.drives[joint]).is_none() {
                continue;
            }
            if let Some(frame) = driver.poll(now_us) {
                out.push(frame);
            }
            match driver.status() {
                StartupStatus::Done => done += 1,
                StartupStatus::Failed(_) if self.startup_attempts[joint] < STARTUP_RETRIES => {
                    self.startup_attempts[joint] += 1;
                    if let Some(abort) = driver.restart() {
                        out.push(abort);
                    }
                }
                StartupStatus::Failed(e) => {
                    if self.controller_faults & faults::STARTUP_FAILED == 0 {
                        self.events.push(Event::StartupFailed {
                            node: e.node.get(),
                            index: e.index,
                            sub: e.sub,
                        });
                    }
                    self.controller_faults |= faults::STARTUP_FAILED;
                }
                _ => {}
            }
        }
        if done == JOINTS {
            // Restart every timer now that the nodes run with their configured heartbeat.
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
            self.lifecycle = Lifecycle::Running;
            self.lifecycle_ticks = 0;
            self.events.push(Event::DrivesConfigured);
        } else if self.lifecycle_ticks > STARTUP_TIMEOUT_TICKS
            && self.controller_faults & faults::STARTUP_FAILED == 0
        {
            self.controller_faults |= faults::STARTUP_FAILED;
            self.events.push(Event::StartupTimedOut);
        }
    }

    fn step_lifecycle(&mut self) {
        if self.disable_after_retract && matches!(self.law.phase(), Phase::Idle) {
            self.disable_after_retract = false;
            self.enable_requested = false;
            self.target = None;
        }
        if self.lifecycle == Lifecycle::ShuttingDown {
            let retracted = !matches!(
                self.law.phase(),
                Phase::Retract | Phase::Approach | Phase::ForceRamp | Phase::Hold
            );
            if retracted {
                self.enable_requested = false;
            }
            let disabled = self
                .masters
                .iter()
                .all(|m| !matches!(m.state(), Some(DriveState::OperationEnabled)));
            if (retracted && disabled) || self.lifecycle_ticks > SHUTDOWN_TIMEOUT_TICKS {
                self.lifecycle = Lifecycle::Finished;
                self.events.push(Event::ShutdownComplete);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn publish_state(
        &mut self,
        now_ns: u64,
        seq: u64,
        region_pos: &Vector3<f64>,
        tool: &Isometry3<f64>,
        contact_force: f64,
        phase: Phase,
        settled: bool,
    ) {
        let mode = self.mode_code();
        let guided = self.law.guided();
        // Latched faults only: holding a tick or two on missing feedback is the shaper doing its
        // job, not a fault for clients to abort on.
        let fault_bits = self.shaper.latched().bits() | self.controller_faults;
        let shaper_counts = self.shaper.rejects().counts;
        // The shaper's own last reason would hide every later one of ours; `accept_target`
        // records the shaper's in `last_reject` as they happen.
        let last_reject = self.last_reject;
        let settled = settled && self.target.is_some();
        let st = &mut self.state;
        st.header = Header::new(seq, now_ns);
        st.mode = mode;
        st.phase = match phase {
            Phase::Idle => ContactPhase::Idle,
            Phase::Approach => ContactPhase::Approach,
            Phase::ForceRamp => ContactPhase::ForceRamp,
            Phase::Hold if guided => ContactPhase::HandGuide,
            Phase::Hold => ContactPhase::Hold,
            Phase::Retract => ContactPhase::Retract,
        } as u32;
        st.fault_bits = fault_bits;
        st.settled = u32::from(settled);
        st.held = u32::from(self.held);
        st.joint_count = JOINTS as u32;
        st.tool_pos_m = tool.translation.vector.into();
        let q = tool.rotation.quaternion();
        st.tool_quat_wxyz = [q.w, q.i, q.j, q.k];
        st.region_pos_m = (*region_pos).into();
        st.force_n = self.force_n;
        st.torque_nm = self.torque_nm;
        st.contact_force_n = if contact_force.is_finite() {
            contact_force
        } else {
            0.0
        };
        let (target, target_seq) = self.target.map_or((None, 0), |(t, seq)| (Some(t), seq));
        st.target_seq = target_seq;
        st.target_x_m = target.map_or(0.0, |t| t.x_m);
        st.target_y_m = target.map_or(0.0, |t| t.y_m);
        st.target_force_n = target.map_or(0.0, |t| t.force_n);
        for j in 0..MAX_JOINTS {
            st.joint_pos_rad[j] = if j < JOINTS { self.q_meas[j] } else { 0.0 };
            st.joint_vel_rad_s[j] = if j < JOINTS { self.qd_meas[j] } else { 0.0 };
        }
        for (i, slot) in st.rejected.iter_mut().enumerate() {
            // The shaper counts the reasons it can give (the first ones); the rest are ours.
            let shaper = shaper_counts.get(i).copied().unwrap_or(0);
            *slot = self.reject_base[i] + shaper + self.rejected[i];
        }
        st.last_reject_reason = last_reject;
    }

    fn mode_code(&self) -> u32 {
        self.mode() as u32
    }

    /// The state of the last tick (loop statistics are filled in by the loop).
    pub fn state_mut(&mut self) -> &mut RobotState {
        &mut self.state
    }
}

fn map_reason(reason: sono_motion::RejectReason) -> RejectReason {
    // sono-motion mirrors the wire codes one to one.
    sono_ipc_types::WireEnum::from_code(reason as u32).unwrap_or(RejectReason::OtherInvalid)
}

/// A wire speed limit as the law takes it: 0 asks for the configured speed.
fn speed_limit(wire_m_s: f64) -> Option<f64> {
    (wire_m_s != 0.0).then_some(wire_m_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shapers_reject_reasons_are_the_first_wire_reasons_by_code_and_name() {
        use sono_ipc_types::WireEnum;
        let ours = [
            sono_motion::RejectReason::WrongVersion,
            sono_motion::RejectReason::NonFinite,
            sono_motion::RejectReason::OutsideWorkspace,
            sono_motion::RejectReason::ForceOutOfRange,
            sono_motion::RejectReason::Stale,
            sono_motion::RejectReason::UnknownCode,
            sono_motion::RejectReason::NotEnabled,
            sono_motion::RejectReason::OtherInvalid,
        ];
        assert_eq!(ours.len(), sono_motion::safety::REJECT_REASONS);
        for (code, reason) in ours.into_iter().enumerate() {
            assert_eq!(reason as usize, code);
            let wire = RejectReason::from_code(code as u32).unwrap();
            assert_eq!(map_reason(reason), wire);
            assert_eq!(format!("{reason:?}"), format!("{wire:?}"));
        }
        const { assert!(sono_motion::safety::REJECT_REASONS <= REJECT_REASONS) };
    }

    #[test]
    fn fault_bits_on_the_wire_mean_what_the_shaper_and_controller_mean() {
        let mut expected: Vec<(u32, &str)> = FaultBits::NAMED
            .iter()
            .map(|(bit, name)| (bit.bits(), *name))
            .collect();
        expected.extend([
            (faults::STARTUP_FAILED, "StartupFailed"),
            (faults::DRIVE_FAULT, "DriveFault"),
            (faults::DRIVE_REBOOTED, "DriveRebooted"),
            (faults::SENSOR_FAULT, "SensorFault"),
            (faults::SENSOR_IMPLAUSIBLE, "SensorImplausible"),
            (faults::DRIVE_STOPPED, "DriveStopped"),
            (faults::FOLLOWING_ERROR, "FollowingError"),
            (faults::LOOP_STALLED, "LoopStalled"),
        ]);
        assert_eq!(expected, sono_ipc_types::FAULT_BITS.to_vec());
    }
}
