//! The shipped file loads; every kind of mistake gives an error naming file, key, value and
//! what was expected.

use crate::rt::{RtPolicy, prefault_stack, set_timer_slack, setup_current_thread};
use crate::*;

const SHIPPED: &str = include_str!("../../config/sono.toml");

fn with(replace: &str, by: &str) -> String {
    assert!(
        SHIPPED.contains(replace),
        "fixture: {replace:?} not in sono.toml"
    );
    SHIPPED.replacen(replace, by, 1)
}

fn error_text(text: &str) -> String {
    Config::from_toml("sono.toml", text)
        .unwrap_err()
        .to_string()
}

#[test]
fn the_shipped_file_loads_with_the_papers_parameters() {
    let c = Config::from_toml("sono.toml", SHIPPED).unwrap();
    assert_eq!(c.planner.x_m, [0.0, 0.15]);
    assert_eq!(c.planner.y_m, [0.0, 0.15]);
    assert_eq!(c.planner.force_n, [8.0, 20.0]);
    assert_eq!(c.planner.xi, 0.1);
    assert_eq!(c.planner.max_evals, 50);
    assert_eq!(c.safety.force_max_n, 20.0);
    assert_eq!(c.safety.force_trip_n, 25.0);
    assert_eq!(c.namespace().as_str(), "sono");
    assert_eq!(c.target_limits().force_n, [8.0, 20.0]);
}

#[test]
fn load_names_a_missing_file() {
    let err = Config::load("/nonexistent/sono.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("/nonexistent/sono.toml: cannot read the file"),
        "{err}"
    );
}

#[test]
fn a_trip_below_the_force_limit_is_explained_as_in_the_issue() {
    let err = error_text(&with("force_trip_n = 25.0", "force_trip_n = 12.0"));
    assert!(err.contains("sono.toml:"), "{err}");
    assert!(
        err.contains("safety.force_trip_n = 12 must be greater than safety.force_max_n = 20"),
        "{err}"
    );
}

#[test]
fn semantic_errors_carry_the_line_of_the_key() {
    let text = with("force_trip_n = 25.0", "force_trip_n = 12.0");
    let line = text
        .lines()
        .position(|l| l.starts_with("force_trip_n"))
        .unwrap()
        + 1;
    assert!(error_text(&text).starts_with(&format!("sono.toml:{line}: safety.force_trip_n")));
    // Also under a section header with a comment after it (`[control.force]   # ...`).
    let text = with(
        "kp_m_s_per_n = 0.004                  # (m/s) per N of force error\n",
        "kp_m_s_per_n = 0.0\n",
    );
    let line = text
        .lines()
        .position(|l| l.starts_with("kp_m_s_per_n"))
        .unwrap()
        + 1;
    let err = error_text(&text);
    assert!(
        err.starts_with(&format!("sono.toml:{line}: control.force.kp_m_s_per_n")),
        "{err}"
    );
}

#[test]
fn unknown_keys_are_errors_naming_the_section_and_key() {
    let err = error_text(&with(
        "[control.xy]\n",
        "[control.xy]\nmax_jerk_m_s3 = 5.0\n",
    ));
    assert!(
        err.contains("control.xy") && err.contains("unknown field `max_jerk_m_s3`"),
        "{err}"
    );
}

#[test]
fn missing_gains_are_errors_not_silent_defaults() {
    let err = error_text(&with(
        "kp_m_s_per_n = 0.004                  # (m/s) per N of force error\n",
        "",
    ));
    assert!(
        err.contains("control.force") && err.contains("missing field `kp_m_s_per_n`"),
        "{err}"
    );
}

#[test]
fn wrong_types_name_the_key() {
    let err = error_text(&with("rate_hz = 1000.0", "rate_hz = \"fast\""));
    assert!(
        err.contains("control.rate_hz") && err.contains("invalid type"),
        "{err}"
    );
}

#[test]
fn syntax_errors_give_the_line() {
    let err = error_text(&with("[safety]", "[safety"));
    let line = SHIPPED
        .lines()
        .position(|l| l.starts_with("[safety]"))
        .unwrap()
        + 1;
    assert!(err.starts_with(&format!("sono.toml:{line}:")), "{err}");
}

