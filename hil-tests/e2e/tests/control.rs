//! The controller as a real process on the fake arm (shared-memory CAN bus): contact, moves,
//! retract, EStop, and each fault of the safety table. Every test also checks that the contact
//! force never exceeded the 20 N limit by more than 2 N, except the force-spike one, whose
//! injected spike is itself above the limit (it checks the trip and the retract instead).

use std::time::Duration;

use sono_hil_e2e::{Rig, summary};
use sono_ipc_types::{
    CommandKind, ContactPhase, ControlMode, Header, ProbeTarget, RejectReason, SensorAxes,
};

const FORCE_LIMIT_N: f64 = 20.0;
const FORCE_MARGIN_N: f64 = 2.0;
const FORCE_TRIP: u32 = 1 << 0;
const HEARTBEAT_LOST: u32 = 1 << 2;
const ESTOP: u32 = 1 << 4;
const FOLLOWING_ERROR: u32 = 1 << 22;

fn rig(name: &str) -> Rig {
    let mut rig = Rig::new(name, |c| c);
    rig.start_controller_on_flat_surface();
    rig
}

fn assert_force_stayed_bounded(rig: &Rig) {
    let max = rig.trace().max_force_n;
    assert!(
        max <= FORCE_LIMIT_N + FORCE_MARGIN_N,
        "contact force reached {max:.2} N\n{}",
        rig.logs()
    );
}

fn inject(rig: &Rig, fault: &[&str]) {
    let mut args = vec!["inject", "--namespace", &rig.namespace];
    args.extend_from_slice(fault);
    let (code, out, err) = rig.run("sono-fake-arm", &args);
    assert_eq!(code, 0, "inject {fault:?}: {out}{err}");
}

#[test]
fn enables_approaches_and_holds_16_n_on_the_flat_surface() {
    let rig = rig("hold");
    let settled = rig.enable_and_settle(0.075, 0.075, 16.0);
    assert!(
        (settled.contact_force_n - 16.0).abs() < 0.5,
        "{}",
        summary(&settled)
    );
    assert!(
        (settled.region_pos_m[0] - 0.075).abs() < 0.002,
        "{}",
        summary(&settled)
    );
    assert_eq!(settled.phase, ContactPhase::Hold as u32);
    std::thread::sleep(Duration::from_millis(500));
    let later = rig.state().unwrap();
    assert!(
        (later.contact_force_n - 16.0).abs() < 0.5,
        "holds the force: {}",
        summary(&later)
    );
    assert_force_stayed_bounded(&rig);
}

#[test]
fn moves_to_a_new_position_under_contact_and_retracts() {
    let rig = rig("move");
    rig.enable_and_settle(0.075, 0.075, 14.0);
    let seq = rig.target(0.10, 0.05, 14.0);
    let moved = rig.wait_for(
        "settled at the second target",
        Duration::from_secs(30),
        |s| s.target_seq == seq && s.settled == 1,
    );
    assert!(
        (moved.region_pos_m[0] - 0.10).abs() < 0.002
            && (moved.region_pos_m[1] - 0.05).abs() < 0.002,
        "{}",
        summary(&moved)
    );
    // Contact was kept during the move.
    let lowest_in_move = rig
        .trace()
        .states
        .iter()
        .rev()
        .take_while(|s| s.target_seq == seq)
        .map(|s| s.contact_force_n)
        .fold(f64::MAX, f64::min);
    assert!(
        lowest_in_move > 10.0,
        "force dropped to {lowest_in_move:.2} N while moving"
    );
    rig.command(CommandKind::Retract);
    let idle = rig.wait_for("retracted", Duration::from_secs(20), |s| {
        s.phase == ContactPhase::Idle as u32
    });
    assert!(
        idle.contact_force_n.abs() < 0.5 && idle.region_pos_m[2] > 0.01,
        "{}",
        summary(&idle)
    );
    assert_force_stayed_bounded(&rig);
}

