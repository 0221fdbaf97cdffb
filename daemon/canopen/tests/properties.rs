//! Property tests: any frame into any decoder or state machine never panics, and every codec
//! round-trips.

use proptest::prelude::*;
use sono_canopen::cia402::{DeviceDrive, DriveMaster, DriveState, Goal, QuickStopOption};
use sono_canopen::emcy::Emcy;
use sono_canopen::ft_sensor::{FtHalf, FtHalfKind, FtReceiver, FtStatus};
use sono_canopen::heartbeat::{Heartbeat, HeartbeatConsumer};
use sono_canopen::message::NodeRoles;
use sono_canopen::nmt::{NmtRequest, NmtSlave, NmtState, Sync};
use sono_canopen::pdo::{Rpdo1, Tpdo1, Tpdo2};
use sono_canopen::sdo::{AbortCode, ObjectDictionary, SdoClient, SdoEvent, SdoServer};
use sono_canopen::startup::{AbortConnectionOption, DriveConfig, StartupDriver};
use sono_canopen::{CanFrame, NodeId, decode};

const NODE: u8 = 5;

fn node() -> NodeId {
    NodeId::new(NODE).unwrap()
}

/// Any 11-bit frame, with ids of node 5's services (and the broadcast ones) made likely so that
/// state machines see frames they actually act on.
fn any_frame() -> impl Strategy<Value = CanFrame> {
    let id = prop_oneof![
        0u32..=0x7FF,
        prop::sample::select(vec![
            0x000, 0x080, 0x085, 0x185, 0x205, 0x285, 0x585, 0x605, 0x705
        ]),
    ];
    (id, 0u8..=8, any::<[u8; 8]>())
        .prop_map(|(id, dlc, data)| CanFrame::from_raw(id, dlc, data).unwrap())
}

/// SDO-shaped frames: 8 bytes, command bytes that are valid more often than not.
fn sdo_frame(id: u32) -> impl Strategy<Value = CanFrame> {
    let cmd = prop_oneof![
        any::<u8>(),
        prop::sample::select(vec![
            0x00, 0x01, 0x10, 0x11, 0x0F, 0x1F, 0x20, 0x30, 0x21, 0x23, 0x2F, 0x40, 0x41, 0x43,
            0x4F, 0x60, 0x70, 0x80
        ]),
    ];
    (cmd, any::<[u8; 7]>(), 0u8..=1).prop_map(move |(c, rest, short)| {
        let mut d = [0u8; 8];
        d[0] = c;
        d[1..].copy_from_slice(&rest);
        if short == 0 {
            // Same object as the test transfers use, so initiate responses match.
            d[1] = 0x08;
            d[2] = 0x10;
            d[3] = 0;
        }
        CanFrame::new(id, &d).unwrap()
    })
}

#[derive(Default)]
struct FlatOd {
    store: [u8; 32],
    len: usize,
}

impl ObjectDictionary for FlatOd {
    fn read(&self, index: u16, _sub: u8, buf: &mut [u8]) -> Result<usize, AbortCode> {
        match index {
            0x1008 => {
                let n = self.len.min(buf.len());
                buf[..n].copy_from_slice(&self.store[..n]);
                Ok(n)
            }
            // A misbehaving dictionary that claims more than fits.
            0x2FFF => Ok(usize::MAX),
            _ => Err(AbortCode::NoSuchObject),
        }
    }
    fn write(&mut self, index: u16, _sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        if index != 0x1008 || data.len() > self.store.len() {
            return Err(AbortCode::LengthTooHigh);
        }
        self.store[..data.len()].copy_from_slice(data);
        self.len = data.len();
        Ok(())
    }
}

