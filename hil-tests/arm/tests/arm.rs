//! The whole fake arm from the deployment file: start-up of all drives over a MemoryBus, the
//! contact force at a pose below the surface, the F/T sensor and its tare, fault injection.

use core::time::Duration;

use nalgebra::Translation3;
use sono_canbus::{CanBus, MemoryBus, MemoryHub};
use sono_canopen::cia402::DriveState;
use sono_canopen::emcy::Emcy;
use sono_canopen::frame::CobKind;
use sono_canopen::ft_sensor::{FtReceiver, TARE_INDEX, TARE_SUB, TareCommand};
use sono_canopen::heartbeat::Heartbeat;
use sono_canopen::nmt::{NmtCommand, NmtRequest, NmtState, NmtTarget, Sync};
use sono_canopen::pdo::Tpdo1;
use sono_canopen::sdo::{SdoClient, SdoEvent};
use sono_canopen::startup::{
    AbortConnectionOption, ConsumerEntry, DriveConfig, StartupDriver, StartupStatus,
};
use sono_canopen::{CanFrame, NodeId};
use sono_fake_arm::ipc::{FaultCommand, FaultKind};
use sono_fake_arm::{ArmParams, FakeArm, FlatSpring, NodeMask};
use sono_motion::IkParams;
use sono_motion::kinematics::JointVector;
use sono_rt_config::Config;

fn config() -> Config {
    Config::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/sono.toml"
    ))
    .unwrap()
}

fn quiet_params() -> ArmParams {
    let mut p = ArmParams::from_config(&config()).unwrap();
    p.ft.force_noise_n = 0.0;
    p.ft.torque_noise_nm = 0.0;
    p
}

fn sync() -> CanFrame {
    Sync { counter: None }.encode()
}

fn start_all() -> CanFrame {
    NmtRequest {
        command: NmtCommand::Start,
        target: NmtTarget::All,
    }
    .encode()
}

/// Feeds `frame` at `now_us` and returns what the arm sent.
fn feed<C: sono_fake_arm::Contact>(
    arm: &mut FakeArm<C>,
    frame: &CanFrame,
    now_us: u64,
) -> Vec<CanFrame> {
    arm.on_frame(frame, now_us);
    arm.drain_outbox().collect()
}

fn poll<C: sono_fake_arm::Contact>(arm: &mut FakeArm<C>, now_us: u64) -> Vec<CanFrame> {
    arm.poll(now_us);
    arm.drain_outbox().collect()
}

/// Joint angles whose probe tip is `depth_m` below the region surface, from home, with the
/// home orientation (the controller's IK does the same).
fn pose_below_surface(p: &ArmParams, depth_m: f64) -> [f64; 6] {
    let home = JointVector::from_column_slice(&config().kinematics.home_joints_rad);
    let home_pose = p.kinematics.forward(&home);
    let o = p.region_origin_m;
    let mut target = home_pose;
    target.translation = Translation3::new(o[0] + 0.05, o[1] + 0.05, o[2] - depth_m);
    let sol = p
        .kinematics
        .solve_ik(&target, &home, &IkParams::new(0.01, 500, 1e-10, 1e-9, 0.05))
        .unwrap();
    core::array::from_fn(|j| sol.q_rad[j])
}

#[test]
fn the_arm_from_the_deployment_file_starts_at_home_with_its_node_ids() {
    let cfg = config();
    let mut arm = FakeArm::from_config(&cfg).unwrap();
    let boot = poll(&mut arm, 0);
    let ids: Vec<u16> = boot.iter().map(CanFrame::id).collect();
    assert_eq!(ids, [0x701, 0x702, 0x703, 0x704, 0x705, 0x706, 0x710]);
    let w = arm.world();
    for (q, h) in w.joints_rad.iter().zip(&cfg.kinematics.home_joints_rad) {
        assert!((q - h).abs() < 1e-12);
    }
    assert!(
        w.tip_region_m[2] > 0.0,
        "home is above the surface: {:?}",
        w.tip_region_m
    );
    assert_eq!(arm.contact_force_n(), 0.0);
    // The sensor starts itself; the drives wait for the controller.
    assert_eq!(w.sensor_nmt, NmtState::Operational);
    assert_eq!(w.drive_nmt, [NmtState::PreOperational; 6]);
}

