//! Checking the force/torque sensor's mounting against the config, from the friction a sliding
//! probe feels.
//!
//! The controller turns the sensor's reading into tool axes with the configured mounting
//! (`[kinematics] ft_sensor_rpy_deg`). If the sensor is really turned about the probe axis by
//! an angle the config does not say, the probe-axis force is still right (scans work), but the
//! lateral reading is turned: hand guiding then moves the probe off the push, and from 90 degrees
//! on the tissue's friction pushes the probe along its own motion, so that a released probe keeps
//! going (only the workspace clamp and the hand-guiding speed cap would stop it).
//!
//! Friction is a reference the rig always has: while the probe slides in contact under position
//! control (between a scan's poses, or to a `goto`), the surface drags against the motion, so the
//! force the probe exerts on the tissue points along its velocity. [`SensorAxesCheck`] averages
//! the angle between the two (weighted by the drag) over the sliding it has seen, and its
//! [`AxesVerdict`] says whether the configured mounting agrees with the friction. A lateral bias
//! of the sensor or the probe's inertia average out over moves in different directions; a
//! lubricated surface that drags too little gives no verdict (the check never refuses without
//! evidence).

use nalgebra::{UnitQuaternion, Vector2};

/// The sensor-to-tool rotation of a mounting given as roll, pitch, yaw about the tool's x, y, z
/// axes (applied in that order, fixed axes), degrees (`[kinematics] ft_sensor_rpy_deg`): a
/// reading in tool axes is `mounting(..) * reading in sensor axes`.
pub fn mounting(rpy_deg: [f64; 3]) -> UnitQuaternion<f64> {
    let [roll, pitch, yaw] = rpy_deg.map(f64::to_radians);
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

/// The mounting the friction points to: `configured_rpy_deg` turned about the probe axis so
/// that drag read `angle_rad` off the motion (counter-clockwise about region z, as in
/// [`AxesVerdict`]) would read along it. Assumes what the law holds: the probe points down the
/// region's z axis (so a turn about tool z is the opposite turn about region z), and the
/// configured mounting is wrong about the probe axis only (a roll or pitch error tilts the
/// probe-axis force and shows as a contact-force error instead). Degrees, as the config takes
/// them.
pub fn corrected_mounting(configured_rpy_deg: [f64; 3], angle_rad: f64) -> [f64; 3] {
    let turn = UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), angle_rad);
    let (roll, pitch, yaw) = (turn * mounting(configured_rpy_deg)).euler_angles();
    [roll, pitch, yaw].map(|a| {
        let deg = a.to_degrees();
        // -0.0 and 1e-14 read badly in a message.
        if deg.abs() < 1e-9 { 0.0 } else { deg }
    })
}

/// Lowest set-point speed counted as sliding, m/s: slower, Coulomb friction has not built up.
pub const MIN_SLIDING_SPEED_M_S: f64 = 0.003;
/// Sliding time the check needs before it judges, s.
pub const MIN_EVIDENCE_S: f64 = 0.5;
/// Mean drag (the norm of the averaged drag vector, in the motion's frame) below which the
/// check does not judge, N: sensor noise and bias, not friction.
pub const MIN_MEAN_DRAG_N: f64 = 0.3;
/// Largest angle between the drag and the motion that still agrees, rad (60 degrees). At 90
/// degrees friction stops braking a hand-guided probe; this keeps a margin below that.
pub const MAX_AGREEING_ANGLE_RAD: f64 = core::f64::consts::FRAC_PI_3;

/// What the sliding seen so far says about the configured mounting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AxesVerdict {
    /// Not enough sliding, or too little drag, to judge.
    Unknown,
    /// The drag runs along the motion within [`MAX_AGREEING_ANGLE_RAD`].
    Agrees {
        /// Angle from the motion to the drag, counter-clockwise about the region z axis, rad.
        angle_rad: f64,
    },
    /// The drag runs more than [`MAX_AGREEING_ANGLE_RAD`] off the motion: the sensor is mounted
    /// otherwise than the config says (about the probe axis by about this angle).
    Disagrees {
        /// Angle from the motion to the drag, counter-clockwise about the region z axis, rad.
        angle_rad: f64,
    },
}

impl AxesVerdict {
    /// True for [`AxesVerdict::Disagrees`].
    pub const fn disagrees(&self) -> bool {
        matches!(self, AxesVerdict::Disagrees { .. })
    }
}

/// Running evidence: the drag integrated along and across the motion over the sliding time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorAxesCheck {
    along_n_s: f64,
    across_n_s: f64,
    sliding_s: f64,
}

