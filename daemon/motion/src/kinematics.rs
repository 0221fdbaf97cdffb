//! Serial-arm kinematics: standard Denavit-Hartenberg forward kinematics, the geometric Jacobian,
//! damped least-squares differential IK with joint-limit clamping, and an iterative full-pose IK.
//!
//! This module owns the arm's geometry ([`Arm`]) and nothing else: no timing, no safety policy.
//! All lengths are metres, all angles radians, all poses are base frame -> tool frame (the probe
//! tip, tool z along the probe axis). Everything is fixed-size (six joints) so that the per-tick
//! functions never allocate.

use nalgebra::{
    Isometry3, Matrix6, SMatrix, SVector, Translation3, UnitQuaternion, Vector3, Vector6,
};

/// Number of joints of the arm. Fixed at six: every arm this product drives is a 6-axis arm, and
/// a constant keeps all matrices on the stack.
pub const JOINTS: usize = 6;

/// Joint positions (rad) or joint increments (rad), one entry per joint, base to flange.
pub type JointVector = SVector<f64, JOINTS>;

/// Geometric Jacobian: rows 0..3 linear velocity (m/s), rows 3..6 angular velocity (rad/s), both in
/// the base frame; one column per joint (per rad/s of that joint).
pub type Jacobian = Matrix6<f64>;

/// Cartesian twist in the base frame: linear part (m or m/s) first, then angular part (rad or
/// rad/s).
pub type Twist = Vector6<f64>;

/// One row of a standard (distal) DH table: `T = Rz(theta + theta_offset) Tz(d) Tx(a) Rx(alpha)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhJoint {
    /// Link offset along the previous z axis, metres.
    pub d_m: f64,
    /// Link length along the new x axis, metres.
    pub a_m: f64,
    /// Link twist about the new x axis, radians.
    pub alpha_rad: f64,
    /// Constant added to the joint angle before applying the row, radians (zero on UR arms).
    pub theta_offset_rad: f64,
}

impl DhJoint {
    /// A DH row from its four parameters (metres, metres, radians, radians).
    pub const fn new(d_m: f64, a_m: f64, alpha_rad: f64, theta_offset_rad: f64) -> Self {
        Self {
            d_m,
            a_m,
            alpha_rad,
            theta_offset_rad,
        }
    }

    /// Transform from this joint's parent frame to its own frame at joint angle `q_rad`.
    /// RT-safe.
    pub fn transform(&self, q_rad: f64) -> Isometry3<f64> {
        let theta = q_rad + self.theta_offset_rad;
        // Rz(theta) Tz(d) Tx(a) Rx(alpha) = translation (a cos, a sin, d) with rotation Rz Rx.
        let translation =
            Translation3::new(self.a_m * theta.cos(), self.a_m * theta.sin(), self.d_m);
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha_rad);
        Isometry3::from_parts(translation, rotation)
    }
}

/// Position limits of one joint, radians; `min_rad <= max_rad`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimit {
    /// Lowest allowed joint position, radians.
    pub min_rad: f64,
    /// Highest allowed joint position, radians.
    pub max_rad: f64,
}

impl JointLimit {
    /// Limits from the lowest and highest allowed positions, radians.
    pub const fn new(min_rad: f64, max_rad: f64) -> Self {
        Self { min_rad, max_rad }
    }
}

/// Which joints a clamp moved back inside their limits: bit `i` set means joint `i` was clamped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClampReport(pub u8);

impl ClampReport {
    /// True when at least one joint was clamped.
    pub const fn any(self) -> bool {
        self.0 != 0
    }

    /// True when joint `joint` (0-based) was clamped.
    pub const fn is_clamped(self, joint: usize) -> bool {
        joint < JOINTS && self.0 & (1 << joint) != 0
    }
}

/// Result of one differential IK step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiffIkStep {
    /// Next joint positions, inside the joint limits, radians.
    pub q_rad: JointVector,
    /// Joints whose unclamped next position was outside its limits.
    pub clamped: ClampReport,
}