#[test]
fn the_contact_force_is_stiffness_times_penetration_below_the_surface() {
    let mut p = quiet_params();
    let q = pose_below_surface(&p, 0.004);
    for (d, q) in p.drives.iter_mut().zip(q) {
        d.initial_position_rad = q;
    }
    let spring = FlatSpring::default();
    let mut arm = FakeArm::new(p, spring);
    poll(&mut arm, 0);
    let w = arm.world();
    assert!(
        (w.tip_region_m[2] + 0.004).abs() < 1e-6,
        "{:?}",
        w.tip_region_m
    );
    assert!((w.penetration_m - 0.004).abs() < 1e-6);
    assert!((w.contact_force_n - spring.stiffness_n_m * w.penetration_m).abs() < 1e-9);
    assert!((w.contact_force_n - 16.0).abs() < 0.01);
    // The sensor (tool frame, z into the tissue) reads it as +Fz, and nothing sideways at rest.
    assert!((w.sensor_force_n[2] - w.contact_force_n).abs() < 1e-6);
    let mut rx = FtReceiver::new(NodeId::new(16).unwrap());
    let wrench = feed(&mut arm, &sync(), 1000)
        .iter()
        .find_map(|f| rx.on_frame(f))
        .unwrap()
        .unwrap();
    assert!((wrench.force_n[2] - 16.0).abs() < 0.02, "{wrench:?}");
    assert!(wrench.force_n[0].abs() < 0.01 && wrench.force_n[1].abs() < 0.01);
}

fn sdo(arm: &mut FakeArm, node: u8, now: u64, start: impl FnOnce(&mut SdoClient<8>) -> CanFrame) {
    let mut client = SdoClient::<8>::new(NodeId::new(node).unwrap(), 100_000);
    let mut pending = vec![start(&mut client)];
    while let Some(f) = pending.pop() {
        for resp in feed(arm, &f, now) {
            match client.on_frame(&resp, now) {
                Some(SdoEvent::Send(next)) => pending.push(next),
                Some(SdoEvent::Downloaded { .. } | SdoEvent::Uploaded { .. }) => return,
                Some(other) => panic!("SDO to {node}: {other:?}"),
                None => {}
            }
        }
    }
    panic!("no SDO answer from {node}");
}

#[test]
fn a_tare_by_sdo_removes_the_sensor_offset_until_cleared() {
    let mut p = quiet_params();
    p.ft.force_offset_n = [0.3, -0.2, 1.5];
    let mut arm = FakeArm::new(p, FlatSpring::default());
    poll(&mut arm, 0);
    let mut rx = FtReceiver::new(NodeId::new(16).unwrap());
    let mut read = |arm: &mut FakeArm, now| {
        feed(arm, &sync(), now)
            .iter()
            .find_map(|f| rx.on_frame(f))
            .unwrap()
            .unwrap()
    };
    let before = read(&mut arm, 1000);
    assert!((before.force_n[2] - 1.5).abs() < 0.01 && !before.status.bias_active());
    sdo(&mut arm, 16, 2000, |c| {
        c.start_download(TARE_INDEX, TARE_SUB, &TareCommand::Tare.bytes(), 2000)
            .unwrap()
    });
    let tared = read(&mut arm, 3000);
    assert!(tared.force_n.iter().all(|f| f.abs() < 0.01), "{tared:?}");
    assert!(tared.status.bias_active() && arm.world().sensor_bias_active);
    sdo(&mut arm, 16, 4000, |c| {
        c.start_download(TARE_INDEX, TARE_SUB, &TareCommand::ClearBias.bytes(), 4000)
            .unwrap()
    });
    assert!((read(&mut arm, 5000).force_n[2] - 1.5).abs() < 0.01);
}

