//! Per-joint speed and acceleration limits on the commanded joint steps: the last bound between
//! the Cartesian set-point (already limited in speed and acceleration by the safety shaper) and
//! the drives, for the places where a small Cartesian step asks a large joint step (near a
//! singularity, a wrist flip). Pure maths, no allocation.

use crate::kinematics::JointVector;

/// Speed and acceleration limits per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointMotionLimits {
    /// Fastest commanded joint speed, rad/s, per joint (positive).
    pub max_speed_rad_s: JointVector,
    /// Largest commanded joint acceleration, rad/s^2, per joint (positive).
    pub max_accel_rad_s2: JointVector,
}

/// A joint step after the limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitedStep {
    /// The step to command this tick, rad.
    pub dq_rad: JointVector,
    /// Whether a limit changed it.
    pub limited: bool,
}

impl JointMotionLimits {
    /// Limits from per-joint values (rad/s, rad/s^2).
    pub fn new(max_speed_rad_s: JointVector, max_accel_rad_s2: JointVector) -> Self {
        Self {
            max_speed_rad_s,
            max_accel_rad_s2,
        }
    }

    /// Limits the step `dq_rad` wanted this tick, given the step `last_dq_rad` commanded at the
    /// tick before, for a tick of `dt_s`. Scales the whole step when a uniform scale meets
    /// every limit (the joint-space path keeps its direction); otherwise (braking a reversal
    /// faster than the acceleration allows) clamps each joint into what it may do. A
    /// non-finite step comes back as no step. RT-safe.
    pub fn limit_step(
        &self,
        dq_rad: &JointVector,
        last_dq_rad: &JointVector,
        dt_s: f64,
    ) -> LimitedStep {
        if !(dq_rad.iter().all(|v| v.is_finite()) && dt_s.is_finite() && dt_s > 0.0) {
            return LimitedStep {
                dq_rad: JointVector::zeros(),
                limited: true,
            };
        }
        // What each joint may step this tick: its speed bound, and within its acceleration of
        // the last step.
        let bounds = |j: usize| {
            let speed = self.max_speed_rad_s[j] * dt_s;
            let accel = self.max_accel_rad_s2[j] * dt_s * dt_s;
            let last = if last_dq_rad[j].is_finite() {
                last_dq_rad[j]
            } else {
                0.0
            };
            let lo = (last - accel).max(-speed);
            let hi = (last + accel).min(speed);
            // A last step beyond today's speed bound (limits changed): the speed bound wins.
            if lo <= hi { (lo, hi) } else { (-speed, speed) }
        };
        // The largest s in [0, 1] with s * dq_j within bounds(j) for every joint.
        let (mut s_lo, mut s_hi) = (0.0f64, 1.0f64);
        for j in 0..dq_rad.len() {
            let (lo, hi) = bounds(j);
            let d = dq_rad[j];
            if d == 0.0 {
                if lo > 0.0 || hi < 0.0 {
                    // This joint cannot be still this tick: no uniform scale exists.
                    s_hi = -1.0;
                }
                continue;
            }
            let (a, b) = if d > 0.0 {
                (lo / d, hi / d)
            } else {
                (hi / d, lo / d)
            };
            s_lo = s_lo.max(a);
            s_hi = s_hi.min(b);
        }
        let dq = if s_lo <= s_hi {
            dq_rad * s_hi
        } else {
            JointVector::from_fn(|j, _| {
                let (lo, hi) = bounds(j);
                dq_rad[j].clamp(lo, hi)
            })
        };
        LimitedStep {
            limited: dq != *dq_rad,
            dq_rad: dq,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    fn limits() -> JointMotionLimits {
        JointMotionLimits::new(JointVector::repeat(3.0), JointVector::repeat(20.0))
    }

    #[test]
    fn a_step_within_the_limits_passes_unchanged() {
        let dq = JointVector::from_fn(|j, _| 1e-6 * j as f64);
        let out = limits().limit_step(&dq, &dq, DT);
        assert_eq!(out.dq_rad, dq);
        assert!(!out.limited);
    }

    #[test]
    fn a_step_beyond_one_joints_speed_scales_every_joint_alike() {
        let mut dq = JointVector::repeat(0.001);
        dq[2] = 0.006; // 6 rad/s
        // Going at half of it, joint 3 at its 3 rad/s limit.
        let last = dq * 0.5;
        let out = limits().limit_step(&dq, &last, DT);
        assert!(out.limited);
        assert!((out.dq_rad[2] - 0.003).abs() < 1e-15, "{}", out.dq_rad[2]);
        assert!((out.dq_rad[0] - 0.0005).abs() < 1e-15, "same direction");
    }

    #[test]
    fn speed_builds_up_no_faster_than_the_acceleration_limit() {
        let l = limits();
        let wanted = JointVector::repeat(0.003);
        let mut last = JointVector::zeros();
        for tick in 1..=200 {
            let out = l.limit_step(&wanted, &last, DT);
            let speed = out.dq_rad[0] / DT;
            assert!(speed <= 3.0 + 1e-9);
            assert!(
                (out.dq_rad - last).amax() / (DT * DT) <= 20.0 + 1e-6,
                "tick {tick}"
            );
            last = out.dq_rad;
        }
        assert!((last[0] / DT - 3.0).abs() < 1e-9, "reaches the speed limit");
    }

    #[test]
    fn a_reversal_brakes_each_joint_within_its_acceleration() {
        let l = limits();
        let last = JointVector::repeat(0.002);
        let mut wanted = JointVector::repeat(-0.002);
        wanted[0] = 0.0;
        let out = l.limit_step(&wanted, &last, DT);
        assert!(out.limited);
        for j in 0..6 {
            assert!(((out.dq_rad[j] - last[j]) / (DT * DT)).abs() <= 20.0 + 1e-6);
        }
        assert!(out.dq_rad[1] < last[1], "braking");
    }

    #[test]
    fn a_non_finite_step_is_no_step() {
        let mut dq = JointVector::zeros();
        dq[3] = f64::NAN;
        let out = limits().limit_step(&dq, &JointVector::zeros(), DT);
        assert_eq!(out.dq_rad, JointVector::zeros());
        assert!(out.limited);
    }
}