/// Parameters of the iterative pose IK ([`Arm::solve_ik`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkParams {
    /// Damping `lambda` of the least-squares step, in the Jacobian's units (metres, roughly): it
    /// trades accuracy near singularities for bounded joint steps.
    pub damping: f64,
    /// Most iterations before giving up; bounds the run time of a solve.
    pub max_iterations: u32,
    /// Position error accepted as converged, metres.
    pub pos_tolerance_m: f64,
    /// Orientation error (rotation angle) accepted as converged, radians.
    pub rot_tolerance_rad: f64,
    /// Largest joint change per iteration (infinity norm), radians; keeps the linearisation valid.
    pub max_step_rad: f64,
}

impl IkParams {
    /// Parameters from their values (see the field docs for units).
    pub const fn new(
        damping: f64,
        max_iterations: u32,
        pos_tolerance_m: f64,
        rot_tolerance_rad: f64,
        max_step_rad: f64,
    ) -> Self {
        Self {
            damping,
            max_iterations,
            pos_tolerance_m,
            rot_tolerance_rad,
            max_step_rad,
        }
    }
}

/// A converged IK solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// Joint positions reaching the target within tolerance, radians.
    pub q_rad: JointVector,
    /// Iterations used.
    pub iterations: u32,
    /// Remaining position error, metres.
    pub pos_error_m: f64,
    /// Remaining orientation error, radians.
    pub rot_error_rad: f64,
}

/// Why an IK step or solve failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    /// An input (target, seed or twist) or an intermediate value was NaN or infinite.
    #[error("non-finite value in IK input or iteration")]
    NonFinite,
    /// `J J^T + lambda^2 I` was not positive definite (only possible with zero damping).
    #[error("damped normal matrix is singular")]
    Singular,
    /// The iteration budget ran out before reaching the tolerances.
    #[error(
        "IK did not converge in {iterations} iterations (pos {pos_error_m} m, rot {rot_error_rad} rad)"
    )]
    NotConverged {
        /// Iterations used.
        iterations: u32,
        /// Position error at the end, metres.
        pos_error_m: f64,
        /// Orientation error at the end, radians.
        rot_error_rad: f64,
    },
}

/// A 6-joint serial arm: DH table, joint limits and the fixed flange-to-tool transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arm {
    /// DH rows, base to flange.
    pub dh: [DhJoint; JOINTS],
    /// Joint position limits, base to flange.
    pub limits: [JointLimit; JOINTS],
    /// Fixed transform from the flange frame to the tool (probe tip) frame.
    pub flange_to_tool: Isometry3<f64>,
}

impl Arm {
    /// An arm whose tool frame is the flange frame shifted `probe_offset_m` metres along flange z
    /// (a straight probe mounted on the flange axis).
    pub fn new(dh: [DhJoint; JOINTS], limits: [JointLimit; JOINTS], probe_offset_m: f64) -> Self {
        Self::with_tool(dh, limits, Isometry3::translation(0.0, 0.0, probe_offset_m))
    }

    /// An arm with an arbitrary fixed flange-to-tool transform.
    pub fn with_tool(
        dh: [DhJoint; JOINTS],
        limits: [JointLimit; JOINTS],
        flange_to_tool: Isometry3<f64>,
    ) -> Self {
        Self {
            dh,
            limits,
            flange_to_tool,
        }
    }

