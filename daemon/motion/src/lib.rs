//! Pure motion maths for the robotic sonographer: DH kinematics and damped least-squares IK
//! ([`kinematics`]), the hybrid force/position control law ([`law`]) and the safety shaping the
//! loop applies to every command ([`safety`]), and the check of the force sensor's mounting
//! against the friction a sliding probe feels ([`sensor_axes`]).
//!
//! Nothing here does I/O, reads a clock or spawns a thread: time steps are passed in. Functions
//! marked "RT-safe" never allocate, lock or block and may run in the 1 kHz loop (a test with a
//! counting allocator checks this).
//!
//! # Wiring in the loop (one tick)
//!
//! ```text
//! target  = shaper.validate_target(&request, now_ns)?        // on arrival; rejects are counted
//! out     = law.step(&LawInput { measured..., last_setpoint_m: shaper.last_setpoint_m(), .. }, dt)
//! shaped  = shaper.shape(&ShaperInput { joints_fresh, wrench_fresh, measured_force_n, .. }, dt)
//! match shaped.action { Retract => next law command = Retract, QuickStop => law.stop() + drive
//!                       quick stop, Hold | Pass => {} }
//! pose    = region offset * (shaped.setpoint_m, out.orientation)  // region -> base frame
//! q       = arm.dls_step(..) or arm.solve_ik(..); on failure: shaper.reject_last(IK_FAILURE)
//! ```
//!
//! Feeding the shaped set-point back as the law's `last_setpoint_m` keeps the law from winding up
//! against the shaper's limits.

pub mod joint_motion;
pub mod kinematics;
pub mod law;
pub mod safety;
pub mod sensor_axes;

pub use joint_motion::JointMotionLimits;
pub use kinematics::{Arm, DhJoint, IkError, IkParams, JointLimit, JointVector};
pub use law::{HybridController, LawCommand, LawConfig, LawInput, LawOutput, LawTarget, Phase};
pub use safety::{FaultBits, RejectReason, SafetyAction, SafetyConfig, SafetyShaper};
pub use sensor_axes::{AxesVerdict, SensorAxesCheck};
