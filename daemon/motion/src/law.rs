//! The hybrid force/position control law: x, y under rate-limited position control, the probe
//! axis under PI admittance force control, orientation fixed normal to the (flat) phantom.
//!
//! This module owns the law's phases (Idle, Approach, ForceRamp, Hold, Retract), hand guiding
//! (an admittance in x, y entered from Hold), its set-point generation and the `settled` flag.
//! It is a pure function of its state, its input and the time
//! step passed in: no clock, no I/O, no allocation. Safety shaping (limits, trips, staleness) is
//! not here but in [`crate::safety`], which the loop applies to every output of this law.
//!
//! Frame: the region frame (x, y on the phantom surface, z up, surface at z = 0). The tool z axis
//! points down into the tissue, so pressing harder means moving towards negative region z.

use nalgebra::{UnitQuaternion, Vector2, Vector3};

/// Limits of the x, y set-point motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XyMotion {
    /// Highest x, y set-point speed (norm of the planar velocity), m/s.
    pub max_speed_m_s: f64,
    /// Highest x, y set-point acceleration (norm), m/s^2; also the braking deceleration.
    pub max_accel_m_s2: f64,
}

impl XyMotion {
    /// Limits from their values, m/s and m/s^2.
    pub const fn new(max_speed_m_s: f64, max_accel_m_s2: f64) -> Self {
        Self {
            max_speed_m_s,
            max_accel_m_s2,
        }
    }
}

/// Gains and limits of the admittance PI along the probe axis. The output is a velocity along
/// tool z (positive = into the tissue) computed from the force error (set-point minus measured).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcePi {
    /// Proportional gain, (m/s) per N of force error.
    pub kp_m_s_per_n: f64,
    /// Integral gain, (m/s) per N*s of integrated force error.
    pub ki_m_s_per_n_s: f64,
    /// Clamp of the integrated force error, N*s (symmetric).
    pub integral_limit_n_s: f64,
    /// Highest probe-axis speed while in contact, m/s; out of contact the approach speed caps it.
    pub max_speed_m_s: f64,
}

impl ForcePi {
    /// Gains and limits from their values (see the field docs for units).
    pub const fn new(
        kp_m_s_per_n: f64,
        ki_m_s_per_n_s: f64,
        integral_limit_n_s: f64,
        max_speed_m_s: f64,
    ) -> Self {
        Self {
            kp_m_s_per_n,
            ki_m_s_per_n_s,
            integral_limit_n_s,
            max_speed_m_s,
        }
    }
}

/// Speeds, thresholds and heights of the phase sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseParams {
    /// Downward speed while looking for contact, m/s (also the probe-axis speed cap whenever the
    /// measured force is below the contact threshold).
    pub approach_speed_m_s: f64,
    /// Measured force above which the probe is in contact, N.
    pub contact_force_n: f64,
    /// Slew rate of the force set-point (contact ramp and target changes), N/s.
    pub force_ramp_rate_n_s: f64,
    /// Upward speed while retracting, m/s.
    pub retract_speed_m_s: f64,
    /// Region-frame z at which a retract ends (safe height above the phantom), m.
    pub retract_height_m: f64,
}

impl PhaseParams {
    /// Parameters from their values (see the field docs for units).
    pub const fn new(
        approach_speed_m_s: f64,
        contact_force_n: f64,
        force_ramp_rate_n_s: f64,
        retract_speed_m_s: f64,
        retract_height_m: f64,
    ) -> Self {
        Self {
            approach_speed_m_s,
            contact_force_n,
            force_ramp_rate_n_s,
            retract_speed_m_s,
            retract_height_m,
        }
    }
}

/// When the law reports `settled`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleCriteria {
    /// Largest x, y distance between measured tool position and target, m.
    pub pos_tolerance_m: f64,
    /// Largest |target force - measured force|, N.
    pub force_tolerance_n: f64,
    /// How long both tolerances must hold without a break, s.
    pub settle_time_s: f64,
}

impl SettleCriteria {
    /// Criteria from their values, m, N and s.
    pub const fn new(pos_tolerance_m: f64, force_tolerance_n: f64, settle_time_s: f64) -> Self {
        Self {
            pos_tolerance_m,
            force_tolerance_n,
            settle_time_s,
        }
    }
}

/// Hand guiding: the expert pushes the probe sideways and it follows, pressing on as before.
/// The x, y speed is `gain * (|push| - deadband)` along the push, capped at `max_speed_m_s` (and
/// the configured x, y speed) and changed within the x, y acceleration limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandGuide {
    /// x, y speed per newton of push beyond the deadband, (m/s)/N.
    pub gain_m_s_per_n: f64,
    /// Push (norm of the lateral force) below which the probe stays put, N: it has to cover
    /// the sensor's noise and bias and the probe's friction on the tissue while it rests.
    pub deadband_n: f64,
    /// Highest hand-guided x, y speed, m/s (never above [`XyMotion::max_speed_m_s`]).
    pub max_speed_m_s: f64,
}

impl HandGuide {
    /// Parameters from their values, (m/s)/N, N and m/s.
    pub const fn new(gain_m_s_per_n: f64, deadband_n: f64, max_speed_m_s: f64) -> Self {
        Self {
            gain_m_s_per_n,
            deadband_n,
            max_speed_m_s,
        }
    }

    /// The x, y velocity a lateral `push_n` asks for (before the acceleration limit), m/s:
    /// zero inside the deadband, then growing linearly from zero along the push, capped at
    /// `cap_m_s`. RT-safe.
    pub fn velocity(&self, push_n: Vector2<f64>, cap_m_s: f64) -> Vector2<f64> {
        let push = push_n.norm();
        if push <= self.deadband_n {
            return Vector2::zeros();
        }
        let speed = (self.gain_m_s_per_n * (push - self.deadband_n)).min(cap_m_s);
        push_n * (speed / push)
    }
}