#[test]
fn every_problem_is_reported_at_once() {
    let text = with("force_min_n = 8.0", "force_min_n = -1.0")
        .replacen("xi = 0.1  ", "xi = -0.5  ", 1)
        .replacen("namespace = \"sono\"", "namespace = \"Bad/Name\"", 1);
    let err = Config::from_toml("sono.toml", &text).unwrap_err();
    let keys: Vec<_> = err.problems.iter().map(|p| p.key.as_str()).collect();
    for key in ["ipc.namespace", "safety.force_min_n", "planner.xi"] {
        assert!(keys.contains(&key), "{key} missing from {keys:?}");
    }
}

#[test]
fn cross_section_rules_are_checked() {
    let cases = [
        (
            with(
                "x_m = [0.0, 0.15]                     # search region A (paper)",
                "x_m = [0.0, 0.30]",
            ),
            "planner.x_m",
            "must lie within safety.workspace_x_m",
        ),
        (
            with("force_n = [8.0, 20.0]", "force_n = [8.0, 24.0]"),
            "planner.force_n",
            "must lie within",
        ),
        (
            with(
                "max_speed_m_s = 0.02                  # at most control.xy.max_speed_m_s",
                "max_speed_m_s = 0.08",
            ),
            "control.hand_guide.max_speed_m_s",
            "must be within [0.001, control.xy.max_speed_m_s = 0.05]",
        ),
        (
            with(
                "drive_buses = [0, 0, 1, 1, 2, 2]",
                "drive_buses = [0, 0, 1, 1, 2, 4]",
            ),
            "arm.drive_buses",
            "a bus index below 4",
        ),
        (
            with("ft_sensor_bus = 3 ", "ft_sensor_bus = 7 "),
            "arm.ft_sensor_bus",
            "a bus index below 4",
        ),
        (
            with("velocity_every_syncs = 10", "velocity_every_syncs = 0"),
            "arm.velocity_every_syncs",
            "within 1..=240",
        ),
        (
            with("bitrate_bps = 1000000", "bitrate_bps = 2000000"),
            "arm.bitrate_bps",
            "classic CAN",
        ),
        (
            with("heartbeat_timeout_ms = 300", "heartbeat_timeout_ms = 15"),
            "arm.heartbeat_timeout_ms",
            "at least twice arm.heartbeat_producer_ms = 10",
        ),
        (
            with("ft_sensor_node_id = 16", "ft_sensor_node_id = 127"),
            "arm.drive_node_ids",
            "127 is the controller's own",
        ),
        (
            with("target_max_age_ms = 200.0", "target_max_age_ms = 1e300"),
            "control.target_max_age_ms",
            "must be within [1, 1000]",
        ),
        (
            with("ft_sensor_node_id = 16", "ft_sensor_node_id = 3"),
            "arm.drive_node_ids",
            "unique",
        ),
        (
            with("stale_retract_ticks = 60", "stale_retract_ticks = 2"),
            "safety.stale_retract_ticks",
            "greater than safety.stale_hold_ticks = 3",
        ),
        (
            with(
                "dh_d_m = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]",
                "dh_d_m = [0.1625, 0.0]",
            ),
            "kinematics.dh_d_m",
            "one entry per joint",
        ),
        (
            with(
                "ft_sensor_rpy_deg = [0.0, 0.0, 0.0]",
                "ft_sensor_rpy_deg = [0.0, 0.0, 540.0]",
            ),
            "kinematics.ft_sensor_rpy_deg",
            "within [-360, 360] degrees",
        ),
        (
            with("source = \"hil\"", "source = \"v4l2\""),
            "imaging.device",
            "must name the V4L2 device",
        ),
        (
            with("priority = 80", "priority = 120"),
            "control.realtime.priority",
            "1..=99",
        ),
        (
            with(
                "max_speed_m_s = 0.05                  # x, y speed limit of the probe",
                "max_speed_m_s = 0.5",
            ),
            "control.xy.max_speed_m_s",
            "must be within [0.001, safety.max_speed_m_s = 0.1]",
        ),
        (
            with(
                "fit = true                            # maximum-likelihood fit",
                "fit = false                           # maximum-likelihood fit",
            ),
            "planner.kernel.ard",
            "needs planner.kernel.fit = true",
        ),
        (
            with("following_error_rad = 0.05", "following_error_rad = 0.02"),
            "arm.following_error_rad",
            "at least 3 x control.ik.max_step_rad = 0.01",
        ),
        (
            with("following_error_rad = 0.05", "following_error_rad = inf"),
            "arm.following_error_rad",
            "must be within",
        ),
        (
            with(
                "drive_node_ids = [1, 2, 3, 4, 5, 6]",
                "drive_node_ids = [1, 2, 3, 4, 5]",
            ),
            "arm.drive_node_ids",
            "must list 6 drives",
        ),
        (
            with("max_step_rad = 0.01", "max_step_rad = 0.5"),
            "control.ik.max_step_rad",
            "at most 10 rad/s / control.rate_hz = 0.01",
        ),
        (
            with("following_error_ms = 10", "following_error_ms = 0"),
            "arm.following_error_ms",
            "2..=1000",
        ),
    ];
    for (text, key, expected) in cases {
        let err = error_text(&text);
        assert!(err.contains(key) && err.contains(expected), "{key}: {err}");
    }
}