impl SensorAxesCheck {
    /// No evidence yet.
    pub const fn new() -> Self {
        Self {
            along_n_s: 0.0,
            across_n_s: 0.0,
            sliding_s: 0.0,
        }
    }

    /// One tick of `dt_s`. `drag_n`: the lateral force the probe exerts on the surface, region
    /// axes, as the configured mounting reads it. `velocity_m_s`: the probe's lateral set-point
    /// velocity. `sliding`: in contact and under position control (not hand-guided: a hand's
    /// push is no reference), with a fresh reading. Ticks that are not sliding, or slower than
    /// [`MIN_SLIDING_SPEED_M_S`], or not finite, add nothing. RT-safe.
    pub fn observe(
        &mut self,
        drag_n: Vector2<f64>,
        velocity_m_s: Vector2<f64>,
        sliding: bool,
        dt_s: f64,
    ) {
        let speed = velocity_m_s.norm();
        let usable = drag_n.iter().all(|v| v.is_finite())
            && speed.is_finite()
            && dt_s.is_finite()
            && dt_s > 0.0;
        if !sliding || !usable || speed < MIN_SLIDING_SPEED_M_S {
            return;
        }
        let dir = velocity_m_s / speed;
        self.along_n_s += drag_n.dot(&dir) * dt_s;
        self.across_n_s += dir.perp(&drag_n) * dt_s;
        self.sliding_s += dt_s;
    }

    /// Sliding time seen, s.
    pub const fn sliding_s(&self) -> f64 {
        self.sliding_s
    }

