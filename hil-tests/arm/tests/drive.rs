//! One fake drive driven frame by frame with plain numbers: start-up plan, NMT, PDOs on SYNC,
//! CSP following, the protections and fault reset. 1 ms per tick; no wall clock.

use sono_canopen::cia402::{DriveMaster, DriveState, Goal};
use sono_canopen::emcy::{Emcy, codes};
use sono_canopen::frame::CobKind;
use sono_canopen::heartbeat::Heartbeat;
use sono_canopen::nmt::{NmtCommand, NmtRequest, NmtState, Sync};
use sono_canopen::pdo::{PositionScale, Rpdo1, Tpdo1, Tpdo2};
use sono_canopen::sdo::{SdoClient, SdoEvent};
use sono_canopen::startup::{
    AbortConnectionOption, ConsumerEntry, DriveConfig, FollowingErrorLimit, StartupDriver,
    StartupStatus,
};
use sono_canopen::{CanFrame, NodeId};
use sono_fake_arm::drive::emcy_codes;
use sono_fake_arm::{DriveFaults, DriveParams, FakeDrive, JointParams};

const CPR: u32 = 524_288;
const CONTROLLER: u8 = 0x7F;
const RAD_PER_COUNT: f64 = core::f64::consts::TAU / CPR as f64;

fn node() -> NodeId {
    NodeId::new(3).unwrap()
}

fn scale() -> PositionScale {
    PositionScale::new(CPR).unwrap()
}

fn params() -> DriveParams {
    DriveParams {
        initial_position_rad: 0.5,
        ..DriveParams::new(node(), scale())
    }
}

fn drive_config() -> DriveConfig {
    DriveConfig {
        node: node(),
        cycle_period_us: 1000,
        heartbeat_producer_ms: 20,
        heartbeat_consumer: Some(ConsumerEntry {
            producer: NodeId::new(CONTROLLER).unwrap(),
            timeout_ms: 60,
        }),
        following_error: None,
        abort_connection: AbortConnectionOption::QuickStop,
        rpdo_timeout_ms: Some(3),
        quick_stop_decel_counts_s2: None,
        velocity_every_syncs: 1,
        disable_unused_pdos: true,
        sdo_timeout_us: 20_000,
    }
}

/// A fake drive on a bench: the time, what it sent.
struct Bench {
    drive: FakeDrive,
    now_us: u64,
    sent: Vec<CanFrame>,
    master: DriveMaster,
}

impl Bench {
    fn new(params: DriveParams) -> Self {
        let mut drive = FakeDrive::new(params);
        let mut sent = Vec::new();
        drive.poll(0, &mut sent);
        Self {
            drive,
            now_us: 0,
            sent,
            master: DriveMaster::new(),
        }
    }

    /// Feeds a frame now; returns what the drive answered.
    fn send(&mut self, f: &CanFrame) -> Vec<CanFrame> {
        let mut out = Vec::new();
        self.drive.on_frame(f, self.now_us, &mut out);
        self.sent.extend(out.iter().copied());
        out
    }

    /// Advances by `us` with a poll; returns what the drive sent.
    fn wait(&mut self, us: u64) -> Vec<CanFrame> {
        self.now_us += us;
        let mut out = Vec::new();
        self.drive.poll(self.now_us, &mut out);
        self.sent.extend(out.iter().copied());
        out
    }

    /// Runs the controller's start-up plan against the drive, one tick per ms.
    fn start_up(&mut self, cfg: &DriveConfig) -> StartupStatus {
        let mut driver = StartupDriver::new(cfg);
        for _ in 0..200 {
            let mut pending: Vec<CanFrame> = driver.poll(self.now_us).into_iter().collect();
            while let Some(f) = pending.pop() {
                for resp in self.send(&f) {
                    pending.extend(driver.on_frame(&resp, self.now_us));
                }
            }
            if matches!(
                driver.status(),
                StartupStatus::Done | StartupStatus::Failed(_)
            ) {
                break;
            }
            self.wait(1000);
        }
        driver.status()
    }