#[test]
fn unknown_enum_values_list_the_choices() {
    let err = error_text(&with("method = \"learned\"", "method = \"magic\""));
    assert!(
        err.contains("scorer.method") && err.contains("learned") && err.contains("segmentation"),
        "{err}"
    );
}

#[test]
fn stack_prefault_touches_at_least_what_was_asked() {
    assert!(prefault_stack(100_000) >= 100_000);
    assert_eq!(prefault_stack(0), 0);
}

#[test]
fn timer_slack_is_read_back() {
    assert_eq!(set_timer_slack(1), Ok(1));
    assert_eq!(set_timer_slack(50_000), Ok(50_000));
}

#[test]
fn best_effort_set_up_reports_instead_of_failing() {
    let c = Config::from_toml("sono.toml", SHIPPED).unwrap();
    let mut rt = c.control.realtime.clone();
    rt.cpus = vec![0];
    rt.lock_memory = false;
    // In a thread of its own, so SCHED_FIFO does not leak into the test harness's threads.
    let report = std::thread::spawn(move || setup_current_thread(&rt, RtPolicy::BestEffort))
        .join()
        .unwrap()
        .unwrap();
    assert_eq!(report.cpus, Ok(vec![0]));
    // Root (as in CI here) obtains SCHED_FIFO; others get a reason, never a silent pass.
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        assert_eq!(report.fifo_priority, Ok(80));
        // The kernel gives real-time threads no timer slack at all, whatever was asked.
        assert_eq!(report.timer_slack_ns, Ok(0));
    } else {
        assert!(report.fifo_priority.is_err());
        assert_eq!(report.timer_slack_ns, Ok(1));
    }
}

#[test]
fn required_set_up_fails_with_a_report_when_a_guarantee_is_missing() {
    let c = Config::from_toml("sono.toml", SHIPPED).unwrap();
    let mut rt = c.control.realtime.clone();
    rt.cpus = vec![1000]; // no such CPU: affinity cannot be granted
    rt.lock_memory = false;
    let err = std::thread::spawn(move || setup_current_thread(&rt, RtPolicy::Required))
        .join()
        .unwrap()
        .unwrap_err();
    assert!(err.report.cpus.is_err());
    assert!(err.to_string().contains("--rt best-effort"), "{err}");
}

#[test]
fn the_real_arm_template_keeps_the_designs_safety_policy() {
    let c = Config::from_toml(
        "sono-real-arm.toml",
        include_str!("../../config/sono-real-arm.toml"),
    )
    .unwrap();
    assert_eq!(
        (
            c.safety.stale_hold_ticks,
            c.safety.stale_retract_ticks,
            c.safety.stale_quick_stop_ms
        ),
        (3, 5, 20.0)
    );
    assert_eq!((c.safety.force_max_n, c.safety.force_trip_n), (20.0, 25.0));
    assert_eq!(c.arm.bus, BusKind::Socketcan);
}