    /// The verdict on the evidence so far. RT-safe.
    pub fn verdict(&self) -> AxesVerdict {
        if self.sliding_s < MIN_EVIDENCE_S {
            return AxesVerdict::Unknown;
        }
        let mean = Vector2::new(self.along_n_s, self.across_n_s) / self.sliding_s;
        if mean.norm() < MIN_MEAN_DRAG_N {
            return AxesVerdict::Unknown;
        }
        let angle_rad = mean.y.atan2(mean.x);
        if angle_rad.abs() <= MAX_AGREEING_ANGLE_RAD {
            AxesVerdict::Agrees { angle_rad }
        } else {
            AxesVerdict::Disagrees { angle_rad }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation2, Vector3};

    const DT: f64 = 0.001;

    /// Slides for `seconds` along `dir_rad` at 10 mm/s with friction `mu_n` read through a
    /// sensor turned by `mount_error_rad`, plus a constant lateral `bias_n`.
    fn slide(
        check: &mut SensorAxesCheck,
        dir_rad: f64,
        seconds: f64,
        mu_n: f64,
        mount_error_rad: f64,
        bias_n: Vector2<f64>,
    ) {
        let v = Rotation2::new(dir_rad) * Vector2::new(0.01, 0.0);
        let drag = Rotation2::new(mount_error_rad) * (v.normalize() * mu_n) + bias_n;
        for _ in 0..(seconds / DT).round() as usize {
            check.observe(drag, v, true, DT);
        }
    }

    fn angle_deg(v: AxesVerdict) -> f64 {
        match v {
            AxesVerdict::Agrees { angle_rad } | AxesVerdict::Disagrees { angle_rad } => {
                angle_rad.to_degrees()
            }
            AxesVerdict::Unknown => f64::NAN,
        }
    }

    #[test]
    fn a_sensor_turned_a_quarter_about_the_probe_axis_reads_tool_x_on_its_minus_y() {
        let m = mounting([0.0, 0.0, 90.0]);
        // The sensor's x axis is the tool's y: a force along tool +x reads along sensor -y.
        let in_tool = m * Vector3::new(0.0, -1.0, 0.0);
        assert!((in_tool - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        let flipped = mounting([180.0, 0.0, 0.0]) * Vector3::new(0.0, 0.0, 5.0);
        assert!((flipped.z + 5.0).abs() < 1e-12, "{flipped}");
        assert_eq!(mounting([0.0; 3]), UnitQuaternion::identity());
    }

    /// What the controller reads, in region axes, for drag `drag_region` with the sensor
    /// mounted at `true_rpy` and configured as `cfg_rpy`; the probe points down (tool = a half
    /// turn about region x), as the law holds it.
    fn read_in_region(
        drag_region: Vector3<f64>,
        true_rpy: [f64; 3],
        cfg_rpy: [f64; 3],
    ) -> Vector3<f64> {
        let tool = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI);
        let sensor = mounting(true_rpy).inverse() * (tool.inverse() * drag_region);
        tool * (mounting(cfg_rpy) * sensor)
    }

    #[test]
    fn the_corrected_mounting_turns_the_read_drag_back_onto_the_motion() {
        let drag = Vector3::new(1.5, 0.0, 0.0); // sliding along region +x
        for (true_rpy, cfg_rpy) in [
            ([0.0, 0.0, 90.0], [0.0, 0.0, 0.0]),
            ([0.0, 0.0, 180.0], [0.0, 0.0, 0.0]),
            ([0.0, 0.0, -30.0], [0.0, 0.0, 60.0]),
            ([180.0, 0.0, 45.0], [180.0, 0.0, -45.0]),
        ] {
            let read = read_in_region(drag, true_rpy, cfg_rpy);
            let angle = read.y.atan2(read.x);
            let fixed = corrected_mounting(cfg_rpy, angle);
            let again = read_in_region(drag, true_rpy, fixed);
            assert!(
                (again - drag).norm() < 1e-9,
                "true {true_rpy:?}, configured {cfg_rpy:?}: corrected to {fixed:?} reads {again}"
            );
            let same = mounting(fixed).angle_to(&mounting(true_rpy));
            assert!(same < 1e-9, "{fixed:?} is not {true_rpy:?}");
        }
        assert_eq!(corrected_mounting([0.0; 3], 0.0), [0.0; 3]);
    }

    #[test]
    fn friction_along_the_motion_agrees_and_a_turned_sensor_disagrees_by_its_angle() {
        for (error_deg, disagrees) in [
            (0.0, false),
            (30.0, false),
            (-45.0, false),
            (75.0, true),
            (-90.0, true),
            (180.0, true),
        ] {
            let mut check = SensorAxesCheck::new();
            // Moves in four directions, as a scan makes them.
            for dir in [0.0_f64, 100.0, 200.0, 300.0] {
                slide(
                    &mut check,
                    dir.to_radians(),
                    0.3,
                    1.5,
                    f64::to_radians(error_deg),
                    Vector2::zeros(),
                );
            }
            let verdict = check.verdict();
            assert_eq!(
                verdict.disagrees(),
                disagrees,
                "{error_deg} deg: {verdict:?}"
            );
            let got = angle_deg(verdict);
            let wrapped = (got - error_deg + 540.0).rem_euclid(360.0) - 180.0;
            assert!(wrapped.abs() < 1e-6, "{error_deg} deg read as {got}");
        }
    }

    #[test]
    fn no_verdict_without_enough_sliding_or_drag() {
        let mut check = SensorAxesCheck::new();
        slide(&mut check, 0.0, 0.4, 1.5, 0.0, Vector2::zeros());
        assert_eq!(check.verdict(), AxesVerdict::Unknown, "0.4 s is too little");
        slide(&mut check, 0.0, 0.2, 1.5, 0.0, Vector2::zeros());
        assert!(matches!(check.verdict(), AxesVerdict::Agrees { .. }));

        // A lubricated surface: 0.1 N of drag is not told from noise.
        let mut slick = SensorAxesCheck::new();
        slide(
            &mut slick,
            0.5,
            2.0,
            0.1,
            core::f64::consts::PI,
            Vector2::zeros(),
        );
        assert_eq!(slick.verdict(), AxesVerdict::Unknown);
    }

    #[test]
    fn resting_held_guided_or_unusable_ticks_add_nothing() {
        let mut check = SensorAxesCheck::new();
        let drag = Vector2::new(-1.5, 0.0);
        for _ in 0..2000 {
            check.observe(drag, Vector2::new(0.002, 0.0), true, DT); // too slow
            check.observe(drag, Vector2::new(0.01, 0.0), false, DT); // not sliding
            check.observe(
                Vector2::new(f64::NAN, 0.0),
                Vector2::new(0.01, 0.0),
                true,
                DT,
            );
            check.observe(drag, Vector2::new(f64::NAN, 0.0), true, DT);
            check.observe(drag, Vector2::new(0.01, 0.0), true, f64::NAN);
        }
        assert_eq!(check.sliding_s(), 0.0);
        assert_eq!(check.verdict(), AxesVerdict::Unknown);
    }

    #[test]
    fn a_lateral_bias_averages_out_over_moves_both_ways() {
        let mut check = SensorAxesCheck::new();
        let bias = Vector2::new(0.0, 1.0); // as large as two thirds of the friction
        slide(&mut check, 0.0, 0.5, 1.5, 0.0, bias);
        slide(&mut check, core::f64::consts::PI, 0.5, 1.5, 0.0, bias);
        let angle = angle_deg(check.verdict());
        assert!(angle.abs() < 1e-9, "{angle}");
    }
}