proptest! {
    #[test]
    fn frame_constructor_accepts_exactly_eleven_bit_ids_and_up_to_eight_bytes(
        id in any::<u32>(), data in prop::collection::vec(any::<u8>(), 0..16)
    ) {
        let f = CanFrame::new(id, &data);
        prop_assert_eq!(f.is_ok(), id <= 0x7FF && data.len() <= 8);
        if let Ok(f) = f {
            prop_assert_eq!(f.data(), &data[..]);
            prop_assert_eq!(u32::from(f.id()), id);
        }
    }

    #[test]
    fn every_decoder_takes_any_frame_without_panicking(frame in any_frame()) {
        let _ = decode(&frame);
        let _ = NmtRequest::decode(&frame);
        let _ = Sync::decode(&frame);
        let _ = Emcy::decode(&frame);
        let _ = Heartbeat::decode(&frame);
        let _ = Rpdo1::decode(&frame);
        let _ = Tpdo1::decode(&frame);
        let _ = Tpdo2::decode(&frame);
        let _ = FtHalf::decode(&frame);
        let roles = NodeRoles { drives: [NodeId::new(1).unwrap(), node()], ft_sensor: NodeId::new(0x10).unwrap() };
        let _ = roles.decode(&frame);
        let _ = frame.kind();
        let _ = format!("{frame:?}");
    }

    #[test]
    fn sdo_client_survives_any_responses_in_every_phase(
        start in 0u8..3,
        data in prop::collection::vec(any::<u8>(), 1..=16),
        frames in prop::collection::vec(prop_oneof![any_frame(), sdo_frame(0x585)], 0..24),
    ) {
        let mut c = SdoClient::<16>::new(node(), 1000);
        let _ = match start {
            0 => c.start_upload(0x1008, 0, 0),
            1 => c.start_download(0x1008, 0, &data, 0),
            _ => c.start_download(0x1008, 0, &data[..1], 0),
        };
        for (i, f) in frames.iter().enumerate() {
            if let Some(SdoEvent::Send(out) | SdoEvent::Failed { abort: Some(out), .. }) = c.on_frame(f, i as u64) {
                prop_assert_eq!((out.id(), out.dlc()), (0x605, 8));
            }
            let _ = c.poll(i as u64 * 100);
            prop_assert!(c.data().len() <= 16);
        }
    }

    #[test]
    fn sdo_server_survives_any_requests_and_answers_in_eight_bytes(
        frames in prop::collection::vec(prop_oneof![any_frame(), sdo_frame(0x605)], 0..32),
    ) {
        let mut s = SdoServer::<16>::new(node(), 1000);
        let mut od = FlatOd::default();
        for (i, f) in frames.iter().enumerate() {
            if let Some(out) = s.on_frame(&mut od, f, i as u64) {
                prop_assert_eq!((out.id(), out.dlc()), (0x585, 8));
            }
            let _ = s.poll(i as u64 * 100);
        }
        let bad = CanFrame::new(0x605, &[0x40, 0xFF, 0x2F, 0, 0, 0, 0, 0]).unwrap();
        let out = s.on_frame(&mut od, &bad, 0).unwrap();
        prop_assert_eq!(out.data()[0], 0x80);
    }

    #[test]
    fn download_then_upload_returns_the_same_bytes(data in prop::collection::vec(any::<u8>(), 1..=32)) {
        let mut c = SdoClient::<64>::new(node(), 1000);
        let mut s = SdoServer::<64>::new(node(), 1000);
        let mut od = FlatOd::default();
        for upload in [false, true] {
            let mut req = if upload { c.start_upload(0x1008, 0, 0) } else { c.start_download(0x1008, 0, &data, 0) }.unwrap();
            loop {
                let resp = s.on_frame(&mut od, &req, 0).unwrap();
                match c.on_frame(&resp, 0).unwrap() {
                    SdoEvent::Send(f) => req = f,
                    SdoEvent::Downloaded { .. } => break,
                    SdoEvent::Uploaded { len, .. } => {
                        prop_assert_eq!(len, data.len());
                        break;
                    }
                    SdoEvent::Failed { error, .. } => return Err(TestCaseError::fail(format!("{error}"))),
                }
            }
        }
        prop_assert_eq!(c.data(), &data[..]);
    }

    #[test]
    fn startup_driver_survives_any_frames(frames in prop::collection::vec(prop_oneof![any_frame(), sdo_frame(0x585)], 0..40)) {
        let cfg = DriveConfig {
            node: node(),
            cycle_period_us: 1000,
            heartbeat_producer_ms: 10,
            heartbeat_consumer: None,
            following_error: None,
            abort_connection: AbortConnectionOption::QuickStop,
            rpdo_timeout_ms: None,
            quick_stop_decel_counts_s2: None,
            velocity_every_syncs: 1,
            disable_unused_pdos: false,
            sdo_timeout_us: 5000,
        };
        let mut d = StartupDriver::new(&cfg);
        for (i, f) in frames.iter().enumerate() {
            let now = i as u64 * 1000;
            let _ = d.poll(now);
            let _ = d.on_frame(f, now);
            let _ = d.status();
        }
    }

    #[test]
    fn heartbeat_consumer_ft_receiver_and_nmt_slave_survive_any_frames(
        frames in prop::collection::vec(any_frame(), 0..40), step_us in 0u64..100_000
    ) {
        let mut hb = HeartbeatConsumer::<2>::new();
        hb.watch(node(), 50, 0).unwrap();
        let mut ft = FtReceiver::new(node());
        let mut nmt = NmtSlave::new(node());
        let _ = nmt.boot();
        for (i, f) in frames.iter().enumerate() {
            if nmt.on_frame(f).is_some() && nmt.state() == NmtState::BootUp {
                let _ = nmt.boot();
            }
            let now = i as u64 * step_us;
            let _ = hb.on_frame(f, now);
            while hb.poll(now).is_some() {}
            let _ = ft.on_frame(f);
        }
    }

    #[test]
    fn cia402_machines_survive_any_controlword_and_statusword(
        words in prop::collection::vec(any::<u16>(), 0..64), goal in 0u8..4
    ) {
        let mut dev = DeviceDrive::new(QuickStopOption::StayInQuickStop);
        let mut m = DriveMaster::new();
        m.set_goal([Goal::Enabled, Goal::Disabled, Goal::QuickStop, Goal::FaultReset][usize::from(goal)]);
        for w in words {
            dev.on_controlword(w);
            prop_assert!(DriveState::from_statusword(dev.statusword()).is_ok());
            let _ = m.on_statusword(w);
            let _ = m.command(1, 2);
        }
    }

    #[test]
    fn drive_pdos_round_trip(cw in any::<u16>(), pos in any::<i32>(), vel in any::<i32>()) {
        let r = Rpdo1 { controlword: cw, target_position: pos };
        prop_assert_eq!(Rpdo1::decode(&r.encode(node())), Ok(r));
        let t = Tpdo1 { statusword: cw, position_actual: pos };
        prop_assert_eq!(Tpdo1::decode(&t.encode(node())), Ok(t));
        let v = Tpdo2 { velocity_actual: vel };
        prop_assert_eq!(Tpdo2::decode(&v.encode(node())), Ok(v));
    }

    #[test]
    fn emcy_heartbeat_and_ft_frames_round_trip(
        code in any::<u16>(), reg in any::<u8>(), m in any::<[u8; 5]>(),
        state in prop::sample::select(vec![NmtState::BootUp, NmtState::Stopped, NmtState::Operational, NmtState::PreOperational]),
        raw in any::<[i16; 3]>(), seq in any::<u8>(), status in any::<u8>(), torque in any::<bool>(),
    ) {
        let e = Emcy { error_code: code, error_register: reg, manufacturer: m };
        prop_assert_eq!(Emcy::decode(&e.encode(node())), Ok((node(), e)));
        let h = Heartbeat { node: node(), state };
        prop_assert_eq!(Heartbeat::decode(&h.encode()), Ok(h));
        let kind = if torque { FtHalfKind::Torque } else { FtHalfKind::Force };
        let half = FtHalf { kind, raw, seq, status: FtStatus(status) };
        prop_assert_eq!(FtHalf::decode(&half.encode(node())), Ok(half));
    }
}
