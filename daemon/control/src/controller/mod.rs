//! The controller's per-tick logic, without I/O. The loop hands it the frames it read
//! ([`Controller::on_frame`]) and the clients' messages ([`Controller::on_command`],
//! [`Controller::on_target`], [`Controller::on_estop`]), then runs one [`Controller::step`]:
//! read, estimate, law, shape, IK, write. It returns the frames to send (the set-points, applied
//! at the next [`Controller::sync`]) and the [`RobotState`] to publish.
//!
//! | part | owns |
//! |---|---|
//! | `hardware.rs` | CAN and CANopen: start-up, CiA 402, heartbeats, PDOs, the sensor's frames |
//! | `clients.rs` | commands, targets and EStops turned into the cycle's intent, refusals |
//! | `supervision.rs` | the loop's stalls, following error, sensor plausibility and mounting |
//! | `report.rs` | the published state |
//! | `mod.rs` (this file) | the cycle: the law, the shaper, the IK, the drives' goal, the lifecycle |
//!
//! Everything here is RT-safe after [`Controller::new`]: fixed-size state, no allocation, no
//! lock, no clock (time is passed in), no logging (events go out through [`Controller::events`]).

mod clients;
mod hardware;
mod report;
mod supervision;

use nalgebra::{Isometry3, Translation3, Vector2, Vector3};
use sono_canbus::BusError;
use sono_canopen::CanFrame;
use sono_ipc_types::{ControlMode, Header, REJECT_REASONS, RobotState};
use sono_motion::kinematics::{JOINTS, JointVector, pose_error};
use sono_motion::law::{LawInput, LawOutput, LawTarget, Phase};
use sono_motion::safety::{SafetyAction, SafetyEvents, ShapedCommand, ShaperInput};
use sono_motion::{FaultBits, HybridController, LawCommand, SafetyShaper, SensorAxesCheck};

use crate::events::{Event, EventSink};
use crate::settings::Settings;
use clients::Intent;
pub use hardware::Outbox;
use hardware::{DriveCommand, DriveGoal, Feedback, Hardware, Stage, Tare};
pub use supervision::faults;
use supervision::{Following, GUIDE_TAIL_S, QUICK_STOP_FAULTS};

/// Ticks a shutdown may take to retract and disable before giving up (5 s at 1 kHz).
const SHUTDOWN_TIMEOUT_TICKS: u64 = 5_000;

/// The controller's life; the hardware's [`Stage`] follows it (`Starting` is its
/// `Configuring`, which the hardware ends by itself; `ShuttingDown` and `Finished` its
/// `Stopping`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Lifecycle {
    /// SDO start-up of the drives.
    Starting,
    /// Configured; drives follow the goal of [`Controller::drive_goal`].
    Running,
    /// Shutting down: retract, then disable, then done.
    ShuttingDown,
    /// Shut down: drives disabled (or the timeout passed).
    Finished,
}

/// Where the probe is this tick, from the feedback.
struct Estimate {
    tool: Isometry3<f64>,
    /// The tool position in region axes, m.
    region_pos: Vector3<f64>,
    /// The probe-axis force, N.
    contact_force: f64,
    /// The force the probe exerts sideways, in region axes (a sliding probe's drag reads along
    /// its motion), N.
    drag: Vector2<f64>,
}

