//! `[control]`: the loop's rate and real-time set-up, and the hybrid law's gains, speeds and
//! tolerances, each against the `[safety]` limit it works under.

use super::safety::WORKSPACE_Z_M;
use super::{Checker, MAX_FORCE_N, MIN_SPEED_M_S, Num};
use crate::schema::*;

/// The fastest a joint may be commanded to turn, rad/s: `control.ik.max_step_rad` per tick
/// may not allow more (it is the limit of one IK step, beyond which the step is a failure).
pub const MAX_JOINT_SPEED_RAD_S: f64 = 10.0;

/// The longest the force set-point may take to ramp from `safety.force_max_n` to 0 (or back),
/// s: `control.phases.force_ramp_rate_n_s` is at least the force limit over it.
pub(crate) const MAX_FORCE_RAMP_S: f64 = 5.0;

/// The fastest force set-point ramp, N/s: 20 N in 20 ms; a faster one is a step.
pub(crate) const MAX_FORCE_RAMP_RATE_N_S: f64 = 1000.0;

/// The longest a retract from the bottom of `safety.workspace_z_m` up to
/// `control.phases.retract_height_m` may take, s.
pub(crate) const MAX_RETRACT_S: f64 = 10.0;

/// The lightest force that counts as contact, N: below it the F/T sensor's noise would.
pub(crate) const MIN_CONTACT_FORCE_N: f64 = 0.1;

/// The lowest retract height, m: a retract must clear the skin by more than its own bumps.
pub(crate) const MIN_RETRACT_HEIGHT_M: f64 = 0.005;

/// `[control]` and its subsections, against the `[safety]` limits they work under.
pub(super) fn check_control(k: &mut Checker, c: &Config) {
    let ctl = &c.control;
    k.range("control.rate_hz", ctl.rate_hz, 100.0, 4000.0);
    // Beyond a second a "fresh" move could be from before the operator last looked.
    k.range(
        "control.target_max_age_ms",
        ctl.target_max_age_ms,
        1.0,
        1000.0,
    );
    k.range(
        "control.command_max_age_ms",
        ctl.command_max_age_ms,
        1.0,
        1000.0,
    );
    check_realtime(k, &ctl.realtime, ctl.rate_hz);
    let safe_speed = c.safety.max_speed_m_s;
    k.range_up_to(
        "control.xy.max_speed_m_s",
        ctl.xy.max_speed_m_s,
        MIN_SPEED_M_S,
        "safety.max_speed_m_s",
        safe_speed,
    );
    // Below 1 cm/s^2 the probe takes seconds to reach a few mm/s.
    k.range_up_to(
        "control.xy.max_accel_m_s2",
        ctl.xy.max_accel_m_s2,
        0.01,
        "safety.max_accel_m_s2",
        c.safety.max_accel_m_s2,
    );
    check_force(k, &ctl.force, safe_speed);
    check_phases(k, c);
    let settle = &ctl.settle;
    k.range_because(
        "control.settle.pos_tolerance_m",
        settle.pos_tolerance_m,
        1e-5,
        0.01,
        "10 um (the arm's repeatability) to 1 cm (a target further off is not reached)",
    );
    k.range_because(
        "control.settle.force_tolerance_n",
        settle.force_tolerance_n,
        0.01,
        5.0,
        "above the F/T sensor's resolution, and a fraction of the 8..20 N set-points",
    );
    k.range(
        "control.settle.settle_time_s",
        settle.settle_time_s,
        0.0,
        60.0,
    );
    let ik = &ctl.ik;
    k.range_because(
        "control.ik.damping",
        ik.damping,
        1e-4,
        1.0,
        "damped least squares needs some damping, and more than 1 stalls every step",
    );
    k.count(
        "control.ik.max_iterations",
        u64::from(ik.max_iterations),
        1,
        10_000,
        "the full-pose solve at start-up must end",
    );
    k.range(
        "control.ik.pos_tolerance_m",
        ik.pos_tolerance_m,
        1e-12,
        1e-4,
    );
    k.range(
        "control.ik.rot_tolerance_rad",
        ik.rot_tolerance_rad,
        1e-12,
        1e-3,
    );
    let most = MAX_JOINT_SPEED_RAD_S / ctl.rate_hz;
    if !(ik.max_step_rad.is_finite() && ik.max_step_rad > 0.0 && ik.max_step_rad <= most) {
        k.fail(
            "control.ik.max_step_rad",
            Num(ik.max_step_rad),
            format!(
                "must be positive and at most {MAX_JOINT_SPEED_RAD_S} rad/s / control.rate_hz = \
                 {} (one tick's joint step)",
                Num(most)
            ),
        );
    }
    let hg = &ctl.hand_guide;
    k.range_because(
        "control.hand_guide.gain_m_s_per_n",
        hg.gain_m_s_per_n,
        1e-4,
        0.1,
        "(m/s)/N: 0.1 would move the probe at the safety speed for 1 N of push",
    );
    // A zero deadband would let the sensor's noise and bias walk the probe.
    k.range(
        "control.hand_guide.deadband_n",
        hg.deadband_n,
        0.5,
        MAX_FORCE_N,
    );
    k.range_up_to(
        "control.hand_guide.max_speed_m_s",
        hg.max_speed_m_s,
        MIN_SPEED_M_S,
        "control.xy.max_speed_m_s",
        ctl.xy.max_speed_m_s,
    );
}

