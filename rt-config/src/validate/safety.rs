//! `[safety]`: the force envelope, the workspace box, speed and acceleration limits and the
//! reactions to lost feedback and a stalled loop.

use super::{Checker, MAX_FORCE_N, MIN_SPEED_M_S, Num};
use crate::schema::*;

/// The longest `safety.stale_quick_stop_ms` accepted.
const MAX_STALE_QUICK_STOP_MS: f64 = 1000.0;

/// Bounds of the workspace's x and y, m: within a metre of the region's corner
/// (`kinematics.region_origin_m`), which is within the arm's reach.
pub(crate) const WORKSPACE_XY_M: [f64; 2] = [-1.0, 1.0];

/// Bounds of the workspace's z, m: at most 10 cm into tissue (20 N presses a few cm), at most
/// half a metre above the surface.
pub(crate) const WORKSPACE_Z_M: [f64; 2] = [-0.1, 0.5];

/// The fastest `safety.max_speed_m_s`, m/s: a probe-holding arm near a patient (the shipped
/// limit is 0.1).
pub(crate) const MAX_SPEED_M_S: f64 = 0.5;

/// Bounds of `safety.max_accel_m_s2`, m/s^2.
pub(crate) const ACCEL_M_S2: [f64; 2] = [0.01, 10.0];

/// `[safety]`; `rate_hz` is the loop's (`control.rate_hz`), which turns ticks into time.
pub(super) fn check_safety(k: &mut Checker, s: &Safety, rate_hz: f64) {
    k.positive("safety.force_min_n", s.force_min_n);
    // Written so that a NaN fails too: every comparison with NaN is false.
    if !(s.force_max_n.is_finite() && s.force_max_n > s.force_min_n && s.force_max_n <= MAX_FORCE_N)
    {
        k.fail(
            "safety.force_max_n",
            Num(s.force_max_n),
            format!(
                "must be greater than safety.force_min_n = {} and at most {MAX_FORCE_N} N (the \
                 paper's force control keeps 20 N)",
                Num(s.force_min_n)
            ),
        );
    }
    if s.force_trip_n <= s.force_max_n {
        k.fail(
            "safety.force_trip_n",
            Num(s.force_trip_n),
            format!(
                "must be greater than safety.force_max_n = {}",
                Num(s.force_max_n)
            ),
        );
    }
    k.range_because(
        "safety.force_trip_n",
        s.force_trip_n,
        0.0,
        MAX_FORCE_N,
        "a trip above this comes after the harm (the paper's is 25 N)",
    );
    let box_xy = "within a metre of kinematics.region_origin_m";
    k.interval(
        "safety.workspace_x_m",
        s.workspace_x_m,
        WORKSPACE_XY_M,
        box_xy,
    );
    k.interval(
        "safety.workspace_y_m",
        s.workspace_y_m,
        WORKSPACE_XY_M,
        box_xy,
    );
    k.interval(
        "safety.workspace_z_m",
        s.workspace_z_m,
        WORKSPACE_Z_M,
        "at most 10 cm into tissue and 50 cm above the surface",
    );
    // The probe must be able to reach the surface, or no contact is ever made.
    if s.workspace_z_m[0] > 0.0 {
        k.fail(
            "safety.workspace_z_m",
            format!("{:?}", s.workspace_z_m),
            "must reach the surface: min <= 0 (negative: into tissue)",
        );
    }
    k.range_because(
        "safety.max_speed_m_s",
        s.max_speed_m_s,
        MIN_SPEED_M_S,
        MAX_SPEED_M_S,
        "a probe-holding arm near a patient",
    );
    k.range(
        "safety.max_accel_m_s2",
        s.max_accel_m_s2,
        ACCEL_M_S2[0],
        ACCEL_M_S2[1],
    );
    if s.stale_hold_ticks == 0 {
        k.fail("safety.stale_hold_ticks", 0, "must be at least 1");
    }
    if s.stale_retract_ticks <= s.stale_hold_ticks {
        k.fail(
            "safety.stale_retract_ticks",
            s.stale_retract_ticks,
            format!(
                "must be greater than safety.stale_hold_ticks = {}",
                s.stale_hold_ticks
            ),
        );
    }
    let retract_ms = f64::from(s.stale_retract_ticks) * 1000.0 / rate_hz;
    if s.stale_quick_stop_ms.is_nan() || s.stale_quick_stop_ms <= retract_ms {
        k.fail(
            "safety.stale_quick_stop_ms",
            Num(s.stale_quick_stop_ms),
            format!(
                "must be longer than safety.stale_retract_ticks at control.rate_hz ({} ms)",
                Num(retract_ms)
            ),
        );
    } else if s.stale_quick_stop_ms > MAX_STALE_QUICK_STOP_MS {
        // A huge value (or inf) would switch the quick stop after lost feedback off.
        k.fail(
            "safety.stale_quick_stop_ms",
            Num(s.stale_quick_stop_ms),
            format!(
                "must be at most {MAX_STALE_QUICK_STOP_MS} ms (the quick stop after lost \
                 feedback must come)"
            ),
        );
    }
    // From two periods (one late tick is the scheduler's jitter, not a stall) to the time
    // without valid control that quick-stops anyway.
    let two_ticks_ms = 2000.0 / rate_hz;
    if !(s.stall_limit_ms.is_finite()
        && s.stall_limit_ms >= two_ticks_ms
        && s.stall_limit_ms <= s.stale_quick_stop_ms)
    {
        k.fail(
            "safety.stall_limit_ms",
            Num(s.stall_limit_ms),
            format!(
                "must be within [{}, safety.stale_quick_stop_ms = {}]: at least two control \
                 periods",
                Num(two_ticks_ms),
                Num(s.stale_quick_stop_ms)
            ),
        );
    }
}
