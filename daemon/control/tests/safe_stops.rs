//! Where the probe ends up after each fault, and what a stall of the controller or of the arm
//! does, in-process against the fake arm in simulated time (so a stall is exactly as long as
//! the test says, whatever the VM does). The fault table these tests check row by row is the
//! README's ("Where the probe ends up after a fault"). The same stalls in real processes
//! (SIGSTOP) are in `hil-tests/e2e/tests/stalls.rs`.

mod common;

use common::*;
use sono_canopen::emcy::Emcy;

/// The force the probe may reach on the way to a stop: the 20 N limit and 2 N.
const FORCE_BOUND_N: f64 = 22.0;
/// The retract height of the shipped config (`control.phases.retract_height_m`), m.
const RETRACT_HEIGHT_M: f64 = 0.03;

/// Presses 16 N at the centre of the region (the pressing force), on the shipped
/// simulated rig's config.
fn pressing_16() -> Bench {
    pressing_16_with(|_| {})
}

/// As [`pressing_16`], the config changed by `edit`; the drives' SYNC watchdog has the margin
/// the fake arm process gives it (`arm.heartbeat_timeout_ms`), as in the HIL rig.
fn pressing_16_with(edit: impl FnOnce(&mut Config)) -> Bench {
    let mut b = Bench::configured(edit, [0.0; 3]);
    let mut params = b.arm.params().clone();
    let floor_us = 1000 * 300;
    for d in &mut params.drives {
        d.comm_timeout_floor_us = floor_us;
    }
    b.arm = FakeArm::new(params, FlatSpring::default());
    b.press_at(16.0)
}

/// Ticks until the fake arm's probe tip has moved less than 20 um in 200 ms; returns the last
/// state.
fn until_still(b: &mut Bench, what: &str) -> RobotState {
    let mut anchor = b.arm.tip_region_m();
    let mut still_ticks = 0;
    for _ in 0..20_000 {
        let s = b.tick();
        let tip = b.arm.tip_region_m();
        if tip_moved(tip, anchor) < 20e-6 {
            still_ticks += 1;
            if still_ticks >= 200 {
                return s;
            }
        } else {
            anchor = tip;
            still_ticks = 0;
        }
    }
    panic!("{what}: the arm did not come to rest within 20 s");
}

fn drive_states(b: &Bench) -> Vec<DriveState> {
    (0..6).map(|j| b.arm.drive(j).unwrap().state()).collect()
}

fn sensor_emcy() -> CanFrame {
    Emcy {
        error_code: 0x5000,
        error_register: 0x01,
        manufacturer: [0; 5],
    }
    .encode(NodeId::new(SENSOR_NODE).unwrap())
}

/// What a patient gets: the probe retracted along its axis (up, off the body), or held where
/// it was.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Ends {
    /// Up at the retract height, the drives still following (enabled).
    RetractedEnabled,
    /// Up at the retract height, then held by the drives' quick stop.
    RetractedThenHeld,
    /// Held where it was by the drives' quick stop (Quick stop active, 0x605A = 6).
    HeldInPlace,
}

/// One row of the fault table: press 16 N, `upset`, run until the arm is still; check the
/// force on the way and where the probe ended.
fn row(name: &str, bit: u32, ends: Ends, upset: impl FnOnce(&mut Bench)) {
    let mut b = pressing_16();
    let at_fault = b.arm.tip_region_m();
    b.max_force_n = 0.0;
    upset(&mut b);
    let s = b.run_until(name, 1.0, |s| s.fault_bits & bit != 0);
    assert_ne!(s.mode, ControlMode::Enabled as u32, "{name}: latched");
    let end = until_still(&mut b, name);
    let tip = b.arm.tip_region_m();
    let states = drive_states(&b);
    assert!(
        b.max_force_n <= FORCE_BOUND_N,
        "{name}: the probe pressed {:.2} N on the way",
        b.max_force_n
    );
    assert_ne!(end.fault_bits & bit, 0, "{name}: still latched");
    let lateral = (tip[0] - at_fault[0]).hypot(tip[1] - at_fault[1]);
    match ends {
        Ends::RetractedEnabled | Ends::RetractedThenHeld => {
            assert!(
                tip[2] > RETRACT_HEIGHT_M - 0.002 && lateral < 0.001,
                "{name}: not retracted along the probe axis: tip {tip:?} from {at_fault:?}"
            );
            assert!(b.arm.contact_force_n() < 0.1, "{name}: off the body");
        }
        Ends::HeldInPlace => assert!(
            tip_moved(tip, at_fault) < 0.001,
            "{name}: moved {:.4} m after the fault",
            tip_moved(tip, at_fault)
        ),
    }
    match ends {
        Ends::RetractedEnabled => assert!(
            states.iter().all(|s| *s == DriveState::OperationEnabled),
            "{name}: {states:?}"
        ),
        Ends::RetractedThenHeld | Ends::HeldInPlace => assert!(
            states
                .iter()
                .all(|s| matches!(s, DriveState::QuickStopActive | DriveState::Fault)),
            "{name}: the drives hold in Quick stop active: {states:?}"
        ),
    }
}