/// `[control.realtime]`; `rate_hz` is the loop's.
fn check_realtime(k: &mut Checker, rt: &Realtime, rate_hz: f64) {
    if !(1..=99).contains(&rt.priority) {
        k.fail(
            "control.realtime.priority",
            rt.priority,
            "must be a SCHED_FIFO priority within 1..=99",
        );
    }
    let cpus = std::thread::available_parallelism()
        .map_or(1024, usize::from)
        .max(1024);
    if rt.cpus.is_empty() || rt.cpus.iter().any(|cpu| *cpu >= cpus) {
        k.fail(
            "control.realtime.cpus",
            format!("{:?}", rt.cpus),
            "must list at least one CPU number",
        );
    }
    if rt.prefault_stack_bytes > 64 << 20 {
        k.fail(
            "control.realtime.prefault_stack_bytes",
            rt.prefault_stack_bytes,
            "must be at most 64 MiB",
        );
    }
    // A tenth of the period, in ns (a rate that is not positive is refused on its own).
    let tenth_period_ns = 1e8 / rate_hz;
    if rt.timer_slack_ns == 0 {
        k.fail(
            "control.realtime.timer_slack_ns",
            0,
            "must be at least 1 (0 means the default of 50 us)",
        );
    } else if rate_hz > 0.0 && rt.timer_slack_ns as f64 > tenth_period_ns {
        k.fail(
            "control.realtime.timer_slack_ns",
            rt.timer_slack_ns,
            format!(
                "must be within 1..={} ns, a tenth of the period (the kernel may wake the loop \
                 this late)",
                Num(tenth_period_ns.floor())
            ),
        );
    }
    // Half the period, in us (a rate that is not positive is refused on its own).
    let half_period_us = 0.5e6 / rate_hz;
    if rate_hz > 0.0 && rt.spin_us as f64 > half_period_us {
        k.fail(
            "control.realtime.spin_us",
            rt.spin_us,
            "must be at most half the period (the rest of the period is the tick's)",
        );
    }
}

/// `[control.force]`; `safe_speed` is `safety.max_speed_m_s`.
fn check_force(k: &mut Checker, f: &Force, safe_speed: f64) {
    // Around the shipped 0.004 (m/s)/N, 0.02 (m/s)/(N s) and 0.5 N s: a decade or two either
    // way is a tuning, further a typo (or an unstable loop on stiff tissue).
    k.range_because(
        "control.force.kp_m_s_per_n",
        f.kp_m_s_per_n,
        1e-4,
        0.1,
        "(m/s)/N: 0.1 asks for the safety speed from 1 N of force error",
    );
    k.range_because(
        "control.force.ki_m_s_per_n_s",
        f.ki_m_s_per_n_s,
        0.0,
        1.0,
        "(m/s)/(N s), 0 for a pure P loop",
    );
    k.range_because(
        "control.force.integral_limit_n_s",
        f.integral_limit_n_s,
        0.0,
        20.0,
        "N s: 20 N of error held for a second",
    );
    k.range_up_to(
        "control.force.max_speed_m_s",
        f.max_speed_m_s,
        MIN_SPEED_M_S,
        "safety.max_speed_m_s",
        safe_speed,
    );
}