#[test]
fn a_nan_or_infinite_safety_number_is_refused_not_let_through_by_a_comparison() {
    // TOML spells them `nan` and `inf`; every comparison with NaN is false, so a check written
    // as `if max <= min { fail }` lets one through to the controller (f64::clamp panics on it).
    for (replace, by, key) in [
        (
            "force_max_n = 20.0",
            "force_max_n = nan",
            "safety.force_max_n",
        ),
        (
            "force_max_n = 20.0",
            "force_max_n = inf",
            "safety.force_max_n",
        ),
        // Refused before too (by its range check); kept so that it stays refused.
        (
            "force_trip_n = 25.0",
            "force_trip_n = nan",
            "safety.force_trip_n",
        ),
    ] {
        let err = error_text(&with(replace, by));
        assert!(err.contains(key), "{by}: {err}");
    }
}

#[test]
fn a_quick_stop_delay_that_would_never_come_is_refused() {
    for by in ["stale_quick_stop_ms = inf", "stale_quick_stop_ms = 1e9"] {
        let err = error_text(&with("stale_quick_stop_ms = 250.0", by));
        assert!(
            err.contains("safety.stale_quick_stop_ms") && err.contains("at most 1000 ms"),
            "{by}: {err}"
        );
    }
    let ok = with(
        "stale_quick_stop_ms = 250.0",
        "stale_quick_stop_ms = 1000.0",
    );
    assert!(Config::from_toml("sono.toml", &ok).is_ok());
}

#[test]
fn the_old_one_bus_plan_is_refused_with_its_load() {
    // Every drive and the sensor on one bus, velocities every SYNC: 21 frames a millisecond.
    let one = with(
        "interfaces = [\"j12\", \"j34\", \"j56\", \"ft\"]",
        "interfaces = [\"can0\"]",
    )
    .replacen(
        "drive_buses = [0, 0, 1, 1, 2, 2]",
        "drive_buses = [0, 0, 0, 0, 0, 0]",
        1,
    )
    .replacen("ft_sensor_bus = 3 ", "ft_sensor_bus = 0 ", 1)
    .replacen("velocity_every_syncs = 10", "velocity_every_syncs = 1", 1);
    let err = error_text(&one);
    assert!(
        err.contains("arm.interfaces") && err.contains("\"can0\"") && err.contains("takes 233 %"),
        "{err}"
    );
    // Three drives a bus is within the limit, barely: the shipped plan keeps two.
    let c = Config::from_toml("sono.toml", SHIPPED).unwrap();
    let loads = c.bus_loads();
    assert_eq!(loads.len(), 4);
    assert!(loads.iter().all(|l| *l < 0.6), "{loads:?}");
    assert_eq!(c.node_buses()[5], (6, 2));
    assert_eq!(c.node_buses()[6], (16, 3));
}

#[test]
fn a_spin_of_more_than_half_the_period_is_refused_and_a_missing_one_is_none() {
    let spin = "spin_us = 50                          # spin this long before each deadline (0: sleep to it)";
    let err = error_text(&with(spin, "spin_us = 600"));
    assert!(
        err.contains("control.realtime.spin_us = 600 must be at most half the period"),
        "{err}"
    );
    let c = Config::from_toml("sono.toml", &with(spin, "spin_us = 500")).unwrap();
    assert_eq!(c.control.realtime.spin_us, 500);
    // A file from before the key sleeps to the deadline.
    let c = Config::from_toml("sono.toml", &with(spin, "")).unwrap();
    assert_eq!(c.control.realtime.spin_us, 0);
}

/// Text edits of the shipped file: `(replace, by)`, each applied once.
type Edits = &'static [(&'static str, &'static str)];

/// `SHIPPED` with each `(replace, by)` applied once.
fn with_all(edits: &[(&str, &str)]) -> String {
    edits
        .iter()
        .fold(SHIPPED.to_owned(), |text, (replace, by)| {
            assert!(
                text.contains(replace),
                "fixture: {replace:?} not in sono.toml"
            );
            text.replacen(replace, by, 1)
        })
}

#[test]
fn every_shipped_file_passes_the_physical_ranges() {
    // Every deployment file under config/, the ones added later too.
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../config");
    let mut checked = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            if let Err(e) = Config::load(&path) {
                panic!("{e}");
            }
            checked.push(path);
        }
    }
    assert!(checked.len() >= 2, "{checked:?}");
}

