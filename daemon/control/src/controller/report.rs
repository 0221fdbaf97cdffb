//! What the controller publishes: the tick's [`RobotState`] from the cycle's feedback, the
//! law's phase, the faults and the refusals counted so far. RT-safe.

use nalgebra::{Isometry3, Vector3};
use sono_ipc_types::{ContactPhase, Header, MAX_JOINTS, RejectReason};
use sono_motion::kinematics::JOINTS;
use sono_motion::law::Phase;

use super::Controller;

impl Controller {
    #[allow(clippy::too_many_arguments)]
    pub(super) fn publish_state(
        &mut self,
        now_ns: u64,
        seq: u64,
        region_pos: &Vector3<f64>,
        tool: &Isometry3<f64>,
        contact_force: f64,
        phase: Phase,
        settled: bool,
    ) {
        let mode = self.mode_code();
        let guided = self.law.guided();
        // Latched faults only: holding a tick or two on missing feedback is the shaper doing its
        // job, not a fault for clients to abort on.
        let fault_bits = self.shaper.latched().bits() | self.controller_faults;
        let shaper_counts = self.shaper.rejects().counts;
        // The shaper's own last reason would hide every later one of ours; `accept_target`
        // records the shaper's in `last_reject` as they happen.
        let last_reject = self.last_reject;
        let settled = settled && self.intent.target.is_some();
        let st = &mut self.state;
        st.header = Header::new(seq, now_ns);
        st.mode = mode;
        st.phase = match phase {
            Phase::Idle => ContactPhase::Idle,
            Phase::Approach => ContactPhase::Approach,
            Phase::ForceRamp => ContactPhase::ForceRamp,
            Phase::Hold if guided => ContactPhase::HandGuide,
            Phase::Hold => ContactPhase::Hold,
            Phase::Retract => ContactPhase::Retract,
        } as u32;
        st.fault_bits = fault_bits;
        st.settled = u32::from(settled);
        st.held = u32::from(self.held);
        st.joint_count = JOINTS as u32;
        st.tool_pos_m = tool.translation.vector.into();
        let q = tool.rotation.quaternion();
        st.tool_quat_wxyz = [q.w, q.i, q.j, q.k];
        st.region_pos_m = (*region_pos).into();
        st.force_n = self.fb.force_n;
        st.torque_nm = self.fb.torque_nm;
        st.contact_force_n = if contact_force.is_finite() {
            contact_force
        } else {
            0.0
        };
        let (target, target_seq) = self
            .intent
            .target
            .map_or((None, 0), |(t, seq)| (Some(t), seq));
        st.target_seq = target_seq;
        st.target_x_m = target.map_or(0.0, |t| t.x_m);
        st.target_y_m = target.map_or(0.0, |t| t.y_m);
        st.target_force_n = target.map_or(0.0, |t| t.force_n);
        for j in 0..MAX_JOINTS {
            st.joint_pos_rad[j] = if j < JOINTS { self.fb.q_rad[j] } else { 0.0 };
            st.joint_vel_rad_s[j] = if j < JOINTS { self.fb.qd_rad_s[j] } else { 0.0 };
        }
        for (i, slot) in st.rejected.iter_mut().enumerate() {
            // The shaper counts the reasons it can give (the first ones); the rest are ours.
            let shaper = shaper_counts.get(i).copied().unwrap_or(0);
            *slot = self.reject_base[i] + shaper + self.rejected[i];
        }
        st.last_reject_reason = last_reject;
    }

    fn mode_code(&self) -> u32 {
        self.mode() as u32
    }
}

/// A reason of the shaper's as the wire gives it (sono-motion mirrors the wire codes one to
/// one).
pub(super) fn map_reason(reason: sono_motion::RejectReason) -> RejectReason {
    sono_ipc_types::WireEnum::from_code(reason as u32).unwrap_or(RejectReason::OtherInvalid)
}