/// `[control.phases]`: approach, contact, ramp and retract, against `[safety]`.
fn check_phases(k: &mut Checker, c: &Config) {
    let ph = &c.control.phases;
    let s = &c.safety;
    k.range_up_to(
        "control.phases.approach_speed_m_s",
        ph.approach_speed_m_s,
        MIN_SPEED_M_S,
        "safety.max_speed_m_s",
        s.max_speed_m_s,
    );
    if !(ph.contact_force_n >= MIN_CONTACT_FORCE_N && ph.contact_force_n < s.force_min_n) {
        k.fail(
            "control.phases.contact_force_n",
            Num(ph.contact_force_n),
            format!(
                "must be at least {MIN_CONTACT_FORCE_N} (above the F/T sensor's noise) and below \
                 safety.force_min_n = {}",
                Num(s.force_min_n)
            ),
        );
    }
    // The ramp down from the force limit (and up to it) must end in a few seconds; a force
    // limit that is no number is refused on its own, and taken as the absolute limit here.
    let force_max = if s.force_max_n.is_finite() {
        s.force_max_n.clamp(0.0, MAX_FORCE_N)
    } else {
        MAX_FORCE_N
    };
    // Rounded to 1 mN/s, so that the bound shown is the bound checked.
    let low = (force_max / MAX_FORCE_RAMP_S * 1e3).round() / 1e3;
    if !(ph.force_ramp_rate_n_s.is_finite()
        && (low..=MAX_FORCE_RAMP_RATE_N_S).contains(&ph.force_ramp_rate_n_s))
    {
        k.fail(
            "control.phases.force_ramp_rate_n_s",
            Num(ph.force_ramp_rate_n_s),
            format!(
                "must be within [{}, {MAX_FORCE_RAMP_RATE_N_S}] N/s: at least safety.force_max_n \
                 = {} over {MAX_FORCE_RAMP_S} s (a ramp from the force limit to 0 must end \
                 within {MAX_FORCE_RAMP_S} s)",
                Num(low),
                Num(force_max)
            ),
        );
    }
    // A retract from the deepest point the probe may be at must end in bounded time (rounded
    // to 1 um/s, so that the bound shown is the bound checked); a bottom or a height out of
    // its own range is refused on its own, and only the slowest speed is asked here.
    let bottom = s.workspace_z_m[0];
    let height = ph.retract_height_m;
    let low = if (WORKSPACE_Z_M[0]..=0.0).contains(&bottom)
        && (MIN_RETRACT_HEIGHT_M..=WORKSPACE_Z_M[1]).contains(&height)
    {
        ((height - bottom) / MAX_RETRACT_S * 1e6).round() / 1e6
    } else {
        0.0
    }
    .max(MIN_SPEED_M_S);
    if !(ph.retract_speed_m_s.is_finite()
        && (low..=s.max_speed_m_s).contains(&ph.retract_speed_m_s))
    {
        k.fail(
            "control.phases.retract_speed_m_s",
            Num(ph.retract_speed_m_s),
            format!(
                "must be within [{}, safety.max_speed_m_s = {}]: a retract from \
                 safety.workspace_z_m's bottom {} up to control.phases.retract_height_m = {} \
                 must end within {MAX_RETRACT_S} s",
                Num(low),
                Num(s.max_speed_m_s),
                Num(bottom),
                Num(height)
            ),
        );
    }
    k.range_up_to(
        "control.phases.retract_height_m",
        ph.retract_height_m,
        MIN_RETRACT_HEIGHT_M,
        "safety.workspace_z_m's top",
        s.workspace_z_m[1],
    );
}