/// Everything the law needs from configuration. Validation happens where the config is loaded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawConfig {
    /// x, y motion limits.
    pub xy: XyMotion,
    /// Probe-axis admittance PI.
    pub force: ForcePi,
    /// Phase sequence parameters.
    pub phases: PhaseParams,
    /// `settled` criteria.
    pub settle: SettleCriteria,
    /// Hand guiding.
    pub hand_guide: HandGuide,
}

impl LawConfig {
    /// A configuration from its parts.
    pub const fn new(
        xy: XyMotion,
        force: ForcePi,
        phases: PhaseParams,
        settle: SettleCriteria,
        hand_guide: HandGuide,
    ) -> Self {
        Self {
            xy,
            force,
            phases,
            settle,
            hand_guide,
        }
    }
}

/// Phase of the law.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Holding the last set-point, no force control.
    Idle,
    /// Moving down at the approach speed until the measured force exceeds the contact threshold.
    Approach,
    /// In contact; the force set-point ramps from the contact threshold to the target.
    ForceRamp,
    /// Tracking the target force and (while in contact) the target x, y, or, while hand-guided,
    /// the hand's push in x, y.
    Hold,
    /// Moving up at the retract speed to the retract height; then Idle.
    Retract,
}

/// An operator or planner command, delivered on the tick it arrives (edge, not level).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LawCommand {
    /// From Idle: start the approach. While held or hand-guided: resume following the target.
    Enable,
    /// Freeze: stop x, y (braking within the acceleration limit), keep the current force
    /// set-point and pause an approach, ignoring target changes until the next Enable.
    Hold,
    /// Leave the tissue: move up to the retract height, then Idle. Accepted in every phase.
    Retract,
    /// In Hold and in contact: follow the hand's push in x, y (pressing on with the target
    /// force) until Hold, Enable or Retract, or until contact is lost (then held where it was).
    /// Ignored in other phases and out of contact.
    HandGuide,
}

/// The target the law follows (already validated and clamped by the safety layer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawTarget {
    /// Target tool x in the region frame, m.
    pub x_m: f64,
    /// Target tool y in the region frame, m.
    pub y_m: f64,
    /// Target contact force along tool z, N (positive pressing).
    pub force_n: f64,
    /// This move's x, y speed limit, m/s (`None`: [`XyMotion::max_speed_m_s`]). It only ever
    /// lowers the configured limit; a target asking for more moves at the configured speed.
    pub max_speed_m_s: Option<f64>,
}

impl LawTarget {
    /// A target at the configured speed.
    pub const fn new(x_m: f64, y_m: f64, force_n: f64) -> Self {
        Self {
            x_m,
            y_m,
            force_n,
            max_speed_m_s: None,
        }
    }
}

/// One tick's input to the law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawInput {
    /// Measured tool (probe tip) position in the region frame, m.
    pub measured_pos_m: Vector3<f64>,
    /// Measured contact force along tool z, N (positive when pressing).
    pub measured_force_n: f64,
    /// The position set-point actually commanded last tick (after safety shaping), region frame,
    /// m; on the first tick, the measured position. The law integrates from it so that it never
    /// drifts away from what the shaper let through.
    pub last_setpoint_m: Vector3<f64>,
    /// Current target.
    pub target: LawTarget,
    /// Lateral push of a hand on the probe, region frame, N: the force/torque reading's x, y
    /// with the sign flipped (the sensor reads the force the probe exerts). Only hand guiding
    /// uses it; it must be finite all the same.
    pub push_n: Vector2<f64>,
    /// Command arriving this tick, if any.
    pub command: Option<LawCommand>,
}

/// One tick's output of the law (before safety shaping).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput {
    /// Next tool position set-point in the region frame, m.
    pub setpoint_m: Vector3<f64>,
    /// Commanded tool velocity in the region frame, m/s (`(setpoint - last_setpoint) / dt`).
    pub velocity_m_s: Vector3<f64>,
    /// Commanded tool orientation in the region frame (tool z along -region z).
    pub orientation: UnitQuaternion<f64>,
    /// Force set-point the admittance loop tracked this tick, N (0 when not force-controlling).
    pub force_setpoint_n: f64,
    /// Phase after this tick.
    pub phase: Phase,
    /// Measured force above the contact threshold.
    pub in_contact: bool,
    /// Position and force within tolerance for the whole settle time (Hold only).
    pub settled: bool,
    /// The law is frozen: by a Hold command, or by contact lost while hand-guided (cleared by
    /// Enable, Retract or HandGuide).
    pub held: bool,
    /// The law follows the hand's push in x, y ([`LawCommand::HandGuide`]).
    pub guided: bool,
    /// The input or `dt` was not finite (or `dt <= 0`, or the target's speed limit not
    /// positive): the law changed no state and repeated the last set-point at rest.
    pub input_rejected: bool,
}

/// Tool orientation normal to a flat phantom: tool z pointing down (region -z), tool x along
/// region x. A rotation of pi about region x. RT-safe.
pub fn surface_normal_orientation() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI)
}

/// PI admittance with anti-windup: the integrator is clamped and, while the output saturates in
/// the direction the error pushes, it stops integrating (conditional integration), so a long
/// saturation leaves no stored charge to overshoot with afterwards. The caller can also freeze it
/// (`integrate = false`) while the force set-point slews: the proportional lag behind a ramp is
/// expected and would otherwise charge the integrator into an overshoot at the end of the ramp.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AdmittancePi {
    /// Integrated force error, N*s.
    pub integral_n_s: f64,
}

