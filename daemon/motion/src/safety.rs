//! Safety shaping: the checks and limits the loop applies to every command, separate from the law.
//!
//! This module owns the safety policy of DESIGN.md ("Safety policy"): finite checks, the workspace
//! box, set-point speed and acceleration limits, the force set-point range, the force trip, the
//! staleness policy (hold, retract, quick stop), EStop / heartbeat / EMCY reactions, the fault
//! bits and the counted rejection of invalid targets and commands. Whatever the law computes, what
//! leaves [`SafetyShaper::shape`] is finite, inside the box and within the rate limits.
//!
//! All positions are region-frame metres (z up, phantom surface at z = 0), like the law's. The
//! shaper is pure: the time step and `now` stamps are passed in.

use nalgebra::Vector3;

use crate::law::{LawTarget, braking_speed};

/// Fault bits, as published in `RobotState::fault_bits`. A small `u32` newtype so that it can go
/// on the wire unchanged; combine with `|`, test with [`FaultBits::contains`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FaultBits(pub u32);

impl FaultBits {
    /// No fault.
    pub const NONE: Self = Self(0);
    /// Measured force exceeded the trip level; the probe retracts. Latched.
    pub const FORCE_TRIP: Self = Self(1 << 0);
    /// Drive/sensor feedback missing or invalid for the hold threshold (active) or the retract
    /// threshold (then latched, the probe retracts).
    pub const FEEDBACK_STALE: Self = Self(1 << 1);
    /// A drive's heartbeat was not seen within its consumer timeout; quick stop. Latched.
    pub const HEARTBEAT_LOST: Self = Self(1 << 2);
    /// A drive sent an emergency (EMCY) message; quick stop. Latched.
    pub const EMCY: Self = Self(1 << 3);
    /// An EStop command arrived: the probe retracts along its axis to the retract height (the
    /// drives still follow), then the arm quick-stops and holds there. Latched.
    pub const ESTOP: Self = Self(1 << 4);
    /// The set-point could not be converted to joints (IK failed); the previous set-point is held.
    /// Active only on the tick it happened.
    pub const IK_FAILURE: Self = Self(1 << 5);
    /// The joints for the set-point were outside the joint limits; the previous set-point is held.
    /// Active only on the tick it happened.
    pub const JOINT_LIMIT: Self = Self(1 << 6);
    /// No valid control (valid feedback and a valid command) for the quick-stop time; quick stop.
    /// Latched.
    pub const CONTROL_TIMEOUT: Self = Self(1 << 7);
    /// The law produced a NaN or infinite command; the previous set-point is held. Active only on
    /// the tick it happened (a persistent one ends in `CONTROL_TIMEOUT`); latched, with a quick
    /// stop, only if the shaper itself has no finite set-point (a non-finite start).
    pub const NON_FINITE_COMMAND: Self = Self(1 << 8);

    /// Every named bit with its name, for publishing and logs.
    pub const NAMED: [(Self, &'static str); 9] = [
        (Self::FORCE_TRIP, "ForceTrip"),
        (Self::FEEDBACK_STALE, "FeedbackStale"),
        (Self::HEARTBEAT_LOST, "HeartbeatLost"),
        (Self::EMCY, "Emcy"),
        (Self::ESTOP, "EStop"),
        (Self::IK_FAILURE, "IkFailure"),
        (Self::JOINT_LIMIT, "JointLimit"),
        (Self::CONTROL_TIMEOUT, "ControlTimeout"),
        (Self::NON_FINITE_COMMAND, "NonFiniteCommand"),
    ];

    /// Faults that quick-stop the arm where it is: the drives may no longer follow (a silent
    /// or failing drive), or there is no valid control to move them with.
    pub const QUICK_STOP: Self =
        Self(Self::HEARTBEAT_LOST.0 | Self::EMCY.0 | Self::CONTROL_TIMEOUT.0);

    /// Faults that retract the probe first (the drives still follow), then quick-stop.
    pub const RETRACT_THEN_STOP: Self = Self::ESTOP;

    /// Faults that retract the probe and then hold it there, enabled.
    pub const RETRACT: Self = Self(Self::FORCE_TRIP.0 | Self::FEEDBACK_STALE.0);

    /// The raw bits.
    pub const fn bits(self) -> u32 {
        self.0
    }

    /// True when no bit is set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// True when every bit of `other` is set in `self`.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// True when any bit of `other` is set in `self`.
    pub const fn intersects(self, other: Self) -> bool {
        self.0 & other.0 != 0
    }

    /// Sets the bits of `other`.
    pub fn insert(&mut self, other: Self) {
        self.0 |= other.0;
    }
}

impl core::ops::BitOr for FaultBits {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        Self(self.0 | rhs.0)
    }
}

impl core::ops::BitOrAssign for FaultBits {
    fn bitor_assign(&mut self, rhs: Self) {
        self.0 |= rhs.0;
    }
}

/// Why a target or command was rejected. The codes equal `sono-ipc-types`' `RejectReason` so that
/// the counters can be published as they are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum RejectReason {
    /// Another wire version.
    WrongVersion = 0,
    /// NaN or infinite field.
    NonFinite = 1,
    /// x or y outside the workspace box.
    OutsideWorkspace = 2,
    /// Force outside `[force_min_n, force_max_n]`.
    ForceOutOfRange = 3,
    /// Older than the maximum input age (or stamped in the future by more than it).
    Stale = 4,
    /// Unknown command kind or field code.
    UnknownCode = 5,
    /// The controller is not enabled (or faulted) and the command would move the robot.
    NotEnabled = 6,
    /// Any other invalid value.
    OtherInvalid = 7,
}

/// Number of [`RejectReason`]s.
pub const REJECT_REASONS: usize = 8;

/// Rejections counted per reason, indexed by the reason's code. Fixed size: counting never
/// allocates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RejectCounters {
    /// Count per [`RejectReason`] code (wrapping at `u32::MAX`).
    pub counts: [u32; REJECT_REASONS],
    /// The most recent reason, if any.
    pub last: Option<RejectReason>,
}

impl RejectCounters {
    /// Counts one rejection. RT-safe.
    pub fn count(&mut self, reason: RejectReason) {
        let slot = &mut self.counts[reason as usize];
        *slot = slot.wrapping_add(1);
        self.last = Some(reason);
    }

    /// Rejections with this reason so far.
    pub fn get(&self, reason: RejectReason) -> u32 {
        self.counts[reason as usize]
    }
}