fn drive_configs() -> Vec<DriveConfig> {
    (1..=6)
        .map(|id| DriveConfig {
            node: NodeId::new(id).unwrap(),
            cycle_period_us: 1000,
            heartbeat_producer_ms: 10,
            heartbeat_consumer: Some(ConsumerEntry {
                producer: NodeId::new(0x7F).unwrap(),
                timeout_ms: 100,
            }),
            following_error: None,
            abort_connection: AbortConnectionOption::QuickStop,
            rpdo_timeout_ms: None,
            quick_stop_decel_counts_s2: None,
            velocity_every_syncs: 1,
            disable_unused_pdos: true,
            sdo_timeout_us: 500_000,
        })
        .collect()
}

fn recv_all(bus: &mut MemoryBus) -> Vec<CanFrame> {
    let mut v = Vec::new();
    while let Some(f) = bus.recv_timeout(Duration::ZERO).unwrap() {
        v.push(f);
    }
    v
}

#[test]
fn all_six_drives_take_the_startup_plan_over_a_memory_bus() {
    let hub = MemoryHub::new();
    let mut ctl = hub.endpoint();
    let mut arm_bus = hub.endpoint();
    let mut arm = FakeArm::from_config(&config()).unwrap();
    let mut drivers: Vec<StartupDriver> = drive_configs().iter().map(StartupDriver::new).collect();
    let mut now = 0;
    for _ in 0..500 {
        for f in recv_all(&mut ctl) {
            for d in &mut drivers {
                if let Some(out) = d.on_frame(&f, now) {
                    ctl.send(&out).unwrap();
                }
            }
        }
        for d in &mut drivers {
            if let Some(out) = d.poll(now) {
                ctl.send(&out).unwrap();
            }
        }
        arm.step(now, &mut arm_bus).unwrap();
        if drivers.iter().all(|d| d.status() == StartupStatus::Done) {
            break;
        }
        now += 1000;
    }
    for d in &drivers {
        assert_eq!(d.status(), StartupStatus::Done);
    }
    arm.step(now, &mut arm_bus).unwrap();
    assert_eq!(arm.world().drive_nmt, [NmtState::Operational; 6]);
    recv_all(&mut ctl);
    ctl.send(&sync()).unwrap();
    let report = arm.step(now + 1000, &mut arm_bus).unwrap();
    assert_eq!((report.received, report.syncs), (1, 1));
    let frames = recv_all(&mut ctl);
    let tpdo1 = frames
        .iter()
        .filter(
            |f| matches!(f.kind(), CobKind::Tpdo(sono_canopen::PdoNum::Pdo1, n) if n.get() <= 6),
        )
        .count();
    assert_eq!(tpdo1, 6);
    assert_eq!(
        frames
            .iter()
            .filter(
                |f| f.kind() == CobKind::Tpdo(sono_canopen::PdoNum::Pdo1, NodeId::new(16).unwrap())
            )
            .count(),
        1
    );
}

/// An arm whose nodes are all operational, at `now` = 0.
fn operational() -> FakeArm {
    let mut arm = FakeArm::new(quiet_params(), FlatSpring::default());
    poll(&mut arm, 0);
    feed(&mut arm, &start_all(), 0);
    arm
}

fn tpdos(frames: &[CanFrame]) -> usize {
    frames
        .iter()
        .filter(|f| matches!(f.kind(), CobKind::Tpdo(..)))
        .count()
}

#[test]
fn a_muted_node_sends_nothing_and_the_others_go_on() {
    let mut arm = operational();
    arm.faults_mut().mute = true;
    arm.faults_mut().nodes = NodeMask::joint(2);
    let out = feed(&mut arm, &sync(), 1000);
    assert_eq!(tpdos(&out), 5 * 2 + 2);
    assert!(out.iter().all(|f| f.id() & 0x7F != 3));
}

#[test]
fn stopped_heartbeats_leave_the_pdos_running() {
    let mut arm = operational();
    arm.faults_mut().stop_heartbeats = true;
    let mut out = Vec::new();
    for t in 1..=50 {
        out.extend(feed(&mut arm, &sync(), t * 1000));
        out.extend(poll(&mut arm, t * 1000));
    }
    assert!(out.iter().all(|f| Heartbeat::decode(f).is_err()));
    assert_eq!(tpdos(&out), 50 * 14);
}