    /// A UR5e from Universal Robots' published DH table, joint limits +-2 pi (the UR5e's
    /// +-360 degrees), probe tip `probe_offset_m` metres along flange z.
    pub fn ur5e(probe_offset_m: f64) -> Self {
        use core::f64::consts::{FRAC_PI_2, TAU};
        let d = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996];
        let a = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0];
        let alpha = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];
        let dh = core::array::from_fn(|i| DhJoint::new(d[i], a[i], alpha[i], 0.0));
        Self::new(dh, [JointLimit::new(-TAU, TAU); JOINTS], probe_offset_m)
    }

    /// Base-to-frame transforms of every DH frame: entry 0 is the base itself, entry `i` the frame
    /// after joint `i` (entry 6 is the flange). RT-safe.
    pub fn frames(&self, q_rad: &JointVector) -> [Isometry3<f64>; JOINTS + 1] {
        let mut frames = [Isometry3::identity(); JOINTS + 1];
        for i in 0..JOINTS {
            frames[i + 1] = frames[i] * self.dh[i].transform(q_rad[i]);
        }
        frames
    }

    /// Base-to-flange pose. RT-safe.
    pub fn flange_pose(&self, q_rad: &JointVector) -> Isometry3<f64> {
        self.frames(q_rad)[JOINTS]
    }

    /// Base-to-tool (probe tip) pose. RT-safe.
    pub fn forward(&self, q_rad: &JointVector) -> Isometry3<f64> {
        self.flange_pose(q_rad) * self.flange_to_tool
    }

    /// Geometric Jacobian of the tool point in the base frame (linear rows, then angular rows).
    /// Column `i` is `[z_i x (p_tool - o_i); z_i]` with `z_i`, `o_i` the axis and origin of the
    /// frame joint `i` rotates about. RT-safe.
    pub fn jacobian(&self, q_rad: &JointVector) -> Jacobian {
        let frames = self.frames(q_rad);
        let p_tool = (frames[JOINTS] * self.flange_to_tool).translation.vector;
        let mut jac = Jacobian::zeros();
        for (i, frame) in frames.iter().take(JOINTS).enumerate() {
            let z = frame.rotation * Vector3::z();
            let linear = z.cross(&(p_tool - frame.translation.vector));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        jac
    }

    /// Clamps `q_rad` into the joint limits and reports which joints moved. RT-safe.
    pub fn clamp_to_limits(&self, q_rad: &JointVector) -> (JointVector, ClampReport) {
        let mut out = *q_rad;
        let mut mask = 0u8;
        for (i, limit) in self.limits.iter().enumerate() {
            let clamped = out[i].clamp(limit.min_rad, limit.max_rad);
            if clamped != out[i] {
                mask |= 1 << i;
            }
            out[i] = clamped;
        }
        (out, ClampReport(mask))
    }

    /// One damped least-squares step: `dq = J^T (J J^T + lambda^2 I)^-1 twist` at `q_rad`, then
    /// `q + dq` clamped into the joint limits. `twist` is the wanted tool displacement over the
    /// step (metres, radians; base frame). RT-safe.
    pub fn dls_step(
        &self,
        q_rad: &JointVector,
        twist: &Twist,
        damping: f64,
    ) -> Result<DiffIkStep, IkError> {
        let dq = dls_increment(&self.jacobian(q_rad), twist, damping)?;
        let (q_next, clamped) = self.clamp_to_limits(&(q_rad + dq));
        Ok(DiffIkStep {
            q_rad: q_next,
            clamped,
        })
    }

    /// Iterative pose IK from `seed_rad`: repeated damped least-squares steps on the pose error
    /// until the position and orientation tolerances hold. Bounded by `params.max_iterations`, so
    /// it is RT-safe (no allocation) but its run time scales with that bound.
    pub fn solve_ik(
        &self,
        target: &Isometry3<f64>,
        seed_rad: &JointVector,
        params: &IkParams,
    ) -> Result<IkSolution, IkError> {
        if !pose_is_finite(target) || !seed_rad.iter().all(|v| v.is_finite()) {
            return Err(IkError::NonFinite);
        }
        let (mut q, _) = self.clamp_to_limits(seed_rad);
        let mut pos_err = f64::INFINITY;
        let mut rot_err = f64::INFINITY;
        for iteration in 0..=params.max_iterations {
            let error = pose_error(target, &self.forward(&q));
            pos_err = error.fixed_rows::<3>(0).norm();
            rot_err = error.fixed_rows::<3>(3).norm();
            if !(pos_err.is_finite() && rot_err.is_finite()) {
                return Err(IkError::NonFinite);
            }
            if pos_err <= params.pos_tolerance_m && rot_err <= params.rot_tolerance_rad {
                return Ok(IkSolution {
                    q_rad: q,
                    iterations: iteration,
                    pos_error_m: pos_err,
                    rot_error_rad: rot_err,
                });
            }
            if iteration == params.max_iterations {
                break;
            }
            let mut dq = dls_increment(&self.jacobian(&q), &error, params.damping)?;
            let largest = dq.amax();
            if largest > params.max_step_rad {
                dq *= params.max_step_rad / largest;
            }
            q = self.clamp_to_limits(&(q + dq)).0;
        }
        Err(IkError::NotConverged {
            iterations: params.max_iterations,
            pos_error_m: pos_err,
            rot_error_rad: rot_err,
        })
    }
}

