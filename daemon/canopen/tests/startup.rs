//! The start-up sequence driven against an SDO server over a fake dictionary that records writes.

use sono_canopen::nmt::{NmtCommand, NmtRequest, NmtTarget};
use sono_canopen::sdo::{AbortCode, ObjectDictionary, SdoError, SdoServer};
use sono_canopen::startup::{
    AbortConnectionOption, ConsumerEntry, DriveConfig, SdoValue, StartupDriver, StartupError,
    StartupStatus,
};
use sono_canopen::{CanFrame, CobKind, NodeId};

fn node() -> NodeId {
    NodeId::new(3).unwrap()
}

fn cfg() -> DriveConfig {
    DriveConfig {
        node: node(),
        cycle_period_us: 1000,
        heartbeat_producer_ms: 20,
        heartbeat_consumer: Some(ConsumerEntry {
            producer: NodeId::new(0x7F).unwrap(),
            timeout_ms: 60,
        }),
        following_error: None,
        abort_connection: AbortConnectionOption::QuickStop,
        rpdo_timeout_ms: None,
        quick_stop_decel_counts_s2: None,
        velocity_every_syncs: 1,
        disable_unused_pdos: true,
        sdo_timeout_us: 20_000,
    }
}

/// Accepts every write except those to `refuse`, and records them in order.
#[derive(Default)]
struct RecordingOd {
    writes: Vec<(u16, u8, Vec<u8>)>,
    refuse: Option<(u16, u8, AbortCode)>,
}

impl ObjectDictionary for RecordingOd {
    fn read(&self, _index: u16, _sub: u8, _buf: &mut [u8]) -> Result<usize, AbortCode> {
        Err(AbortCode::NoSuchObject)
    }
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        if let Some((i, s, code)) = self.refuse
            && (i, s) == (index, sub)
        {
            return Err(code);
        }
        self.writes.push((index, sub, data.to_vec()));
        Ok(())
    }
}

/// Runs the driver against the server, 1 ms per tick; returns the NMT frames the driver sent.
fn drive(driver: &mut StartupDriver, od: &mut RecordingOd, ticks: u64) -> Vec<NmtRequest> {
    let mut server = SdoServer::<8>::new(node(), 1_000_000);
    let mut nmt = Vec::new();
    let mut outbox: Vec<CanFrame> = Vec::new();
    for tick in 0..ticks {
        let now = tick * 1000;
        outbox.extend(driver.poll(now));
        while let Some(f) = outbox.pop() {
            match f.kind() {
                CobKind::Nmt => nmt.push(NmtRequest::decode(&f).unwrap()),
                CobKind::SdoRx(_) => {
                    if let Some(resp) = server.on_frame(od, &f, now) {
                        outbox.extend(driver.on_frame(&resp, now));
                    }
                }
                other => panic!("unexpected frame {other:?}"),
            }
        }
        if matches!(
            driver.status(),
            StartupStatus::Done | StartupStatus::Failed(_)
        ) {
            break;
        }
    }
    nmt
}

/// The object-dictionary writes `driver`'s plan makes, as `RecordingOd` records them.
fn plan_writes(driver: &StartupDriver) -> Vec<(u16, u8, Vec<u8>)> {
    driver
        .plan()
        .as_slice()
        .iter()
        .map(|w| {
            let (b, n) = w.value.to_le();
            (w.index, w.sub, b[..n].to_vec())
        })
        .collect()
}

#[test]
fn startup_writes_the_whole_plan_in_order_between_pre_op_and_start() {
    let mut driver = StartupDriver::new(&cfg());
    let mut od = RecordingOd::default();
    let nmt = drive(&mut driver, &mut od, 10);
    assert_eq!(driver.status(), StartupStatus::Done);
    assert_eq!(
        nmt,
        [
            NmtRequest {
                command: NmtCommand::EnterPreOperational,
                target: NmtTarget::Node(node())
            },
            NmtRequest {
                command: NmtCommand::Start,
                target: NmtTarget::Node(node())
            },
        ]
    );
    let expected = plan_writes(&driver);
    assert_eq!(od.writes, expected);
}

