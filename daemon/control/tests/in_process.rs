//! The controller's tick logic ([`Controller`]) in-process against the HIL fake arm, in
//! simulated time: every tick the arm's frames go to `on_frame`, then `step` runs and its frames
//! go to the arm. No processes, no clock, no scheduler: what these tests check (allocation,
//! what a faulted or silent sensor does to a hand-guided probe) does not depend on the VM's
//! stalls. The real-process tests are in `hil-tests/e2e`.

mod common;

use common::*;

#[test]
fn the_controller_allocates_nothing_from_start_up_through_contact_sliding_guiding_and_stops() {
    // The counter counts (a test that cannot fail is no test).
    let before = allocations();
    counted(|| drop(std::hint::black_box(Box::new(1u64))));
    assert_eq!(allocations() - before, 1);
    let mut b = Bench::pressing();
    // Sliding in contact feeds the sensor-mounting check.
    let slid = slide(&mut b);
    assert_eq!(slid.sensor_axes, SensorAxes::Agrees as u32);
    b.hand_guided();
    b.arm.faults_mut().hand_push_n = [8.0, 0.0];
    b.run_for(0.5);
    b.arm.faults_mut().hand_push_n = [0.0, 0.0];
    b.command(CommandKind::Hold);
    b.run_until("settled after guiding", 5.0, |s| s.settled == 1);
    b.command(CommandKind::Retract);
    b.run_until("retracted", 10.0, |s| s.phase == ContactPhase::Idle as u32);
    b.command(CommandKind::EStop);
    b.run_until("EStopped", 1.0, |s| s.mode == ControlMode::EStopped as u32);
    b.command(CommandKind::ClearFault);
    b.run_for(0.5);
    assert!(b.seq > 5000, "only {} ticks", b.seq);
    assert_eq!(
        b.allocations, 0,
        "the controller allocated {} times in {} ticks",
        b.allocations, b.seq
    );
}

#[test]
fn the_state_says_when_a_hold_keeps_the_probe_off_its_target_and_a_new_target_resumes() {
    let mut b = Bench::pressing();
    let seq = b.target(0.095, 0.075, 14.0);
    b.run_until("on its way", 1.0, |s| s.region_pos_m[0] > 0.08);
    b.command(CommandKind::Hold);
    let held = b.run_until("held", 0.1, |s| s.held == 1);
    // Braked short of the target, with the target's number still on it: only `held` tells a
    // client (the planner) why nothing is going to settle there.
    let later = b.run_for(2.0);
    assert_eq!((later.held, later.settled, later.target_seq), (1, 0, seq));
    assert!(
        (later.region_pos_m[0] - held.region_pos_m[0]).abs() < 0.005,
        "{} -> {}",
        held.region_pos_m[0],
        later.region_pos_m[0]
    );
    assert!(later.region_pos_m[0] < 0.094, "{}", later.region_pos_m[0]);
    let s = b.settle_at(0.095, 0.075, 14.0);
    assert_eq!(s.held, 0);
    b.command(CommandKind::Hold);
    b.run_until("held", 0.1, |s| s.held == 1);
    b.command(CommandKind::Retract);
    let s = b.run_until("retracting", 0.1, |s| {
        s.phase == ContactPhase::Retract as u32
    });
    assert_eq!(s.held, 0, "a retract is never held");
}

#[test]
fn a_target_sent_before_a_hold_reached_the_controller_does_not_resume_the_probe() {
    let mut b = Bench::pressing();
    b.target(0.095, 0.075, 14.0);
    b.run_until("on its way", 1.0, |s| s.region_pos_m[0] > 0.08);
    // The planner's next target, published half a millisecond before the operator's Hold was
    // taken, arrives in the Hold's tick and in the next one.
    let sent = b.now_ns - 500_000;
    b.command(CommandKind::Hold);
    b.target_stamped(0.060, 0.075, 14.0, sent);
    let held = b.run_until("held", 0.1, |s| s.held == 1);
    b.target_stamped(0.060, 0.075, 14.0, sent);
    let later = b.run_for(1.0);
    let stale = RejectReason::Stale as usize;
    assert_eq!(later.rejected[stale] - held.rejected[stale], 1);
    assert_eq!(held.rejected[stale], 1);
    assert_eq!(
        later.held, 1,
        "a target from before the Hold resumed the probe"
    );
    assert!(
        (later.region_pos_m[0] - held.region_pos_m[0]).abs() < 0.005,
        "{} -> {}",
        held.region_pos_m[0],
        later.region_pos_m[0]
    );
    // One sent after the Hold is the sender's new decision: it resumes.
    let s = b.settle_at(0.060, 0.075, 14.0);
    assert_eq!((s.held, s.rejected[stale]), (0, 2));
}