/// The controller state machine for one arm.
pub struct Controller {
    s: Settings,
    hw: Hardware,
    /// The feedback of the current tick (taken at its read; between ticks, the last tick's).
    fb: Feedback,
    intent: Intent,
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
    q_cmd: JointVector,
    q_cmd_valid: bool,
    following: Following,
    /// The sensor's mounting judged by the friction of sliding in contact.
    axes: SensorAxesCheck,
    /// Ticks since the law last guided (saturating), and how many count as "a hand may still
    /// be on the probe" after it.
    ticks_since_guided: u32,
    guide_tail_ticks: u32,
    // Events of the current tick, for the shaper.
    emcy: bool,
    heartbeat_lost: bool,
    controller_faults: u32,
    reject_base: [u32; REJECT_REASONS],
    rejected: [u32; REJECT_REASONS],
    last_reject: u32,
    held: bool,
    /// The bus reported an error this tick, and the tick before (see `on_bus_error`).
    bus_errors_this_tick: bool,
    bus_errors_last_tick: bool,
    /// The CAN controller's last error report logged (classes and status; see `on_bus_error`).
    last_controller_report: Option<(u32, u8)>,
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
        let home_region = settings
            .arm
            .forward(&settings.home_q_rad)
            .translation
            .vector
            - settings.region_origin_m;
        let hw = Hardware::new(&settings, events.clone());
        Self {
            fb: hw.feedback(),
            hw,
            intent: Intent::default(),
            law: HybridController::new(settings.law),
            shaper: SafetyShaper::new(settings.safety, home_region),
            lifecycle: Lifecycle::Starting,
            lifecycle_ticks: 0,
            last_tick_ns: None,
            last_dq: JointVector::zeros(),
            quick_stopping: false,
            q_cmd: settings.home_q_rad,
            q_cmd_valid: false,
            following: Following::new(settings.home_q_rad),
            axes: SensorAxesCheck::new(),
            ticks_since_guided: u32::MAX,
            guide_tail_ticks: (GUIDE_TAIL_S / settings.period_s).ceil() as u32,
            emcy: false,
            heartbeat_lost: false,
            controller_faults: 0,
            reject_base: [0; REJECT_REASONS],
            rejected: [0; REJECT_REASONS],
            last_reject: u32::MAX,
            held: false,
            bus_errors_this_tick: false,
            bus_errors_last_tick: false,
            last_controller_report: None,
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
            self.hw.set_stage(Stage::Stopping);
            self.intent.pending_law = Some(LawCommand::Retract);
            self.events.push(Event::ShutdownRequested);
        }
    }

    /// The SYNC that starts a cycle, to be sent at wake-up before anything else: the drives
    /// apply the set-points sent before it and sample their feedback. RT-safe.
    pub fn sync(&self) -> CanFrame {
        self.hw.sync()
    }

    /// Takes in one received frame (the hardware decodes it). RT-safe.
    pub fn on_frame(&mut self, frame: &CanFrame, now_ns: u64) {
        let news = self.hw.on_frame(frame, now_ns);
        self.take_news(news);
        self.take_tare();
    }

    /// Counts a finished tare: the lateral bias the sensor check fitted is gone with the
    /// offset.
    fn take_tare(&mut self) {
        match self.hw.take_tare() {
            Some(Tare::Done) => {
                self.state.sensor_tares = self.state.sensor_tares.wrapping_add(1);
                self.axes.restart_evidence();
            }
            Some(Tare::Failed) => {
                self.state.sensor_tare_failures = self.state.sensor_tare_failures.wrapping_add(1);
            }
            None => {}
        }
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

    /// The mode as published.
    pub fn mode(&self) -> ControlMode {
        let latched = self.shaper.latched();
        if latched.contains(FaultBits::ESTOP) {
            ControlMode::EStopped
        } else if !latched.is_empty() || self.controller_faults != 0 {
            ControlMode::Faulted
        } else if self.lifecycle == Lifecycle::Starting {
            ControlMode::Starting
        } else if self.intent.enable_requested && self.hw.drives_enabled() {
            ControlMode::Enabled
        } else {
            ControlMode::Disabled
        }
    }

    /// One cycle: read, estimate, law, shape, IK, write. Returns the frames to send in order
    /// and the state to publish. RT-safe.
    pub fn step(&mut self, now_ns: u64, seq: u64) -> (Outbox, &RobotState) {
        self.lifecycle_ticks += 1;
        let (elapsed_ns, stalled) = self.check_stall(now_ns);
        self.bus_errors_last_tick = core::mem::take(&mut self.bus_errors_this_tick);

        // Read.
        let (fb, news) = self.hw.read(now_ns);
        self.fb = fb;
        if stalled {
            // Frames queued before the stall would read as new.
            self.fb.joint_fresh = [false; JOINTS];
            self.fb.wrench_fresh = false;
        }
        self.take_news(news);
        self.take_tare();

        // Estimate.
        let est = self.estimate();
        let mode_before = self.mode();
        // The law and the shaper run on every tick once configured, so staleness, trips and
        // events are judged whatever the mode. Until the drives are enabled the law holds and
        // the commanded joints track the measured ones.
        let active = mode_before == ControlMode::Enabled
            || (matches!(mode_before, ControlMode::Faulted | ControlMode::EStopped)
                && self.q_cmd_valid);
        if !active {
            self.reset_motion(&est.region_pos);
        }

        // Law.
        let setpoint_before = self.shaper.last_setpoint_m();
        let law_out = self.run_law(&est, mode_before);

        // Shape and supervise.
        let shaped = self.shape(&est, &law_out, elapsed_ns);
        self.check_following();
        let quick_stop = shaped.action == SafetyAction::QuickStop
            || self.controller_faults & QUICK_STOP_FAULTS != 0;
        self.quick_stopping = quick_stop;
        match shaped.action {
            SafetyAction::Retract => self.intent.pending_law = Some(LawCommand::Retract),
            SafetyAction::QuickStop => self.law.stop(),
            SafetyAction::Pass | SafetyAction::Hold => {}
        }
        self.check_plausibility(law_out.phase, est.contact_force);
        self.after_shaping(
            &est,
            &law_out,
            &shaped,
            setpoint_before,
            mode_before,
            quick_stop,
        );

        // IK, then write: the drives' goal and set-points.
        let moving = active && !quick_stop;
        self.last_dq = if moving {
            self.ik(&shaped, &law_out)
        } else {
            JointVector::zeros()
        };
        let command = DriveCommand {
            goal: self.drive_goal(quick_stop),
            q_rad: moving.then_some(self.q_cmd),
        };
        let (out, sent) = self.hw.write(&command);
        if self.hw.configured() {
            self.following.sent(moving.then_some(sent));
        }
        self.step_lifecycle();

        self.publish_state(
            now_ns,
            seq,
            &est.region_pos,
            &est.tool,
            est.contact_force,
            law_out.phase,
            law_out.settled,
        );
        (out, &self.state)
    }

    /// Where the probe is and what it reads, from this tick's feedback.
    fn estimate(&self) -> Estimate {
        let tool = self.s.arm.forward(&self.fb.q_rad);
        let region_pos = tool.translation.vector - self.s.region_origin_m;
        // The sensor reads the force the probe exerts (in tool axes, once turned by the
        // mounting): the drag on the surface of a sliding probe reads along its motion, a hand
        // pushing the probe along +x reads -x.
        let drag = (tool.rotation * Vector3::from(self.fb.force_n)).xy();
        Estimate {
            tool,
            region_pos,
            contact_force: self.fb.force_n[2],
            drag,
        }
    }

    /// The hybrid law's step toward the target, with the command the clients (or the safety
    /// layer) left for it.
    fn run_law(&mut self, est: &Estimate, mode_before: ControlMode) -> LawOutput {
        // The push is the drag in region axes (parallel to the base's), sign flipped. Only a
        // fresh reading of a healthy sensor while enabled moves a guided probe: a stale one
        // would repeat the last push, a faulted one push with nonsense.
        let push = -est.drag;
        let push = if mode_before == ControlMode::Enabled
            && self.fb.wrench_fresh
            && push.iter().all(|v| v.is_finite())
        {
            push
        } else {
            Vector2::zeros()
        };
        let target = self.intent.target.map_or(
            LawTarget::new(
                est.region_pos.x,
                est.region_pos.y,
                self.s.safety.force.force_min_n,
            ),
            |(t, _)| t,
        );
        let mut command = self.intent.pending_law.take();
        if self.law.guided()
            && mode_before != ControlMode::Enabled
            && command != Some(LawCommand::Retract)
        {
            // A fault (e.g. the sensor's) ends hand guiding: held where it is.
            command = Some(LawCommand::Hold);
        }
        let law_out = self.law.step(
            &LawInput {
                measured_pos_m: est.region_pos,
                measured_force_n: est.contact_force,
                last_setpoint_m: self.shaper.last_setpoint_m(),
                target,
                push_n: push,
                command,
            },
            self.s.period_s,
        );
        self.held = law_out.held;
        self.intent.target_this_tick = false;
        if law_out.input_rejected {
            // The law drops the command of a tick it cannot use (a non-finite reading): a
            // Retract or Hold (never lost: they only ever stop things) waits for the next one,
            // and so does the Enable of a new target (else a held law would stay held, and
            // show `held` with the new target's number).
            if matches!(
                command,
                Some(LawCommand::Retract | LawCommand::Hold | LawCommand::Enable)
            ) {
                self.intent.pending_law = self.intent.pending_law.or(command);
            }
        } else if command == Some(LawCommand::HandGuide) && !law_out.guided {
            // The law found no contact to guide (checked on this tick's reading): say so.
            self.reject(sono_ipc_types::RejectReason::OtherInvalid);
        }
        law_out
    }

    /// The safety shaper's judgement of the law's set-point on this tick's readings.
    fn shape(&mut self, est: &Estimate, law_out: &LawOutput, elapsed_ns: u64) -> ShapedCommand {
        let starting = self.lifecycle == Lifecycle::Starting;
        let drives_following = self.intent.enable_requested && self.hw.drives_enabled();
        let contact_force = est.contact_force;
        self.shaper.shape(
            &ShaperInput {
                joints_fresh: self.fb.joint_fresh.iter().all(|f| *f) || starting,
                wrench_fresh: self.fb.wrench_fresh || starting,
                // The trip judges the whole force (the norm, which no mounting error can turn
                // away from the probe axis), not only its probe-axis part; but not while a hand
                // may be on the probe (guided, and a while after), whose push is the arm's to
                // bear, not the patient's.
                measured_force_n: if !contact_force.is_finite() {
                    f64::NAN
                } else if law_out.guided || self.ticks_since_guided < self.guide_tail_ticks {
                    contact_force
                } else {
                    Vector3::from(self.fb.force_n).norm()
                },
                setpoint_m: law_out.setpoint_m,
                elapsed_ns,
                drives_following,
                events: SafetyEvents {
                    estop: core::mem::take(&mut self.intent.estop),
                    heartbeat_lost: core::mem::take(&mut self.heartbeat_lost),
                    emcy: core::mem::take(&mut self.emcy),
                },
            },
            self.s.period_s,
        )
    }

    /// After the shaper: hand guiding's tail, the sensor mounting check, where the target
    /// follows the set-point, the fault latch's event.
    fn after_shaping(
        &mut self,
        est: &Estimate,
        law_out: &LawOutput,
        shaped: &ShapedCommand,
        setpoint_before: Vector3<f64>,
        mode_before: ControlMode,
        quick_stop: bool,
    ) {
        self.ticks_since_guided = if law_out.guided {
            0
        } else {
            self.ticks_since_guided.saturating_add(1)
        };
        // Sliding under position control only: not while a hand may be on the probe (guided,
        // and for a while after, when it brakes with the hand still pushing) nor while held.
        // A reading that is not fresh (a frame late) leaves the tick out, not the slide.
        let fresh_drag = if self.fb.wrench_fresh {
            est.drag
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
                && est.contact_force >= self.s.law.phases.contact_force_n,
        );
        // From hand guiding until a new target or Enable, through the Hold that ends it and the
        // braking after it, the target follows the set-point: so the probe settles where the
        // hand left it, and the state shows where it is.
        if law_out.guided {
            self.intent.target_follows_setpoint = true;
        } else if !law_out.held {
            self.intent.target_follows_setpoint = false;
        }
        if self.intent.target_follows_setpoint
            && let Some((target, seq)) = &mut self.intent.target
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
    }

    /// Differential IK from the commanded joints toward the shaped set-point, each joint's
    /// step then bounded by its speed and acceleration limits. Returns the step taken.
    fn ik(&mut self, shaped: &ShapedCommand, law_out: &LawOutput) -> JointVector {
        let desired = Isometry3::from_parts(
            Translation3::from(region_to_base(&self.s, &shaped.setpoint_m)),
            law_out.orientation,
        );
        let current = self.s.arm.forward(&self.q_cmd);
        let twist = pose_error(&desired, &current);
        match self.s.arm.dls_step(&self.q_cmd, &twist, self.s.ik.damping) {
            Ok(step) if step.clamped.any() => {
                self.shaper.reject_last(FaultBits::JOINT_LIMIT);
                JointVector::zeros()
            }
            Ok(step) if (step.q_rad - self.q_cmd).amax() > self.s.ik.max_step_rad => {
                self.shaper.reject_last(FaultBits::IK_FAILURE);
                JointVector::zeros()
            }
            Ok(step) => {
                let wanted = step.q_rad - self.q_cmd;
                let dq = self
                    .s
                    .joint_motion
                    .limit_step(&wanted, &self.last_dq, self.s.period_s)
                    .dq_rad;
                self.q_cmd += dq;
                dq
            }
            Err(_) => {
                self.shaper.reject_last(FaultBits::IK_FAILURE);
                JointVector::zeros()
            }
        }
    }

    fn drive_goal(&self, quick_stop: bool) -> DriveGoal {
        // While shutting down, `enable_requested` stays set until the retract is done.
        if quick_stop {
            DriveGoal::QuickStop
        } else if self.intent.enable_requested
            && matches!(self.lifecycle, Lifecycle::Running | Lifecycle::ShuttingDown)
        {
            DriveGoal::Enabled
        } else {
            DriveGoal::Disabled
        }
    }

    fn reset_motion(&mut self, region_pos: &Vector3<f64>) {
        self.q_cmd = self.fb.q_rad;
        self.q_cmd_valid = self.fb.joints_seen;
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

    fn step_lifecycle(&mut self) {
        if self.intent.disable_after_retract && matches!(self.law.phase(), Phase::Idle) {
            self.intent.disable_after_retract = false;
            self.intent.enable_requested = false;
            self.intent.target = None;
        }
        if self.lifecycle == Lifecycle::ShuttingDown {
            let retracted = !matches!(
                self.law.phase(),
                Phase::Retract | Phase::Approach | Phase::ForceRamp | Phase::Hold
            );
            if retracted {
                self.intent.enable_requested = false;
            }
            if (retracted && !self.hw.any_drive_enabled())
                || self.lifecycle_ticks > SHUTDOWN_TIMEOUT_TICKS
            {
                self.lifecycle = Lifecycle::Finished;
                self.events.push(Event::ShutdownComplete);
            }
        }
    }

    /// The state of the last tick (loop statistics are filled in by the loop).
    pub fn state_mut(&mut self) -> &mut RobotState {
        &mut self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sono_ipc_types::RejectReason;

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
            assert_eq!(report::map_reason(reason), wire);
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