#[test]
fn values_no_physical_rig_can_have_are_refused_naming_the_key_and_the_range() {
    // The values issue 25 found accepted, each with what the message must say.
    let cases: [(Edits, &[&str]); 9] = [
        (
            &[("approach_speed_m_s = 0.02", "approach_speed_m_s = 0.5")],
            &[
                "control.phases.approach_speed_m_s = 0.5 must be within [0.001, \
               safety.max_speed_m_s = 0.1]",
            ],
        ),
        (
            &[("score_timeout_s = 3.0", "score_timeout_s = 1e300")],
            &["planner.score_timeout_s = 1e300 must be within [0.01, 600] s"],
        ),
        (
            &[(
                "workspace_z_m = [-0.04, 0.10]",
                "workspace_z_m = [-10.0, 0.1]",
            )],
            &[
                "safety.workspace_z_m = [-10.0, 0.1] must be [min, max] with min < max, both \
               within [-0.1, 0.5]",
            ],
        ),
        (
            &[
                ("force_max_n = 20.0", "force_max_n = 99.0"),
                ("force_trip_n = 25.0", "force_trip_n = 100.0"),
            ],
            &[
                "safety.force_max_n = 99 must be greater than safety.force_min_n = 8 and at \
                 most 50 N",
                "safety.force_trip_n = 100 must be within [0, 50]",
            ],
        ),
        (
            &[
                ("retract_speed_m_s = 0.02", "retract_speed_m_s = 1e-300"),
                ("force_ramp_rate_n_s = 40.0", "force_ramp_rate_n_s = 1e-300"),
            ],
            &[
                "control.phases.retract_speed_m_s = 1e-300 must be within [",
                "must end within 10 s",
                "control.phases.force_ramp_rate_n_s = 1e-300 must be within [4, 1000] N/s: at \
                 least safety.force_max_n = 20 over 5 s",
            ],
        ),
        (
            &[("kp_m_s_per_n = 0.004", "kp_m_s_per_n = 1e6")],
            &["control.force.kp_m_s_per_n = 1000000 must be within [0.0001, 0.1]"],
        ),
        (
            &[("ki_m_s_per_n_s = 0.02", "ki_m_s_per_n_s = 1e6")],
            &["control.force.ki_m_s_per_n_s = 1000000 must be within [0, 1]"],
        ),
        (
            &[("gain_m_s_per_n = 0.004", "gain_m_s_per_n = 1e6")],
            &["control.hand_guide.gain_m_s_per_n = 1000000 must be within [0.0001, 0.1]"],
        ),
        (
            &[("exploit_evals = 20", "exploit_evals = 60")],
            &[
                "planner.exploit_evals = 60 must be within 0..=25: at most half of \
               planner.max_evals = 50",
            ],
        ),
    ];
    for (edits, expected) in cases {
        let err = Config::from_toml("sono.toml", &with_all(edits)).unwrap_err();
        let text = err.to_string();
        for e in expected {
            assert!(text.contains(e), "{edits:?}: expected {e:?} in\n{text}");
        }
        // Only the keys edited are blamed, each with its line.
        for p in &err.problems {
            let leaf = p.key.rsplit('.').next().unwrap();
            assert!(
                edits.iter().any(|(_, by)| by.starts_with(leaf)) && p.line.is_some(),
                "{edits:?}: {p:?}"
            );
        }
    }
}