#[test]
fn a_target_sent_before_a_retract_does_not_bring_the_probe_back_down() {
    let mut b = Bench::pressing();
    b.command(CommandKind::Retract);
    b.run_until("retracted", 10.0, |s| s.phase == ContactPhase::Idle as u32);
    // A retract asked of a probe that is already up, and a target sent just before it: the
    // target would start an approach from Idle.
    let sent = b.now_ns - 200_000;
    b.command(CommandKind::Retract);
    b.run_for(0.002);
    b.target_stamped(0.075, 0.075, 14.0, sent);
    let s = b.run_for(0.5);
    assert_eq!(s.phase, ContactPhase::Idle as u32);
    assert_eq!(s.rejected[RejectReason::Stale as usize], 1);
    b.settle_at(0.075, 0.075, 14.0);
}

/// Presses, lets `upset` act on the bench, and returns the state once `bit` is latched.
fn pressing_until_fault(upset: impl FnOnce(&mut Bench), bit: u32) -> (Bench, RobotState) {
    let mut b = Bench::pressing();
    upset(&mut b);
    let s = b.run_until("the fault latched", 0.05, |s| s.fault_bits & bit != 0);
    assert_eq!(s.mode, ControlMode::Faulted as u32);
    (b, s)
}

#[test]
fn a_drive_that_leaves_nmt_operational_while_pressing_is_a_fault_and_stops_the_arm() {
    // Drive 1's heartbeat says pre-operational: it no longer takes set-points.
    let preop = CanFrame::new(0x701, &[0x7F]).unwrap();
    let (mut b, _) = pressing_until_fault(|b| b.inject.push(preop), faults::DRIVE_STOPPED);
    assert!(
        b.events
            .iter()
            .any(|e| matches!(e, Event::DriveStopped { node: 1 }))
    );
    let later = b.run_for(0.5);
    assert_ne!(later.fault_bits & faults::DRIVE_STOPPED, 0, "latched");
    // Its next heartbeats say Operational again (the fake drive never left): cleared, the arm
    // waits for a new Enable.
    b.command(CommandKind::ClearFault);
    let s = b.run_for(0.1);
    assert_eq!((s.fault_bits, s.mode), (0, ControlMode::Disabled as u32));
}

#[test]
fn a_drive_that_quick_stops_by_itself_is_a_fault_and_is_not_re_enabled_unasked() {
    let (mut b, s) =
        pressing_until_fault(|b| b.drive_quick_stops_once = true, faults::DRIVE_STOPPED);
    // Without the fault the controller would walk the drive back to Operation enabled and go
    // on pressing.
    let later = b.run_for(1.0);
    assert_eq!(later.mode, ControlMode::Faulted as u32);
    assert_ne!(later.fault_bits & faults::DRIVE_STOPPED, 0);
    assert!(
        lateral(&later, &s) < 0.002 && (later.region_pos_m[2] - s.region_pos_m[2]).abs() < 0.002,
        "moved after the stop"
    );
}