#[test]
fn estop_quick_stops_and_latches_until_clear_fault() {
    let rig = rig("estop");
    rig.enable_and_settle(0.075, 0.075, 16.0);
    rig.command(CommandKind::EStop);
    let stopped = rig.wait_for("EStopped", Duration::from_secs(2), |s| {
        s.mode == ControlMode::EStopped as u32
    });
    assert!(stopped.fault_bits & ESTOP != 0);
    // A target is refused while stopped.
    rig.target(0.05, 0.05, 12.0);
    let still = rig.wait_for("the target rejected", Duration::from_secs(5), |s| {
        s.rejected[RejectReason::NotEnabled as usize] >= 1
    });
    assert_eq!(
        still.mode,
        ControlMode::EStopped as u32,
        "{}",
        summary(&still)
    );
    assert!(
        still.rejected[RejectReason::NotEnabled as usize] >= 1,
        "{}",
        summary(&still)
    );
    rig.command(CommandKind::ClearFault);
    rig.wait_for("cleared", Duration::from_secs(5), |s| {
        s.fault_bits == 0 && s.mode == ControlMode::Disabled as u32
    });
    assert_force_stayed_bounded(&rig);
}

#[test]
fn rejects_nan_out_of_workspace_too_fast_and_tilted_targets_and_keeps_holding() {
    let rig = rig("reject");
    let before = rig.enable_and_settle(0.075, 0.075, 16.0);
    let mut nan = ProbeTarget::new(Header::new(1, sono_ipc::now_ns()), f64::NAN, 0.05, 16.0);
    rig.raw_target(&nan);
    nan = ProbeTarget::new(Header::new(2, sono_ipc::now_ns()), 0.5, 0.05, 16.0);
    rig.raw_target(&nan);
    rig.raw_target(&ProbeTarget::new(
        Header::new(3, sono_ipc::now_ns()),
        0.05,
        0.05,
        35.0,
    ));
    // Faster than the safety limit (0.10 m/s).
    let mut fast = ProbeTarget::new(Header::new(4, sono_ipc::now_ns()), 0.05, 0.05, 14.0);
    fast.max_speed_m_s = 0.5;
    rig.raw_target(&fast);
    // Valid on the wire, but asking for what this controller does not do (the surface normal):
    // refused, not followed at another orientation than asked.
    let mut tilted = ProbeTarget::new(Header::new(5, sono_ipc::now_ns()), 0.05, 0.05, 14.0);
    tilted.has_orientation = 1;
    tilted.orientation_wxyz = [0.0, 1.0, 0.0, 0.0];
    rig.raw_target(&tilted);
    let after = rig.wait_for("five rejections", Duration::from_secs(2), |s| {
        s.rejected[RejectReason::NonFinite as usize] >= 1
            && s.rejected[RejectReason::OutsideWorkspace as usize] >= 1
            && s.rejected[RejectReason::ForceOutOfRange as usize] >= 1
            && s.rejected[RejectReason::OtherInvalid as usize] >= 2
    });
    assert_eq!(after.target_seq, before.target_seq, "the old target stays");
    assert_eq!(after.mode, ControlMode::Enabled as u32);
    assert!(
        (after.contact_force_n - 16.0).abs() < 1.0,
        "{}",
        summary(&after)
    );
    assert_force_stayed_bounded(&rig);
}

#[test]
fn a_target_with_a_speed_limit_moves_no_faster_than_it_asked() {
    let rig = rig("slow");
    let start = rig.enable_and_settle(0.075, 0.075, 14.0);
    // 30 mm at 10 mm/s (the configured speed is 50 mm/s: 0.6 s).
    let (goal_x, speed) = (0.045, 0.01);
    let seq = sono_ipc::now_ns();
    let mut slow = ProbeTarget::new(Header::new(seq, sono_ipc::now_ns()), goal_x, 0.075, 14.0);
    slow.max_speed_m_s = speed;
    rig.raw_target(&slow);
    let arrived = rig.wait_for("settled at the slow target", Duration::from_secs(30), |s| {
        s.target_seq == seq && s.settled == 1
    });
    // The move's first state on the new target to its first within 1 mm of the goal, by the
    // controller's stamps. A lower bound only: stalls of the VM can only make it longer.
    let trace = rig.trace();
    let on_target = || trace.states.iter().filter(|s| s.target_seq == seq);
    let first = on_target().next().expect("states on the new target");
    let near = on_target()
        .find(|s| (s.region_pos_m[0] - goal_x).abs() < 0.001)
        .expect("a state near the goal");
    let took_s = (near.header.stamp_ns - first.header.stamp_ns) as f64 * 1e-9;
    let travel = (start.region_pos_m[0] - goal_x).abs() - 0.001;
    assert!(
        took_s >= 0.95 * travel / speed,
        "{travel:.4} m in {took_s:.2} s: faster than {speed} m/s\n{}",
        summary(&arrived)
    );
    assert!(
        (arrived.region_pos_m[0] - goal_x).abs() < 0.002,
        "{}",
        summary(&arrived)
    );
    assert_force_stayed_bounded(&rig);
}