#[test]
fn related_limits_are_checked_against_each_other() {
    let cases: [(Edits, &str); 12] = [
        // The ramp down from a 20 N limit must end within 5 s: 4 N/s.
        (
            &[("force_ramp_rate_n_s = 40.0", "force_ramp_rate_n_s = 3.0")],
            "control.phases.force_ramp_rate_n_s = 3 must be within [4, 1000] N/s",
        ),
        // From 4 cm deep to 3 cm high in 10 s: 7 mm/s.
        (
            &[("retract_speed_m_s = 0.02", "retract_speed_m_s = 0.005")],
            "control.phases.retract_speed_m_s = 0.005 must be within [0.007, safety.max_speed_m_s = 0.1]",
        ),
        (
            &[("retract_speed_m_s = 0.02", "retract_speed_m_s = 0.2")],
            "safety.max_speed_m_s = 0.1]",
        ),
        (
            &[(
                "max_speed_m_s = 0.02                  # speed limit along the probe axis under \
                 force control",
                "max_speed_m_s = 0.2",
            )],
            "control.force.max_speed_m_s = 0.2 must be within [0.001, safety.max_speed_m_s = \
             0.1]",
        ),
        (
            &[("settle_timeout_s = 10.0", "settle_timeout_s = 0.1")],
            "planner.settle_timeout_s = 0.1 must be within [0.01, 600] s and longer than \
             control.settle.settle_time_s = 0.2",
        ),
        // Five scores at 30 frames a second take 0.167 s.
        (
            &[("score_timeout_s = 3.0", "score_timeout_s = 0.1")],
            "at least planner.samples_per_eval / imaging.frame_rate_hz = 0.167 s",
        ),
        (
            &[(
                "workspace_z_m = [-0.04, 0.10]",
                "workspace_z_m = [0.01, 0.10]",
            )],
            "safety.workspace_z_m = [0.01, 0.1] must reach the surface",
        ),
        (
            &[(
                "region_origin_m = [-0.6285, -0.2083, 0.05]",
                "region_origin_m = [-1.6285, -0.2083, 0.05]",
            )],
            "kinematics.region_origin_m = [-1.6285, -0.2083, 0.05] must lie within the arm's \
             reach",
        ),
        (
            &[
                ("counts_per_rev = 524288", "counts_per_rev = 268435456"),
                (
                    "quick_stop_decel_rad_s2 = 20.0",
                    "quick_stop_decel_rad_s2 = 200.0",
                ),
            ],
            "arm.quick_stop_decel_rad_s2 = 200 must be at most 100 rad/s^2 at arm.counts_per_rev",
        ),
        (
            &[("timer_slack_ns = 1 ", "timer_slack_ns = 200000 ")],
            "control.realtime.timer_slack_ns = 200000 must be within 1..=100000 ns",
        ),
        (
            &[("contact_force_n = 1.0", "contact_force_n = 0.01")],
            "control.phases.contact_force_n = 0.01 must be at least 0.1",
        ),
        (
            &[("sdo_timeout_ms = 500", "sdo_timeout_ms = 4000000")],
            "arm.sdo_timeout_ms = 4000000 must be within 1..=10000",
        ),
    ];
    for (edits, expected) in cases {
        let err = error_text(&with_all(edits));
        assert!(
            err.contains(expected),
            "{edits:?}: expected {expected:?} in\n{err}"
        );
    }
}

#[test]
fn the_overrides_other_tests_write_stay_accepted() {
    // What hil-tests, the daemons' process tests and the real arm's template set.
    for edits in [
        &[("stall_limit_ms = 100.0", "stall_limit_ms = 30.0")][..],
        &[(
            "ft_sensor_rpy_deg = [0.0, 0.0, 0.0]",
            "ft_sensor_rpy_deg = [0.0, 0.0, 90.0]",
        )],
        &[("crop_px = [0, 0, 256, 256]", "crop_px = [1, 1, 6, 4]")],
        &[("samples_per_eval = 5", "samples_per_eval = 3")],
        &[("samples_per_eval = 5", "samples_per_eval = 4")],
        &[
            ("stale_retract_ticks = 60", "stale_retract_ticks = 5"),
            ("stale_quick_stop_ms = 250.0", "stale_quick_stop_ms = 20.0"),
            ("stall_limit_ms = 100.0", "stall_limit_ms = 5.0"),
        ],
        // The edges of the new ranges are inside them.
        &[
            ("force_max_n = 20.0", "force_max_n = 45.0"),
            ("force_trip_n = 25.0", "force_trip_n = 50.0"),
            ("force_ramp_rate_n_s = 40.0", "force_ramp_rate_n_s = 9.0"),
        ],
        &[("retract_speed_m_s = 0.02", "retract_speed_m_s = 0.1")],
        &[("retract_speed_m_s = 0.02", "retract_speed_m_s = 0.007")],
        &[("exploit_evals = 20", "exploit_evals = 25")],
        &[("exploit_evals = 20", "exploit_evals = 0")],
    ] {
        let text = with_all(edits);
        if let Err(e) = Config::from_toml("sono.toml", &text) {
            panic!("{edits:?}: {e}");
        }
    }
}