#[test]
fn fault_table_estop_retracts_then_holds() {
    row("EStop", 1 << 4, Ends::RetractedThenHeld, Bench::estop);
}

#[test]
fn fault_table_force_trip_retracts() {
    row("force trip", 1 << 0, Ends::RetractedEnabled, |b| {
        let now_us = b.now_ns / 1000;
        b.arm.inject_force_spike(15.0, 100.0, now_us);
    });
}

#[test]
fn fault_table_sensor_heartbeat_lost_retracts() {
    row(
        "sensor heartbeat lost",
        faults::SENSOR_FAULT,
        Ends::RetractedEnabled,
        |b| {
            let f = b.arm.faults_mut();
            f.nodes = NodeMask::SENSOR;
            f.stop_heartbeats = true;
        },
    );
}

#[test]
fn fault_table_sensor_emcy_retracts() {
    row(
        "sensor EMCY",
        faults::SENSOR_FAULT,
        Ends::RetractedEnabled,
        |b| {
            b.inject.push(sensor_emcy());
        },
    );
}

#[test]
fn fault_table_drive_heartbeat_lost_holds() {
    row("drive heartbeat lost", 1 << 2, Ends::HeldInPlace, |b| {
        let f = b.arm.faults_mut();
        f.nodes = NodeMask::joint(1);
        f.stop_heartbeats = true;
    });
}

#[test]
fn fault_table_drive_emcy_and_fault_holds() {
    row("drive fault", faults::DRIVE_FAULT, Ends::HeldInPlace, |b| {
        let now_us = b.now_ns / 1000;
        b.arm.inject_drive_fault(2, 0x2310, now_us);
    });
}

#[test]
fn fault_table_controller_stall_holds() {
    row("stall", faults::LOOP_STALLED, Ends::HeldInPlace, |b| {
        b.stall_controller(0.2)
    });
}

#[test]
fn clearing_an_estop_during_its_retract_finishes_the_retract_then_disables() {
    let mut b = pressing_16();
    b.estop();
    b.run_for(0.05);
    b.command(CommandKind::ClearFault);
    let s = b.run_until("disabled at the top", 10.0, |s| {
        s.mode == ControlMode::Disabled as u32
    });
    assert_eq!(s.fault_bits, 0);
    assert!(
        b.arm.tip_region_m()[2] > RETRACT_HEIGHT_M - 0.002,
        "{:?}",
        b.arm.tip_region_m()
    );
    // And stays so: nothing re-enables the drives unasked.
    assert_eq!(b.run_for(0.5).mode, ControlMode::Disabled as u32);
}

#[test]
fn an_estop_while_the_drives_are_still_enabling_stops_them_and_moves_nothing() {
    let mut b = Bench::new();
    b.run_until("drives configured", 10.0, |s| {
        s.mode == ControlMode::Disabled as u32
    });
    let tip = b.arm.tip_region_m();
    b.command(CommandKind::Enable);
    b.tick();
    b.estop();
    let s = b.run_for(1.0);
    assert_eq!(s.mode, ControlMode::EStopped as u32);
    assert!(
        drive_states(&b)
            .iter()
            .all(|d| *d != DriveState::OperationEnabled),
        "{:?}",
        drive_states(&b)
    );
    assert!(tip_moved(b.arm.tip_region_m(), tip) < 0.0005, "moved");
    b.command(CommandKind::ClearFault);
    let s = b.run_for(0.2);
    assert_eq!(
        s.mode,
        ControlMode::Disabled as u32,
        "not enabled by the clear"
    );
}

#[test]
fn partial_feedback_a_30_n_reading_with_one_joint_frame_dropped_trips() {
    let mut b = pressing_16();
    // Joint 4's frames stop (dropped on the bus); at the same time the sensor reads 30 N.
    let f = b.arm.faults_mut();
    f.nodes = NodeMask::joint(3);
    f.drop_fraction = 1.0;
    let now_us = b.now_ns / 1000;
    b.arm.inject_force_spike(14.0, 20.0, now_us);
    let s = b.run_until("the force trip", 0.01, |s| s.fault_bits & 1 != 0);
    assert_ne!(s.fault_bits & 1, 0);
}

#[test]
fn estop_ends_the_move_within_one_tick_of_arriving() {
    let mut b = pressing_16();
    b.target(0.12, 0.075, 16.0);
    b.run_for(0.2);
    let before = b.tick();
    b.estop();
    let s = b.tick();
    assert_eq!(s.mode, ControlMode::EStopped as u32);
    assert_ne!(s.fault_bits & (1 << 4), 0, "latched on the tick it arrived");
    // From that tick on the probe brakes out of the move (at most v^2 / 2a at the set-point
    // limits: 0.05 m/s, 1 m/s^2, 1.25 mm, and the arm's lag) and goes up.
    let x = b.arm.tip_region_m()[0];
    let s = b.run_for(0.3);
    let further = b.arm.tip_region_m()[0] - x;
    assert!(further < 0.002, "kept moving along x: {further} m");
    assert!(s.region_pos_m[2] > before.region_pos_m[2], "lifted");
}

