//! The client side: commands, targets and EStops from IPC turned into the intent the cycle
//! carries out (enable, the law's next command, the target, a stop), each refused with its
//! reason when it cannot be taken. RT-safe: no allocation, no lock, no clock.

use sono_ipc_types::{CommandKind, ControlCommand, ControlMode, ProbeTarget, RejectReason};
use sono_motion::FaultBits;
use sono_motion::law::{LawCommand, LawTarget, Phase};
use sono_motion::safety::TargetRequest;

use super::report::map_reason;
use super::supervision::{QUICK_STOP_FAULTS, faults};
use super::{Controller, Lifecycle};
use crate::events::Event;

/// What the clients asked for, as the cycle is to carry it out.
#[derive(Debug, Clone, Default)]
pub(super) struct Intent {
    /// Enable was taken: the drives are to follow (until a Disable's retract is done).
    pub enable_requested: bool,
    /// Disable the drives once the retract on its way reaches the top.
    pub disable_after_retract: bool,
    /// The law's command for the next step.
    pub pending_law: Option<LawCommand>,
    /// When the last Hold, Retract, Disable or EStop was taken (the tick's time): a target or
    /// Goto stamped at or before it was decided before the stop and is refused as stale.
    pub stopped_at_ns: u64,
    /// The target followed and its client's number (0: the hand's).
    pub target: Option<(LawTarget, u64)>,
    /// An EStop arrived since the last tick.
    pub estop: bool,
    /// A target was taken since the last tick.
    pub target_this_tick: bool,
    /// From hand guiding until a new target, the target follows the set-point.
    pub target_follows_setpoint: bool,
}