#[test]
fn startup_maps_rpdo1_as_controlword_and_target_position() {
    let mut driver = StartupDriver::new(&cfg());
    let mut od = RecordingOd::default();
    drive(&mut driver, &mut od, 10);
    let to = |i: u16| {
        od.writes
            .iter()
            .filter(move |w| w.0 == i)
            .map(|w| (w.1, w.2.clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        to(0x1600),
        [
            (0, vec![0]),
            (1, 0x6040_0010u32.to_le_bytes().to_vec()),
            (2, 0x607A_0020u32.to_le_bytes().to_vec()),
            (0, vec![2])
        ]
    );
    assert_eq!(
        to(0x1400),
        [
            (1, 0x8000_0203u32.to_le_bytes().to_vec()),
            (2, vec![1]),
            (1, 0x0000_0203u32.to_le_bytes().to_vec())
        ]
    );
    assert_eq!(to(0x6060), [(0, vec![8])]);
    assert_eq!(to(0x6007), [(0, 3i16.to_le_bytes().to_vec())]);
    assert_eq!(to(0x1006), [(0, 1000u32.to_le_bytes().to_vec())]);
    assert_eq!(to(0x1017), [(0, 20u16.to_le_bytes().to_vec())]);
    assert_eq!(to(0x1016), [(1, 0x007F_003Cu32.to_le_bytes().to_vec())]);
}

#[test]
fn a_refused_write_stops_the_startup_before_nmt_start() {
    let mut driver = StartupDriver::new(&cfg());
    let mut od = RecordingOd {
        refuse: Some((0x1A00, 2, AbortCode::NotMappable)),
        ..Default::default()
    };
    let nmt = drive(&mut driver, &mut od, 10);
    let step = driver
        .plan()
        .as_slice()
        .iter()
        .position(|w| w.index == 0x1A00 && w.sub == 2)
        .unwrap();
    assert_eq!(
        driver.status(),
        StartupStatus::Failed(StartupError {
            node: node(),
            step,
            index: 0x1A00,
            sub: 2,
            error: SdoError::Abort {
                index: 0x1A00,
                sub: 2,
                code: AbortCode::NotMappable
            },
        })
    );
    assert_eq!(nmt.len(), 1, "only pre-operational was sent");
    assert_eq!(od.writes.len(), step);
}

#[test]
fn a_silent_drive_fails_the_startup_with_a_timeout_and_an_abort_frame() {
    let mut driver = StartupDriver::new(&cfg());
    assert!(driver.poll(0).is_some()); // NMT pre-op
    let first = driver.poll(1000).unwrap();
    assert_eq!(first.data()[0], 0x2F); // 0x6060 = 8, one byte expedited
    assert_eq!(driver.poll(21_000), None);
    let abort = driver.poll(21_001).unwrap();
    assert_eq!(abort.data()[0], 0x80);
    assert!(matches!(
        driver.status(),
        StartupStatus::Failed(StartupError {
            step: 0,
            index: 0x6060,
            error: SdoError::Timeout { .. },
            ..
        })
    ));
    assert_eq!(driver.poll(100_000), None);
}

#[test]
fn restart_runs_the_sequence_again_from_pre_operational() {
    let mut driver = StartupDriver::new(&cfg());
    let mut od = RecordingOd::default();
    let first = drive(&mut driver, &mut od, 10);
    let plan = plan_writes(&driver);
    assert!(
        driver
            .plan()
            .as_slice()
            .iter()
            .any(|w| w.value == SdoValue::I8(8)),
        "the plan sets CSP mode"
    );
    assert_eq!(od.writes, plan);
    assert_eq!(driver.restart(), None);
    assert_eq!(driver.status(), StartupStatus::NotStarted);
    let again = drive(&mut driver, &mut od, 10);
    assert_eq!(driver.status(), StartupStatus::Done);
    // The same NMT sequence (pre-operational, then start) and the whole plan written again.
    assert_eq!(again, first);
    assert_eq!(
        again.iter().map(|r| r.command).collect::<Vec<_>>(),
        [NmtCommand::EnterPreOperational, NmtCommand::Start]
    );
    assert_eq!(od.writes, [plan.clone(), plan].concat());
}
