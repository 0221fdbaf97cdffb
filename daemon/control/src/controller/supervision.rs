//! Supervision: the checks that judge the arm and the loop from the cycle's feedback and
//! commands, and the fault bits they latch: the loop's own stalls, the following error, the
//! sensor's plausibility and mounting. (The shaper's limits and trips are `sono-motion`'s;
//! the hardware raises the faults it reads off the bus.)

use nalgebra::Vector2;
use sono_ipc_types::SensorAxes;
use sono_motion::AxesVerdict;
use sono_motion::kinematics::{JOINTS, JointVector};
use sono_motion::law::{LawCommand, Phase};

use super::Controller;
use super::hardware::Feedback;
use crate::events::Event;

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
pub(super) const QUICK_STOP_FAULTS: u32 = faults::DRIVE_FAULT
    | faults::DRIVE_REBOOTED
    | faults::DRIVE_STOPPED
    | faults::FOLLOWING_ERROR
    | faults::LOOP_STALLED;

/// Commands kept for the following-error check: a drive's reading lags the command it follows
/// by the transport (sent at one tick, applied at the next SYNC, read back the tick after).
pub const FOLLOWING_LAG_TICKS: usize = 3;

/// How long after hand guiding a hand may still be on the probe, s: its push is then not a
/// force on the patient, and no reference for the sensor check.
pub(super) const GUIDE_TAIL_S: f64 = 1.0;

/// The following-error check's memory: the joint commands of the last ticks and each joint's
/// run of readings outside its window. Pure.
#[derive(Debug, Clone)]
pub struct Following {
    /// The joint commands sent at the last ticks, newest first; `len` of them are valid (the
    /// ticks since the drives last got something else: a hold, a quick stop).
    sent: [JointVector; FOLLOWING_LAG_TICKS],
    len: usize,
    /// Consecutive fresh readings outside the window, per joint.
    outside: [u32; JOINTS],
}

impl Following {
    /// Nothing sent yet.
    pub fn new(home: JointVector) -> Self {
        Self {
            sent: [home; FOLLOWING_LAG_TICKS],
            len: 0,
            outside: [0; JOINTS],
        }
    }

    /// What the drives were sent this tick: `Some` joint commands they follow, `None` for
    /// anything else (held where they are, quick-stopped), which restarts the lag.
    pub fn sent(&mut self, commanded: Option<JointVector>) {
        match commanded {
            Some(q) => {
                self.sent.rotate_right(1);
                self.sent[0] = q;
                self.len = (self.len + 1).min(FOLLOWING_LAG_TICKS);
            }
            None => self.len = 0,
        }
    }

    /// Judges this tick's readings: a joint whose fresh reading is further than `window_rad`
    /// (widened by the distance the commanded speed covers in the transport lag) from each of
    /// its last commands, on `limit_ticks` ticks in a row, is returned with its error. Judged
    /// only while every drive `follows` (Operation enabled) and has been sent commands (not
    /// holds) for the whole lag.
    pub fn check(
        &mut self,
        feedback: &Feedback,
        follows: bool,
        window_rad: f64,
        limit_ticks: u32,
    ) -> Option<(usize, f64)> {
        if !(follows && self.len == FOLLOWING_LAG_TICKS) {
            self.outside = [0; JOINTS];
            return None;
        }
        let mut over = None;
        for joint in 0..JOINTS {
            if !feedback.joint_fresh[joint] {
                continue;
            }
            let error = self
                .sent
                .iter()
                .map(|q| (feedback.q_rad[joint] - q[joint]).abs())
                .fold(f64::INFINITY, f64::min);
            // A joint trails its commands by its own dynamics too, more the faster it is
            // commanded to move: the window grows by the distance the lag covers at the
            // commanded speed.
            let step = (self.sent[0][joint] - self.sent[1][joint]).abs();
            let window = window_rad + step * FOLLOWING_LAG_TICKS as f64;
            // A NaN reading counts as outside.
            if error <= window {
                self.outside[joint] = 0;
                continue;
            }
            self.outside[joint] = self.outside[joint].saturating_add(1);
            if self.outside[joint] >= limit_ticks && over.is_none() {
                over = Some((joint, error));
            }
        }
        over
    }
}

impl Controller {
    /// The time since the last tick, and whether it was a stall: longer than
    /// `safety.stall_limit_ms` while a drive was enabled. A stall latches `LOOP_STALLED`, and
    /// the caller drops the tick's readings (frames queued before the stall would read as
    /// new). RT-safe.
    pub(super) fn check_stall(&mut self, now_ns: u64) -> (u64, bool) {
        let elapsed = self
            .last_tick_ns
            .map_or(0, |last| now_ns.saturating_sub(last));
        self.last_tick_ns = Some(now_ns);
        let stalled = elapsed > self.s.stall_limit_ns
            && self.lifecycle != super::Lifecycle::Starting
            && self.hw.any_drive_enabled();
        if stalled {
            if self.controller_faults & faults::LOOP_STALLED == 0 {
                self.events.push(Event::LoopStalled {
                    gap_ms: (elapsed / 1_000_000).min(u64::from(u32::MAX)) as u32,
                });
            }
            self.controller_faults |= faults::LOOP_STALLED;
        }
        (elapsed, stalled)
    }