impl AdmittancePi {
    /// Velocity along tool z (m/s, positive into the tissue) for `error_n` (set-point minus
    /// measured) over `dt_s`, limited to `+-max_speed_m_s`; `integrate = false` freezes the
    /// integrator this tick. Returns the velocity and whether it saturated. RT-safe.
    pub fn update(
        &mut self,
        gains: &ForcePi,
        error_n: f64,
        dt_s: f64,
        max_speed_m_s: f64,
        integrate: bool,
    ) -> (f64, bool) {
        let limit = gains.integral_limit_n_s;
        let candidate = (self.integral_n_s + error_n * dt_s).clamp(-limit, limit);
        let unsat = gains.kp_m_s_per_n * error_n + gains.ki_m_s_per_n_s * candidate;
        let saturated = unsat.abs() > max_speed_m_s;
        // Integrate unless that would drive a saturated output further into saturation.
        if integrate && (!saturated || unsat.signum() != error_n.signum()) {
            self.integral_n_s = candidate;
        }
        let out = gains.kp_m_s_per_n * error_n + gains.ki_m_s_per_n_s * self.integral_n_s;
        (out.clamp(-max_speed_m_s, max_speed_m_s), saturated)
    }

    /// Forgets the integrated error. RT-safe.
    pub fn reset(&mut self) {
        self.integral_n_s = 0.0;
    }
}

fn input_is_usable(input: &LawInput) -> bool {
    input.measured_pos_m.iter().all(|v| v.is_finite())
        && input.last_setpoint_m.iter().all(|v| v.is_finite())
        && input.measured_force_n.is_finite()
        && input.target.x_m.is_finite()
        && input.target.y_m.is_finite()
        && input.target.force_n.is_finite()
        && input.push_n.iter().all(|v| v.is_finite())
        // A zero or negative limit would freeze x, y with the target unreached.
        && input
            .target
            .max_speed_m_s
            .is_none_or(|v| v.is_finite() && v > 0.0)
}

/// Speed from which a discrete-time brake at `accel` per tick `dt` stops within `dist` without
/// passing it (the continuous `sqrt(2 a d)` would overshoot by up to one tick of travel).
pub(crate) fn braking_speed(dist: f64, accel: f64, dt: f64) -> f64 {
    let half_step = 0.5 * accel * dt;
    ((half_step * half_step + 2.0 * accel * dist).sqrt() - half_step).max(0.0)
}

/// The hybrid force/position law. Create it with [`HybridController::new`]; call
/// [`HybridController::step`] once per tick.
#[derive(Debug, Clone, PartialEq)]
pub struct HybridController {
    config: LawConfig,
    phase: Phase,
    held: bool,
    guided: bool,
    xy_velocity_m_s: Vector2<f64>,
    force_setpoint_n: f64,
    pi: AdmittancePi,
    settle_timer_s: f64,
}

impl HybridController {
    /// A law in Idle with the given configuration.
    pub fn new(config: LawConfig) -> Self {
        Self {
            config,
            phase: Phase::Idle,
            held: false,
            guided: false,
            xy_velocity_m_s: Vector2::zeros(),
            force_setpoint_n: 0.0,
            pi: AdmittancePi::default(),
            settle_timer_s: 0.0,
        }
    }

    /// Current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The configuration in use.
    pub fn config(&self) -> &LawConfig {
        &self.config
    }

    /// The admittance integrator (for state reports and tests).
    pub fn integrator(&self) -> &AdmittancePi {
        &self.pi
    }

    /// Drops to Idle at once, forgetting motion and integrator state; the loop calls this when
    /// the safety layer quick-stops so that the law restarts from rest. RT-safe.
    pub fn stop(&mut self) {
        self.phase = Phase::Idle;
        self.held = false;
        self.guided = false;
        self.xy_velocity_m_s = Vector2::zeros();
        self.force_setpoint_n = 0.0;
        self.pi.reset();
        self.settle_timer_s = 0.0;
    }

    fn apply_command(&mut self, command: Option<LawCommand>, in_contact: bool) {
        match command {
            None => {}
            Some(LawCommand::Enable) => {
                self.held = false;
                self.guided = false;
                if self.phase == Phase::Idle {
                    self.phase = Phase::Approach;
                    self.xy_velocity_m_s = Vector2::zeros();
                }
            }
            Some(LawCommand::Hold) if self.phase != Phase::Idle && self.phase != Phase::Retract => {
                self.held = true;
                self.guided = false;
            }
            // Nothing to freeze in Idle, and a retract is never paused.
            Some(LawCommand::Hold) => {}
            Some(LawCommand::Retract) => {
                self.held = false;
                self.guided = false;
                self.phase = Phase::Retract;
            }
            Some(LawCommand::HandGuide) if self.phase == Phase::Hold && in_contact => {
                self.held = false;
                self.guided = true;
            }
            // Guiding starts from a held contact, never from an approach, a ramp or the air.
            Some(LawCommand::HandGuide) => {}
        }
    }

    /// Whether the law follows the hand's push ([`LawCommand::HandGuide`]).
    pub fn guided(&self) -> bool {
        self.guided
    }

    /// Changes the x, y set-point velocity towards `wanted`, within the acceleration limit.
    fn accelerate_towards(&mut self, wanted: Vector2<f64>, dt_s: f64) {
        let change = wanted - self.xy_velocity_m_s;
        let max_change = self.config.xy.max_accel_m_s2 * dt_s;
        let change_norm = change.norm();
        self.xy_velocity_m_s += if change_norm > max_change {
            change * (max_change / change_norm)
        } else {
            change
        };
    }

    /// Hand-guided x, y set-point step: towards the velocity the push asks for. RT-safe.
    fn guide_step(&mut self, from: Vector2<f64>, push_n: Vector2<f64>, dt_s: f64) -> Vector2<f64> {
        let hg = self.config.hand_guide;
        let wanted = hg.velocity(push_n, hg.max_speed_m_s.min(self.config.xy.max_speed_m_s));
        self.accelerate_towards(wanted, dt_s);
        from + self.xy_velocity_m_s * dt_s
    }