#[test]
fn a_joint_whose_reading_freezes_while_the_arm_moves_is_a_following_error_and_stops_it() {
    let mut b = Bench::pressing();
    // The drives follow, but their position readings stay those of the freeze (a stuck
    // encoder feed): the controller's pose estimate would no longer be the arm's. The F/T
    // sensor is not frozen (that is staleness, caught by its sequence numbers).
    let faults = b.arm.faults_mut();
    faults.nodes = NodeMask(0b0011_1111);
    faults.freeze_feedback = true;
    b.target(0.14, 0.075, 14.0);
    let s = b.run_until("the following error latched", 5.0, |s| {
        s.fault_bits & faults::FOLLOWING_ERROR != 0
    });
    assert_eq!(s.mode, ControlMode::Faulted as u32);
    assert_eq!(
        s.fault_bits & faults::DRIVE_FAULT,
        0,
        "the drives did follow"
    );
    assert!(
        b.events
            .iter()
            .any(|e| matches!(e, Event::FollowingError { error_mrad, .. } if *error_mrad >= 50)),
        "{:?}",
        b.events
    );
    // Quick stop: the arm itself (not its frozen reading) stops within the ramp.
    let at_fault = b.arm.tip_region_m();
    b.run_for(0.2);
    let stopped = b.arm.tip_region_m();
    b.run_for(1.0);
    let later = b.arm.tip_region_m();
    assert!(tip_moved(at_fault, stopped) < 0.01, "ramp too long");
    assert!(tip_moved(stopped, later) < 1e-4, "moved after the stop");
    for joint in 0..6 {
        assert_ne!(
            b.arm.drive(joint).unwrap().state(),
            DriveState::OperationEnabled,
            "joint {joint}"
        );
    }
    // The frozen statuswords still say "enabled": ClearFault must not take that for an arm in
    // use and walk the quick-stopped drives back into following.
    b.command(CommandKind::ClearFault);
    for _ in 0..200 {
        let s = b.tick();
        assert_ne!(
            s.mode,
            ControlMode::Enabled as u32,
            "re-enabled by ClearFault"
        );
    }
    assert!(
        tip_moved(later, b.arm.tip_region_m()) < 1e-4,
        "moved after ClearFault"
    );
}

#[test]
fn a_joint_too_slow_for_its_commands_is_stopped_by_the_window_the_config_gave_its_drive() {
    let mut b = Bench::configured(|c| c.arm.following_error_rad = 0.08, [0.0; 3]);
    let mut params = b.arm.params().clone();
    params.ft.force_noise_n = 0.0;
    params.ft.torque_noise_nm = 0.0;
    b.arm = FakeArm::new(params, FlatSpring::default());
    b.run_until("drives configured", 10.0, |s| {
        s.mode == ControlMode::Disabled as u32
    });
    // The start-up wrote the configured window and time to every drive (0x6065, 0x6066).
    let counts = (0.08_f64 * 524_288.0 / std::f64::consts::TAU).round() as u32;
    for joint in 0..6 {
        let od = b.arm.drive(joint).unwrap().objects();
        assert_eq!(
            (od.following_error_window, od.following_error_timeout_ms),
            (counts, 10),
            "joint {joint}"
        );
    }
    b.command(CommandKind::Enable);
    b.run_until("enabled", 5.0, |s| s.mode == ControlMode::Enabled as u32);
    b.settle_at(0.075, 0.075, 14.0);
    // Now every joint can turn at 0.01 rad/s only (a blocked or overloaded joint): the move
    // across the region outruns it.
    for joint in 0..6 {
        let drive = b.arm.drive_mut(joint).unwrap();
        let mut p = drive.params().joint;
        p.max_velocity_rad_s = 0.01;
        drive.set_joint_params(p);
    }
    b.target(0.14, 0.075, 14.0);
    let s = b.run_until("a following error latched", 10.0, |s| {
        s.fault_bits & (faults::FOLLOWING_ERROR | faults::DRIVE_FAULT) != 0
    });
    assert_eq!(s.mode, ControlMode::Faulted as u32);
    let at_fault = b.arm.tip_region_m();
    b.run_for(0.5);
    let later = b.arm.tip_region_m();
    let moved = tip_moved(at_fault, later);
    assert!(moved < 0.005, "moved {moved} m after the fault");
}

/// Presses, then settles at each of `moves` with the fake arm's feedback `delay_cycles` late;
/// no fault, and no following error on the way.
fn moves_without_following_error(delay_cycles: u32, moves: &[(f64, f64, f64)]) {
    let mut b = Bench::pressing();
    b.arm.faults_mut().delay_cycles = delay_cycles;
    for &(x, y, f) in moves {
        let s = b.settle_at(x, y, f);
        assert_eq!(s.fault_bits, 0, "at ({x}, {y}, {f})");
    }
    assert!(
        !b.events
            .iter()
            .any(|e| matches!(e, Event::FollowingError { .. }))
    );
}

#[test]
fn a_healthy_arm_whose_feedback_arrives_two_cycles_late_has_no_following_error() {
    moves_without_following_error(2, &[(0.02, 0.03, 14.0), (0.13, 0.12, 14.0)]);
}