/// Limits applied to every position set-point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointLimits {
    /// Lowest corner of the allowed tool-position box, region frame, m.
    pub workspace_min_m: Vector3<f64>,
    /// Highest corner of the allowed tool-position box, region frame, m.
    pub workspace_max_m: Vector3<f64>,
    /// Highest set-point speed (norm of the 3-D velocity), m/s.
    pub max_speed_m_s: f64,
    /// Highest set-point acceleration (norm), m/s^2.
    pub max_accel_m_s2: f64,
}

impl SetpointLimits {
    /// Limits from their values, m, m, m/s, m/s^2.
    pub const fn new(
        workspace_min_m: Vector3<f64>,
        workspace_max_m: Vector3<f64>,
        max_speed_m_s: f64,
        max_accel_m_s2: f64,
    ) -> Self {
        Self {
            workspace_min_m,
            workspace_max_m,
            max_speed_m_s,
            max_accel_m_s2,
        }
    }
}

/// Contact-force limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceLimits {
    /// Lowest accepted target force, N (paper: 8 N).
    pub force_min_n: f64,
    /// Highest target and set-point force, N (paper: 20 N).
    pub force_max_n: f64,
    /// Measured force above which the probe retracts and `FORCE_TRIP` latches, N (shipped: 25 N).
    pub force_trip_n: f64,
}

impl ForceLimits {
    /// Limits from their values, N.
    pub const fn new(force_min_n: f64, force_max_n: f64, force_trip_n: f64) -> Self {
        Self {
            force_min_n,
            force_max_n,
            force_trip_n,
        }
    }
}

/// Thresholds of the staleness policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StalenessConfig {
    /// Consecutive ticks without valid feedback after which the set-point is held (shipped: 3).
    pub hold_after_ticks: u32,
    /// Consecutive ticks without valid feedback after which the force ramps down and the probe
    /// retracts (shipped: 5).
    pub retract_after_ticks: u32,
    /// Time without valid control (valid feedback and a valid command) after which the arm
    /// quick-stops, ms (shipped: 20).
    pub quick_stop_after_ms: f64,
    /// Nominal tick period, s; stands in for a non-finite or non-positive `dt` passed in.
    pub tick_period_s: f64,
}

impl StalenessConfig {
    /// Thresholds from their values (ticks, ticks, ms, s).
    pub const fn new(
        hold_after_ticks: u32,
        retract_after_ticks: u32,
        quick_stop_after_ms: f64,
        tick_period_s: f64,
    ) -> Self {
        Self {
            hold_after_ticks,
            retract_after_ticks,
            quick_stop_after_ms,
            tick_period_s,
        }
    }
}

/// How the shaper retracts on its own (force trip, stale feedback).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetractParams {
    /// Upward set-point speed, m/s.
    pub speed_m_s: f64,
    /// Region-frame z where the retract stops, m.
    pub height_m: f64,
    /// Set-point acceleration limit while the shaper retracts, m/s^2; may exceed the normal
    /// `max_accel_m_s2` so that a force trip leaves the tissue quickly.
    pub accel_m_s2: f64,
}

impl RetractParams {
    /// Parameters from their values, m/s, m, m/s^2.
    pub const fn new(speed_m_s: f64, height_m: f64, accel_m_s2: f64) -> Self {
        Self {
            speed_m_s,
            height_m,
            accel_m_s2,
        }
    }
}

/// Everything the shaper needs from configuration. Validation happens where the config is loaded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// Position set-point limits.
    pub setpoint: SetpointLimits,
    /// Force limits and trip.
    pub force: ForceLimits,
    /// Staleness thresholds.
    pub staleness: StalenessConfig,
    /// The shaper's own retract.
    pub retract: RetractParams,
    /// Oldest accepted target or command (by its stamp), ms.
    pub max_input_age_ms: f64,
}

impl SafetyConfig {
    /// A configuration from its parts (`max_input_age_ms` in ms).
    pub const fn new(
        setpoint: SetpointLimits,
        force: ForceLimits,
        staleness: StalenessConfig,
        retract: RetractParams,
        max_input_age_ms: f64,
    ) -> Self {
        Self {
            setpoint,
            force,
            staleness,
            retract,
            max_input_age_ms,
        }
    }
}

/// Level of the staleness policy on this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Staleness {
    /// Feedback is fresh, or missing for fewer ticks than the hold threshold.
    Fresh,
    /// Feedback missing for at least the hold threshold: hold the last set-point.
    Hold,
    /// Feedback missing for at least the retract threshold: retract.
    Retract,
    /// No valid control for the quick-stop time: quick stop.
    QuickStop,
}

/// The staleness policy as a pure state machine: consecutive ticks without valid feedback, and
/// nanoseconds (measured, not counted ticks) since the last tick with valid control.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StalenessMonitor {
    missing_feedback_ticks: u32,
    since_valid_control_ns: u64,
}

impl StalenessMonitor {
    /// Advances by one tick that came `elapsed_ns` after the one before. `feedback_valid`:
    /// every reading of this tick was fresh; `control_valid`: this tick could control the arm
    /// (fresh enough feedback for what it does, and a valid command). RT-safe.
    pub fn tick(
        &mut self,
        config: &StalenessConfig,
        feedback_valid: bool,
        control_valid: bool,
        elapsed_ns: u64,
    ) -> Staleness {
        self.missing_feedback_ticks = if feedback_valid {
            0
        } else {
            self.missing_feedback_ticks.saturating_add(1)
        };
        // Integer nanoseconds: summing 1 ms steps in f64 could miss the 20 ms threshold by a tick.
        self.since_valid_control_ns = if control_valid {
            0
        } else {
            self.since_valid_control_ns.saturating_add(elapsed_ns)
        };
        let quick_stop_ns = (config.quick_stop_after_ms * 1e6).round() as u64;
        if self.since_valid_control_ns >= quick_stop_ns {
            Staleness::QuickStop
        } else if self.missing_feedback_ticks >= config.retract_after_ticks {
            Staleness::Retract
        } else if self.missing_feedback_ticks >= config.hold_after_ticks {
            Staleness::Hold
        } else {
            Staleness::Fresh
        }
    }

    /// Consecutive ticks without valid feedback so far.
    pub fn missing_feedback_ticks(&self) -> u32 {
        self.missing_feedback_ticks
    }

    /// Forgets the history (after ClearFault).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

/// What the loop must do with the shaped command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafetyAction {
    /// Use the law's command (within limits).
    Pass,
    /// Hold the last set-point (braking within the acceleration limit); the law's command was not
    /// used this tick.
    Hold,
    /// The shaper retracts on its own; the loop also sends `LawCommand::Retract` to the law so
    /// that both agree once the fault is cleared.
    Retract,
    /// Quick stop: the loop sends the drives' quick stop and calls `HybridController::stop`.
    QuickStop,
}