    /// x, y set-point step towards `goal` (or braking to rest when `None`), within the
    /// acceleration limit and `max_speed_m_s` (at most the configured speed) and never passing
    /// the goal. Above a lowered speed limit, the set-point brakes to it at the acceleration
    /// limit. RT-safe.
    fn xy_step(
        &mut self,
        from: Vector2<f64>,
        goal: Option<Vector2<f64>>,
        max_speed_m_s: Option<f64>,
        dt_s: f64,
    ) -> Vector2<f64> {
        let lim = self.config.xy;
        let max_speed = max_speed_m_s.map_or(lim.max_speed_m_s, |v| v.min(lim.max_speed_m_s));
        let (wanted, dist) = match goal {
            Some(goal) => {
                let delta = goal - from;
                let dist = delta.norm();
                if dist <= f64::EPSILON {
                    (Vector2::zeros(), 0.0)
                } else {
                    let speed = max_speed
                        .min(braking_speed(dist, lim.max_accel_m_s2, dt_s))
                        .min(dist / dt_s);
                    (delta * (speed / dist), dist)
                }
            }
            None => (Vector2::zeros(), f64::INFINITY),
        };
        self.accelerate_towards(wanted, dt_s);
        let step = self.xy_velocity_m_s * dt_s;
        if let Some(goal) = goal
            && step.norm() >= dist
        {
            // The last step lands exactly on the goal; it is below one tick of acceleration.
            self.xy_velocity_m_s = Vector2::zeros();
            return goal;
        }
        from + step
    }

    /// One tick of the law. `dt_s` is the time since the previous tick, seconds (passed in: the
    /// law never reads a clock). A non-finite input, a target speed limit that is not positive
    /// or a non-positive `dt_s` changes no state (one NaN would otherwise poison the integrator
    /// for good) and repeats the last set-point; the command of such a tick is dropped. RT-safe.
    pub fn step(&mut self, input: &LawInput, dt_s: f64) -> LawOutput {
        if !(input_is_usable(input) && dt_s.is_finite() && dt_s > 0.0) {
            return LawOutput {
                setpoint_m: input.last_setpoint_m,
                velocity_m_s: Vector3::zeros(),
                orientation: surface_normal_orientation(),
                force_setpoint_n: self.force_setpoint_n,
                phase: self.phase,
                in_contact: false,
                settled: false,
                held: self.held,
                guided: self.guided,
                input_rejected: true,
            };
        }
        let p = self.config.phases;
        let force = input.measured_force_n;
        let in_contact = force > p.contact_force_n;
        self.apply_command(input.command, in_contact);
        let last = input.last_setpoint_m;
        let last_xy = last.xy();
        let target_xy = Vector2::new(input.target.x_m, input.target.y_m);

        // Phase transitions driven by measurements, before computing this tick's motion.
        if self.phase == Phase::Approach && in_contact && !self.held {
            self.phase = Phase::ForceRamp;
            self.force_setpoint_n = p.contact_force_n;
            self.pi.reset();
        }

        let mut z_velocity = 0.0;
        let mut xy_goal = None;
        match self.phase {
            Phase::Idle => {
                self.force_setpoint_n = 0.0;
            }
            Phase::Approach => {
                self.force_setpoint_n = 0.0;
                if !self.held {
                    z_velocity = -p.approach_speed_m_s;
                }
            }
            Phase::ForceRamp | Phase::Hold => {
                if self.guided && !(self.phase == Phase::Hold && in_contact) {
                    // A guided probe that lost contact stops where it is: it would slide
                    // over nothing, and must not run back to the old target when it touches.
                    self.guided = false;
                    self.held = true;
                }
                let mut slewing = false;
                if !self.held {
                    let max_change = p.force_ramp_rate_n_s * dt_s;
                    let change = (input.target.force_n - self.force_setpoint_n)
                        .clamp(-max_change, max_change);
                    self.force_setpoint_n += change;
                    slewing = change != 0.0;
                    if self.phase == Phase::ForceRamp
                        && self.force_setpoint_n == input.target.force_n
                    {
                        self.phase = Phase::Hold;
                    }
                    // x, y follow the target only in Hold and only while touching: sliding a
                    // probe that lost contact would scan nothing and could catch an edge.
                    if self.phase == Phase::Hold && in_contact && !self.guided {
                        xy_goal = Some(target_xy);
                    }
                }
                let speed_cap = if in_contact {
                    self.config.force.max_speed_m_s
                } else {
                    self.config.force.max_speed_m_s.min(p.approach_speed_m_s)
                };
                let error = self.force_setpoint_n - force;
                let (into_tissue, _) =
                    self.pi
                        .update(&self.config.force, error, dt_s, speed_cap, !slewing);
                z_velocity = -into_tissue;
            }
            Phase::Retract => {
                self.force_setpoint_n = 0.0;
                self.pi.reset();
                z_velocity = p.retract_speed_m_s;
            }
        }

        let xy = if self.phase == Phase::Idle {
            self.xy_velocity_m_s = Vector2::zeros();
            last_xy
        } else if self.guided {
            self.guide_step(last_xy, input.push_n, dt_s)
        } else {
            self.xy_step(last_xy, xy_goal, input.target.max_speed_m_s, dt_s)
        };
        let mut z = last.z + z_velocity * dt_s;
        if self.phase == Phase::Retract && z >= p.retract_height_m {
            z = z.min(last.z.max(p.retract_height_m));
            if self.xy_velocity_m_s.norm() == 0.0 {
                self.phase = Phase::Idle;
            }
        }

        let setpoint = Vector3::new(xy.x, xy.y, z);
        let settled = self.update_settled(input, in_contact, dt_s);
        LawOutput {
            setpoint_m: setpoint,
            velocity_m_s: (setpoint - last) / dt_s,
            orientation: surface_normal_orientation(),
            force_setpoint_n: self.force_setpoint_n,
            phase: self.phase,
            in_contact,
            settled,
            held: self.held,
            guided: self.guided,
            input_rejected: false,
        }
    }