#[test]
fn a_healthy_arm_moving_across_the_region_has_no_following_error() {
    moves_without_following_error(
        0,
        &[
            (0.01, 0.01, 10.0),
            (0.14, 0.14, 18.0),
            (0.01, 0.14, 12.0),
            (0.14, 0.01, 20.0),
        ],
    );
}

#[test]
fn an_emcy_too_short_to_read_is_still_an_emergency() {
    let short = CanFrame::new(0x081, &[0x10, 0x23]).unwrap();
    let (b, _) = pressing_until_fault(
        |b| b.inject.push(short),
        sono_motion::FaultBits::EMCY.bits(),
    );
    assert!(
        b.events
            .iter()
            .any(|e| matches!(e, Event::UnreadableEmcy { node: 1 }))
    );
}

#[test]
fn a_saturated_force_axis_is_a_sensor_fault_not_a_reading() {
    // Fy saturated (the bit, whatever the value says): "at least 256 N" on that axis, far
    // above the trip; lifted off.
    let (mut b, _) = pressing_until_fault(|b| b.sensor_status = 1 << 1, faults::SENSOR_FAULT);
    let s = b.run_until("retracting", 0.2, |s| {
        s.phase == ContactPhase::Retract as u32
    });
    assert_ne!(s.fault_bits & sono_motion::FaultBits::FORCE_TRIP.bits(), 0);
}

#[test]
fn clearing_a_fault_while_pressing_keeps_the_drives_enabled_and_holds() {
    let mut b = Bench::pressing();
    // One frame of the sensor reporting a fault: latched, nothing else stopped.
    b.sensor_status = FtStatus::FAULT;
    b.tick();
    b.sensor_status = 0;
    let faulted = b.run_for(0.2);
    assert_eq!(faulted.mode, ControlMode::Faulted as u32);
    assert_ne!(faulted.phase, ContactPhase::Retract as u32);
    b.command(CommandKind::ClearFault);
    let s = b.run_for(0.5);
    // Before, every drive was sent a fault reset, whose first controlword disables the
    // voltage: the torque went off a pressing arm.
    assert_eq!(
        (s.mode, s.fault_bits, s.held),
        (ControlMode::Enabled as u32, 0, 1)
    );
    assert!(
        (s.contact_force_n - 14.0).abs() < 1.5,
        "{}",
        s.contact_force_n
    );
    b.command(CommandKind::Retract);
    b.run_until("retracted", 10.0, |s| s.phase == ContactPhase::Idle as u32);
}

#[test]
fn an_enable_with_the_probe_outside_the_workspace_box_is_refused() {
    // The box ends 1 cm above the surface: the arm's home pose (retract height and more) is
    // above it, and enabling would pull the probe down into the box unasked.
    let mut b = Bench::configured(|cfg| cfg.safety.workspace_z_m = [-0.04, 0.01], [0.0; 3]);
    let s = b.run_until("drives configured", 10.0, |s| {
        s.mode == ControlMode::Disabled as u32
    });
    assert!(s.region_pos_m[2] > 0.011, "{:?}", s.region_pos_m);
    b.command(CommandKind::Enable);
    let later = b.run_for(0.5);
    assert_eq!(later.mode, ControlMode::Disabled as u32);
    assert_eq!(later.rejected[RejectReason::OutsideWorkspace as usize], 1);
    assert!(
        (later.region_pos_m[2] - s.region_pos_m[2]).abs() < 1e-4,
        "moved"
    );
    // Inside the box (the shipped one), the same arm enables.
    let mut b = Bench::new();
    b.run_until("drives configured", 10.0, |s| {
        s.mode == ControlMode::Disabled as u32
    });
    b.command(CommandKind::Enable);
    b.run_until("enabled", 5.0, |s| s.mode == ControlMode::Enabled as u32);
}