impl Controller {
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
    pub(super) fn accept_target(&mut self, request: TargetRequest, seq: u64, now_ns: u64) {
        // Leaving is not enabled for new moves: the target must not replace the retract.
        if self.mode() != ControlMode::Enabled || self.leaving() {
            return self.reject(RejectReason::NotEnabled);
        }
        // A move sent before a stop reached us (the planner's next target, published in the
        // millisecond an operator held or retracted) must not undo the stop.
        if request.stamp_ns <= self.intent.stopped_at_ns {
            return self.reject(RejectReason::Stale);
        }
        match self.shaper.validate_target(&request, now_ns) {
            Ok(law_target) => {
                self.intent.target = Some((law_target, seq));
                self.intent.target_follows_setpoint = false;
                self.intent.target_this_tick = true;
                // A new target starts the approach from Idle, resumes a held law and ends hand
                // guiding.
                if matches!(self.law.phase(), Phase::Idle)
                    || self.held
                    || self.law.guided()
                    || self.intent.pending_law == Some(LawCommand::HandGuide)
                {
                    self.intent.pending_law = Some(LawCommand::Enable);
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
        self.intent.stopped_at_ns = self.intent.stopped_at_ns.max(now_ns);
        self.intent.estop = true;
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
            self.intent.stopped_at_ns = self.intent.stopped_at_ns.max(taken_at_ns);
        }
        match kind {
            CommandKind::EStop => self.intent.estop = true,
            CommandKind::Enable => {
                if self.mode() == ControlMode::Disabled && !self.inside_workspace() {
                    // Enabled there, the shaper would pull the probe into the box on its own
                    // (from above: down towards the patient).
                    self.reject(RejectReason::OutsideWorkspace);
                } else if self.mode() == ControlMode::Disabled {
                    self.intent.enable_requested = true;
                    self.intent.disable_after_retract = false;
                } else if self.mode() != ControlMode::Enabled {
                    self.reject(RejectReason::NotEnabled);
                }
            }
            CommandKind::Disable => {
                self.intent.disable_after_retract = true;
                self.intent.pending_law = Some(LawCommand::Retract);
            }
            // A Hold never pauses a retract on its way (a client's, a Disable's or the safety
            // layer's): the planner's abort sends one exactly when a fault appears.
            CommandKind::Hold if self.leaving() => {}
            CommandKind::Hold => self.intent.pending_law = Some(LawCommand::Hold),
            CommandKind::Retract => self.intent.pending_law = Some(LawCommand::Retract),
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
                if self.hw.start_tare(now_ns).is_err() {
                    self.reject(RejectReason::OtherInvalid);
                }
            }
            CommandKind::HandGuide => {
                if self.mode() != ControlMode::Enabled {
                    return self.reject(RejectReason::NotEnabled);
                }
                // Never in place of a retract that has not reached the law yet, nor of a target
                // taken this tick (its client waits for it). Whether there is a held contact to
                // guide, the law decides on this tick's reading (refused after its step if not).
                if self.leaving() || self.intent.target_this_tick {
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
                self.intent.pending_law = Some(LawCommand::HandGuide);
            }
        }
    }

    /// A retract is on its way that no new move may replace: a Disable's, a shutdown's, or one
    /// asked this tick (by a client or the safety layer).
    pub(super) fn leaving(&self) -> bool {
        self.intent.disable_after_retract
            || self.lifecycle != Lifecycle::Running
            || self.intent.pending_law == Some(LawCommand::Retract)
    }

    pub(super) fn clear_faults(&mut self) {
        // Every drive still enabled with the probe down (a latched sensor fault, say, that
        // stopped nothing): disabling them now would take the torque off a pressing arm. Not
        // after a fault that quick-stopped the drives: their statuswords may still say enabled
        // (a frozen feed does), and they must not be walked back into following unasked.
        let quick_stopped = self.controller_faults & QUICK_STOP_FAULTS != 0 || self.quick_stopping;
        // An EStop's retract still on its way (the drives follow it): cleared, it goes on up,
        // and the drives are disabled at the top; an EStop never ends in an enabled arm.
        let estopped = self.shaper.latched().contains(FaultBits::ESTOP);
        let all_enabled = self.hw.drives_enabled();
        let estop_retracting = estopped
            && !quick_stopped
            && self.lifecycle == Lifecycle::Running
            && self.intent.enable_requested
            && all_enabled;
        let in_use = !quick_stopped
            && !estopped
            && self.lifecycle == Lifecycle::Running
            && self.intent.enable_requested
            && !matches!(self.law.phase(), Phase::Idle)
            && all_enabled;
        self.shaper.clear_faults();
        self.controller_faults &= faults::STARTUP_FAILED;
        // A node still out of Operational, or still silent, stays a fault (the hardware
        // re-checks them); a faulted drive starts its fault reset.
        let news = self.hw.clear_faults();
        self.take_news(news);
        if estop_retracting {
            self.intent.disable_after_retract = true;
            self.intent.pending_law = Some(LawCommand::Retract);
            self.intent.target = None;
        } else if in_use {
            // Cleared, still enabled, held where it is (a retract on its way goes on): the
            // operator retracts or sends a target (the old one is not resumed).
            if !self.leaving() {
                self.intent.pending_law = Some(LawCommand::Hold);
            }
        } else {
            self.intent.enable_requested = false;
            self.intent.target = None;
        }
        self.events.push(Event::FaultsCleared);
    }

    pub(super) fn reject(&mut self, reason: RejectReason) {
        self.rejected[reason as usize] += 1;
        self.last_reject = reason as u32;
        self.events.push(Event::Rejected {
            reason: reason as u8,
        });
    }

    pub(super) fn reject_validation(&mut self, error: &sono_ipc_types::ValidationError) {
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

    /// Whether the measured tool position lies in the workspace box (within 1 mm).
    fn inside_workspace(&self) -> bool {
        let limits = &self.s.safety.setpoint;
        let p = self.state.region_pos_m;
        (0..3).all(|i| {
            p[i] >= limits.workspace_min_m[i] - 1e-3 && p[i] <= limits.workspace_max_m[i] + 1e-3
        })
    }
}

/// A wire speed limit as the law takes it: 0 asks for the configured speed.
fn speed_limit(wire_m_s: f64) -> Option<f64> {
    (wire_m_s != 0.0).then_some(wire_m_s)
}
