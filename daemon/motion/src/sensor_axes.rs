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
//! force the probe exerts on the tissue points along its velocity. [`SensorAxesCheck`] fits the
//! drag it reads to a bias plus the friction turned by an angle (least squares over the sliding
//! it has seen), and its [`AxesVerdict`] says whether the configured mounting agrees with the
//! friction. A lateral bias (a sloped surface, a slightly tilted sensor, drift since the tare)
//! is told from friction only on slides in more than one direction: slides all one way give no
//! verdict, whatever they read. A lubricated surface that drags too little gives none either.
//! Only a turn about the probe axis is checked: a roll or pitch error of the config shows as a
//! lateral bias and a lower (or negative) probe-axis force, not as an angle.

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
/// probe-axis force into a lateral bias, which this cannot see). Degrees, as the config takes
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
/// Length of each slide (from rest, or after a turn of more than 45 degrees) left out, m: on
/// compliant tissue the probe first drags the surface along with it, and the force then follows
/// the displacement since it stuck, not the velocity.
pub const SKIPPED_START_M: f64 = 0.003;
/// Sliding time the check needs before it judges, s.
pub const MIN_EVIDENCE_S: f64 = 1.0;
/// How varied the directions of the sliding must be before the check judges: 1 - |mean
/// direction|^2 (0 for slides all one way, 1 for slides evenly both ways or round a square).
/// A lateral bias (a sloped surface, a tilted sensor, drift since the tare) cannot be told
/// from friction on slides one way: it is fitted together with the friction, which needs slides
/// in more than one direction.
pub const MIN_DIRECTION_SPREAD: f64 = 0.5;
/// Friction (the fitted drag along the motion, bias removed) below which the check does not
/// judge, N: sensor noise, not friction.
pub const MIN_FRICTION_N: f64 = 0.3;
/// Largest angle between the drag and the motion that still agrees, rad (60 degrees). At 90
/// degrees friction stops braking a hand-guided probe; this keeps a margin below that.
pub const MAX_AGREEING_ANGLE_RAD: f64 = core::f64::consts::FRAC_PI_3;

/// What the sliding seen so far says about the configured mounting. Once judged, the verdict
/// never goes back to `Unknown`, and `Disagrees` is kept (until the controller restarts with
/// a corrected config): a later stretch of agreeing evidence does not make a turned sensor safe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AxesVerdict {
    /// Not enough sliding, too little friction, or slides in too few directions to judge.
    Unknown,
    /// The drag runs along the motion within [`MAX_AGREEING_ANGLE_RAD`].
    Agrees {
        /// Angle from the motion to the drag, counter-clockwise about the region z axis, rad.
        angle_rad: f64,
    },
    /// The drag runs more than [`MAX_AGREEING_ANGLE_RAD`] off the motion: the sensor is turned
    /// from the configured mounting (about the probe axis by about this angle).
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

    /// True for [`AxesVerdict::Agrees`].
    pub const fn agrees(&self) -> bool {
        matches!(self, AxesVerdict::Agrees { .. })
    }
}

/// The drag model fitted to the sliding: drag = bias + friction * (the motion's direction
/// turned by `angle_rad`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxesFit {
    /// Angle from the motion to the friction, counter-clockwise about region z, rad.
    pub angle_rad: f64,
    /// Friction, N.
    pub friction_n: f64,
    /// Lateral drag that does not turn with the motion (region axes), N.
    pub bias_n: Vector2<f64>,
}

/// Running evidence (time integrals over the sliding ticks) and the verdict.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorAxesCheck {
    sliding_s: f64,
    /// Motion direction, integrated.
    dir_s: Vector2<f64>,
    /// Drag, integrated.
    drag_n_s: Vector2<f64>,
    /// Drag along and across (counter-clockwise of) the motion, integrated.
    along_n_s: f64,
    across_n_s: f64,
    verdict: AxesVerdict,
    /// The latest fit there was.
    last_fit: Option<AxesFit>,
    /// The current slide: its starting direction (zero between slides) and its length so far.
    run_dir: Vector2<f64>,
    run_m: f64,
}

impl Default for SensorAxesCheck {
    fn default() -> Self {
        Self::new()
    }
}

impl SensorAxesCheck {
    /// No evidence yet.
    pub const fn new() -> Self {
        Self {
            sliding_s: 0.0,
            dir_s: Vector2::new(0.0, 0.0),
            drag_n_s: Vector2::new(0.0, 0.0),
            along_n_s: 0.0,
            across_n_s: 0.0,
            verdict: AxesVerdict::Unknown,
            last_fit: None,
            run_dir: Vector2::new(0.0, 0.0),
            run_m: 0.0,
        }
    }