    /// One controller cycle: RPDO1 from the master (target in rad), SYNC, TPDO1 back into the
    /// master. Returns the TPDO1 received, if any.
    fn cycle(&mut self, target_rad: f64) -> Option<Tpdo1> {
        let hold = scale().to_counts(self.drive.position_rad()).unwrap();
        let target = scale().to_counts(target_rad).unwrap();
        let rpdo = self.master.command(target, hold).encode(node());
        self.send(&rpdo);
        let out = self.send(&Sync { counter: None }.encode());
        let tpdo1 = out.iter().find_map(|f| Tpdo1::decode(f).ok());
        if let Some(t) = tpdo1 {
            self.master.on_statusword(t.statusword).unwrap();
        }
        self.wait(1000);
        tpdo1
    }

    fn enable(&mut self) {
        self.master.set_goal(Goal::Enabled);
        for _ in 0..10 {
            let p = self.drive.position_rad();
            self.cycle(p);
            if self.drive.state() == DriveState::OperationEnabled {
                return;
            }
        }
        panic!("not enabled: {:?}", self.drive.state());
    }

    fn emcys(&self) -> Vec<u16> {
        self.sent
            .iter()
            .filter_map(|f| Emcy::decode(f).ok())
            .map(|(_, e)| e.error_code)
            .collect()
    }

    fn running(params: DriveParams) -> Self {
        let mut b = Self::new(params);
        assert_eq!(b.start_up(&drive_config()), StartupStatus::Done);
        b.enable();
        b
    }
}

#[test]
fn a_drive_boots_pre_operational_with_a_boot_up_message() {
    let b = Bench::new(params());
    assert_eq!(b.sent.len(), 1);
    assert_eq!(
        Heartbeat::decode(&b.sent[0]).unwrap().state,
        NmtState::BootUp
    );
    assert_eq!(b.drive.nmt_state(), NmtState::PreOperational);
    assert_eq!(b.drive.state(), DriveState::SwitchOnDisabled);
}

#[test]
fn the_controllers_startup_plan_is_accepted_and_starts_the_node() {
    let mut b = Bench::new(params());
    let cfg = DriveConfig {
        following_error: Some(FollowingErrorLimit {
            window_counts: 1234,
            timeout_ms: 7,
        }),
        ..drive_config()
    };
    assert_eq!(b.start_up(&cfg), StartupStatus::Done);
    assert_eq!(b.drive.nmt_state(), NmtState::Operational);
    let od = b.drive.objects();
    assert_eq!(od.mode_display, 8);
    assert_eq!(od.cycle_period_us, 1000);
    assert_eq!(od.producer_heartbeat_ms, 20);
    assert_eq!(od.consumer_heartbeat, 0x007F_003C);
    assert_eq!(od.abort_connection, 3);
    assert_eq!(od.following_error_window, 1234);
    assert_eq!(od.following_error_timeout_ms, 7);
    assert_eq!(od.rpdo_comm[0].cob_id, 0x203);
    assert_eq!(od.tpdo_comm[1].cob_id, 0x283);
    assert!(!od.rpdo_comm[1].enabled() && !od.tpdo_comm[3].enabled());
    assert_eq!(od.tpdo_map[0].active(), &[0x6041_0010, 0x6064_0020]);
    assert_eq!(b.drive.comm_timeout_us(), Some(3000));
    // The RPDO deadline and the quick stop reaction are the controller's, not the factory's.
    assert_eq!(od.rpdo_comm[0].event_timer_ms, 3);
    assert_eq!(od.quick_stop_option, 6);
}

#[test]
fn heartbeats_come_at_the_period_the_startup_configured() {
    let mut b = Bench::new(params());
    b.start_up(&drive_config());
    b.sent.clear();
    for _ in 0..100 {
        b.wait(1000);
    }
    let beats: Vec<_> = b
        .sent
        .iter()
        .filter_map(|f| Heartbeat::decode(f).ok())
        .collect();
    assert_eq!(beats.len(), 5, "20 ms period over 100 ms");
    assert!(beats.iter().all(|h| h.state == NmtState::Operational));
}