/// Asynchronous events the loop reports each tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SafetyEvents {
    /// An EStop command arrived.
    pub estop: bool,
    /// A drive's heartbeat consumer timeout expired.
    pub heartbeat_lost: bool,
    /// An EMCY message arrived.
    pub emcy: bool,
}

/// One tick's input to the shaper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShaperInput {
    /// Every joint's reading of this tick is fresh.
    pub joints_fresh: bool,
    /// The force/torque reading of this tick is fresh (a NaN measured force counts as not).
    /// The force trip is judged on it alone: a missing joint frame never hides an overload.
    pub wrench_fresh: bool,
    /// Measured contact force along tool z, N (positive pressing).
    pub measured_force_n: f64,
    /// The law's position set-point, region frame, m.
    pub setpoint_m: Vector3<f64>,
    /// Measured time since the previous tick, ns: the staleness timer runs on it, so a stalled
    /// loop's ticks count for what they took. 0 counts as the nominal period.
    pub elapsed_ns: u64,
    /// Every drive follows set-points now (enabled on request, in Operation enabled). An EStop
    /// retracts only if they did when it came; else (still enabling, say) it quick-stops, so
    /// that it never finishes enabling them to move the arm.
    pub drives_following: bool,
    /// Events seen this tick.
    pub events: SafetyEvents,
}

/// Which limits changed the command this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Limited {
    /// The workspace box clamped the set-point.
    pub workspace: bool,
    /// The speed limit scaled the set-point step.
    pub speed: bool,
    /// The acceleration limit changed the set-point step.
    pub accel: bool,
}

/// The shaped command: what the loop converts to joints and sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapedCommand {
    /// Position set-point, region frame, m; finite and inside the workspace box.
    pub setpoint_m: Vector3<f64>,
    /// Set-point velocity, region frame, m/s.
    pub velocity_m_s: Vector3<f64>,
    /// What the loop must do.
    pub action: SafetyAction,
    /// Staleness level this tick.
    pub staleness: Staleness,
    /// Latched faults plus the ones active this tick.
    pub faults: FaultBits,
    /// Limits that acted this tick.
    pub limited: Limited,
}

/// A target as it arrives from outside (untrusted), region frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetRequest {
    /// Target tool x, m.
    pub x_m: f64,
    /// Target tool y, m.
    pub y_m: f64,
    /// Target contact force, N.
    pub force_n: f64,
    /// This move's x, y speed limit, m/s (`None`: the law's configured speed).
    pub max_speed_m_s: Option<f64>,
    /// Sender's CLOCK_MONOTONIC stamp, ns.
    pub stamp_ns: u64,
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite())
}

/// The safety shaper. One per loop; call [`SafetyShaper::shape`] on every tick with the law's
/// output, whatever the phase.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyShaper {
    config: SafetyConfig,
    last_setpoint_m: Vector3<f64>,
    last_velocity_m_s: Vector3<f64>,
    previous_setpoint_m: Vector3<f64>,
    latched: FaultBits,
    pending: FaultBits,
    monitor: StalenessMonitor,
    rejects: RejectCounters,
    /// Set-points the loop could not carry out, as a debt: +2 per rejected tick, -1 per tick
    /// without one. A loop that fails every other tick (each failure followed by a held tick
    /// that counts as valid control) never reaches the quick-stop time of no valid control;
    /// the debt does, and latches `CONTROL_TIMEOUT` as a persistent failure would.
    ik_debt_ticks: u32,
    /// The latched EStop came while the drives followed: it retracts before it stops.
    estop_retracts: bool,
}

