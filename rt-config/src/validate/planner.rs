//! `[planner]`: the search region, the evaluation budget and its waits, the kernel and the
//! expert prior's spreads.

use super::safety::WORKSPACE_XY_M;
use super::{Checker, MAX_FORCE_N, Num, TIMEOUT_S};
use crate::schema::*;

/// `[planner]`: the search region within the safety envelope, the budget, the waits, the
/// kernel and the prior.
pub(super) fn check_planner(k: &mut Checker, c: &Config) {
    let p = &c.planner;
    let region = "within a metre of kinematics.region_origin_m";
    k.interval("planner.x_m", p.x_m, WORKSPACE_XY_M, region);
    k.interval("planner.y_m", p.y_m, WORKSPACE_XY_M, region);
    k.interval("planner.force_n", p.force_n, [0.0, MAX_FORCE_N], "");
    k.within(
        "planner.x_m",
        p.x_m,
        "safety.workspace_x_m",
        c.safety.workspace_x_m,
    );
    k.within(
        "planner.y_m",
        p.y_m,
        "safety.workspace_y_m",
        c.safety.workspace_y_m,
    );
    k.within(
        "planner.force_n",
        p.force_n,
        "[safety.force_min_n, safety.force_max_n]",
        [c.safety.force_min_n, c.safety.force_max_n],
    );
    k.range("planner.xi", p.xi, 0.0, 10.0);
    k.range("planner.exploit_xi", p.exploit_xi, 0.0, 10.0);
    k.count("planner.max_evals", u64::from(p.max_evals), 1, 500, "");
    // The optimiser exploits at most half the budget (it would cut a longer phase short).
    let half = p.max_evals / 2;
    if p.exploit_evals > half {
        k.fail(
            "planner.exploit_evals",
            p.exploit_evals,
            format!(
                "must be within 0..={half}: at most half of planner.max_evals = {}",
                p.max_evals
            ),
        );
    }
    k.range("planner.quality_threshold", p.quality_threshold, 0.0, 1.0);
    k.range("planner.ei_tolerance", p.ei_tolerance, 0.0, 1.0);
    k.count(
        "planner.samples_per_eval",
        u64::from(p.samples_per_eval),
        1,
        100,
        "",
    );
    check_waits(k, c);
    if p.scan_log_dir.is_empty() {
        k.fail("planner.scan_log_dir", "\"\"", "must name a directory");
    }
    let kernel = &p.kernel;
    if kernel.ard && !kernel.fit {
        k.fail(
            "planner.kernel.ard",
            "true",
            "needs planner.kernel.fit = true (per-axis length scales are fitted, never fixed), \
             or set ard = false",
        );
    }
    // Inputs on the unit cube, qualities in [0, 1].
    k.range_because(
        "planner.kernel.lengthscale",
        kernel.lengthscale,
        0.01,
        10.0,
        "on the unit cube: shorter correlates no two evaluations, longer makes quality flat",
    );
    k.range_because(
        "planner.kernel.signal_var",
        kernel.signal_var,
        1e-4,
        10.0,
        "qualities lie in [0, 1]",
    );
    k.range_because(
        "planner.kernel.noise_var",
        kernel.noise_var,
        1e-8,
        1.0,
        "qualities lie in [0, 1]",
    );
    let sigma = &p.prior_sigma;
    k.range("planner.prior_sigma.dx_m", sigma.dx_m, 1e-4, 1.0);
    k.range("planner.prior_sigma.dy_m", sigma.dy_m, 1e-4, 1.0);
    k.range("planner.prior_sigma.df_n", sigma.df_n, 0.01, MAX_FORCE_N);
    k.range_because(
        "planner.prior_sigma.s_q",
        sigma.s_q,
        1e-3,
        10.0,
        "a spread of the quality scale, which is around 1",
    );
}

/// The planner's waits: within milliseconds to minutes, and long enough for what they wait
/// for (the controller's settle time; K frames at the frame rate).
fn check_waits(k: &mut Checker, c: &Config) {
    let p = &c.planner;
    let [lo, hi] = TIMEOUT_S;
    let settle = c.control.settle.settle_time_s;
    if !(p.settle_timeout_s.is_finite()
        && (lo..=hi).contains(&p.settle_timeout_s)
        && p.settle_timeout_s > settle)
    {
        k.fail(
            "planner.settle_timeout_s",
            Num(p.settle_timeout_s),
            format!(
                "must be within [{lo}, {hi}] s and longer than control.settle.settle_time_s = {} \
                 (settled is reported only after it)",
                Num(settle)
            ),
        );
    }
    // K scores need K frames (a frame rate that is no rate is refused on its own).
    let frames_s = f64::from(p.samples_per_eval) / c.imaging.frame_rate_hz;
    let frames_s = if frames_s.is_finite() { frames_s } else { 0.0 };
    if !(p.score_timeout_s.is_finite()
        && (lo..=hi).contains(&p.score_timeout_s)
        && p.score_timeout_s >= frames_s)
    {
        k.fail(
            "planner.score_timeout_s",
            Num(p.score_timeout_s),
            format!(
                "must be within [{lo}, {hi}] s and at least planner.samples_per_eval / \
                 imaging.frame_rate_hz = {frames_s:.3} s (the K scores need K frames)",
            ),
        );
    }
}