#[test]
fn pdos_flow_only_after_nmt_start() {
    let mut b = Bench::new(params());
    let sync = Sync { counter: None }.encode();
    assert!(b.send(&sync).is_empty(), "pre-operational: no TPDO");
    b.send(&NmtRequest::to_node(NmtCommand::Start, node()).encode());
    let out = b.send(&sync);
    let ids: Vec<u16> = out.iter().map(CanFrame::id).collect();
    assert_eq!(ids, [0x183, 0x283]);
    let t1 = Tpdo1::decode(&out[0]).unwrap();
    assert_eq!(t1.position_actual, scale().to_counts(0.5).unwrap());
    assert_eq!(Tpdo2::decode(&out[1]).unwrap().velocity_actual, 0);
    b.send(&NmtRequest::to_node(NmtCommand::Stop, node()).encode());
    assert!(b.send(&sync).is_empty(), "stopped: no TPDO");
}

#[test]
fn the_cia402_drive_master_enables_the_drive_with_three_controlwords_after_one_status_cycle() {
    let mut b = Bench::new(params());
    b.start_up(&drive_config());
    b.master.set_goal(Goal::Enabled);
    let mut cycles = 0;
    while !b.master.goal_reached() {
        b.cycle(0.5);
        cycles += 1;
        assert!(cycles < 10);
    }
    // The first cycle only reports the state; then shutdown, switch on, enable operation.
    assert_eq!(cycles, 4);
    assert_eq!(b.drive.state(), DriveState::OperationEnabled);
    // Enabling never moves the joint (beyond the half count the set-point is rounded to).
    assert!((b.drive.position_rad() - 0.5).abs() < RAD_PER_COUNT);
}

#[test]
fn csp_setpoints_are_followed_with_a_first_order_lag() {
    let mut b = Bench::running(params());
    let start = b.drive.position_rad();
    let target = start + 0.01;
    // The set-point applies at the SYNC; then 5 ms = one time constant.
    for _ in 0..5 {
        b.cycle(target);
    }
    let moved = b.drive.position_rad() - start;
    let expected = 0.01 * (1.0 - (-1.0f64).exp());
    assert!(
        (moved - expected).abs() < 2e-6,
        "moved {moved}, expected {expected}"
    );
    for _ in 0..100 {
        b.cycle(target);
    }
    assert!((b.drive.position_rad() - target).abs() < 1e-6);
}

#[test]
fn a_ramp_is_followed_with_a_lag_of_speed_times_time_constant() {
    let mut b = Bench::running(params());
    let start = b.drive.position_rad();
    let speed = 0.5; // rad/s
    let mut target = start;
    for _ in 0..200 {
        target += speed * 0.001;
        b.cycle(target);
    }
    let lag = target - b.drive.position_rad();
    let tau = JointParams::default().time_constant_s;
    assert!((lag - speed * tau).abs() < 0.1 * speed * tau, "lag {lag}");
    assert!((b.drive.velocity_rad_s() - speed).abs() < 0.02);
}

fn ramp_then_stop(b: &mut Bench, speed: f64) -> f64 {
    let mut target = b.drive.position_rad();
    for _ in 0..100 {
        target += speed * 0.001;
        b.cycle(target);
    }
    b.drive.velocity_rad_s()
}

#[test]
fn the_drive_quick_stops_to_standstill_when_sync_stops() {
    let mut b = Bench::running(params());
    let v0 = ramp_then_stop(&mut b, 1.0);
    assert!(v0 > 0.9);
    b.sent.clear();
    let p0 = b.drive.position_rad();
    // 3 cycles of 0x1006 pass without SYNC: still running (3 ms is the limit, strictly more).
    b.wait(2000);
    assert_eq!(b.drive.state(), DriveState::OperationEnabled);
    b.wait(1000);
    assert_eq!(b.drive.state(), DriveState::QuickStopActive);
    assert!(b.drive.faults().contains(DriveFaults::SYNC_LOST));
    assert!(b.emcys().contains(&emcy_codes::RPDO_TIMEOUT));
    for _ in 0..200 {
        b.wait(1000);
    }
    assert_eq!(b.drive.velocity_rad_s(), 0.0);
    // 0x605A = 6, as the controller's start-up writes it: stopped, then held there.
    assert_eq!(b.drive.state(), DriveState::QuickStopActive);
    // Without new set-points a CSP drive settles on the last one (v * tau ahead) before the
    // watchdog fires; the quick stop then brakes what is left.
    let travel = b.drive.position_rad() - p0;
    let lag = v0 * JointParams::default().time_constant_s;
    let ramp = v0 * v0 / (2.0 * JointParams::default().quick_stop_decel_rad_s2);
    assert!(travel > lag && travel < lag + ramp, "travel {travel}");
}