    /// One tick of `dt_s`; returns the verdict after it. `drag_n`: the lateral force the probe
    /// exerts on the surface, region axes, as the configured mounting reads it. `velocity_m_s`:
    /// the probe's lateral set-point velocity. `sliding`: in contact and under position control
    /// (not hand-guided: a hand's push is no reference). Ticks that are not sliding, or slower
    /// than [`MIN_SLIDING_SPEED_M_S`], end the slide; a tick whose reading is missing (pass
    /// NaN) or not finite adds nothing but does not end it. RT-safe.
    pub fn observe(
        &mut self,
        drag_n: Vector2<f64>,
        velocity_m_s: Vector2<f64>,
        sliding: bool,
        dt_s: f64,
    ) -> AxesVerdict {
        let speed = velocity_m_s.norm();
        let moving = speed.is_finite() && dt_s.is_finite() && dt_s > 0.0;
        if !sliding || !moving || speed < MIN_SLIDING_SPEED_M_S {
            self.run_dir = Vector2::zeros();
            return self.verdict;
        }
        let dir = velocity_m_s / speed;
        if dir.dot(&self.run_dir) < core::f64::consts::FRAC_1_SQRT_2 {
            self.run_dir = dir;
            self.run_m = 0.0;
        }
        self.run_m += speed * dt_s;
        // A tick without a usable reading (a frame late) is left out, not the slide.
        if self.run_m < SKIPPED_START_M || !drag_n.iter().all(|v| v.is_finite()) {
            return self.verdict;
        }
        self.sliding_s += dt_s;
        self.dir_s += dir * dt_s;
        self.drag_n_s += drag_n * dt_s;
        self.along_n_s += drag_n.dot(&dir) * dt_s;
        self.across_n_s += dir.perp(&drag_n) * dt_s;
        if let Some(fit) = self.fit() {
            self.last_fit = Some(fit);
            let judged = if fit.angle_rad.abs() <= MAX_AGREEING_ANGLE_RAD {
                AxesVerdict::Agrees {
                    angle_rad: fit.angle_rad,
                }
            } else {
                AxesVerdict::Disagrees {
                    angle_rad: fit.angle_rad,
                }
            };
            // A disagreement is kept; an agreement follows the evidence.
            if !self.verdict.disagrees() {
                self.verdict = judged;
            }
        }
        self.verdict
    }

    /// Forgets the evidence (after a tare: the bias has changed) and keeps the verdict: a
    /// tare does not turn the sensor, and a disagreement stays. RT-safe.
    pub fn restart_evidence(&mut self) {
        *self = Self {
            verdict: self.verdict,
            ..Self::new()
        };
    }

    /// Sliding time seen, s.
    pub const fn sliding_s(&self) -> f64 {
        self.sliding_s
    }

    /// The latest fit there was (the evidence may since have become one-sided). RT-safe.
    pub const fn last_fit(&self) -> Option<AxesFit> {
        self.last_fit
    }

    /// The verdict so far. RT-safe.
    pub const fn verdict(&self) -> AxesVerdict {
        self.verdict
    }