    /// The following-error check on this tick's readings; latches `FOLLOWING_ERROR`. RT-safe.
    pub(super) fn check_following(&mut self) {
        let over = self.following.check(
            &self.fb,
            self.hw.drives_enabled(),
            self.s.following_error_rad,
            self.s.following_error_ticks,
        );
        if let Some((joint, error)) = over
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

    /// Pressing down reads a clearly negative probe-axis force: the sign or the configured
    /// mounting is wrong, and the approach would never see the contact it makes. Latches
    /// `SENSOR_IMPLAUSIBLE` and retracts. RT-safe.
    pub(super) fn check_plausibility(&mut self, phase: Phase, contact_force_n: f64) {
        if self.fb.wrench_fresh
            && matches!(phase, Phase::Approach | Phase::ForceRamp)
            && contact_force_n < -2.0 * self.s.law.phases.contact_force_n
            && self.controller_faults & faults::SENSOR_IMPLAUSIBLE == 0
        {
            self.controller_faults |= faults::SENSOR_IMPLAUSIBLE;
            self.intent.pending_law = Some(LawCommand::Retract);
        }
    }

    /// Feeds the sensor mounting check one tick and reports a changed verdict. RT-safe.
    pub(super) fn check_sensor_axes(
        &mut self,
        drag: Vector2<f64>,
        velocity: Vector2<f64>,
        sliding: bool,
    ) {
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

    /// Takes in what the hardware found: its fault bits, and what they mean for the motion.
    pub(super) fn take_news(&mut self, news: super::hardware::News) {
        self.controller_faults |= news.faults;
        self.emcy |= news.drive_emcy;
        self.heartbeat_lost |= news.heartbeat_lost;
        if news.sensor_lost
            && self.lifecycle == super::Lifecycle::Running
            && !matches!(self.law.phase(), Phase::Idle)
        {
            // No force reading to trust: the probe retracts along its axis under position
            // control.
            self.intent.pending_law = Some(LawCommand::Retract);
        }
        // (The hardware moved itself to its running stage; the two stay in step.)
        if news.configured && self.lifecycle == super::Lifecycle::Starting {
            self.lifecycle = super::Lifecycle::Running;
            self.lifecycle_ticks = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feedback(q: f64) -> Feedback {
        Feedback {
            q_rad: JointVector::repeat(q),
            qd_rad_s: JointVector::zeros(),
            joint_fresh: [true; JOINTS],
            joints_seen: true,
            force_n: [0.0; 3],
            torque_nm: [0.0; 3],
            wrench_fresh: true,
        }
    }

    #[test]
    fn a_joint_off_every_recent_command_for_long_enough_is_a_following_error() {
        let mut f = Following::new(JointVector::zeros());
        for _ in 0..FOLLOWING_LAG_TICKS {
            f.sent(Some(JointVector::zeros()));
        }
        // Within the window of some recent command: fine, however long.
        for _ in 0..10 {
            assert_eq!(f.check(&feedback(0.009), true, 0.01, 3), None);
        }
        assert_eq!(f.check(&feedback(0.05), true, 0.01, 3), None);
        assert_eq!(f.check(&feedback(0.05), true, 0.01, 3), None);
        let (joint, error) = f.check(&feedback(0.05), true, 0.01, 3).unwrap();
        assert_eq!(joint, 0);
        assert!((error - 0.05).abs() < 1e-12);
        // Not judged while a drive does not follow, nor until the lag is full again.
        assert_eq!(f.check(&feedback(0.05), false, 0.01, 3), None);
        f.sent(None);
        f.sent(Some(JointVector::zeros()));
        for _ in 0..5 {
            assert_eq!(f.check(&feedback(0.05), true, 0.01, 3), None);
        }
    }

    #[test]
    fn a_fast_command_widens_the_window_by_what_the_lag_covers() {
        let mut f = Following::new(JointVector::zeros());
        for k in 0..FOLLOWING_LAG_TICKS {
            f.sent(Some(JointVector::repeat(0.01 * k as f64)));
        }
        // Commands 0.02, 0.01, 0 (newest first): the window is 0.01 + 3 x 0.01 = 0.04, and
        // -0.05 is 0.05 from the nearest: outside.
        for _ in 0..2 {
            assert_eq!(f.check(&feedback(-0.05), true, 0.01, 3), None);
        }
        assert!(f.check(&feedback(-0.05), true, 0.01, 3).is_some());
        // -0.035 is 0.035 from the nearest: inside (the window without the widening, 0.01,
        // would have it outside).
        let mut g = Following::new(JointVector::zeros());
        for k in 0..FOLLOWING_LAG_TICKS {
            g.sent(Some(JointVector::repeat(0.01 * k as f64)));
        }
        for _ in 0..10 {
            assert_eq!(g.check(&feedback(-0.035), true, 0.01, 3), None);
        }
    }

    #[test]
    fn a_nan_reading_counts_as_outside() {
        let mut f = Following::new(JointVector::zeros());
        for _ in 0..FOLLOWING_LAG_TICKS {
            f.sent(Some(JointVector::zeros()));
        }
        let nan = feedback(f64::NAN);
        assert_eq!(f.check(&nan, true, 0.01, 2), None);
        assert!(f.check(&nan, true, 0.01, 2).is_some());
    }
}