#[test]
fn a_quick_stop_controlword_ramps_down_at_the_quick_stop_deceleration() {
    let mut b = Bench::running(params());
    let v0 = ramp_then_stop(&mut b, 1.0);
    let p0 = b.drive.position_rad();
    let qs = Rpdo1 {
        controlword: 0x0002,
        target_position: scale().to_counts(p0).unwrap(),
    }
    .encode(node());
    b.send(&qs);
    b.send(&Sync { counter: None }.encode());
    assert_eq!(b.drive.state(), DriveState::QuickStopActive);
    let mut ms = 0;
    while b.drive.velocity_rad_s() != 0.0 {
        b.send(&qs);
        b.send(&Sync { counter: None }.encode());
        b.wait(1000);
        ms += 1;
    }
    let decel = JointParams::default().quick_stop_decel_rad_s2;
    assert!((ms as f64 - 1000.0 * v0 / decel).abs() <= 1.0, "{ms} ms");
    let travel = b.drive.position_rad() - p0;
    assert!(
        (travel - v0 * v0 / (2.0 * decel)).abs() < 1e-3,
        "travel {travel}"
    );
    // 0x605A = 6, as the controller's start-up writes it: stopped, then held there.
    assert_eq!(b.drive.state(), DriveState::QuickStopActive);
}

#[test]
fn the_drive_quick_stops_when_rpdos_stop_but_sync_goes_on() {
    let mut b = Bench::running(params());
    ramp_then_stop(&mut b, 0.5);
    for _ in 0..5 {
        b.send(&Sync { counter: None }.encode());
        b.wait(1000);
    }
    assert!(b.drive.faults().contains(DriveFaults::RPDO_LOST));
    assert!(!b.drive.faults().contains(DriveFaults::SYNC_LOST));
    assert_eq!(b.drive.state(), DriveState::QuickStopActive);
}

#[test]
fn losing_the_controllers_heartbeat_quick_stops_the_drive() {
    let mut b = Bench::running(params());
    let hb = Heartbeat {
        node: NodeId::new(CONTROLLER).unwrap(),
        state: NmtState::Operational,
    }
    .encode();
    let p = b.drive.position_rad();
    for i in 0..100 {
        if i % 10 == 0 && i < 30 {
            b.send(&hb);
        }
        b.cycle(p);
        if b.drive.state() != DriveState::OperationEnabled {
            // Last heartbeat at tick 20, timeout 60 ms: lost from tick 80 on.
            assert!(i >= 80, "stopped at tick {i}");
            break;
        }
    }
    assert!(b.drive.faults().contains(DriveFaults::HEARTBEAT_LOST));
    assert!(b.emcys().contains(&codes::HEARTBEAT));
    for _ in 0..10 {
        b.wait(1000);
    }
    // 0x605A = 6, as the controller's start-up writes it: stopped, then held there.
    assert_eq!(b.drive.state(), DriveState::QuickStopActive);
    b.send(&hb);
    assert!(!b.drive.faults().contains(DriveFaults::HEARTBEAT_LOST));
}

#[test]
fn a_following_error_raises_an_emcy_and_faults_the_drive() {
    let slow = DriveParams {
        joint: JointParams {
            max_velocity_rad_s: 0.2,
            ..JointParams::default()
        },
        ..params()
    };
    let mut b = Bench::running(slow);
    let mut target = b.drive.position_rad();
    let mut faulted_at = None;
    for i in 0..200 {
        target += 0.001; // 1 rad/s against a 0.2 rad/s joint
        b.cycle(target);
        if b.drive.state().is_fault() {
            faulted_at = Some(i);
            break;
        }
    }
    // The error passes 0.05 rad after 0.05 / 0.8 s = 63 ms, plus the 10 ms time out.
    let i = faulted_at.expect("no following error");
    assert!((70..=76).contains(&i), "faulted at {i}");
    assert!(b.emcys().contains(&codes::FOLLOWING_ERROR));
    assert!(b.drive.faults().contains(DriveFaults::FOLLOWING_ERROR));
    for _ in 0..50 {
        b.wait(1000);
    }
    assert_eq!(b.drive.state(), DriveState::Fault);
    assert_eq!(b.drive.velocity_rad_s(), 0.0);
}