    /// The least-squares fit of drag = bias + R(angle) * friction * direction to the sliding
    /// seen, once there is enough of it in varied enough directions with enough friction.
    /// Closed form: with m the mean direction, D the mean drag and a, c the mean drag along and
    /// across the motion, friction * (cos, sin)(angle) = (a - m.D, c - m x D) / (1 - |m|^2) and
    /// bias = D - R(angle) * friction * m. RT-safe.
    pub fn fit(&self) -> Option<AxesFit> {
        if self.sliding_s < MIN_EVIDENCE_S {
            return None;
        }
        let t = self.sliding_s;
        let m = self.dir_s / t;
        let d = self.drag_n_s / t;
        let spread = 1.0 - m.norm_squared();
        if spread < MIN_DIRECTION_SPREAD {
            return None;
        }
        let along = (self.along_n_s / t - m.dot(&d)) / spread;
        let across = (self.across_n_s / t - m.perp(&d)) / spread;
        let friction_n = along.hypot(across);
        if friction_n < MIN_FRICTION_N {
            return None;
        }
        let turned_m = Vector2::new(along * m.x - across * m.y, along * m.y + across * m.x);
        Some(AxesFit {
            angle_rad: across.atan2(along),
            friction_n,
            bias_n: d - turned_m,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation2, Vector3};

    const DT: f64 = 0.001;

    /// Slides for `seconds` along `dir_deg` at 10 mm/s with friction `mu_n` read through a
    /// sensor turned by `mount_error_deg`, plus a constant lateral `bias_n`; returns the last
    /// verdict.
    fn slide(
        check: &mut SensorAxesCheck,
        dir_deg: f64,
        seconds: f64,
        mu_n: f64,
        mount_error_deg: f64,
        bias_n: Vector2<f64>,
    ) -> AxesVerdict {
        let v = Rotation2::new(dir_deg.to_radians()) * Vector2::new(0.01, 0.0);
        let drag = Rotation2::new(mount_error_deg.to_radians()) * (v.normalize() * mu_n) + bias_n;
        let mut verdict = check.verdict();
        for _ in 0..(seconds / DT).round() as usize {
            verdict = check.observe(drag, v, true, DT);
        }
        verdict
    }

    /// Round a square: four slides of 0.7 s (0.4 s after the skipped start), a quarter turn
    /// apart, starting along `first_deg`.
    fn square(
        check: &mut SensorAxesCheck,
        first_deg: f64,
        mu_n: f64,
        error_deg: f64,
        bias_n: Vector2<f64>,
    ) -> AxesVerdict {
        let mut v = AxesVerdict::Unknown;
        for k in 0..4 {
            v = slide(
                check,
                first_deg + 90.0 * f64::from(k),
                0.7,
                mu_n,
                error_deg,
                bias_n,
            );
        }
        v
    }

    fn angle_deg(v: AxesVerdict) -> f64 {
        match v {
            AxesVerdict::Agrees { angle_rad } | AxesVerdict::Disagrees { angle_rad } => {
                angle_rad.to_degrees()
            }
            AxesVerdict::Unknown => f64::NAN,
        }
    }

    fn wrapped_deg(a: f64) -> f64 {
        (a + 540.0).rem_euclid(360.0) - 180.0
    }

    #[test]
    fn the_mounting_is_roll_then_pitch_then_yaw_about_the_fixed_tool_axes() {
        let (r, p, y) = (10.0_f64, -20.0_f64, 30.0_f64);
        let explicit = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), y.to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), p.to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r.to_radians());
        assert!(mounting([r, p, y]).angle_to(&explicit) < 1e-12);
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
    fn friction_along_the_motion_agrees_and_a_turned_sensor_disagrees_by_its_angle_bias_or_not() {
        for bias in [Vector2::zeros(), Vector2::new(0.7, -0.4)] {
            for (error_deg, disagrees) in [
                (0.0, false),
                (30.0, false),
                (-45.0, false),
                (75.0, true),
                (-90.0, true),
                (180.0, true),
            ] {
                let mut check = SensorAxesCheck::new();
                let verdict = square(&mut check, 20.0, 1.5, error_deg, bias);
                assert_eq!(
                    verdict.disagrees(),
                    disagrees,
                    "{error_deg} deg: {verdict:?}"
                );
                let got = angle_deg(verdict);
                assert!(
                    wrapped_deg(got - error_deg).abs() < 1e-6,
                    "{error_deg} deg read as {got} with bias {bias}"
                );
                let fit = check.fit().unwrap();
                assert!((fit.friction_n - 1.5).abs() < 1e-9, "{fit:?}");
                assert!((fit.bias_n - bias).norm() < 1e-9, "{fit:?}");
            }
        }
    }

    #[test]
    fn slides_one_way_never_judge_so_a_bias_against_them_is_not_taken_for_a_turned_sensor() {
        // A sloped pad pulls the probe back by 1 N against a 0.4 N friction: read one way,
        // that is drag at 180 degrees. One-way slides give no verdict...
        let mut check = SensorAxesCheck::new();
        let bias = Vector2::new(-1.0, 0.0);
        assert_eq!(
            slide(&mut check, 0.0, 5.0, 0.4, 0.0, bias),
            AxesVerdict::Unknown
        );
        // ... the way back separates the two: friction along the motion, the bias fitted.
        let verdict = slide(&mut check, 180.0, 5.0, 0.4, 0.0, bias);
        assert!(
            verdict.agrees() && angle_deg(verdict).abs() < 1e-6,
            "{verdict:?}"
        );
        assert!((check.fit().unwrap().bias_n - bias).norm() < 1e-9);
    }