#[test]
fn bus_errors_are_one_event_per_stretch_of_ticks_with_errors() {
    let mut b = Bench::new();
    b.run_for(0.01);
    let bus_events = |b: &Bench| -> Vec<Event> {
        b.events
            .iter()
            .filter(|e| matches!(e, Event::BusError(_)))
            .cloned()
            .collect()
    };
    for _ in 0..10 {
        b.ctl.on_bus_error(&sono_canbus::BusError::TxFull);
        b.tick();
    }
    assert_eq!(bus_events(&b).len(), 1, "{:?}", bus_events(&b));
    b.run_for(0.002);
    b.ctl
        .on_bus_error(&sono_canbus::BusError::Overrun { lost: 3 });
    b.tick();
    assert_eq!(
        bus_events(&b)[1..],
        [Event::BusError(sono_canbus::BusError::Overrun { lost: 3 })]
    );
    // A failing bus: every tick's sends fail, and inside that stretch the CAN controller goes
    // error passive, then bus-off, each reported once per frame it sends: each new state is
    // logged, its repeats are not.
    b.run_for(0.002);
    let report = |classes, controller| {
        sono_canbus::BusError::Controller(sono_canbus::ControllerReport {
            classes,
            controller,
            counters: [0; 2],
        })
    };
    let (passive, bus_off) = (report(0x204, 0x20), report(0x240, 0));
    for i in 0..10 {
        b.ctl.on_bus_error(&sono_canbus::BusError::TxFull);
        b.ctl.on_bus_error(if i < 5 { &passive } else { &bus_off });
        b.tick();
    }
    let events = bus_events(&b);
    assert_eq!(
        events[2..],
        [
            Event::BusError(sono_canbus::BusError::TxFull),
            Event::BusError(passive),
            Event::BusError(bus_off)
        ]
    );
    assert_eq!(events[4].level(), tracing::Level::ERROR);
    assert_eq!(events[3].level(), tracing::Level::WARN);
}

#[test]
fn a_hold_in_the_same_tick_as_a_retract_does_not_cancel_the_retract() {
    let mut b = Bench::pressing();
    b.command(CommandKind::Retract);
    b.command(CommandKind::Hold);
    let s = b.run_until("retracting", 0.1, |s| {
        s.phase == ContactPhase::Retract as u32
    });
    assert_eq!(s.held, 0);
    b.run_until("retracted", 10.0, |s| s.phase == ContactPhase::Idle as u32);
}

#[test]
fn a_sensor_reporting_a_fault_while_hand_guided_stops_the_probe_where_it_is() {
    let mut b = Bench::pressing();
    slide(&mut b);
    let guided = b.hand_guided();
    b.arm.faults_mut().hand_push_n = [8.0, 0.0];
    let moving = b.run_for(0.5);
    b.sensor_status = FtStatus::FAULT;
    let faulted = b.run_until("sensor fault latched", 0.05, |s| {
        s.fault_bits & faults::SENSOR_FAULT != 0
    });
    let after = b.run_for(1.0);
    assert_ne!(after.phase, ContactPhase::HandGuide as u32);
    assert!(
        lateral(&moving, &guided) > 0.003,
        "the push moved the probe before the fault"
    );
    // Braking from at most 20 mm/s within 1 m/s^2 takes 0.2 mm; the push goes on.
    assert!(
        lateral(&after, &faulted) < 0.002,
        "moved {:.4} m after the fault",
        lateral(&after, &faulted)
    );
    assert!(
        b.events
            .iter()
            .any(|e| matches!(e, Event::FaultLatched { bits } if bits & faults::SENSOR_FAULT != 0))
    );
}

#[test]
fn a_silent_sensor_while_hand_guided_stops_the_push_and_the_staleness_policy_retracts() {
    let mut b = Bench::pressing();
    slide(&mut b);
    let guided = b.hand_guided();
    b.arm.faults_mut().hand_push_n = [8.0, 0.0];
    b.run_for(0.5);
    let muted_at = b.tick();
    assert!(
        lateral(&muted_at, &guided) > 0.003,
        "the push moved the probe"
    );
    let sw = b.arm.faults_mut();
    sw.nodes = NodeMask::SENSOR;
    sw.mute = true;
    let stale_bit = sono_motion::FaultBits::FEEDBACK_STALE.bits();
    let stale = b.run_until("feedback stale latched", 1.0, |s| {
        s.fault_bits & stale_bit != 0
    });
    // The last push is not repeated: no fresh reading, no push.
    assert!(
        lateral(&stale, &muted_at) < 0.002,
        "moved {:.4} m on a silent sensor",
        lateral(&stale, &muted_at)
    );
    let retracted = b.run_until("retracted off the surface", 10.0, |s| {
        s.region_pos_m[2] > 0.0 && s.phase != ContactPhase::HandGuide as u32
    });
    assert!(lateral(&retracted, &muted_at) < 0.002);
}