#[test]
fn a_tare_is_refused_in_contact_and_done_out_of_contact() {
    let rig = rig("tare");
    let before = rig.enable_and_settle(0.075, 0.075, 14.0);
    let other = RejectReason::OtherInvalid as usize;
    rig.command(CommandKind::TareForceSensor);
    rig.wait_for("the tare refused in contact", Duration::from_secs(2), |s| {
        s.rejected[other] > before.rejected[other]
    });
    rig.command(CommandKind::Retract);
    rig.wait_for("retracted", Duration::from_secs(20), |s| {
        s.phase == ContactPhase::Idle as u32
    });
    // The retract took longer than the sensor's SDO timeout (500 ms): a transfer started for
    // the refused tare would have failed by now, and blocked this one.
    rig.command(CommandKind::TareForceSensor);
    let log_path = rig.dir.join("sono-control.log");
    let started = std::time::Instant::now();
    let log = loop {
        let log = std::fs::read_to_string(&log_path).unwrap_or_default();
        if log.contains("SensorTared") || started.elapsed() > Duration::from_secs(5) {
            break log;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(log.contains("SensorTared"), "no tare confirmed:\n{log}");
    assert!(!log.contains("SensorTareFailed"), "{log}");
    assert_force_stayed_bounded(&rig);
}

#[test]
fn a_force_spike_above_the_trip_retracts_and_latches_a_fault() {
    let rig = rig("spike");
    rig.enable_and_settle(0.075, 0.075, 16.0);
    inject(&rig, &["force-spike", "15", "--duration-ms", "200"]);
    let tripped = rig.wait_for("force trip", Duration::from_secs(2), |s| {
        s.fault_bits & FORCE_TRIP != 0
    });
    assert_eq!(tripped.mode, ControlMode::Faulted as u32);
    let retracted = rig.wait_for("retracted off the surface", Duration::from_secs(10), |s| {
        s.region_pos_m[2] > 0.005
    });
    assert!(retracted.fault_bits & FORCE_TRIP != 0, "stays latched");
}

#[test]
fn the_arm_falling_silent_stops_the_controller() {
    let rig = rig("silent");
    rig.enable_and_settle(0.075, 0.075, 16.0);
    inject(&rig, &["mute"]);
    let faulted = rig.wait_for("a fault", Duration::from_secs(5), |s| {
        s.mode == ControlMode::Faulted as u32
    });
    assert!(faulted.fault_bits != 0, "{}", summary(&faulted));
    assert_force_stayed_bounded(&rig);
}

#[test]
fn joint_readings_that_freeze_while_the_arm_moves_are_a_following_error_and_stop_it() {
    let rig = rig("following");
    rig.enable_and_settle(0.075, 0.075, 14.0);
    // The drives' position readings stop changing (a stuck feed); the F/T sensor's do not.
    inject(&rig, &["freeze", "--nodes", "1,2,3,4,5,6"]);
    rig.target(0.13, 0.075, 14.0);
    let stopped = rig.wait_for("a following error", Duration::from_secs(10), |s| {
        s.fault_bits & FOLLOWING_ERROR != 0
    });
    assert_eq!(
        stopped.mode,
        ControlMode::Faulted as u32,
        "{}",
        summary(&stopped)
    );
    assert_force_stayed_bounded(&rig);
}

#[test]
fn a_lost_heartbeat_quick_stops_and_latches() {
    let rig = rig("heartbeat");
    rig.enable_and_settle(0.075, 0.075, 16.0);
    inject(&rig, &["stop-heartbeats"]);
    let lost = rig.wait_for("heartbeat lost", Duration::from_secs(5), |s| {
        s.fault_bits & HEARTBEAT_LOST != 0
    });
    assert_eq!(lost.mode, ControlMode::Faulted as u32, "{}", summary(&lost));
    assert_force_stayed_bounded(&rig);
}

#[test]
fn a_killed_target_sender_changes_nothing() {
    let mut rig = rig("killed");
    rig.enable_and_settle(0.075, 0.075, 16.0);
    // A planner-like process: sonoctl sends a target and waits for settled; kill it mid-motion.
    let config = rig.config.display().to_string();
    rig.spawn(
        "sonoctl",
        &["--config", &config, "goto", "0.11", "0.09", "14", "--wait"],
    );
    rig.wait_for("moving to the new target", Duration::from_secs(5), |s| {
        (s.target_x_m - 0.11).abs() < 1e-9
    });
    std::thread::sleep(Duration::from_millis(300));
    rig.kill("sonoctl");
    let settled = rig.wait_for("settled at the last target", Duration::from_secs(30), |s| {
        s.settled == 1 && (s.target_x_m - 0.11).abs() < 1e-9
    });
    assert_eq!(settled.mode, ControlMode::Enabled as u32);
    assert!(
        (settled.contact_force_n - 14.0).abs() < 0.5,
        "{}",
        summary(&settled)
    );
    assert_force_stayed_bounded(&rig);
}

#[test]
fn sigterm_retracts_and_disables_before_exiting() {
    let mut rig = rig("sigterm");
    rig.enable_and_settle(0.075, 0.075, 16.0);
    let code = rig.terminate("sono-control", Duration::from_secs(15));
    assert_eq!(code, Some(0), "{}", rig.logs());
    let last = rig.state().unwrap();
    assert!(
        last.contact_force_n.abs() < 0.5 && last.region_pos_m[2] > 0.005,
        "left the surface: {}",
        summary(&last)
    );
    assert_ne!(last.mode, ControlMode::Enabled as u32, "{}", summary(&last));
    assert_force_stayed_bounded(&rig);
}

#[test]
fn a_hand_guided_probe_follows_the_push_keeps_pressing_and_settles_where_it_was_left() {
    let rig = rig("handguide");
    // Refused before there is a contact to guide.
    rig.command(CommandKind::HandGuide);
    rig.wait_for("refused while disabled", Duration::from_secs(2), |s| {
        s.rejected[RejectReason::NotEnabled as usize] >= 1
    });
    // Enabled but in the air: refused too.
    rig.command(CommandKind::Enable);
    rig.wait_for("enabled", Duration::from_secs(10), |s| {
        s.mode == ControlMode::Enabled as u32
    });
    rig.command(CommandKind::HandGuide);
    rig.wait_for("refused out of contact", Duration::from_secs(2), |s| {
        s.rejected[RejectReason::OtherInvalid as usize] >= 1
    });
    rig.enable_and_settle(0.075, 0.075, 14.0);
    // Refused until sliding has confirmed the sensor's mounting.
    rig.command(CommandKind::HandGuide);
    rig.wait_for("refused before the check", Duration::from_secs(2), |s| {
        s.rejected[RejectReason::SensorAxes as usize] == 1
    });
    let start = slide_in_contact(&rig);
    rig.command(CommandKind::HandGuide);
    rig.wait_for("hand guiding", Duration::from_secs(2), |s| {
        s.phase == ContactPhase::HandGuide as u32 && s.settled == 0 && s.target_seq == 0
    });
    // A push inside the 3 N deadband moves nothing.
    inject(&rig, &["hand-push-x", "2"]);
    std::thread::sleep(Duration::from_millis(300));
    let still = rig.state().unwrap();
    assert!(
        (still.region_pos_m[0] - start.region_pos_m[0]).abs() < 0.001,
        "{}",
        summary(&still)
    );
    // 8 N along +x: it follows, along x only.
    inject(&rig, &["hand-push-x", "8"]);
    rig.wait_for("pushed 10 mm along +x", Duration::from_secs(10), |s| {
        s.region_pos_m[0] > start.region_pos_m[0] + 0.010
    });
    inject(&rig, &["hand-push-x", "0"]);
    std::thread::sleep(Duration::from_millis(300));
    let guided: Vec<_> = rig
        .trace()
        .states
        .iter()
        .filter(|s| s.phase == ContactPhase::HandGuide as u32)
        .map(|s| (s.contact_force_n, s.region_pos_m[1]))
        .collect();
    let drift = guided
        .iter()
        .map(|g| (g.1 - start.region_pos_m[1]).abs())
        .fold(0.0, f64::max);
    assert!(drift < 0.001, "y moved {drift} m under a push along x");
    // 8 N along -y (the sensor's y axis is region -y: a sign slip would run the other way).
    inject(&rig, &["hand-push-y", "-8"]);
    rig.wait_for("pushed 10 mm along -y", Duration::from_secs(10), |s| {
        s.region_pos_m[1] < start.region_pos_m[1] - 0.010
    });
    inject(&rig, &["hand-push-y", "0"]);
    std::thread::sleep(Duration::from_millis(300));
    let left = rig.state().unwrap();
    assert_eq!(left.phase, ContactPhase::HandGuide as u32);
    let lowest = rig
        .trace()
        .states
        .iter()
        .filter(|s| s.phase == ContactPhase::HandGuide as u32)
        .map(|s| s.contact_force_n)
        .fold(f64::MAX, f64::min);
    assert!(lowest > 10.0, "force dropped to {lowest:.2} N while guided");
    // Hold: it settles where the hand left it, at the force it pressed with.
    rig.command(CommandKind::Hold);
    let settled = rig.wait_for("settled where left", Duration::from_secs(5), |s| {
        s.phase == ContactPhase::Hold as u32 && s.settled == 1
    });
    let moved = |a: &sono_ipc_types::RobotState, b: &sono_ipc_types::RobotState| {
        (a.region_pos_m[0] - b.region_pos_m[0]).hypot(a.region_pos_m[1] - b.region_pos_m[1])
    };
    assert!(
        moved(&settled, &left) < 0.0015 && (settled.contact_force_n - 14.0).abs() < 0.5,
        "{}",
        summary(&settled)
    );
    // Now the push moves nothing.
    inject(&rig, &["hand-push-x", "8"]);
    std::thread::sleep(Duration::from_millis(500));
    let held = rig.state().unwrap();
    assert!(moved(&held, &settled) < 0.0005, "{}", summary(&held));
    // Guided again, still pushed: a target ends the guiding and the probe goes to it.
    rig.command(CommandKind::HandGuide);
    rig.wait_for("hand guiding again", Duration::from_secs(2), |s| {
        s.phase == ContactPhase::HandGuide as u32
    });
    let seq = rig.target(0.075, 0.075, 14.0);
    let back = rig.wait_for("settled at the target", Duration::from_secs(10), |s| {
        s.target_seq == seq && s.settled == 1
    });
    assert!(
        (back.region_pos_m[0] - 0.075).abs() < 0.001
            && (back.region_pos_m[1] - 0.075).abs() < 0.001,
        "{}",
        summary(&back)
    );
    // An EStop while guided and pushed: stopped where it is, guiding over.
    rig.command(CommandKind::HandGuide);
    rig.wait_for("hand guiding a third time", Duration::from_secs(2), |s| {
        s.phase == ContactPhase::HandGuide as u32
    });
    rig.command(CommandKind::EStop);
    let stopped = rig.wait_for("EStopped", Duration::from_secs(2), |s| {
        s.mode == ControlMode::EStopped as u32
    });
    std::thread::sleep(Duration::from_millis(300));
    let after = rig.state().unwrap();
    assert_ne!(
        after.phase,
        ContactPhase::HandGuide as u32,
        "{}",
        summary(&after)
    );
    assert!(moved(&after, &stopped) < 0.001, "{}", summary(&after));
    inject(&rig, &["hand-push-x", "0"]);
    assert_force_stayed_bounded(&rig);
}

/// Slides the settled probe in contact through a 20 mm square's corners, as a scan moves it
/// between poses; returns the last settled state.
fn slide_in_contact(rig: &Rig) -> sono_ipc_types::RobotState {
    let mut last = None;
    for (x, y) in [
        (0.095, 0.075),
        (0.095, 0.095),
        (0.075, 0.095),
        (0.075, 0.075),
    ] {
        let seq = rig.target(x, y, 14.0);
        last = Some(
            rig.wait_for("settled after sliding", Duration::from_secs(10), |s| {
                s.target_seq == seq && s.settled == 1
            }),
        );
    }
    last.unwrap()
}

#[test]
fn a_sensor_turned_as_the_config_says_passes_the_friction_check_and_guides_along_the_push() {
    // The sensor is mounted a quarter turn about the probe axis, and the config says so.
    let mut rig = Rig::new("axes-configured", |c| {
        c.replacen(
            "ft_sensor_rpy_deg = [0.0, 0.0, 0.0]",
            "ft_sensor_rpy_deg = [0.0, 0.0, 90.0]",
            1,
        )
    });
    rig.start_controller_on_flat_surface();
    let start = rig.enable_and_settle(0.075, 0.075, 14.0);
    assert_eq!(
        start.sensor_axes,
        SensorAxes::Unchecked as u32,
        "no sliding yet"
    );
    let slid = slide_in_contact(&rig);
    assert_eq!(
        slid.sensor_axes,
        SensorAxes::Agrees as u32,
        "{} deg",
        slid.sensor_axes_angle_deg
    );
    assert!(
        slid.sensor_axes_angle_deg.abs() < 20.0,
        "friction read {} deg off the motion",
        slid.sensor_axes_angle_deg
    );
    rig.command(CommandKind::HandGuide);
    rig.wait_for("hand guiding", Duration::from_secs(2), |s| {
        s.phase == ContactPhase::HandGuide as u32
    });
    inject(&rig, &["hand-push-x", "8"]);
    rig.wait_for("pushed 10 mm along +x", Duration::from_secs(10), |s| {
        s.region_pos_m[0] > slid.region_pos_m[0] + 0.010
    });
    inject(&rig, &["hand-push-x", "0"]);
    let guided = rig.state().unwrap();
    assert!(
        (guided.region_pos_m[1] - slid.region_pos_m[1]).abs() < 0.001,
        "a push along x moved y: {}",
        summary(&guided)
    );
    rig.command(CommandKind::Hold);
    assert_force_stayed_bounded(&rig);
}

#[test]
fn a_sensor_turned_otherwise_than_configured_is_found_by_friction_and_refuses_hand_guiding() {
    // The config says the sensor's axes are the tool's; it is mounted half a turn about the
    // probe axis. The probe-axis force is right (the scan's contact works), the lateral reading
    // is reversed: guided, the probe would run from the hand and friction would push it on.
    let mut rig = Rig::new("axes-turned", |c| c);
    rig.start_controller_on_flat_surface_with(&["--ft-mount-rpy-deg", "0,0,180"]);
    rig.enable_and_settle(0.075, 0.075, 14.0);
    let slid = slide_in_contact(&rig);
    assert_eq!(
        slid.sensor_axes,
        SensorAxes::Disagrees as u32,
        "{} deg",
        slid.sensor_axes_angle_deg
    );
    assert!(
        slid.sensor_axes_angle_deg.abs() > 160.0,
        "friction read {} deg off the motion",
        slid.sensor_axes_angle_deg
    );
    rig.command(CommandKind::HandGuide);
    rig.wait_for("hand guiding refused", Duration::from_secs(2), |s| {
        s.rejected[RejectReason::SensorAxes as usize] == 1
            && s.last_reject_reason == RejectReason::SensorAxes as u32
    });
    let config = rig.config.display().to_string();
    let (code, out, err) = rig.run(
        "sonoctl",
        &[
            "--config",
            &config,
            "--namespace",
            &rig.namespace,
            "hand-guide",
        ],
    );
    assert_eq!(code, 4, "{out}{err}");
    // It names the mounting the friction points to: half a turn about the probe axis.
    let suggested: Vec<f64> = err
        .split("puts it at about ft_sensor_rpy_deg = [")
        .nth(1)
        .and_then(|rest| rest.split(']').next())
        .map(|list| list.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .unwrap_or_else(|| panic!("no suggested mounting in: {err}"));
    assert!(
        suggested[0].abs() < 1.0 && suggested[1].abs() < 1.0 && suggested[2].abs() > 175.0,
        "{suggested:?}: {err}"
    );
    let (code, out, err) = rig.run(
        "sonoctl",
        &["--config", &config, "--namespace", &rig.namespace, "status"],
    );
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("NOT mounted as configured"), "{out}");
    // Hand guiding never started; scans go on (position control does not use the lateral
    // reading).
    let now = rig.state().unwrap();
    assert_eq!(now.phase, ContactPhase::Hold as u32, "{}", summary(&now));
    assert!(
        rig.logs()
            .contains("is turned from what [kinematics] ft_sensor_rpy_deg says"),
        "the controller's log says why:\n{}",
        rig.logs()
    );
    assert_force_stayed_bounded(&rig);
}