    #[test]
    fn no_verdict_without_enough_sliding_or_friction() {
        // 10 mm/s: the first 0.3 s of each slide are skipped.
        let mut check = SensorAxesCheck::new();
        assert_eq!(
            slide(&mut check, 0.0, 0.75, 1.5, 0.0, Vector2::zeros()),
            AxesVerdict::Unknown
        );
        assert_eq!(
            slide(&mut check, 180.0, 0.75, 1.5, 0.0, Vector2::zeros()),
            AxesVerdict::Unknown,
            "0.9 s is too little"
        );
        assert!(slide(&mut check, 90.0, 0.5, 1.5, 0.0, Vector2::zeros()).agrees());

        // A lubricated surface: 0.1 N of friction is not told from noise.
        let mut slick = SensorAxesCheck::new();
        let v = square(&mut slick, 0.0, 0.1, 180.0, Vector2::zeros());
        assert_eq!(v, AxesVerdict::Unknown);
    }

    #[test]
    fn a_disagreement_is_kept_and_a_verdict_never_goes_back_to_unknown() {
        let mut check = SensorAxesCheck::new();
        assert!(square(&mut check, 0.0, 1.5, 120.0, Vector2::zeros()).disagrees());
        // Much more agreeing evidence later: still refused.
        for _ in 0..10 {
            square(&mut check, 0.0, 1.5, 0.0, Vector2::zeros());
        }
        assert!(check.verdict().disagrees(), "{:?}", check.verdict());

        let mut check = SensorAxesCheck::new();
        assert!(square(&mut check, 0.0, 1.5, 0.0, Vector2::zeros()).agrees());
        // Then a long one-way slide makes the fit unavailable: the verdict stays.
        slide(&mut check, 0.0, 20.0, 1.5, 0.0, Vector2::zeros());
        assert!(check.fit().is_none());
        assert!(check.verdict().agrees());
    }

    #[test]
    fn the_start_of_each_slide_is_left_out_so_a_stuck_surface_is_not_taken_for_a_turn() {
        // Each slide starts with 2.9 mm where the stuck surface pulls back across the motion
        // (here: at 120 degrees), then slides with friction along it.
        let mut check = SensorAxesCheck::new();
        let stuck = |check: &mut SensorAxesCheck, dir_deg: f64| {
            let v = Rotation2::new(f64::to_radians(dir_deg)) * Vector2::new(0.01, 0.0);
            let pull = Rotation2::new(f64::to_radians(120.0)) * v.normalize() * 3.0;
            for _ in 0..290 {
                check.observe(pull, v, true, DT);
            }
            slide(check, dir_deg, 0.5, 1.5, 0.0, Vector2::zeros());
        };
        for k in 0..4 {
            stuck(&mut check, 90.0 * f64::from(k));
            // Between slides the probe rests: the next one starts afresh.
            check.observe(Vector2::zeros(), Vector2::zeros(), true, DT);
        }
        let v = check.verdict();
        assert!(v.agrees() && angle_deg(v).abs() < 1e-6, "{v:?}");
    }

    #[test]
    fn a_reading_a_frame_late_leaves_its_tick_out_not_the_slide() {
        // Every third tick has no fresh reading, as a busy bus gives them.
        let mut check = SensorAxesCheck::new();
        for k in 0..4 {
            let v = Rotation2::new(f64::to_radians(90.0 * f64::from(k))) * Vector2::new(0.01, 0.0);
            for t in 0..700 {
                let drag = if t % 3 == 2 {
                    Vector2::repeat(f64::NAN)
                } else {
                    v.normalize() * 1.5
                };
                check.observe(drag, v, true, DT);
            }
        }
        let v = check.verdict();
        assert!(v.agrees() && angle_deg(v).abs() < 1e-6, "{v:?}");
    }

    #[test]
    fn restarting_the_evidence_keeps_the_verdict_and_forgets_the_bias() {
        let mut check = SensorAxesCheck::new();
        square(&mut check, 0.0, 1.5, 0.0, Vector2::new(2.0, 0.0));
        assert!(check.verdict().agrees());
        check.restart_evidence();
        assert!(check.verdict().agrees());
        assert_eq!((check.sliding_s(), check.last_fit()), (0.0, None));
        let mut turned = SensorAxesCheck::new();
        square(&mut turned, 0.0, 1.5, 180.0, Vector2::zeros());
        turned.restart_evidence();
        assert!(turned.verdict().disagrees());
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
        assert_eq!(check.fit(), None);
    }
}