#[test]
fn frozen_feedback_repeats_the_same_frames_and_delay_shifts_them_by_n_syncs() {
    let mut arm = operational();
    arm.faults_mut().freeze_feedback = true;
    let a = feed(&mut arm, &sync(), 1000);
    let b = feed(&mut arm, &sync(), 2000);
    assert_eq!(a, b, "same statusword, position and F/T sequence");
    arm.faults_mut().freeze_feedback = false;
    let c = feed(&mut arm, &sync(), 3000);
    assert_ne!(a, c);
    arm.faults_mut().delay_cycles = 3;
    let first = feed(&mut arm, &sync(), 4000);
    assert_eq!(tpdos(&first), 0);
    feed(&mut arm, &sync(), 5000);
    feed(&mut arm, &sync(), 6000);
    let fourth = feed(&mut arm, &sync(), 7000);
    assert_eq!(
        tpdos(&fourth),
        14,
        "the SYNC of t = 4 ms, three SYNCs later"
    );
}

#[test]
fn a_drop_fraction_drops_about_that_share_of_frames_reproducibly() {
    let count = || {
        let mut arm = operational();
        arm.faults_mut().drop_fraction = 0.25;
        (1..=200)
            .map(|t| tpdos(&feed(&mut arm, &sync(), t * 1000)))
            .sum::<usize>()
    };
    let n = count();
    let expected = 200.0 * 14.0 * 0.75;
    assert!((n as f64 - expected).abs() < 0.05 * expected, "{n}");
    assert_eq!(n, count(), "seeded");
}

#[test]
fn a_force_spike_adds_to_fz_for_its_duration_only() {
    let mut arm = operational();
    let mut rx = FtReceiver::new(NodeId::new(16).unwrap());
    let mut fz = |arm: &mut FakeArm, t: u64| {
        feed(arm, &sync(), t)
            .iter()
            .find_map(|f| rx.on_frame(f))
            .unwrap()
            .unwrap()
            .force_n[2]
    };
    arm.inject_force_spike(30.0, 5.0, 1000);
    assert!((fz(&mut arm, 2000) - 30.0).abs() < 0.01);
    assert!(fz(&mut arm, 7000).abs() < 0.01);
}

#[test]
fn fault_commands_set_switches_and_raise_drive_faults_with_an_emcy() {
    let mut arm = operational();
    let cmd = FaultCommand::new(FaultKind::Drop, NodeMask::SENSOR, 0.5, 0.0);
    assert_eq!(cmd.apply(&mut arm, 0), Ok(FaultKind::Drop));
    assert_eq!(arm.faults().drop_fraction, 0.5);
    assert_eq!(arm.faults().nodes, NodeMask::SENSOR);
    assert!(
        FaultCommand::new(FaultKind::Drop, NodeMask::ALL, 1.5, 0.0)
            .apply(&mut arm, 0)
            .is_err()
    );
    assert!(
        FaultCommand::new(FaultKind::Mute, NodeMask::ALL, f64::NAN, 0.0)
            .apply(&mut arm, 0)
            .is_err()
    );
    FaultCommand::new(FaultKind::Clear, NodeMask(0), 0.0, 0.0)
        .apply(&mut arm, 0)
        .unwrap();
    assert_eq!(arm.faults().drop_fraction, 0.0);
    FaultCommand::new(
        FaultKind::DriveFault,
        NodeMask::joint(4),
        0x2310 as f64,
        0.0,
    )
    .apply(&mut arm, 1000)
    .unwrap();
    let emcy: Vec<_> = arm
        .drain_outbox()
        .filter_map(|f| Emcy::decode(&f).ok())
        .collect();
    assert_eq!(emcy.len(), 1);
    assert_eq!((emcy[0].0.get(), emcy[0].1.error_code), (5, 0x2310));
    for _ in 0..5 {
        poll(&mut arm, 2000);
    }
    assert_eq!(arm.world().drive_states[4], DriveState::Fault);
    assert!(arm.world().any_drive_fault());
    let sw = feed(&mut arm, &sync(), 3000)
        .iter()
        .find(|f| f.id() == 0x185)
        .map(|f| Tpdo1::decode(f).unwrap().statusword)
        .unwrap();
    assert_eq!(DriveState::from_statusword(sw), Ok(DriveState::Fault));
}

