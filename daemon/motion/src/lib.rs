//! Pure motion maths for the robotic sonographer: DH kinematics and damped least-squares IK
//! ([`kinematics`]), the hybrid force/position control law ([`law`]) and the safety shaping the
//! loop applies to every command ([`safety`]).
//!
//! Nothing here does I/O, reads a clock or spawns a thread: time steps are passed in. Functions
//! marked "RT-safe" never allocate, lock or block and may run in the 1 kHz loop.

pub mod kinematics;
pub mod law;
pub mod safety;

pub use kinematics::{Arm, DhJoint, IkError, IkParams, JointLimit, JointVector};
pub use law::{HybridController, LawCommand, LawConfig, LawInput, LawOutput, LawTarget, Phase};
pub use safety::{FaultBits, RejectReason, SafetyAction, SafetyConfig, SafetyShaper};
