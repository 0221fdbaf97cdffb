//! Joint dynamics of one fake drive: how the actual position follows the CSP set-point, and the
//! quick-stop ramp.
//!
//! The model is a drive's closed position loop seen from outside: a **first-order lag with a
//! velocity limit**. Over a step of `dt` seconds the position moves toward the set-point by
//! `(1 - exp(-dt / tau)) * (target - pos)` (the exact solution of `tau * dpos/dt = target - pos`,
//! stable for any `dt`, so a stalled process that steps late does not blow up), and that move is
//! clamped to `max_velocity * dt`. The velocity reported is the move divided by `dt`. A ramp
//! (constant set-point velocity `v`) is followed with a steady lag of `v * tau`: the following
//! error a real servo shows. Braking (quick stop, fault reaction) ignores the set-point and
//! decelerates at a constant rate to standstill.

/// Parameters of the joint model; units in the names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointParams {
    /// Time constant of the position lag, s (a servo position loop of about 30 Hz: 0.005 s).
    pub time_constant_s: f64,
    /// Largest joint speed, rad/s.
    pub max_velocity_rad_s: f64,
    /// Deceleration of the quick-stop and fault-reaction ramps, rad/s^2.
    pub quick_stop_decel_rad_s2: f64,
}

impl Default for JointParams {
    /// tau = 5 ms, 3.14 rad/s (a UR5e's 180 deg/s), quick stop at 20 rad/s^2.
    fn default() -> Self {
        Self {
            time_constant_s: 0.005,
            max_velocity_rad_s: core::f64::consts::PI,
            quick_stop_decel_rad_s2: 20.0,
        }
    }
}

/// State of one joint: position and velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointModel {
    /// Actual position, rad.
    pub pos_rad: f64,
    /// Actual velocity, rad/s.
    pub vel_rad_s: f64,
}

impl JointModel {
    /// A joint at rest at `pos_rad`.
    pub const fn at(pos_rad: f64) -> Self {
        Self {
            pos_rad,
            vel_rad_s: 0.0,
        }
    }

    /// Follows `target_rad` for `dt_s` seconds (first-order lag, velocity limit). RT-safe.
    pub fn follow(&mut self, target_rad: f64, dt_s: f64, p: &JointParams) {
        if dt_s <= 0.0 || !target_rad.is_finite() {
            return;
        }
        let alpha = if p.time_constant_s > 0.0 {
            1.0 - (-dt_s / p.time_constant_s).exp()
        } else {
            1.0
        };
        let max_step = p.max_velocity_rad_s * dt_s;
        let step = (alpha * (target_rad - self.pos_rad)).clamp(-max_step, max_step);
        self.pos_rad += step;
        self.vel_rad_s = step / dt_s;
    }

    /// Decelerates toward standstill for `dt_s` seconds at `p.quick_stop_decel_rad_s2`; returns
    /// whether the joint is at rest. RT-safe.
    pub fn brake(&mut self, dt_s: f64, p: &JointParams) -> bool {
        if self.vel_rad_s == 0.0 {
            return true;
        }
        if dt_s <= 0.0 {
            return false;
        }
        let dv = p.quick_stop_decel_rad_s2 * dt_s;
        if self.vel_rad_s.abs() <= dv {
            // Stops inside this step: travel the rest of the triangle.
            let t_stop = self.vel_rad_s.abs() / p.quick_stop_decel_rad_s2;
            self.pos_rad += 0.5 * self.vel_rad_s * t_stop;
            self.vel_rad_s = 0.0;
            return true;
        }
        let v_new = self.vel_rad_s - dv.copysign(self.vel_rad_s);
        self.pos_rad += 0.5 * (self.vel_rad_s + v_new) * dt_s;
        self.vel_rad_s = v_new;
        false
    }

    /// Holds still (brake engaged, power stage off). RT-safe.
    pub fn hold(&mut self) {
        self.vel_rad_s = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_is_followed_to_63_percent_after_one_time_constant() {
        let p = JointParams {
            max_velocity_rad_s: 1e9,
            ..JointParams::default()
        };
        let mut j = JointModel::at(0.0);
        for _ in 0..5 {
            j.follow(0.01, 0.001, &p);
        }
        assert!((j.pos_rad - 0.01 * (1.0 - (-1.0f64).exp())).abs() < 1e-12);
    }

    #[test]
    fn a_far_target_is_approached_at_the_velocity_limit() {
        let p = JointParams::default();
        let mut j = JointModel::at(0.0);
        j.follow(1.0, 0.001, &p);
        assert!((j.vel_rad_s - p.max_velocity_rad_s).abs() < 1e-9);
        assert!((j.pos_rad - p.max_velocity_rad_s * 0.001).abs() < 1e-12);
    }

    #[test]
    fn braking_stops_in_v_over_a_and_travels_v2_over_2a() {
        let p = JointParams::default();
        let mut j = JointModel {
            pos_rad: 0.0,
            vel_rad_s: 1.0,
        };
        let mut steps = 0;
        while !j.brake(0.001, &p) {
            steps += 1;
        }
        assert_eq!(steps, 49); // 1 rad/s at 20 rad/s^2: 50 ms
        assert!((j.pos_rad - 1.0 / 40.0).abs() < 1e-9);
    }
}