    fn update_settled(&mut self, input: &LawInput, in_contact: bool, dt_s: f64) -> bool {
        let s = self.config.settle;
        let pos_error =
            (Vector2::new(input.target.x_m, input.target.y_m) - input.measured_pos_m.xy()).norm();
        let force_error = (input.target.force_n - input.measured_force_n).abs();
        let within = self.phase == Phase::Hold
            && !self.guided
            && in_contact
            && pos_error < s.pos_tolerance_m
            && force_error < s.force_tolerance_n;
        self.settle_timer_s = if within {
            self.settle_timer_s + dt_s
        } else {
            0.0
        };
        // Half a tick of slack so that summing `dt` in floating point cannot add a tick.
        within && self.settle_timer_s >= s.settle_time_s - 0.5 * dt_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    fn config() -> LawConfig {
        LawConfig::new(
            XyMotion::new(0.02, 0.2),
            ForcePi::new(0.004, 0.02, 0.5, 0.01),
            PhaseParams::new(0.005, 1.0, 20.0, 0.02, 0.05),
            SettleCriteria::new(0.001, 0.5, 0.1),
            HandGuide::new(0.005, 2.0, 0.01),
        )
    }

    fn input(pos: Vector3<f64>, force: f64, target: LawTarget) -> LawInput {
        LawInput {
            measured_pos_m: pos,
            measured_force_n: force,
            last_setpoint_m: pos,
            target,
            push_n: Vector2::zeros(),
            command: None,
        }
    }

    const TARGET: LawTarget = LawTarget::new(0.0, 0.0, 16.0);

    #[test]
    fn idle_holds_the_last_setpoint() {
        let mut law = HybridController::new(config());
        let pos = Vector3::new(0.01, 0.02, 0.03);
        let out = law.step(&input(pos, 0.0, TARGET), DT);
        assert_eq!(out.phase, Phase::Idle);
        assert_eq!(out.setpoint_m, pos);
        assert_eq!(out.velocity_m_s, Vector3::zeros());
    }

    #[test]
    fn enable_starts_approach_at_approach_speed() {
        let mut law = HybridController::new(config());
        let pos = Vector3::new(0.0, 0.0, 0.03);
        let mut inp = input(pos, 0.0, TARGET);
        inp.command = Some(LawCommand::Enable);
        let out = law.step(&inp, DT);
        assert_eq!(out.phase, Phase::Approach);
        assert!((out.velocity_m_s.z + 0.005).abs() < 1e-12);
        assert_eq!(out.setpoint_m.xy(), pos.xy());
    }

    #[test]
    fn contact_starts_the_force_ramp_from_the_contact_threshold() {
        let mut law = HybridController::new(config());
        let pos = Vector3::new(0.0, 0.0, 0.0);
        let mut inp = input(pos, 0.0, TARGET);
        inp.command = Some(LawCommand::Enable);
        law.step(&inp, DT);
        let out = law.step(&input(pos, 1.2, TARGET), DT);
        assert_eq!(out.phase, Phase::ForceRamp);
        assert!((out.force_setpoint_n - (1.0 + 20.0 * DT)).abs() < 1e-12);
    }

    #[test]
    fn retract_moves_up_then_goes_idle_at_the_safe_height() {
        let mut law = HybridController::new(config());
        let mut sp = Vector3::new(0.0, 0.0, 0.049);
        let mut inp = input(sp, 0.0, TARGET);
        inp.command = Some(LawCommand::Retract);
        let out = law.step(&inp, DT);
        assert_eq!(out.phase, Phase::Retract);
        assert!((out.velocity_m_s.z - 0.02).abs() < 1e-12);
        sp = out.setpoint_m;
        let mut phase = out.phase;
        for _ in 0..100 {
            let out = law.step(&input(sp, 0.0, TARGET), DT);
            sp = out.setpoint_m;
            phase = out.phase;
            assert!(sp.z <= 0.05 + 1e-12);
        }
        assert_eq!(phase, Phase::Idle);
        assert!((sp.z - 0.05).abs() < 1e-12);
    }

    /// A law in Hold (put there by hand: contact at the target force) at the origin.
    fn holding_at_origin() -> HybridController {
        let mut law = HybridController::new(config());
        law.phase = Phase::Hold;
        law.force_setpoint_n = 16.0;
        law
    }

    /// Follows `target` in contact for `ticks`, from `sp`, checking that x never overshoots
    /// the target's x or goes backwards; returns the last set-point and the highest speed and
    /// acceleration of the x set-point.
    fn follow(
        law: &mut HybridController,
        mut sp: Vector3<f64>,
        target: LawTarget,
        ticks: usize,
    ) -> (Vector3<f64>, f64, f64) {
        let mut last_v: f64 = law.xy_velocity_m_s.x;
        let (mut max_speed, mut max_accel): (f64, f64) = (0.0, 0.0);
        for _ in 0..ticks {
            let inp = LawInput {
                measured_pos_m: sp,
                measured_force_n: 16.0,
                last_setpoint_m: sp,
                target,
                push_n: Vector2::zeros(),
                command: None,
            };
            let out = law.step(&inp, DT);
            assert!(!out.input_rejected);
            let v = out.velocity_m_s.x;
            max_speed = max_speed.max(v.abs());
            max_accel = max_accel.max((v - last_v).abs() / DT);
            assert!(
                out.setpoint_m.x <= target.x_m,
                "overshoot to {}",
                out.setpoint_m.x
            );
            assert!(out.setpoint_m.x >= sp.x, "x went backwards");
            last_v = v;
            sp = out.setpoint_m;
        }
        (sp, max_speed, max_accel)
    }

    /// Runs a hand-guided law in contact at 16 N for `ticks` with the hand pushing `push`;
    /// returns the last output and the highest x, y set-point speed and acceleration.
    fn guide(
        law: &mut HybridController,
        sp: &mut Vector3<f64>,
        push: Vector2<f64>,
        ticks: usize,
    ) -> (LawOutput, f64, f64) {
        let (mut max_speed, mut max_accel, mut last_v) = (0.0_f64, 0.0_f64, Vector2::zeros());
        let mut out = None;
        for _ in 0..ticks {
            let mut inp = input(*sp, 16.0, TARGET);
            inp.push_n = push;
            let o = law.step(&inp, DT);
            let v = o.velocity_m_s.xy();
            max_speed = max_speed.max(v.norm());
            max_accel = max_accel.max((v - last_v).norm() / DT);
            last_v = v;
            *sp = o.setpoint_m;
            out = Some(o);
        }
        (out.expect("at least one tick"), max_speed, max_accel)
    }

    fn start_guiding(law: &mut HybridController, sp: Vector3<f64>) -> LawOutput {
        let mut inp = input(sp, 16.0, TARGET);
        inp.command = Some(LawCommand::HandGuide);
        law.step(&inp, DT)
    }

    #[test]
    fn hand_guide_velocity_has_a_deadband_a_gain_and_a_cap() {
        let hg = HandGuide::new(0.005, 2.0, 0.01);
        assert_eq!(hg.velocity(Vector2::new(1.5, -1.0), 1.0), Vector2::zeros());
        // 3 N beyond a 2 N deadband along x, 5 mm/s per N: 5 mm/s.
        let v = hg.velocity(Vector2::new(3.0, 0.0), 1.0);
        assert!((v - Vector2::new(0.005, 0.0)).norm() < 1e-15, "{v}");
        // Along the push, whatever its direction.
        let v = hg.velocity(Vector2::new(0.0, -4.0), 1.0);
        assert!((v - Vector2::new(0.0, -0.01)).norm() < 1e-15, "{v}");
        // Capped.
        let v = hg.velocity(Vector2::new(30.0, 40.0), 0.02);
        assert!((v.norm() - 0.02).abs() < 1e-15 && (v.x / v.y - 0.75).abs() < 1e-12);
    }

    #[test]
    fn a_hand_guided_probe_follows_the_push_and_keeps_pressing() {
        let mut law = holding_at_origin();
        let mut sp = Vector3::zeros();
        let out = start_guiding(&mut law, sp);
        assert!(out.guided && !out.held && !out.settled);
        // 3 N along +y beyond the 2 N deadband: 5 mm/s, reached within the acceleration
        // limit (0.2 m/s^2: 25 ms), for 1 s.
        let (out, max_speed, max_accel) = guide(&mut law, &mut sp, Vector2::new(0.0, 3.0), 1000);
        assert!(out.guided && out.phase == Phase::Hold && out.in_contact);
        assert!((sp.y - 0.005).abs() < 1e-4, "moved to y {}", sp.y);
        assert!(sp.x.abs() < 1e-12, "x moved: {}", sp.x);
        assert!(max_speed <= 0.005 + 1e-12 && max_accel <= 0.2 + 1e-9);
        assert_eq!(out.force_setpoint_n, 16.0);
        // A push inside the deadband (friction, noise) brakes it to rest and it stays put.
        let (out, _, _) = guide(&mut law, &mut sp, Vector2::new(0.0, 1.9), 100);
        assert_eq!(out.velocity_m_s.xy(), Vector2::zeros());
        let here = sp;
        guide(&mut law, &mut sp, Vector2::new(1.0, 1.0), 500);
        assert_eq!(sp.xy(), here.xy());
    }

    #[test]
    fn a_hard_shove_moves_no_faster_than_the_hand_guide_cap() {
        let mut law = holding_at_origin();
        let mut sp = Vector3::zeros();
        start_guiding(&mut law, sp);
        let (_, max_speed, max_accel) = guide(&mut law, &mut sp, Vector2::new(-50.0, 0.0), 500);
        assert!((max_speed - 0.01).abs() < 1e-12, "{max_speed}");
        assert!(max_accel <= 0.2 + 1e-9, "{max_accel}");
        assert!(sp.x < 0.0);
    }

    #[test]
    fn hold_ends_hand_guiding_and_ignores_the_push() {
        let mut law = holding_at_origin();
        let mut sp = Vector3::zeros();
        start_guiding(&mut law, sp);
        guide(&mut law, &mut sp, Vector2::new(4.0, 0.0), 300);
        let mut inp = input(sp, 16.0, TARGET);
        inp.push_n = Vector2::new(4.0, 0.0);
        inp.command = Some(LawCommand::Hold);
        let out = law.step(&inp, DT);
        assert!(out.held && !out.guided);
        sp = out.setpoint_m;
        let (out, _, _) = guide(&mut law, &mut sp, Vector2::new(4.0, 0.0), 300);
        assert_eq!(out.velocity_m_s.xy(), Vector2::zeros(), "braked to rest");
        let rest = sp;
        guide(&mut law, &mut sp, Vector2::new(4.0, 0.0), 100);
        assert_eq!(sp, rest, "the push no longer moves it");
    }

    #[test]
    fn enable_ends_hand_guiding_and_returns_to_the_target() {
        let mut law = holding_at_origin();
        let mut sp = Vector3::zeros();
        start_guiding(&mut law, sp);
        guide(&mut law, &mut sp, Vector2::new(4.0, 0.0), 300);
        assert!(sp.x > 0.0);
        let mut inp = input(sp, 16.0, TARGET);
        inp.command = Some(LawCommand::Enable);
        assert!(!law.step(&inp, DT).guided);
        for _ in 0..3000 {
            sp = law.step(&input(sp, 16.0, TARGET), DT).setpoint_m;
        }
        assert_eq!(sp.xy(), Vector2::zeros(), "back at the target");
    }

    #[test]
    fn losing_contact_while_guided_stops_and_holds() {
        let mut law = holding_at_origin();
        let mut sp = Vector3::zeros();
        start_guiding(&mut law, sp);
        guide(&mut law, &mut sp, Vector2::new(4.0, 0.0), 300);
        let mut inp = input(sp, 0.2, TARGET);
        inp.push_n = Vector2::new(4.0, 0.0);
        let out = law.step(&inp, DT);
        assert!(!out.guided && out.held, "held where contact was lost");
        // Touching again, it neither follows the push nor runs back to the old target.
        sp = out.setpoint_m;
        let (out, _, _) = guide(&mut law, &mut sp, Vector2::new(4.0, 0.0), 500);
        assert!(!out.guided && out.velocity_m_s.xy() == Vector2::zeros());
        assert!(sp.x > 0.0);
    }

    #[test]
    fn hand_guide_is_ignored_outside_hold() {
        let mut law = HybridController::new(config());
        let pos = Vector3::new(0.0, 0.0, 0.03);
        let mut inp = input(pos, 0.0, TARGET);
        inp.command = Some(LawCommand::HandGuide);
        assert!(!law.step(&inp, DT).guided, "Idle");
        inp.command = Some(LawCommand::Enable);
        law.step(&inp, DT);
        inp.command = Some(LawCommand::HandGuide);
        let out = law.step(&inp, DT);
        assert!(out.phase == Phase::Approach && !out.guided, "Approach");
    }

    #[test]
    fn hand_guide_is_ignored_in_hold_out_of_contact_and_in_the_force_ramp() {
        let mut law = holding_at_origin();
        let mut inp = input(Vector3::zeros(), 0.5, TARGET);
        inp.command = Some(LawCommand::HandGuide);
        let out = law.step(&inp, DT);
        assert!(
            !out.guided && !out.held,
            "out of contact: ignored, not a Hold"
        );
        let mut law = holding_at_origin();
        law.phase = Phase::ForceRamp;
        let mut inp = input(Vector3::zeros(), 8.0, TARGET);
        inp.command = Some(LawCommand::HandGuide);
        assert!(!law.step(&inp, DT).guided, "ForceRamp");
    }

    #[test]
    fn retract_and_a_quick_stop_end_hand_guiding() {
        let mut law = holding_at_origin();
        let mut sp = Vector3::zeros();
        start_guiding(&mut law, sp);
        guide(&mut law, &mut sp, Vector2::new(4.0, 0.0), 300);
        let mut inp = input(sp, 16.0, TARGET);
        inp.push_n = Vector2::new(4.0, 0.0);
        inp.command = Some(LawCommand::Retract);
        let out = law.step(&inp, DT);
        assert!(out.phase == Phase::Retract && !out.guided);
        // Lifting, x, y brake to rest whatever the push; then the retract ends.
        let mut phase = out.phase;
        sp = out.setpoint_m;
        for _ in 0..5000 {
            let mut inp = input(sp, 0.0, TARGET);
            inp.push_n = Vector2::new(4.0, 0.0);
            let out = law.step(&inp, DT);
            sp = out.setpoint_m;
            phase = out.phase;
        }
        assert_eq!(phase, Phase::Idle, "the retract finished");
        let mut law = holding_at_origin();
        start_guiding(&mut law, Vector3::zeros());
        law.stop();
        assert!(!law.guided());
    }

    #[test]
    fn a_non_finite_push_is_an_unusable_input() {
        let mut law = holding_at_origin();
        let mut inp = input(Vector3::zeros(), 16.0, TARGET);
        inp.push_n = Vector2::new(f64::NAN, 0.0);
        assert!(law.step(&inp, DT).input_rejected);
    }

    #[test]
    fn xy_motion_respects_speed_and_acceleration_without_overshoot() {
        let mut law = holding_at_origin();
        let target = LawTarget::new(0.05, 0.0, 16.0);
        let (sp, max_speed, max_accel) = follow(&mut law, Vector3::zeros(), target, 5000);
        assert_eq!(sp.x, 0.05);
        assert!(max_speed <= 0.02 + 1e-12, "{max_speed}");
        assert!(max_accel <= 0.2 + 1e-9, "{max_accel}");
    }

    #[test]
    fn a_target_speed_limit_lowers_the_configured_one_and_never_raises_it() {
        // 20 mm at the target's 5 mm/s: 4 s and a little for the ramps.
        let mut law = holding_at_origin();
        let slow = LawTarget {
            max_speed_m_s: Some(0.005),
            ..LawTarget::new(0.02, 0.0, 16.0)
        };
        let (sp, max_speed, _) = follow(&mut law, Vector3::zeros(), slow, 3900);
        assert!(sp.x < 0.02, "arrived early, at {}", sp.x);
        assert!((max_speed - 0.005).abs() < 1e-12, "{max_speed}");
        let (sp, _, _) = follow(&mut law, sp, slow, 200);
        assert_eq!(sp.x, 0.02);
        // Asking for 10x the configured 20 mm/s moves at 20 mm/s.
        let mut law = holding_at_origin();
        let fast = LawTarget {
            max_speed_m_s: Some(0.2),
            ..LawTarget::new(0.05, 0.0, 16.0)
        };
        let (_, max_speed, _) = follow(&mut law, Vector3::zeros(), fast, 5000);
        assert!((max_speed - 0.02).abs() < 1e-12, "{max_speed}");
    }

    #[test]
    fn lowering_the_speed_limit_mid_move_brakes_within_the_acceleration_limit() {
        let mut law = holding_at_origin();
        let goal = LawTarget::new(0.05, 0.0, 16.0);
        let (sp, cruise, _) = follow(&mut law, Vector3::zeros(), goal, 500);
        assert!((cruise - 0.02).abs() < 1e-12, "{cruise}");
        let slower = LawTarget {
            max_speed_m_s: Some(0.004),
            ..goal
        };
        let (sp, _, max_accel) = follow(&mut law, sp, slower, 200);
        assert!(max_accel <= 0.2 + 1e-9, "{max_accel}");
        assert!((law.xy_velocity_m_s.x - 0.004).abs() < 1e-12);
        let (sp, max_speed, _) = follow(&mut law, sp, slower, 1000);
        assert!(max_speed <= 0.004 + 1e-12, "{max_speed}");
        assert!(sp.x < 0.05);
    }

    #[test]
    fn a_target_speed_limit_that_is_not_positive_is_an_unusable_input() {
        for bad in [0.0, -0.01, f64::NAN, f64::INFINITY] {
            let mut law = holding_at_origin();
            let target = LawTarget {
                max_speed_m_s: Some(bad),
                ..LawTarget::new(0.05, 0.0, 16.0)
            };
            let before = law.clone();
            let out = law.step(&input(Vector3::zeros(), 16.0, target), DT);
            assert!(out.input_rejected, "{bad}");
            assert_eq!(law, before, "{bad}");
        }
    }

    #[test]
    fn xy_stays_put_while_out_of_contact_in_hold() {
        let mut law = HybridController::new(config());
        law.phase = Phase::Hold;
        law.force_setpoint_n = 16.0;
        let target = LawTarget::new(0.05, 0.0, 16.0);
        let out = law.step(&input(Vector3::zeros(), 0.0, target), DT);
        assert_eq!(out.setpoint_m.xy(), Vector2::zeros());
        // Out of contact the probe axis is capped at the approach speed.
        assert!((out.velocity_m_s.z + 0.005).abs() < 1e-12);
    }

    #[test]
    fn hold_command_freezes_force_setpoint_and_xy() {
        let mut law = HybridController::new(config());
        law.phase = Phase::Hold;
        law.force_setpoint_n = 12.0;
        let mut inp = input(Vector3::zeros(), 12.0, TARGET);
        inp.command = Some(LawCommand::Hold);
        let out = law.step(&inp, DT);
        assert!(out.held);
        assert_eq!(out.force_setpoint_n, 12.0);
        let mut inp = input(Vector3::zeros(), 12.0, TARGET);
        inp.command = Some(LawCommand::Enable);
        let out = law.step(&inp, DT);
        assert!(!out.held);
        assert!(out.force_setpoint_n > 12.0);
    }

    #[test]
    fn anti_windup_stops_integrating_while_saturated() {
        let gains = ForcePi::new(0.004, 0.02, 0.5, 0.01);
        let mut pi = AdmittancePi::default();
        // 16 N of error for 2 s: the P term alone (0.064 m/s) saturates the 0.01 m/s limit.
        for _ in 0..2000 {
            let (v, saturated) = pi.update(&gains, 16.0, DT, 0.01, true);
            assert_eq!(v, 0.01);
            assert!(saturated);
        }
        assert_eq!(pi.integral_n_s, 0.0, "integrated while saturated");
        // The moment the error reverses the output follows at once: no stored charge.
        let (v, _) = pi.update(&gains, -1.0, DT, 0.01, true);
        assert!(v < 0.0);
    }

    #[test]
    fn integrator_is_clamped() {
        let gains = ForcePi::new(0.0, 0.02, 0.5, 1.0);
        let mut pi = AdmittancePi::default();
        for _ in 0..10_000 {
            pi.update(&gains, 1.0, DT, 1.0, true);
        }
        assert_eq!(pi.integral_n_s, 0.5);
    }

    #[test]
    fn integrator_is_frozen_on_request() {
        let gains = ForcePi::new(0.004, 0.02, 0.5, 1.0);
        let mut pi = AdmittancePi::default();
        let (v, _) = pi.update(&gains, 2.0, DT, 1.0, false);
        assert_eq!(pi.integral_n_s, 0.0);
        assert_eq!(v, 0.008);
    }

    #[test]
    fn settled_needs_tolerances_for_the_whole_settle_time() {
        let mut law = HybridController::new(config());
        law.phase = Phase::Hold;
        law.force_setpoint_n = 16.0;
        let mut settled_at = None;
        for i in 0..200 {
            let force = if i == 50 { 17.0 } else { 16.1 };
            let out = law.step(&input(Vector3::zeros(), force, TARGET), DT);
            if out.settled && settled_at.is_none() {
                settled_at = Some(i);
            }
        }
        // The 1 N spike at tick 50 restarts the 100-tick timer: settled from tick 150 on.
        assert_eq!(settled_at, Some(150));
    }

    #[test]
    fn nan_force_changes_no_state_and_repeats_the_setpoint() {
        let mut law = HybridController::new(config());
        law.phase = Phase::Hold;
        law.force_setpoint_n = 16.0;
        let before = law.clone();
        let sp = Vector3::new(0.0, 0.0, -0.005);
        let out = law.step(&input(sp, f64::NAN, TARGET), DT);
        assert!(out.input_rejected);
        assert_eq!(out.setpoint_m, sp);
        assert_eq!(law, before);
        let out = law.step(&input(sp, 16.0, TARGET), 0.0);
        assert!(out.input_rejected);
        let out = law.step(&input(sp, 16.0, TARGET), DT);
        assert!(!out.input_rejected && out.setpoint_m.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn orientation_points_tool_z_down() {
        let q = surface_normal_orientation();
        assert!((q * Vector3::z() + Vector3::z()).norm() < 1e-12);
        assert!((q * Vector3::x() - Vector3::x()).norm() < 1e-12);
    }
}