/// Slides the pressing probe through a 20 mm square's corners, as a scan moves it.
fn slide(b: &mut Bench) -> RobotState {
    for (x, y) in [(0.095, 0.075), (0.095, 0.095), (0.075, 0.095)] {
        b.settle_at(x, y, 14.0);
    }
    b.settle_at(0.075, 0.075, 14.0)
}

#[test]
fn a_quarter_turned_sensor_is_found_and_the_suggested_mounting_makes_it_guide_along_the_push() {
    // Mounted a quarter turn about the probe axis; the config says it is not turned.
    let mut b = Bench::mounted([0.0; 3], [0.0, 0.0, 90.0]).press();
    let slid = slide(&mut b);
    assert_eq!(slid.sensor_axes, SensorAxes::Disagrees as u32);
    assert!(
        (slid.sensor_axes_angle_deg.abs() - 90.0).abs() < 5.0,
        "{} deg",
        slid.sensor_axes_angle_deg
    );
    b.command(CommandKind::HandGuide);
    let refused = b.run_for(0.05);
    assert_ne!(refused.phase, ContactPhase::HandGuide as u32);
    assert_eq!(
        refused.rejected[sono_ipc_types::RejectReason::SensorAxes as usize],
        1
    );
    assert!(
        b.events
            .iter()
            .any(|e| matches!(e, Event::SensorAxes { verdict: 2, .. }))
    );

    // The mounting the friction points to is the real one; configured so, all agrees.
    let fixed = sono_motion::sensor_axes::corrected_mounting(
        [0.0; 3],
        slid.sensor_axes_angle_deg.to_radians(),
    );
    let turned = sono_motion::sensor_axes::mounting(fixed);
    let real = sono_motion::sensor_axes::mounting([0.0, 0.0, 90.0]);
    assert!(
        turned.angle_to(&real).to_degrees() < 5.0,
        "suggested {fixed:?} for a sensor at [0, 0, 90]"
    );
    let mut b = Bench::mounted(fixed, [0.0, 0.0, 90.0]).press();
    let slid = slid_and_checked(&mut b);
    let guided = b.hand_guided();
    b.arm.faults_mut().hand_push_n = [8.0, 0.0];
    let pushed = b.run_for(0.5);
    let (dx, dy) = (
        pushed.region_pos_m[0] - guided.region_pos_m[0],
        pushed.region_pos_m[1] - guided.region_pos_m[1],
    );
    assert!(
        dx > 0.003 && dy.abs() < 0.1 * dx,
        "pushed along +x, moved ({dx:.4}, {dy:.4}) m; check at {} deg",
        slid.sensor_axes_angle_deg
    );
    // A hand's push is no reference for the check: guided ticks leave its evidence alone.
    assert_eq!(pushed.sensor_axes_angle_deg, slid.sensor_axes_angle_deg);
}

fn slid_and_checked(b: &mut Bench) -> RobotState {
    let slid = slide(b);
    assert_eq!(slid.sensor_axes, SensorAxes::Agrees as u32);
    assert!(
        slid.sensor_axes_angle_deg.abs() < 5.0,
        "{} deg",
        slid.sensor_axes_angle_deg
    );
    slid
}

#[test]
fn a_lateral_bias_is_fitted_apart_from_friction_and_a_large_one_refuses_hand_guiding() {
    // The sensor reads 2 N sideways with nothing pushing (untared, drifting, or a sloped pad).
    let mut b = Bench::new();
    b.arm_mut_ft_offset([2.0, 0.0, 0.0]);
    let mut b = b.press();
    // A slide one way cannot tell the bias from friction: no verdict, however long.
    b.settle_at(0.125, 0.075, 14.0);
    let one_way = b.settle_at(0.135, 0.075, 14.0);
    assert_eq!(one_way.sensor_axes, SensorAxes::Unchecked as u32);
    // Round a square it can: the friction runs along the motion, the bias is fitted apart.
    b.settle_at(0.075, 0.075, 14.0);
    let slid = slide(&mut b);
    assert_eq!(slid.sensor_axes, SensorAxes::Agrees as u32);
    assert!(
        slid.sensor_axes_angle_deg.abs() < 5.0,
        "{}",
        slid.sensor_axes_angle_deg
    );
    let logged = b.events.iter().find_map(|e| match e {
        Event::SensorAxes {
            bias_dn,
            friction_dn,
            ..
        } => Some((*bias_dn, *friction_dn)),
        _ => None,
    });
    let (bias_dn, friction_dn) = logged.expect("the verdict is logged");
    assert!((18..=22).contains(&bias_dn), "bias {bias_dn} dN");
    assert!(
        (10..=18).contains(&friction_dn),
        "friction {friction_dn} dN (0.1 x 14 N)"
    );
    // 2 N standing is more than half the 3 N deadband: guided, a released probe would move by
    // itself.
    b.command(CommandKind::HandGuide);
    let refused = b.run_for(0.05);
    assert_ne!(refused.phase, ContactPhase::HandGuide as u32);
    assert_eq!(
        refused.rejected[sono_ipc_types::RejectReason::SensorAxes as usize],
        1
    );
}