/// The controller stops for `seconds` while pressing 16 N, then wakes (its stall limit at
/// 30 ms, as the HIL stall tests set it: the simulated rig's 100 ms is widened for this VM).
fn controller_stall(seconds: f64) -> (Bench, Vec<DriveState>, Vec<u16>) {
    let mut b = pressing_16_with(|c| c.safety.stall_limit_ms = 30.0);
    b.max_force_n = 0.0;
    b.stall_controller(seconds);
    let during = drive_states(&b);
    let flags = (0..6).map(|j| b.arm.drive(j).unwrap().faults().0).collect();
    let woke = b.tick();
    assert_ne!(
        woke.fault_bits & faults::LOOP_STALLED,
        0,
        "{seconds} s: wakes into a latched fault: {:#x}",
        woke.fault_bits
    );
    assert!(
        b.events
            .iter()
            .any(|e| matches!(e, Event::LoopStalled { gap_ms } if u64::from(*gap_ms) >= (seconds * 1e3) as u64))
    );
    (b, during, flags)
}

/// After the wake: nothing moves until ClearFault, and the force stayed bounded.
fn moves_nothing_until_clear_fault(mut b: Bench, seconds: f64) {
    let tip = b.arm.tip_region_m();
    let s = b.run_for(1.0);
    assert_eq!(s.mode, ControlMode::Faulted as u32);
    assert!(
        tip_moved(b.arm.tip_region_m(), tip) < 0.0005,
        "{seconds} s: moved after waking"
    );
    assert!(
        b.max_force_n <= FORCE_BOUND_N,
        "{seconds} s: {:.2} N",
        b.max_force_n
    );
    assert!(
        drive_states(&b)
            .iter()
            .all(|s| *s == DriveState::QuickStopActive),
        "{seconds} s: {:?}",
        drive_states(&b)
    );
    b.command(CommandKind::ClearFault);
    let s = b.run_for(0.2);
    assert_eq!((s.fault_bits, s.mode), (0, ControlMode::Disabled as u32));
}

#[test]
fn stall_of_50_ms_is_caught_by_the_controller_when_it_wakes() {
    let (b, during, _) = controller_stall(0.05);
    // Shorter than the drives' RPDO deadline (arm.rpdo_timeout_ms = 100): they kept following.
    assert!(during.iter().all(|s| *s == DriveState::OperationEnabled));
    moves_nothing_until_clear_fault(b, 0.05);
}

#[test]
fn stall_of_200_ms_stops_the_drives_by_themselves_first() {
    let (b, during, _) = controller_stall(0.2);
    assert!(
        during.iter().all(|s| *s == DriveState::QuickStopActive),
        "the drives' RPDO deadline stopped them: {during:?}"
    );
    moves_nothing_until_clear_fault(b, 0.2);
}

#[test]
fn stall_of_2_s_stops_the_drives_by_themselves_first() {
    let (b, during, flags) = controller_stall(2.0);
    assert!(during.iter().all(|s| *s == DriveState::QuickStopActive));
    assert!(
        flags.iter().all(|f| f & (1 << 4) != 0),
        "the controller's heartbeat was lost too: {flags:?}"
    );
    moves_nothing_until_clear_fault(b, 2.0);
}

#[test]
fn stall_of_the_arm_under_the_design_policy_quick_stops_and_latches() {
    for seconds in [0.05, 0.2, 2.0] {
        // The design's staleness policy (3 ticks / 5 ticks / 20 ms, as on a real arm).
        let mut b = Bench::configured(
            |c| {
                c.safety.stale_retract_ticks = 5;
                c.safety.stale_quick_stop_ms = 20.0;
                c.safety.stall_limit_ms = 5.0;
            },
            [0.0; 3],
        )
        .press_at(16.0);
        b.max_force_n = 0.0;
        let tip = b.arm.tip_region_m();
        b.stall_arm(seconds);
        let s = until_still(&mut b, "after the arm's stall");
        assert_ne!(
            s.fault_bits & (1 << 7),
            0,
            "{seconds} s: ControlTimeout latched: {:#x}",
            s.fault_bits
        );
        assert!(
            b.max_force_n <= FORCE_BOUND_N,
            "{seconds} s: {:.2} N",
            b.max_force_n
        );
        assert!(
            tip_moved(b.arm.tip_region_m(), tip) < 0.001,
            "{seconds} s: moved {:.4} m",
            tip_moved(b.arm.tip_region_m(), tip)
        );
        let later = b.run_for(0.5);
        assert_eq!(later.mode, ControlMode::Faulted as u32);
    }
}