#[test]
fn a_hand_push_reads_on_the_sensor_flipped_in_tool_axes_until_let_go() {
    let mut p = quiet_params();
    let q = pose_below_surface(&p, 0.004);
    for (d, q) in p.drives.iter_mut().zip(q) {
        d.initial_position_rad = q;
    }
    let mut arm = FakeArm::new(p, FlatSpring::default());
    poll(&mut arm, 0);
    let mut rx = FtReceiver::new(NodeId::new(16).unwrap());
    let mut force = |arm: &mut FakeArm, t: u64| {
        feed(arm, &sync(), t)
            .iter()
            .find_map(|f| rx.on_frame(f))
            .unwrap()
            .unwrap()
            .force_n
    };
    for (kind, v) in [(FaultKind::HandPushX, 5.0), (FaultKind::HandPushY, 3.0)] {
        let cmd = FaultCommand::new(kind, NodeMask(0), v, 0.0);
        assert_eq!(cmd.apply(&mut arm, 0), Ok(kind));
    }
    assert_eq!(arm.faults().hand_push_n, [5.0, 3.0]);
    // The probe presses with 16 N and is pushed with (5, 3) N in region x, y; the sensor reads
    // the probe's force on its surroundings, in tool axes (x along region x, y along -y, z down).
    let f = force(&mut arm, 1000);
    assert!((f[0] + 5.0).abs() < 0.05, "{f:?}");
    assert!((f[1] - 3.0).abs() < 0.05, "{f:?}");
    assert!((f[2] - 16.0).abs() < 0.05, "{f:?}");
    assert!(
        FaultCommand::new(FaultKind::HandPushX, NodeMask(0), 150.0, 0.0)
            .apply(&mut arm, 0)
            .is_err(),
        "a push beyond 100 N is refused"
    );
    FaultCommand::new(FaultKind::Clear, NodeMask(0), 0.0, 0.0)
        .apply(&mut arm, 0)
        .unwrap();
    let f = force(&mut arm, 2000);
    assert!(f[0].abs() < 0.05 && f[1].abs() < 0.05, "let go: {f:?}");
}

#[test]
fn a_sensor_mounted_a_quarter_turn_about_the_probe_axis_reads_the_push_in_its_own_axes() {
    let mut p = quiet_params();
    p.ft_mount = sono_motion::sensor_axes::mounting([0.0, 0.0, 90.0]);
    let q = pose_below_surface(&p, 0.004);
    for (d, q) in p.drives.iter_mut().zip(q) {
        d.initial_position_rad = q;
    }
    let mut arm = FakeArm::new(p, FlatSpring::default());
    poll(&mut arm, 0);
    let mut rx = FtReceiver::new(NodeId::new(16).unwrap());
    FaultCommand::new(FaultKind::HandPushX, NodeMask(0), 5.0, 0.0)
        .apply(&mut arm, 0)
        .unwrap();
    let f = feed(&mut arm, &sync(), 1000)
        .iter()
        .find_map(|f| rx.on_frame(f))
        .unwrap()
        .unwrap()
        .force_n;
    // In tool axes the push reads (-5, 0, 16) (see the test above); the sensor's x axis is the
    // tool's y, its y the tool's -x: it reads (0, 5, 16), and the configured mounting turns that
    // back.
    assert!(f[0].abs() < 0.05 && (f[1] - 5.0).abs() < 0.05, "{f:?}");
    assert!((f[2] - 16.0).abs() < 0.05, "{f:?}");
    let back = sono_motion::sensor_axes::mounting([0.0, 0.0, 90.0]) * nalgebra::Vector3::from(f);
    assert!((back.x + 5.0).abs() < 0.05 && back.y.abs() < 0.05, "{back}");
}