/// Enables and sends a 14 N target at the centre; runs until `fault` latches (at most 20 s)
/// and 3 s more; returns the highest true contact force and the state.
fn press_until_fault(b: &mut Bench, fault: u32) -> (f64, RobotState) {
    b.run_until("drives configured", 10.0, |s| {
        s.mode == ControlMode::Disabled as u32
    });
    b.command(CommandKind::Enable);
    b.run_until("enabled", 5.0, |s| s.mode == ControlMode::Enabled as u32);
    b.target(0.075, 0.075, 14.0);
    let mut worst: f64 = 0.0;
    for _ in 0..20_000 {
        let s = b.tick();
        worst = worst.max(b.arm.contact_force_n());
        if s.fault_bits & fault != 0 {
            break;
        }
    }
    (worst, b.run_for(3.0))
}

#[test]
fn a_config_that_turns_the_sensor_upside_down_is_caught_at_a_few_newtons_and_retracts() {
    // Roll 180 degrees in the config, none on the arm: pressing reads as pulling, so the
    // approach would never see the contact it makes.
    let mut b = Bench::mounted([180.0, 0.0, 0.0], [0.0; 3]);
    let (worst, s) = press_until_fault(&mut b, faults::SENSOR_IMPLAUSIBLE);
    assert_ne!(
        s.fault_bits & faults::SENSOR_IMPLAUSIBLE,
        0,
        "pressed {worst:.1} N"
    );
    assert!(
        worst < 4.0,
        "the probe pressed {worst:.1} N before the fault"
    );
    assert!(
        b.arm.contact_force_n() < 0.1,
        "still pressing after the retract"
    );
    assert_eq!(s.phase, ContactPhase::Idle as u32);
}

#[test]
fn a_config_that_turns_the_sensor_a_quarter_about_x_cannot_hide_an_overload_from_the_trip() {
    // Pitch 90 degrees in the config: the probe-axis force reads about 0 whatever the contact,
    // so only the trip on the whole force stops the approach.
    let mut b = Bench::mounted([0.0, 90.0, 0.0], [0.0; 3]);
    let trip = sono_motion::FaultBits::FORCE_TRIP.bits();
    let (worst, s) = press_until_fault(&mut b, trip);
    assert_ne!(
        s.fault_bits & trip,
        0,
        "no trip; the probe pressed {worst:.1} N"
    );
    assert!(
        worst < 27.0,
        "the probe pressed {worst:.1} N before the trip"
    );
    assert!(
        b.arm.contact_force_n() < 1.0,
        "still pressing after the trip"
    );
}

#[test]
fn a_hard_push_while_hand_guided_at_20_n_is_the_arms_to_bear_and_does_not_trip() {
    let mut b = Bench::new().press();
    b.settle_at(0.075, 0.075, 20.0);
    slide(&mut b);
    b.settle_at(0.075, 0.075, 20.0);
    b.hand_guided();
    // 20 N sideways on a probe pressing 20 N: a norm of 28 N, but the patient feels 20 N.
    b.arm.faults_mut().hand_push_n = [0.0, 20.0];
    let pushed = b.run_for(0.4);
    b.arm.faults_mut().hand_push_n = [0.0, 0.0];
    let after = b.run_for(0.5);
    let trip = sono_motion::FaultBits::FORCE_TRIP.bits();
    assert_eq!(pushed.fault_bits & trip, 0, "tripped on the hand's push");
    assert_eq!(after.fault_bits, 0);
    assert!(b.arm.contact_force_n() > 15.0, "let go of the contact");
}