impl SafetyShaper {
    /// A shaper whose last set-point is `start_setpoint_m` (the measured tool position at start,
    /// region frame, m) at rest. A non-finite start leaves nothing safe to hold: every tick then
    /// quick-stops with `NON_FINITE_COMMAND` latched.
    pub fn new(config: SafetyConfig, start_setpoint_m: Vector3<f64>) -> Self {
        Self {
            config,
            last_setpoint_m: start_setpoint_m,
            last_velocity_m_s: Vector3::zeros(),
            previous_setpoint_m: start_setpoint_m,
            latched: FaultBits::NONE,
            pending: FaultBits::NONE,
            monitor: StalenessMonitor::default(),
            ik_debt_ticks: 0,
            estop_retracts: false,
            rejects: RejectCounters::default(),
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// Latched faults.
    pub fn latched(&self) -> FaultBits {
        self.latched
    }

    /// The last shaped set-point, region frame, m (feed it to the law as `last_setpoint_m`).
    pub fn last_setpoint_m(&self) -> Vector3<f64> {
        self.last_setpoint_m
    }

    /// Rejection counters.
    pub fn rejects(&self) -> &RejectCounters {
        &self.rejects
    }

    /// Clears every latched fault and the staleness history (ClearFault). A condition still
    /// present (EStop held, force above the trip) latches again on the next tick. RT-safe.
    pub fn clear_faults(&mut self) {
        self.latched = FaultBits::NONE;
        self.pending = FaultBits::NONE;
        self.monitor.reset();
        self.last_velocity_m_s = Vector3::zeros();
        self.ik_debt_ticks = 0;
        self.estop_retracts = false;
    }

    /// The loop could not carry out the last shaped set-point (`fault` is `IK_FAILURE` or
    /// `JOINT_LIMIT`): go back to the set-point before it, at rest, and report `fault` (and count
    /// the next tick as one without valid control). Returns the set-point to hold. RT-safe.
    pub fn reject_last(&mut self, fault: FaultBits) -> Vector3<f64> {
        self.last_setpoint_m = self.previous_setpoint_m;
        self.last_velocity_m_s = Vector3::zeros();
        self.pending.insert(fault);
        self.ik_debt_ticks = self.ik_debt_ticks.saturating_add(2);
        self.last_setpoint_m
    }

    /// Counts a rejection found elsewhere (wrong version, unknown code, ...). RT-safe.
    pub fn count_reject(&mut self, reason: RejectReason) {
        self.rejects.count(reason);
    }

    fn check_age(&self, stamp_ns: u64, now_ns: u64) -> Result<(), RejectReason> {
        let max_age_ns = (self.config.max_input_age_ms * 1e6).round() as u64;
        if now_ns.abs_diff(stamp_ns) > max_age_ns {
            Err(RejectReason::Stale)
        } else {
            Ok(())
        }
    }

    /// Validates an incoming target against finiteness, age, the workspace box (x, y) and the
    /// force range; counts and returns the reason when it is rejected. RT-safe.
    pub fn validate_target(
        &mut self,
        target: &TargetRequest,
        now_ns: u64,
    ) -> Result<LawTarget, RejectReason> {
        let result = self.check_target(target, now_ns);
        if let Err(reason) = result {
            self.rejects.count(reason);
        }
        result
    }

    fn check_target(&self, t: &TargetRequest, now_ns: u64) -> Result<LawTarget, RejectReason> {
        let speed_finite = t.max_speed_m_s.is_none_or(f64::is_finite);
        if !(t.x_m.is_finite() && t.y_m.is_finite() && t.force_n.is_finite() && speed_finite) {
            return Err(RejectReason::NonFinite);
        }
        self.check_age(t.stamp_ns, now_ns)?;
        let (lo, hi) = (
            self.config.setpoint.workspace_min_m,
            self.config.setpoint.workspace_max_m,
        );
        if !(lo.x..=hi.x).contains(&t.x_m) || !(lo.y..=hi.y).contains(&t.y_m) {
            return Err(RejectReason::OutsideWorkspace);
        }
        let f = self.config.force;
        if !(f.force_min_n..=f.force_max_n).contains(&t.force_n) {
            return Err(RejectReason::ForceOutOfRange);
        }
        if let Some(v) = t.max_speed_m_s
            && !(v > 0.0 && v <= self.config.setpoint.max_speed_m_s)
        {
            return Err(RejectReason::OtherInvalid);
        }
        Ok(LawTarget {
            x_m: t.x_m,
            y_m: t.y_m,
            force_n: t.force_n,
            max_speed_m_s: t.max_speed_m_s,
        })
    }

    /// Validates a command's stamp against the maximum input age; counts a rejection. RT-safe.
    pub fn validate_command_stamp(
        &mut self,
        stamp_ns: u64,
        now_ns: u64,
    ) -> Result<(), RejectReason> {
        let result = self.check_age(stamp_ns, now_ns);
        if let Err(reason) = result {
            self.rejects.count(reason);
        }
        result
    }

    /// Shapes one tick's command. `dt_s` is the time since the previous tick, s (a non-finite or
    /// non-positive value is replaced by the nominal tick period). RT-safe.
    pub fn shape(&mut self, input: &ShaperInput, dt_s: f64) -> ShapedCommand {
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            self.config.staleness.tick_period_s
        };
        let mut active = core::mem::take(&mut self.pending);

        let ev = input.events;
        if ev.estop && !self.latched.contains(FaultBits::ESTOP) {
            self.estop_retracts = input.drives_following;
        }
        if ev.estop {
            self.latched.insert(FaultBits::ESTOP);
        }
        if ev.heartbeat_lost {
            self.latched.insert(FaultBits::HEARTBEAT_LOST);
        }
        if ev.emcy {
            self.latched.insert(FaultBits::EMCY);
        }

        // The trip needs a fresh reading of the force and nothing else.
        let wrench_ok = input.wrench_fresh && input.measured_force_n.is_finite();
        if wrench_ok && input.measured_force_n > self.config.force.force_trip_n {
            self.latched.insert(FaultBits::FORCE_TRIP);
        }
        let feedback_ok = wrench_ok && input.joints_fresh;
        let command_ok = finite3(&input.setpoint_m);
        if !command_ok {
            active.insert(FaultBits::NON_FINITE_COMMAND);
        }
        // Moving the probe away from the patient needs the joints, not the force: a retract
        // on a silent sensor is control, and must not end in a quick stop half-way up.
        let retracting = self
            .latched
            .intersects(FaultBits::RETRACT | FaultBits::RETRACT_THEN_STOP);
        let control_valid =
            command_ok && active.is_empty() && input.joints_fresh && (wrench_ok || retracting);
        let unreachable = FaultBits::IK_FAILURE | FaultBits::JOINT_LIMIT;
        if !active.intersects(unreachable) {
            self.ik_debt_ticks = self.ik_debt_ticks.saturating_sub(1);
        }
        let quick_stop_ticks = (self.config.staleness.quick_stop_after_ms * 1e-3
            / self.config.staleness.tick_period_s)
            .ceil()
            .max(1.0) as u32;
        if self.ik_debt_ticks >= quick_stop_ticks {
            // Which of the two, for the operator.
            self.latched
                .insert(FaultBits::CONTROL_TIMEOUT | FaultBits(active.bits() & unreachable.bits()));
        }
        let elapsed_ns = if input.elapsed_ns == 0 {
            (dt * 1e9).round() as u64
        } else {
            input.elapsed_ns
        };
        let staleness = self.monitor.tick(
            &self.config.staleness,
            feedback_ok,
            control_valid,
            elapsed_ns,
        );
        match staleness {
            Staleness::Fresh => {}
            Staleness::Hold => active.insert(FaultBits::FEEDBACK_STALE),
            Staleness::Retract => self.latched.insert(FaultBits::FEEDBACK_STALE),
            Staleness::QuickStop => {
                self.latched.insert(FaultBits::CONTROL_TIMEOUT);
                if !feedback_ok {
                    self.latched.insert(FaultBits::FEEDBACK_STALE);
                }
            }
        }

        let action = if self.latched.intersects(FaultBits::QUICK_STOP) {
            SafetyAction::QuickStop
        } else if self.latched.intersects(FaultBits::RETRACT_THEN_STOP) {
            if self.retracted() || !self.estop_retracts {
                SafetyAction::QuickStop
            } else {
                SafetyAction::Retract
            }
        } else if self.latched.intersects(FaultBits::RETRACT) {
            SafetyAction::Retract
        } else if !active.is_empty() {
            SafetyAction::Hold
        } else {
            SafetyAction::Pass
        };

        let mut limited = Limited::default();
        let last = self.last_setpoint_m;
        let max_accel = self.config.setpoint.max_accel_m_s2;
        let (setpoint, velocity) = match action {
            // The drives run their own quick-stop ramp; the set-point freezes.
            SafetyAction::QuickStop => (last, Vector3::zeros()),
            SafetyAction::Hold => self.limit_motion(last, dt, max_accel, &mut limited),
            SafetyAction::Retract => {
                let r = self.config.retract;
                // Brake into the retract height instead of overshooting it under the
                // acceleration limit.
                let rise = (r.height_m - last.z).max(0.0);
                let speed = r.speed_m_s.min(braking_speed(rise, r.accel_m_s2, dt));
                let up = (last.z + speed * dt).min(last.z.max(r.height_m));
                self.limit_motion(
                    Vector3::new(last.x, last.y, up),
                    dt,
                    r.accel_m_s2,
                    &mut limited,
                )
            }
            SafetyAction::Pass => self.limit_motion(input.setpoint_m, dt, max_accel, &mut limited),
        };
        // Only reachable with a non-finite start set-point: nothing finite to hold, so stop.
        if !(finite3(&setpoint) && finite3(&velocity)) {
            self.latched.insert(FaultBits::NON_FINITE_COMMAND);
            return ShapedCommand {
                setpoint_m: last,
                velocity_m_s: Vector3::zeros(),
                action: SafetyAction::QuickStop,
                staleness,
                faults: self.latched | active,
                limited,
            };
        }
        self.previous_setpoint_m = last;
        self.last_setpoint_m = setpoint;
        self.last_velocity_m_s = velocity;
        ShapedCommand {
            setpoint_m: setpoint,
            velocity_m_s: velocity,
            action,
            staleness,
            faults: self.latched | active,
            limited,
        }
    }

    /// The shaper's own retract has reached its height and stopped there (or the set-point was
    /// above it to begin with).
    fn retracted(&self) -> bool {
        self.last_setpoint_m.z >= self.config.retract.height_m - 1e-9
            && self.last_velocity_m_s.norm() < 1e-9
    }

    /// Box clamp, speed limit, acceleration limit (`max_accel_m_s2`), box clamp again (the
    /// acceleration limit may bend the step out of the box). Returns the set-point and its
    /// velocity. RT-safe.
    fn limit_motion(
        &self,
        wanted: Vector3<f64>,
        dt: f64,
        max_accel_m_s2: f64,
        limited: &mut Limited,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let lim = &self.config.setpoint;
        let last = self.last_setpoint_m;
        let boxed = clamp_box(&wanted, &lim.workspace_min_m, &lim.workspace_max_m);
        limited.workspace = boxed != wanted;
        let mut velocity = (boxed - last) / dt;
        let speed = velocity.norm();
        if speed > lim.max_speed_m_s {
            velocity *= lim.max_speed_m_s / speed;
            limited.speed = true;
        }
        let change = velocity - self.last_velocity_m_s;
        let max_change = max_accel_m_s2 * dt;
        let change_norm = change.norm();
        if change_norm > max_change {
            velocity = self.last_velocity_m_s + change * (max_change / change_norm);
            limited.accel = true;
        }
        let next = last + velocity * dt;
        let boxed_next = clamp_box(&next, &lim.workspace_min_m, &lim.workspace_max_m);
        if boxed_next != next {
            limited.workspace = true;
        }
        (boxed_next, (boxed_next - last) / dt)
    }
}

fn clamp_box(p: &Vector3<f64>, lo: &Vector3<f64>, hi: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(
        p.x.clamp(lo.x, hi.x),
        p.y.clamp(lo.y, hi.y),
        p.z.clamp(lo.z, hi.z),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    fn config() -> SafetyConfig {
        SafetyConfig::new(
            SetpointLimits::new(
                Vector3::new(-0.1, -0.1, -0.03),
                Vector3::new(0.1, 0.1, 0.1),
                0.05,
                1.0,
            ),
            ForceLimits::new(8.0, 20.0, 25.0),
            StalenessConfig::new(3, 5, 20.0, DT),
            RetractParams::new(0.02, 0.05, 2.0),
            100.0,
        )
    }

    fn shaper() -> SafetyShaper {
        SafetyShaper::new(config(), Vector3::zeros())
    }

    fn ok_input(setpoint: Vector3<f64>, force: f64) -> ShaperInput {
        ShaperInput {
            joints_fresh: true,
            wrench_fresh: true,
            measured_force_n: force,
            setpoint_m: setpoint,
            elapsed_ns: 1_000_000,
            drives_following: true,
            events: SafetyEvents::default(),
        }
    }

    fn stale_input(setpoint: Vector3<f64>) -> ShaperInput {
        ShaperInput {
            joints_fresh: false,
            wrench_fresh: false,
            ..ok_input(setpoint, 16.0)
        }
    }

    #[test]
    fn passes_a_command_within_limits_unchanged() {
        let mut s = shaper();
        // 0.5 um in 1 ms from rest: 0.5 mm/s, within the 1 m/s^2 * 1 ms the first tick allows.
        let wanted = Vector3::new(0.0, 0.0, -0.000_000_5);
        let out = s.shape(&ok_input(wanted, 16.0), DT);
        assert_eq!(out.action, SafetyAction::Pass);
        assert!((out.setpoint_m - wanted).norm() < 1e-15);
        assert_eq!(out.faults, FaultBits::NONE);
        assert_eq!(out.limited, Limited::default());
    }

    #[test]
    fn a_force_target_above_twenty_newtons_is_refused_not_followed() {
        // Where the 20 N bound holds: no target beyond it reaches the law (whose force
        // set-point only ever ramps to its target), and a measured force beyond the trip
        // retracts (below).
        let mut s = shaper();
        for force_n in [20.01, 30.0, 7.99] {
            assert_eq!(
                s.validate_target(&target(0.0, 0.0, force_n, 0), 0),
                Err(RejectReason::ForceOutOfRange)
            );
        }
        let ok = s.validate_target(&target(0.0, 0.0, 20.0, 0), 0).unwrap();
        assert_eq!(ok.force_n, 20.0);
    }

    #[test]
    fn a_force_above_the_trip_with_a_joint_frame_missing_still_trips() {
        let mut s = shaper();
        let mut input = ok_input(Vector3::zeros(), 30.0);
        input.joints_fresh = false;
        let out = s.shape(&input, DT);
        assert!(out.faults.contains(FaultBits::FORCE_TRIP));
        assert_eq!(out.action, SafetyAction::Retract);
        // A stale force reading is no reading: it never trips (its staleness does the rest).
        let mut s = shaper();
        let mut input = ok_input(Vector3::zeros(), 30.0);
        input.wrench_fresh = false;
        assert!(!s.shape(&input, DT).faults.contains(FaultBits::FORCE_TRIP));
    }

    #[test]
    fn an_estop_retracts_to_the_retract_height_then_quick_stops_there() {
        let mut s = SafetyShaper::new(config(), Vector3::new(0.01, 0.02, -0.01));
        let mut input = ok_input(Vector3::new(0.05, 0.02, -0.02), 16.0);
        input.events.estop = true;
        let out = s.shape(&input, DT);
        assert!(out.faults.contains(FaultBits::ESTOP));
        assert_eq!(
            out.action,
            SafetyAction::Retract,
            "the drives still follow: up"
        );
        assert!(out.velocity_m_s.z > 0.0 && out.setpoint_m.x == 0.01);
        input.events.estop = false;
        let mut ticks = 0;
        let top = loop {
            let out = s.shape(&input, DT);
            ticks += 1;
            assert!(ticks < 10_000, "reaches the retract height");
            assert_eq!((out.setpoint_m.x, out.setpoint_m.y), (0.01, 0.02));
            if out.action == SafetyAction::QuickStop {
                break out.setpoint_m;
            }
        };
        assert!((top.z - 0.05).abs() < 1e-9, "{top:?}");
        for _ in 0..100 {
            let out = s.shape(&input, DT);
            assert_eq!(out.action, SafetyAction::QuickStop, "held there");
            assert_eq!(out.setpoint_m, top);
        }
        // The drives not following when it came (still enabling): a quick stop at once.
        let mut s = SafetyShaper::new(config(), Vector3::new(0.01, 0.02, -0.01));
        let mut input = ok_input(Vector3::new(0.05, 0.02, -0.02), 16.0);
        input.events.estop = true;
        input.drives_following = false;
        assert_eq!(s.shape(&input, DT).action, SafetyAction::QuickStop);
        input.events.estop = false;
        input.drives_following = true;
        assert_eq!(
            s.shape(&input, DT).action,
            SafetyAction::QuickStop,
            "for good"
        );
        // Above the retract height already: nothing to retract, a quick stop at once.
        let mut s = SafetyShaper::new(config(), Vector3::new(0.0, 0.0, 0.08));
        let mut input = ok_input(Vector3::new(0.0, 0.0, 0.08), 0.0);
        input.events.estop = true;
        assert_eq!(s.shape(&input, DT).action, SafetyAction::QuickStop);
    }

    #[test]
    fn a_retract_on_a_silent_force_sensor_goes_all_the_way_up() {
        let mut s = shaper();
        let mut input = ok_input(Vector3::zeros(), 16.0);
        input.wrench_fresh = false;
        let mut top = 0.0;
        for _ in 0..5000 {
            let out = s.shape(&input, DT);
            assert_ne!(out.action, SafetyAction::QuickStop, "{out:?}");
            top = out.setpoint_m.z;
        }
        assert!(s.latched().contains(FaultBits::FEEDBACK_STALE));
        assert!((top - 0.05).abs() < 1e-9, "{top}");
        // Without the joints too, there is no control: quick stop.
        input.joints_fresh = false;
        for _ in 0..20 {
            s.shape(&input, DT);
        }
        assert_eq!(s.shape(&input, DT).action, SafetyAction::QuickStop);
    }

    #[test]
    fn a_stalled_tick_counts_for_the_time_it_took() {
        let mut s = shaper();
        let mut input = stale_input(Vector3::zeros());
        s.shape(&input, DT);
        // One tick, 25 ms after the one before: beyond the 20 ms without valid control.
        input.elapsed_ns = 25_000_000;
        let out = s.shape(&input, DT);
        assert_eq!(out.action, SafetyAction::QuickStop);
        assert!(out.faults.contains(FaultBits::CONTROL_TIMEOUT));
    }

    #[test]
    fn clamps_setpoint_to_the_workspace_box() {
        let mut s = SafetyShaper::new(config(), Vector3::new(0.0999, 0.0, -0.0299));
        let out = s.shape(&ok_input(Vector3::new(0.2, 0.0, -0.5), 16.0), DT);
        assert!(out.limited.workspace);
        assert!(out.setpoint_m.x <= 0.1 && out.setpoint_m.z >= -0.03);
        for _ in 0..1000 {
            let out = s.shape(&ok_input(Vector3::new(0.2, 0.0, -0.5), 16.0), DT);
            assert!(out.setpoint_m.x <= 0.1 && out.setpoint_m.z >= -0.03);
        }
    }

    #[test]
    fn limits_setpoint_speed_and_acceleration() {
        let mut s = shaper();
        let far = Vector3::new(0.1, 0.0, 0.0);
        let mut last_v = Vector3::zeros();
        for _ in 0..200 {
            let out = s.shape(&ok_input(far, 16.0), DT);
            assert!(out.velocity_m_s.norm() <= 0.05 + 1e-12);
            assert!((out.velocity_m_s - last_v).norm() / DT <= 1.0 + 1e-9);
            last_v = out.velocity_m_s;
        }
        assert!(
            (last_v.norm() - 0.05).abs() < 1e-12,
            "reaches the speed limit"
        );
    }

    #[test]
    fn retracts_when_force_trips() {
        let mut s = shaper();
        let out = s.shape(&ok_input(Vector3::zeros(), 25.5), DT);
        assert_eq!(out.action, SafetyAction::Retract);
        assert!(out.faults.contains(FaultBits::FORCE_TRIP));
        assert!(out.velocity_m_s.z > 0.0, "moves up on the trip tick");
        // Latched: the force is back to normal but the retract goes on up to the safe height.
        let mut sp = out.setpoint_m;
        for _ in 0..5000 {
            let out = s.shape(&ok_input(Vector3::new(0.0, 0.0, -0.01), 10.0), DT);
            assert_eq!(out.action, SafetyAction::Retract);
            assert!(out.setpoint_m.z >= sp.z);
            sp = out.setpoint_m;
        }
        assert!((sp.z - 0.05).abs() < 1e-12);
    }

    #[test]
    fn force_trip_stays_latched_until_cleared() {
        let mut s = shaper();
        s.shape(&ok_input(Vector3::zeros(), 30.0), DT);
        let out = s.shape(&ok_input(Vector3::zeros(), 0.0), DT);
        assert!(out.faults.contains(FaultBits::FORCE_TRIP));
        s.clear_faults();
        let out = s.shape(&ok_input(s.last_setpoint_m(), 0.0), DT);
        assert_eq!(out.action, SafetyAction::Pass);
        assert_eq!(out.faults, FaultBits::NONE);
    }

    #[test]
    fn keeps_going_for_two_missing_feedback_ticks() {
        let mut s = shaper();
        for _ in 0..2 {
            let out = s.shape(&stale_input(Vector3::zeros()), DT);
            assert_eq!(out.action, SafetyAction::Pass);
            assert_eq!(out.staleness, Staleness::Fresh);
        }
    }

    #[test]
    fn holds_after_three_missing_feedback_ticks() {
        let mut s = shaper();
        let moving = Vector3::new(0.001, 0.0, 0.0);
        for _ in 0..2 {
            s.shape(&stale_input(moving), DT);
        }
        let out = s.shape(&stale_input(moving), DT);
        assert_eq!(out.staleness, Staleness::Hold);
        assert_eq!(out.action, SafetyAction::Hold);
        assert!(out.faults.contains(FaultBits::FEEDBACK_STALE));
        assert!(
            !s.latched().contains(FaultBits::FEEDBACK_STALE),
            "hold is not latched"
        );
        // Feedback returns: back to normal.
        let out = s.shape(&ok_input(moving, 16.0), DT);
        assert_eq!(out.action, SafetyAction::Pass);
    }

    #[test]
    fn retracts_after_five_missing_feedback_ticks() {
        let mut s = shaper();
        s.shape(&ok_input(Vector3::zeros(), 16.0), DT);
        for _ in 0..4 {
            assert_ne!(
                s.shape(&stale_input(Vector3::zeros()), DT).action,
                SafetyAction::Retract
            );
        }
        let out = s.shape(&stale_input(Vector3::zeros()), DT);
        assert_eq!(out.staleness, Staleness::Retract);
        assert_eq!(out.action, SafetyAction::Retract);
        assert!(out.velocity_m_s.z > 0.0);
        assert!(s.latched().contains(FaultBits::FEEDBACK_STALE));
    }

    #[test]
    fn quick_stops_after_twenty_milliseconds_without_valid_control() {
        let mut s = shaper();
        for i in 1..=19 {
            let out = s.shape(&stale_input(Vector3::zeros()), DT);
            assert_ne!(out.action, SafetyAction::QuickStop, "tick {i}");
        }
        let out = s.shape(&stale_input(Vector3::zeros()), DT);
        assert_eq!(out.staleness, Staleness::QuickStop);
        assert_eq!(out.action, SafetyAction::QuickStop);
        assert!(out.faults.contains(FaultBits::CONTROL_TIMEOUT));
        assert_eq!(out.velocity_m_s, Vector3::zeros());
    }

    #[test]
    fn quick_stops_after_twenty_milliseconds_of_non_finite_commands() {
        let mut s = shaper();
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        for _ in 1..=19 {
            let out = s.shape(&ok_input(nan, 16.0), DT);
            assert_eq!(out.action, SafetyAction::Hold);
            assert!(out.faults.contains(FaultBits::NON_FINITE_COMMAND));
            assert!(finite3(&out.setpoint_m));
        }
        assert_eq!(
            s.shape(&ok_input(nan, 16.0), DT).action,
            SafetyAction::QuickStop
        );
    }

    #[test]
    fn an_estop_ends_the_move_within_one_tick() {
        let mut s = shaper();
        let before = s.shape(&ok_input(Vector3::new(0.000_5, 0.0, -0.000_5), 16.0), DT);
        let mut input = ok_input(Vector3::new(0.001, 0.0, -0.001), 16.0);
        input.events.estop = true;
        let out = s.shape(&input, DT);
        assert_eq!(out.action, SafetyAction::Retract);
        assert!(out.faults.contains(FaultBits::ESTOP));
        // On the EStop tick the set-point brakes out of the move (within the acceleration
        // limit) and turns upwards.
        assert!(out.velocity_m_s.x < before.velocity_m_s.x, "{out:?}");
        assert!(out.velocity_m_s.z > before.velocity_m_s.z, "{out:?}");
        // Latched: a normal tick after it still retracts.
        let out = s.shape(&ok_input(Vector3::zeros(), 16.0), DT);
        assert_eq!(out.action, SafetyAction::Retract);
    }

    #[test]
    fn quick_stops_and_latches_on_heartbeat_loss_or_emcy() {
        for (events, bit) in [
            (
                SafetyEvents {
                    heartbeat_lost: true,
                    ..SafetyEvents::default()
                },
                FaultBits::HEARTBEAT_LOST,
            ),
            (
                SafetyEvents {
                    emcy: true,
                    ..SafetyEvents::default()
                },
                FaultBits::EMCY,
            ),
        ] {
            let mut s = shaper();
            let mut input = ok_input(Vector3::zeros(), 16.0);
            input.events = events;
            assert_eq!(s.shape(&input, DT).action, SafetyAction::QuickStop);
            let out = s.shape(&ok_input(Vector3::zeros(), 16.0), DT);
            assert_eq!(out.action, SafetyAction::QuickStop);
            assert!(out.faults.contains(bit));
        }
    }

    #[test]
    fn quick_stop_outranks_force_trip() {
        let mut s = shaper();
        let mut input = ok_input(Vector3::zeros(), 30.0);
        input.events.heartbeat_lost = true;
        let out = s.shape(&input, DT);
        assert_eq!(out.action, SafetyAction::QuickStop);
        assert!(
            out.faults
                .contains(FaultBits::HEARTBEAT_LOST | FaultBits::FORCE_TRIP)
        );
    }

    #[test]
    fn an_ik_failure_every_other_tick_ends_in_a_control_timeout_and_a_rare_one_never() {
        // Quick stop after 20 ms of no valid control: a failure, then a held tick that counts
        // as valid, again and again, never added up to it.
        let mut s = shaper();
        let mut stopped_at = None;
        for tick in 0..200 {
            let out = s.shape(&ok_input(Vector3::zeros(), 16.0), DT);
            if out.action == SafetyAction::QuickStop {
                stopped_at = Some(tick);
                assert!(
                    s.latched()
                        .contains(FaultBits::CONTROL_TIMEOUT | FaultBits::JOINT_LIMIT),
                    "{:?}",
                    s.latched()
                );
                break;
            }
            if tick % 2 == 0 {
                s.reject_last(FaultBits::JOINT_LIMIT);
            }
        }
        let stopped_at = stopped_at.expect("never stopped");
        assert!(stopped_at <= 45, "stopped after {stopped_at} ticks");
        // One failure in ten ticks (a singularity brushed now and then) is not persistent.
        let mut s = shaper();
        for tick in 0..2000 {
            let out = s.shape(&ok_input(Vector3::zeros(), 16.0), DT);
            assert_ne!(out.action, SafetyAction::QuickStop, "tick {tick}");
            if tick % 10 == 0 {
                s.reject_last(FaultBits::IK_FAILURE);
            }
        }
        assert!(s.latched().is_empty());
    }

    #[test]
    fn holds_the_previous_setpoint_after_an_ik_failure() {
        let mut s = shaper();
        let a = s.shape(&ok_input(Vector3::new(0.0, 0.0, -0.000_01), 16.0), DT);
        s.shape(&ok_input(Vector3::new(0.0, 0.0, -0.000_02), 16.0), DT);
        let held = s.reject_last(FaultBits::IK_FAILURE);
        assert_eq!(held, a.setpoint_m);
        let out = s.shape(&ok_input(Vector3::new(0.0, 0.0, -0.000_03), 16.0), DT);
        assert_eq!(out.action, SafetyAction::Hold);
        assert!(out.faults.contains(FaultBits::IK_FAILURE));
        assert_eq!(out.setpoint_m, a.setpoint_m);
        // Not latched: the next good tick passes.
        let out = s.shape(&ok_input(Vector3::new(0.0, 0.0, -0.000_02), 16.0), DT);
        assert_eq!(out.action, SafetyAction::Pass);
        assert_eq!(out.faults, FaultBits::NONE);
    }

    #[test]
    fn nan_measured_force_counts_as_missing_feedback() {
        let mut s = shaper();
        for _ in 0..3 {
            s.shape(&ok_input(Vector3::zeros(), f64::NAN), DT);
        }
        assert_eq!(s.monitor.missing_feedback_ticks(), 3);
    }

    #[test]
    fn quick_stops_when_started_from_a_non_finite_position() {
        let mut s = SafetyShaper::new(config(), Vector3::new(f64::NAN, 0.0, 0.0));
        let out = s.shape(&ok_input(Vector3::zeros(), 16.0), DT);
        assert_eq!(out.action, SafetyAction::QuickStop);
        assert!(s.latched().contains(FaultBits::NON_FINITE_COMMAND));
    }

    #[test]
    fn nan_dt_uses_the_nominal_tick() {
        let input = ok_input(Vector3::new(0.0, 0.0, -0.000_5), 16.0);
        let out = shaper().shape(&input, f64::NAN);
        let nominal = shaper().shape(&input, DT);
        assert!(finite3(&out.setpoint_m) && finite3(&out.velocity_m_s));
        assert_eq!(out.setpoint_m, nominal.setpoint_m);
        assert_eq!(out.velocity_m_s, nominal.velocity_m_s);
        assert_eq!(out.action, nominal.action);
    }

    fn target(x: f64, y: f64, force: f64, stamp_ns: u64) -> TargetRequest {
        TargetRequest {
            x_m: x,
            y_m: y,
            force_n: force,
            max_speed_m_s: None,
            stamp_ns,
        }
    }

    #[test]
    fn rejects_nan_force_target() {
        let mut s = shaper();
        let r = s.validate_target(&target(0.0, 0.0, f64::NAN, 0), 0);
        assert_eq!(r, Err(RejectReason::NonFinite));
        assert_eq!(s.rejects().get(RejectReason::NonFinite), 1);
    }

    #[test]
    fn rejects_targets_outside_the_workspace_and_force_range_and_counts_each_reason() {
        let mut s = shaper();
        let now = 1_000_000_000;
        assert_eq!(
            s.validate_target(&target(0.5, 0.0, 16.0, now), now),
            Err(RejectReason::OutsideWorkspace)
        );
        assert_eq!(
            s.validate_target(&target(0.0, 0.0, 21.0, now), now),
            Err(RejectReason::ForceOutOfRange)
        );
        assert_eq!(
            s.validate_target(&target(0.0, 0.0, 7.0, now), now),
            Err(RejectReason::ForceOutOfRange)
        );
        assert_eq!(
            s.validate_target(&target(0.0, 0.0, 16.0, now - 200_000_000), now),
            Err(RejectReason::Stale)
        );
        assert_eq!(
            s.validate_command_stamp(now + 200_000_000, now),
            Err(RejectReason::Stale)
        );
        s.count_reject(RejectReason::WrongVersion);
        let c = s.rejects();
        assert_eq!(c.get(RejectReason::OutsideWorkspace), 1);
        assert_eq!(c.get(RejectReason::ForceOutOfRange), 2);
        assert_eq!(c.get(RejectReason::Stale), 2);
        assert_eq!(c.get(RejectReason::WrongVersion), 1);
        assert_eq!(c.last, Some(RejectReason::WrongVersion));
        let ok = s
            .validate_target(&target(0.05, -0.02, 16.0, now), now)
            .unwrap();
        assert_eq!((ok.x_m, ok.y_m, ok.force_n), (0.05, -0.02, 16.0));
        assert_eq!(ok.max_speed_m_s, None);
    }

    #[test]
    fn a_target_speed_limit_must_be_positive_and_within_the_set_point_limit() {
        let mut s = shaper();
        let now = 1_000_000_000;
        let limit = s.config.setpoint.max_speed_m_s;
        let with_speed = |v: f64| TargetRequest {
            max_speed_m_s: Some(v),
            ..target(0.05, -0.02, 16.0, now)
        };
        for (v, reason) in [
            (f64::NAN, RejectReason::NonFinite),
            (f64::INFINITY, RejectReason::NonFinite),
            (0.0, RejectReason::OtherInvalid),
            (-0.01, RejectReason::OtherInvalid),
            (limit * 1.01, RejectReason::OtherInvalid),
        ] {
            assert_eq!(s.validate_target(&with_speed(v), now), Err(reason), "{v}");
        }
        for v in [limit, 0.001] {
            let ok = s.validate_target(&with_speed(v), now).unwrap();
            assert_eq!(ok.max_speed_m_s, Some(v));
        }
    }

    #[test]
    fn rejected_target_leaves_the_current_behaviour_alone() {
        // Rejection is counted and returned; the shaper's motion state is untouched.
        let mut s = shaper();
        s.shape(&ok_input(Vector3::new(0.0, 0.0, -0.000_5), 16.0), DT);
        let before = s.clone();
        let _ = s.validate_target(&target(f64::INFINITY, 0.0, 16.0, 0), 0);
        assert_eq!(s.last_setpoint_m, before.last_setpoint_m);
        assert_eq!(s.latched, before.latched);
    }

    #[test]
    fn fault_bits_have_distinct_names() {
        let mut all = FaultBits::NONE;
        let mut names = std::collections::BTreeSet::new();
        for (bit, name) in FaultBits::NAMED {
            assert_eq!(bit.bits().count_ones(), 1, "{name}");
            assert!(!all.intersects(bit), "{name} reused");
            assert!(names.insert(name), "two bits are named {name}");
            all |= bit;
        }
        assert!(FaultBits::RETRACT_THEN_STOP.contains(FaultBits::ESTOP));
        let classes = [
            FaultBits::QUICK_STOP,
            FaultBits::RETRACT_THEN_STOP,
            FaultBits::RETRACT,
        ];
        for (i, a) in classes.iter().enumerate() {
            for b in &classes[i + 1..] {
                assert!(!a.intersects(*b), "one reaction per fault");
            }
        }
    }

    #[test]
    fn staleness_monitor_resets_on_valid_feedback() {
        let cfg = StalenessConfig::new(3, 5, 20.0, DT);
        let mut m = StalenessMonitor::default();
        for _ in 0..4 {
            m.tick(&cfg, false, false, 1_000_000);
        }
        assert_eq!(m.tick(&cfg, true, true, 1_000_000), Staleness::Fresh);
        assert_eq!(m.missing_feedback_ticks(), 0);
        assert_eq!(m.tick(&cfg, false, false, 1_000_000), Staleness::Fresh);
    }
}