/// `dq = J^T (J J^T + lambda^2 I)^-1 twist`, solved with a Cholesky factorisation (the damped
/// normal matrix is symmetric positive definite for `lambda > 0`). RT-safe.
pub fn dls_increment(jac: &Jacobian, twist: &Twist, damping: f64) -> Result<JointVector, IkError> {
    if !twist.iter().all(|v| v.is_finite()) || !damping.is_finite() {
        return Err(IkError::NonFinite);
    }
    let normal: SMatrix<f64, 6, 6> =
        jac * jac.transpose() + Matrix6::identity() * (damping * damping);
    let chol = normal.cholesky().ok_or(IkError::Singular)?;
    let dq = jac.transpose() * chol.solve(twist);
    if dq.iter().all(|v| v.is_finite()) {
        Ok(dq)
    } else {
        Err(IkError::NonFinite)
    }
}

/// Pose error `target - current` as a base-frame twist: position difference (m), then the rotation
/// vector of `R_target R_current^T` (rad). RT-safe.
pub fn pose_error(target: &Isometry3<f64>, current: &Isometry3<f64>) -> Twist {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Twist::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

fn pose_is_finite(pose: &Isometry3<f64>) -> bool {
    pose.translation.vector.iter().all(|v| v.is_finite())
        && pose.rotation.coords.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::{FRAC_PI_2, PI};
    use proptest::prelude::*;

    const PROBE_M: f64 = 0.15;

    fn ik_params() -> IkParams {
        IkParams::new(1e-3, 200, 1e-9, 1e-9, 0.2)
    }

    #[test]
    fn ur5e_zero_pose_matches_hand_computed_dh_chain() {
        // All joints zero, standard DH, UR5e table:
        //   frame 1: up d1 = 0.1625, Rx(pi/2) -> x1 = x0, y1 = z0, z1 = -y0
        //   frames 2, 3: along x1 by a2 + a3 = -0.425 - 0.3922 = -0.8172
        //   frame 4: along z3 = -y0 by d4 = 0.1333 -> y = -0.1333; Rx(pi/2) -> z4 = -z0
        //   frame 5: along z4 = -z0 by d5 = 0.0997 -> z = 0.1625 - 0.0997 = 0.0628;
        //            Rx(-pi/2) -> z5 = -y0
        //   frame 6 (flange): along z5 = -y0 by d6 = 0.0996 -> y = -0.2329
        // Flange at (-0.8172, -0.2329, 0.0628), axes x = x0, y = z0, z = -y0; the probe tip lies
        // a further 0.15 m along -y0.
        let arm = Arm::ur5e(PROBE_M);
        let q = JointVector::zeros();
        let flange = arm.flange_pose(&q);
        let expect = Vector3::new(-0.8172, -0.2329, 0.0628);
        assert!((flange.translation.vector - expect).norm() < 1e-12);
        let tool = arm.forward(&q);
        let expect_tool = Vector3::new(-0.8172, -0.2329 - PROBE_M, 0.0628);
        assert!((tool.translation.vector - expect_tool).norm() < 1e-12);
        let r = tool.rotation.to_rotation_matrix();
        assert!((r * Vector3::x() - Vector3::x()).norm() < 1e-12);
        assert!((r * Vector3::y() - Vector3::z()).norm() < 1e-12);
        assert!((r * Vector3::z() + Vector3::y()).norm() < 1e-12);
    }

    #[test]
    fn ur5e_upright_pose_points_the_arm_straight_up() {
        // q2 = q4 = -pi/2 stands the upper arm, forearm and wrist straight up: x = 0, the
        // lengths add up along z (0.1625 + 0.425 + 0.3922 + 0.0997 = 1.0794) and the wrist
        // offsets along -y (d4 + d6 = 0.2329).
        let arm = Arm::ur5e(0.0);
        let q = JointVector::from_column_slice(&[0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0]);
        let p = arm.flange_pose(&q).translation.vector;
        assert!(
            (p - Vector3::new(0.0, -0.2329, 1.0794)).norm() < 1e-12,
            "{p}"
        );
    }

    fn finite_difference_jacobian(arm: &Arm, q: &JointVector) -> Jacobian {
        let h = 1e-6;
        let mut jac = Jacobian::zeros();
        for i in 0..JOINTS {
            let mut qp = *q;
            let mut qm = *q;
            qp[i] += h;
            qm[i] -= h;
            let col = pose_error(&arm.forward(&qp), &arm.forward(&qm)) / (2.0 * h);
            jac.set_column(i, &col);
        }
        jac
    }

    #[test]
    fn jacobian_matches_finite_differences_of_forward_kinematics() {
        let arm = Arm::ur5e(PROBE_M);
        let q = JointVector::from_column_slice(&[0.3, -1.2, 1.5, -1.9, -1.57, 0.4]);
        let diff = arm.jacobian(&q) - finite_difference_jacobian(&arm, &q);
        assert!(diff.amax() < 1e-7, "max diff {}", diff.amax());
    }

    proptest! {
        #[test]
        fn jacobian_matches_finite_differences_anywhere(
            q in proptest::array::uniform6(-PI..PI)
        ) {
            let arm = Arm::ur5e(PROBE_M);
            let q = JointVector::from_column_slice(&q);
            let diff = arm.jacobian(&q) - finite_difference_jacobian(&arm, &q);
            prop_assert!(diff.amax() < 1e-6, "max diff {}", diff.amax());
        }
    }

    #[test]
    fn ik_round_trip_recovers_pose_from_nearby_seed() {
        let arm = Arm::ur5e(PROBE_M);
        let q_true = JointVector::from_column_slice(&[0.2, -1.3, 1.6, -1.9, -1.45, 0.3]);
        let target = arm.forward(&q_true);
        let seed = q_true + JointVector::from_column_slice(&[0.1, -0.08, 0.1, 0.05, -0.1, 0.1]);
        let sol = arm
            .solve_ik(&target, &seed, &ik_params())
            .expect("converges");
        let err = pose_error(&target, &arm.forward(&sol.q_rad));
        assert!(err.fixed_rows::<3>(0).norm() < 1e-6);
        assert!(err.fixed_rows::<3>(3).norm() < 1e-6);
        assert!(sol.iterations < 50, "took {} iterations", sol.iterations);
    }

    #[test]
    fn ik_reaches_a_probe_pose_pointing_straight_down() {
        // The scan pose: tool z along -base z, a little off the seed's tool position.
        let arm = Arm::ur5e(PROBE_M);
        let seed = JointVector::from_column_slice(&[0.0, -1.6, 1.6, -1.55, -1.55, 0.0]);
        let start = arm.forward(&seed);
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
        let target = Isometry3::from_parts(
            Translation3::from(start.translation.vector + Vector3::new(0.03, -0.02, -0.05)),
            down,
        );
        let sol = arm
            .solve_ik(&target, &seed, &ik_params())
            .expect("converges");
        let reached = arm.forward(&sol.q_rad);
        assert!((reached.translation.vector - target.translation.vector).norm() < 1e-6);
        assert!(reached.rotation.angle_to(&target.rotation) < 1e-6);
    }

    #[test]
    fn ik_reports_unreachable_target_as_not_converged() {
        let arm = Arm::ur5e(PROBE_M);
        let target = Isometry3::translation(3.0, 0.0, 0.5);
        let seed = JointVector::from_column_slice(&[0.0, -1.0, 1.0, -1.0, -1.0, 0.0]);
        let result = arm.solve_ik(&target, &seed, &ik_params());
        assert!(
            matches!(result, Err(IkError::NotConverged { .. })),
            "{result:?}"
        );
    }

    #[test]
    fn ik_rejects_nan_target() {
        let arm = Arm::ur5e(PROBE_M);
        let target = Isometry3::translation(f64::NAN, 0.0, 0.5);
        let result = arm.solve_ik(&target, &JointVector::zeros(), &ik_params());
        assert_eq!(result, Err(IkError::NonFinite));
    }

    #[test]
    fn dls_step_moves_the_tool_along_the_requested_twist() {
        let arm = Arm::ur5e(PROBE_M);
        let q = JointVector::from_column_slice(&[0.3, -1.2, 1.5, -1.9, -1.57, 0.4]);
        let twist = Twist::new(1e-4, -2e-4, 1e-4, 0.0, 0.0, 0.0);
        let step = arm.dls_step(&q, &twist, 1e-3).expect("step");
        assert!(!step.clamped.any());
        let moved = pose_error(&arm.forward(&step.q_rad), &arm.forward(&q));
        assert!((moved - twist).norm() < 1e-6, "{moved}");
    }

    #[test]
    fn dls_step_stays_bounded_at_a_singularity() {
        // All-zero joints is a wrist/elbow singularity of the UR5e (the arm is stretched out);
        // damping keeps the step finite and small.
        let arm = Arm::ur5e(PROBE_M);
        let twist = Twist::new(0.01, 0.0, 0.0, 0.0, 0.0, 0.0);
        let step = arm
            .dls_step(&JointVector::zeros(), &twist, 0.05)
            .expect("step");
        assert!(step.q_rad.amax() < 1.0);
    }

    #[test]
    fn clamps_joints_to_limits_and_reports_which() {
        let mut arm = Arm::ur5e(PROBE_M);
        arm.limits[1] = JointLimit::new(-1.0, 1.0);
        arm.limits[4] = JointLimit::new(-0.5, 0.5);
        let q = JointVector::from_column_slice(&[0.1, 1.5, 0.0, 0.0, -0.7, 0.0]);
        let (clamped, report) = arm.clamp_to_limits(&q);
        assert_eq!(clamped[1], 1.0);
        assert_eq!(clamped[4], -0.5);
        assert_eq!(clamped[0], 0.1);
        assert!(report.is_clamped(1) && report.is_clamped(4));
        assert!(!report.is_clamped(0) && !report.is_clamped(5));
        assert_eq!(report.0, 0b1_0010);
    }

    #[test]
    fn dls_step_clamps_at_joint_limit() {
        let mut arm = Arm::ur5e(PROBE_M);
        let q = JointVector::from_column_slice(&[0.3, -1.2, 1.5, -1.9, -1.57, 0.4]);
        arm.limits[0] = JointLimit::new(-1.0, 0.3);
        // A sideways twist needs base rotation; the base is at its upper limit.
        let jac = arm.jacobian(&q);
        let dq = dls_increment(&jac, &Twist::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.05), 1e-3).unwrap();
        let twist = if dq[0] > 0.0 { 0.05 } else { -0.05 };
        let step = arm
            .dls_step(&q, &Twist::new(0.0, 0.0, 0.0, 0.0, 0.0, twist), 1e-3)
            .unwrap();
        assert!(step.clamped.is_clamped(0));
        assert_eq!(step.q_rad[0], 0.3);
    }
}