#[test]
fn a_setpoint_jump_faults_the_drive_without_moving_it() {
    let mut b = Bench::running(params());
    let p = b.drive.position_rad();
    b.cycle(p + 0.1);
    assert!(b.drive.state().is_fault());
    assert!(b.emcys().contains(&emcy_codes::SETPOINT_JUMP));
    for _ in 0..10 {
        b.wait(1000);
    }
    assert!((b.drive.position_rad() - p).abs() < RAD_PER_COUNT);
}

#[test]
fn a_fault_reset_edge_clears_the_fault_and_sends_an_emcy_reset() {
    let mut b = Bench::running(params());
    let p = b.drive.position_rad();
    b.cycle(p + 0.1);
    b.wait(1000);
    b.master.set_goal(Goal::FaultReset);
    for _ in 0..6 {
        b.cycle(p);
    }
    assert_eq!(b.drive.state(), DriveState::SwitchOnDisabled);
    assert!(b.drive.faults().is_empty());
    assert_eq!(b.emcys().last(), Some(&codes::NO_ERROR));
    b.enable();
}

#[test]
fn sdo_reads_serve_the_statusword_position_device_type_and_name() {
    let mut b = Bench::new(params());
    let mut client = SdoClient::<64>::new(node(), 100_000);
    let mut upload = |b: &mut Bench, index: u16| -> Vec<u8> {
        let mut pending = vec![client.start_upload(index, 0, b.now_us).unwrap()];
        while let Some(f) = pending.pop() {
            for resp in b.send(&f) {
                match client.on_frame(&resp, b.now_us) {
                    Some(SdoEvent::Send(next)) => pending.push(next),
                    Some(SdoEvent::Uploaded { .. }) => return client.data().to_vec(),
                    other => panic!("unexpected {other:?}"),
                }
            }
        }
        panic!("no answer for {index:#x}");
    };
    assert_eq!(upload(&mut b, 0x1000), 0x0002_0192u32.to_le_bytes());
    assert_eq!(upload(&mut b, 0x6041), 0x0240u16.to_le_bytes());
    assert_eq!(
        upload(&mut b, 0x6064),
        scale().to_counts(0.5).unwrap().to_le_bytes()
    );
    assert_eq!(upload(&mut b, 0x1008), b"sono fake CiA 402 drive");
}

#[test]
fn an_rpdo_of_the_wrong_length_is_ignored_with_one_emcy() {
    let mut b = Bench::running(params());
    let bad = CanFrame::new(0x203, &[0x0F, 0, 1]).unwrap();
    b.send(&bad);
    b.send(&bad);
    let n = b
        .emcys()
        .iter()
        .filter(|c| **c == codes::PDO_LENGTH)
        .count();
    assert_eq!(n, 1);
    assert_eq!(b.drive.state(), DriveState::OperationEnabled);
    let good = Rpdo1 {
        controlword: 0x0F,
        target_position: scale().to_counts(b.drive.position_rad()).unwrap(),
    }
    .encode(node());
    b.send(&good);
    assert!(!b.drive.faults().contains(DriveFaults::PDO_LENGTH));
}

#[test]
fn the_boot_up_message_follows_a_reset_node_and_the_configuration_is_gone() {
    let mut b = Bench::new(params());
    b.start_up(&drive_config());
    let out = b.send(&NmtRequest::to_node(NmtCommand::ResetNode, node()).encode());
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].kind(), CobKind::Heartbeat(node()));
    assert_eq!(out[0].data(), &[0]);
    assert_eq!(b.drive.nmt_state(), NmtState::PreOperational);
    assert_eq!(b.drive.objects().cycle_period_us, 0);
    assert_eq!(b.drive.objects().mode_display, 0);
}
