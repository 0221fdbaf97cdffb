//! The shared-memory bus beyond the conformance suite: real processes (the `sono-can` tool)
//! on the bus, malformed wire frames, and a killed peer. Each test has a private namespace and
//! root directory and checks that nothing is left in /dev/shm afterwards.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::Duration;

use common::ShmRig;
use sono_canbus::conformance::{BusFactory, expect_empty, expect_frame, pattern_frame};
use sono_canbus::{BusError, CanBus, CanFrame, ShmBus, Side};
use sono_ipc_types::{CanWireFrame, Header, WIRE_VERSION};

/// A `sono-can` child process on the rig's bus, with its stdout.
struct Tool {
    child: Child,
    out: BufReader<ChildStdout>,
    banner: String,
}

impl Tool {
    /// Starts `sono-can <cmd> --namespace NS --root-dir DIR <extra>` and waits for its banner
    /// (printed once its endpoint is open).
    fn start(rig: &ShmRig, cmd: &str, extra: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_sono-can"))
            .arg(cmd)
            .args(["--namespace", rig.settings.namespace.as_str()])
            .arg("--root-dir")
            .arg(&rig.dir)
            .args(["--timeout-s", "30"])
            .args(extra)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut banner = String::new();
        out.read_line(&mut banner).unwrap();
        assert!(
            banner.starts_with(&format!("# sono-can {cmd} on ")),
            "{banner:?}"
        );
        Self { child, out, banner }
    }

    fn line(&mut self) -> String {
        let mut line = String::new();
        self.out.read_line(&mut line).unwrap();
        line.trim_end().to_owned()
    }

    fn finishes_ok(mut self) {
        assert!(self.child.wait().unwrap().success());
    }
}

fn run_tool(rig: &ShmRig, cmd: &str, extra: &[&str]) {
    let status = Command::new(env!("CARGO_BIN_EXE_sono-can"))
        .arg(cmd)
        .args(["--namespace", rig.settings.namespace.as_str()])
        .arg("--root-dir")
        .arg(&rig.dir)
        .args(extra)
        .status()
        .unwrap();
    assert!(status.success(), "sono-can {cmd} {extra:?}: {status}");
}

#[test]
fn two_processes_exchange_frames_over_the_shared_memory_bus() {
    let mut rig = ShmRig::new("echo");
    let mut me = rig.endpoint();
    let echo = Tool::start(&rig, "echo", &["--count", "2048"]);
    for batch in (0..=0x7FFu16).collect::<Vec<_>>().chunks(128) {
        for &id in batch {
            me.send(&pattern_frame(id)).unwrap();
        }
        for &id in batch {
            assert_eq!(expect_frame(&mut me, "echo"), pattern_frame(id));
        }
    }
    echo.finishes_ok();
    expect_empty(&mut me, "after the echo exited");
    assert_eq!(me.stats().received, 2048);
    assert_eq!(me.stats().own_skipped, 2048);
}

#[test]
fn dump_prints_frames_from_another_process_like_candump() {
    let rig = ShmRig::new("dump");
    let mut dump = Tool::start(&rig, "dump", &["--count", "3"]);
    // A third process: `sono-can send` opens, sends and exits before the dump reads.
    run_tool(
        &rig,
        "send",
        &["181#010203040506", "080#", "7FF#FFFFFFFFFFFFFFFF"],
    );
    let ns = rig.settings.namespace.as_str().to_owned();
    assert_eq!(
        dump.line(),
        format!("  {ns}/can  181   [6]  01 02 03 04 05 06")
    );
    assert_eq!(dump.line(), format!("  {ns}/can  080   [0]"));
    assert_eq!(
        dump.line(),
        format!("  {ns}/can  7FF   [8]  FF FF FF FF FF FF FF FF")
    );
    dump.finishes_ok();
}

#[test]
fn a_dump_writes_candump_logs_and_pcapng_and_a_log_replays_onto_the_bus() {
    let rig = ShmRig::new("capture");
    let (log, pcapng) = (rig.dir.join("bus.log"), rig.dir.join("bus.pcapng"));
    let dump = Tool::start(
        &rig,
        "dump",
        &[
            "--count",
            "3",
            "--log",
            log.to_str().unwrap(),
            "--pcapng",
            pcapng.to_str().unwrap(),
        ],
    );
    let frames = ["181#010203040506", "080#", "7FF#FFFFFFFFFFFFFFFF"];
    run_tool(&rig, "send", &frames);
    dump.finishes_ok();
    // `(seconds.micros) iface ID#DATA`, in order, as candump -l writes it.
    let text = std::fs::read_to_string(&log).unwrap();
    let ns = rig.settings.namespace.as_str().to_owned();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    for (line, frame) in lines.iter().zip(frames) {
        let record = sono_canbus::capture::parse_candump_log_line(line).unwrap();
        assert_eq!(record.iface, format!("{ns}/can"));
        assert!(line.ends_with(&format!(" {frame}")), "{line}");
    }
    // pcapng: a section header, an interface (SocketCAN link type), three packets of 16 bytes.
    let bytes = std::fs::read(&pcapng).unwrap();
    assert_eq!(&bytes[..4], &[0x0A, 0x0D, 0x0D, 0x0A]);
    // 28 (section) + 36 + the name padded to 4 (interface) + 48 a packet.
    let name = format!("{ns}/can").len().next_multiple_of(4);
    assert_eq!(bytes.len(), 28 + 36 + name + 3 * 48);
    // The log back onto the bus, spacing kept: a second dump hears the same frames.
    let mut again = Tool::start(&rig, "dump", &["--count", "3"]);
    run_tool(&rig, "replay", &[log.to_str().unwrap()]);
    assert_eq!(
        again.line(),
        format!("  {ns}/can  181   [6]  01 02 03 04 05 06")
    );
    assert_eq!(again.line(), format!("  {ns}/can  080   [0]"));
    assert_eq!(
        again.line(),
        format!("  {ns}/can  7FF   [8]  FF FF FF FF FF FF FF FF")
    );
    again.finishes_ok();
    // A bad line anywhere: nothing is sent, and the line is named.
    std::fs::write(&log, format!("{}\n(1.000000) can0 123#0\n", lines[0])).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sono-can"))
        .arg("replay")
        .args(["--namespace", rig.settings.namespace.as_str()])
        .arg("--root-dir")
        .arg(&rig.dir)
        .arg(&log)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bus.log:2") && err.contains("whole bytes"),
        "{err}"
    );
}

/// Wireshark's own reader and CANopen dissector (tshark, the Debian package `.ci/peers` installs)
/// on a pcapng capture of `sono-can dump`: every frame read, none malformed, and the SDO
/// index and sub-index, the EMCY code as they were sent.
#[test]
fn a_pcapng_capture_is_read_by_tshark_and_decoded_by_its_canopen_dissector() {
    let rig = ShmRig::new("tshark");
    let pcapng = rig.dir.join("bus.pcapng");
    let dump = Tool::start(
        &rig,
        "dump",
        &["--count", "6", "--pcapng", pcapng.to_str().unwrap()],
    );
    run_tool(
        &rig,
        "send",
        &[
            "000#0101",
            "080#",
            "601#2B40600006000000",
            "581#6040600000000000",
            "081#3081110000000000",
            "701#05",
        ],
    );
    dump.finishes_ok();
    let tshark = |extra: &[&str]| {
        let out = Command::new("tshark")
            .arg("-r")
            .arg(&pcapng)
            .args(["-d", "can.subdissector,canopen"])
            .args(extra)
            .output()
            .expect("tshark runs (apt-get install tshark; .ci/peers installs it)");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let fields = tshark(&[
        "-T",
        "fields",
        "-E",
        "separator=,",
        "-e",
        "can.id",
        "-e",
        "canopen.sdo.main_idx",
        "-e",
        "canopen.sdo.sub_idx",
        "-e",
        "canopen.em.err_code",
    ]);
    let rows: Vec<&str> = fields.lines().collect();
    assert_eq!(
        rows,
        [
            "0,,,",
            "128,,,",
            "1537,0x6040,0x00,",
            "1409,0x6040,0x00,",
            "129,,,0x8130",
            "1793,,,"
        ],
        "{fields}"
    );
    let summary = tshark(&[]);
    for what in [
        "NMT: Start remote node",
        "SYNC",
        "Initiate download request",
        "Initiate download response",
        "EMCY",
        "NMT Error Control: Operational",
    ] {
        assert!(summary.contains(what), "{what} not in:\n{summary}");
    }
    let bad = tshark(&["-Y", "_ws.malformed || _ws.expert.severity >= error"]);
    assert!(bad.trim().is_empty(), "malformed or in error:\n{bad}");
}

fn wire(sender_id: u64, seq: u64) -> CanWireFrame {
    CanWireFrame {
        header: Header::new(seq, sono_ipc::now_ns()),
        sender_id,
        can_id: 0x181,
        dlc: 2,
        bus: 0,
        reserved: [0; 2],
        data: [1, 2, 0, 0, 0, 0, 0, 0],
    }
}

#[test]
fn malformed_wire_frames_are_counted_and_skipped() {
    let mut rig = ShmRig::new("malformed");
    let mut rogue = rig.endpoint();
    let mut me = rig.endpoint();
    let id = 0xBAD_0000;
    let good = wire(id, 0);
    let bad = [
        CanWireFrame { dlc: 9, ..good },
        CanWireFrame { dlc: 255, ..good },
        CanWireFrame {
            can_id: 0x800,
            ..good
        },
        CanWireFrame {
            can_id: u32::MAX,
            ..good
        },
        CanWireFrame {
            header: Header {
                wire_version: WIRE_VERSION + 1,
                ..good.header
            },
            ..good
        },
    ];
    for frame in &bad {
        rogue.publish_raw(frame).unwrap();
    }
    rogue.publish_raw(&wire(id, 1)).unwrap();
    rogue.send(&CanFrame::new(0x123, &[9]).unwrap()).unwrap();
    for _ in &bad {
        assert_eq!(
            me.recv_timeout(Duration::from_secs(5)),
            Err(BusError::Invalid)
        );
    }
    let frame = expect_frame(&mut me, "the valid raw frame after the bad ones");
    assert_eq!((frame.id(), frame.data()), (0x181, &[1, 2][..]));
    let frame = expect_frame(&mut me, "a frame sent normally");
    assert_eq!((frame.id(), frame.data()), (0x123, &[9][..]));
    expect_empty(&mut me, "after the frames");
    let stats = me.stats();
    assert_eq!((stats.invalid, stats.received), (bad.len() as u64, 2));
}

#[test]
fn a_malformed_frame_is_invalid_once_not_also_lost_at_its_senders_next_frame() {
    let mut rig = ShmRig::new("malformed-seq");
    let mut peer = rig.endpoint();
    let mut me = rig.endpoint();
    let bad = |seq| CanWireFrame {
        dlc: 9,
        ..wire(78, seq)
    };
    peer.publish_raw(&wire(78, 1)).unwrap();
    peer.publish_raw(&bad(2)).unwrap();
    peer.publish_raw(&wire(78, 3)).unwrap();
    // A gap before a malformed frame is still a loss, reported before it.
    peer.publish_raw(&bad(6)).unwrap();
    peer.publish_raw(&wire(78, 7)).unwrap();
    assert_eq!(expect_frame(&mut me, "first").id(), 0x181);
    assert_eq!(me.recv_timeout(Duration::ZERO), Err(BusError::Invalid));
    assert_eq!(expect_frame(&mut me, "after the malformed one").id(), 0x181);
    assert_eq!(
        me.recv_timeout(Duration::ZERO),
        Err(BusError::Overrun { lost: 2 })
    );
    assert_eq!(me.recv_timeout(Duration::ZERO), Err(BusError::Invalid));
    assert_eq!(expect_frame(&mut me, "the last").id(), 0x181);
    expect_empty(&mut me, "after the frames");
    let s = me.stats();
    assert_eq!(
        (s.received, s.invalid, s.lost, s.overruns),
        (3, 2, 2, 1),
        "{s:?}"
    );
}

#[test]
fn a_gap_in_a_senders_sequence_is_reported_as_an_overrun_and_the_frame_still_arrives() {
    let mut rig = ShmRig::new("gap");
    let mut peer = rig.endpoint();
    let mut me = rig.endpoint();
    peer.publish_raw(&wire(77, 10)).unwrap();
    peer.publish_raw(&wire(77, 14)).unwrap();
    assert_eq!(expect_frame(&mut me, "first").id(), 0x181);
    assert_eq!(
        me.recv_timeout(Duration::ZERO),
        Err(BusError::Overrun { lost: 3 })
    );
    assert_eq!(expect_frame(&mut me, "the frame after the gap").id(), 0x181);
    expect_empty(&mut me, "after the frames");
    assert_eq!(
        (me.stats().lost, me.stats().overruns, me.stats().received),
        (3, 1, 2)
    );
}

#[test]
fn a_killed_peer_process_does_not_break_the_bus() {
    let mut rig = ShmRig::new("killed");
    let mut a = rig.endpoint();
    let mut b = rig.endpoint();
    let mut doomed = Tool::start(&rig, "echo", &[]);
    a.send(&pattern_frame(0x181)).unwrap();
    assert_eq!(expect_frame(&mut b, "B hears A"), pattern_frame(0x181));
    assert_eq!(
        expect_frame(&mut a, "A hears the echo"),
        pattern_frame(0x181)
    );
    assert_eq!(
        expect_frame(&mut b, "B hears the echo"),
        pattern_frame(0x181)
    );
    doomed.child.kill().unwrap(); // SIGKILL: no clean-up of its own
    doomed.child.wait().unwrap();

    // More than the dead endpoint's receive queue holds: its queue overflows, nobody cares.
    for round in 0..4u16 {
        for i in 0..200u16 {
            a.send(&pattern_frame(round * 200 + i)).unwrap();
        }
        for i in 0..200u16 {
            assert_eq!(expect_frame(&mut b, "B"), pattern_frame(round * 200 + i));
        }
    }

    let restarted = Tool::start(&rig, "echo", &["--count", "1"]);
    assert!(
        restarted.banner.contains("dead nodes cleaned: 1"),
        "the killed node is cleaned when the next one opens: {}",
        restarted.banner
    );
    a.send(&pattern_frame(0x7FF)).unwrap();
    assert_eq!(
        expect_frame(&mut a, "A hears the new echo"),
        pattern_frame(0x7FF)
    );
    // B polls while the echo is still open (see `ShmBus`: a closed sender's unread frames are
    // lost to receivers that never polled while it was open).
    assert_eq!(expect_frame(&mut b, "B hears A"), pattern_frame(0x7FF));
    assert_eq!(
        expect_frame(&mut b, "B hears the echo"),
        pattern_frame(0x7FF)
    );
    restarted.finishes_ok();
    assert_eq!(a.stats().send_failed, 0);
}

#[test]
fn an_endpoint_opened_on_an_existing_node_works_like_one_that_owns_its_node() {
    let rig = ShmRig::new("shared-node");
    let ipc = sono_ipc::Ipc::open(&rig.settings, "two-endpoints").unwrap();
    let mut a = ShmBus::open(&ipc).unwrap();
    let mut b = ShmBus::open(&ipc).unwrap();
    assert_ne!(a.sender_id(), b.sender_id());
    a.send(&pattern_frame(0x601)).unwrap();
    assert_eq!(expect_frame(&mut b, "B"), pattern_frame(0x601));
    expect_empty(&mut a, "A");
    drop((a, b, ipc));
}

/// A raw reader of one direction of bus 0, counting samples (not frames).
fn samples_on(rig: &ShmRig, from_master: bool) -> (sono_ipc::Ipc, impl FnMut() -> usize) {
    let ipc = sono_ipc::Ipc::open(&rig.settings, "sample-counter").unwrap();
    let topic = if from_master {
        sono_ipc_types::topics::CAN_FROM_MASTER
    } else {
        sono_ipc_types::topics::CAN_FROM_DEVICES
    };
    let subscriber = ipc.subscriber(topic).unwrap();
    (ipc, move || {
        let mut n = 0;
        while subscriber.receive().is_some() {
            n += 1;
        }
        n
    })
}

#[test]
fn the_master_hears_the_devices_and_never_itself_and_the_devices_hear_both() {
    let rig = ShmRig::new("sides");
    let ipc = sono_ipc::Ipc::open(&rig.settings, "sides").unwrap();
    let mut master = ShmBus::open_side(&ipc, 0, Side::Master).unwrap();
    let mut second_master = ShmBus::open_side(&ipc, 0, Side::Master).unwrap();
    let mut drive = ShmBus::open(&ipc).unwrap();
    let mut sensor = ShmBus::open(&ipc).unwrap();
    master.send(&pattern_frame(0x080)).unwrap();
    assert_eq!(expect_frame(&mut drive, "drive"), pattern_frame(0x080));
    assert_eq!(expect_frame(&mut sensor, "sensor"), pattern_frame(0x080));
    drive.send(&pattern_frame(0x181)).unwrap();
    assert_eq!(expect_frame(&mut master, "master"), pattern_frame(0x181));
    assert_eq!(expect_frame(&mut sensor, "sensor"), pattern_frame(0x181));
    expect_empty(
        &mut master,
        "the master after its own SYNC and a drive's frame",
    );
    expect_empty(&mut drive, "the drive after its own frame");
    // A second master hears the devices, not the first master (CANopen has one).
    assert_eq!(
        expect_frame(&mut second_master, "second"),
        pattern_frame(0x181)
    );
    expect_empty(&mut second_master, "the second master");
    assert_eq!(
        master.stats().own_skipped,
        0,
        "nothing of its own read back"
    );
    assert_eq!(drive.stats().own_skipped, 1);
    drop((master, second_master, drive, sensor, ipc));
}

#[test]
fn a_batching_endpoint_publishes_one_sample_per_flush_and_a_full_batch_at_once() {
    let rig = ShmRig::new("batch");
    let ipc = sono_ipc::Ipc::open(&rig.settings, "batch").unwrap();
    let (counter_ipc, mut samples) = samples_on(&rig, true);
    let mut master = ShmBus::open_side(&ipc, 0, Side::Master).unwrap().batched();
    let mut drive = ShmBus::open(&ipc).unwrap();
    let cycle: Vec<CanFrame> = (0x201..0x207).map(pattern_frame).collect();
    for f in &cycle {
        master.send(f).unwrap();
    }
    master.send(&pattern_frame(0x080)).unwrap();
    expect_empty(&mut drive, "the drive before the flush");
    assert_eq!(samples(), 0);
    master.flush().unwrap();
    master.flush().unwrap(); // nothing waiting: nothing published
    assert_eq!(samples(), 1, "one sample for the cycle");
    for f in cycle.iter().chain([&pattern_frame(0x080)]) {
        assert_eq!(&expect_frame(&mut drive, "drive"), f, "in send order");
    }
    expect_empty(&mut drive, "the drive after the cycle");
    // More than a batch holds: the full batch goes at once, the rest at the flush.
    let many = sono_ipc_types::CAN_BATCH_FRAMES + 5;
    for i in 0..many {
        master.send(&pattern_frame(0x300 + i as u16)).unwrap();
    }
    assert_eq!(samples(), 1);
    master.flush().unwrap();
    assert_eq!(samples(), 1);
    for i in 0..many {
        assert_eq!(
            expect_frame(&mut drive, "drive"),
            pattern_frame(0x300 + i as u16)
        );
    }
    assert_eq!(master.stats().sent, (cycle.len() + 1 + many) as u64);
    drop((master, drive, samples, ipc, counter_ipc));
}

#[test]
fn a_sample_claiming_more_frames_than_it_holds_is_invalid_and_the_next_is_read() {
    let rig = ShmRig::new("badlen");
    let mut rogue = rig_endpoint(&rig, "rogue");
    let mut good = rig_endpoint(&rig, "good");
    let mut listener = rig_endpoint(&rig, "listener");
    let mut batch = sono_ipc_types::CanWireBatch::new(Header::new(0, 1));
    batch.frames[0] = wire(rogue.sender_id(), 0);
    batch.len = sono_ipc_types::CAN_BATCH_FRAMES as u32 + 1;
    rogue.publish_raw_batch(&batch).unwrap();
    assert_eq!(
        listener.recv_timeout(Duration::from_secs(5)),
        Err(BusError::Invalid)
    );
    good.send(&pattern_frame(0x181)).unwrap();
    assert_eq!(
        expect_frame(&mut listener, "listener"),
        pattern_frame(0x181)
    );
    assert_eq!(listener.stats().invalid, 1);
    drop((rogue, good, listener));
}

fn rig_endpoint(rig: &ShmRig, name: &str) -> ShmBus {
    ShmBus::connect(&rig.settings, name).unwrap()
}

#[test]
fn a_plan_endpoint_sends_every_bus_in_one_sample_and_each_bus_hears_only_its_own() {
    let rig = ShmRig::new("plan");
    let ipc = sono_ipc::Ipc::open(&rig.settings, "plan").unwrap();
    let (counter_ipc, mut samples) = samples_on(&rig, true);
    let mut master = ShmBus::open_plan_endpoint(&ipc, 4, Side::Master)
        .unwrap()
        .batched();
    let mut on_bus: Vec<ShmBus> = (0..4).map(|i| ShmBus::open_bus(&ipc, i).unwrap()).collect();
    let mut everything = ShmBus::open_plan_endpoint(&ipc, 4, Side::Device).unwrap();
    // A cycle: SYNC on every bus, an RPDO on each of buses 0..3, and again.
    for _ in 0..2 {
        for bus in 0..4 {
            master.send_on(bus, &pattern_frame(0x080)).unwrap();
            master
                .send_on(bus, &pattern_frame(0x201 + bus as u16))
                .unwrap();
        }
        master.flush().unwrap();
    }
    assert_eq!(samples(), 2, "one sample per cycle for all four buses");
    for (bus, endpoint) in on_bus.iter_mut().enumerate() {
        for _ in 0..2 {
            assert_eq!(expect_frame(endpoint, "bus"), pattern_frame(0x080));
            assert_eq!(
                expect_frame(endpoint, "bus"),
                pattern_frame(0x201 + bus as u16)
            );
        }
        expect_empty(endpoint, "a bus endpoint after its frames");
        // Its sender's count on this bus has no gaps: the other buses' frames are not a loss.
        assert_eq!(endpoint.stats().lost, 0);
    }
    let mut heard = Vec::new();
    while let Some((frame, bus)) = everything.recv_from(Duration::from_millis(200)).unwrap() {
        heard.push((bus, frame.id()));
    }
    assert_eq!(heard.len(), 16);
    for bus in 0..4 {
        assert_eq!(
            heard.iter().filter(|(b, _)| *b == Some(bus)).count(),
            4,
            "bus {bus}: {heard:?}"
        );
        assert!(heard.contains(&(Some(bus), 0x201 + bus as u16)));
    }
    // A device answers on bus 2: the master hears it with its bus, the bus-0 endpoint does not.
    on_bus[2].send(&pattern_frame(0x183)).unwrap();
    assert_eq!(
        master.recv_from(Duration::from_secs(5)).unwrap(),
        Some((pattern_frame(0x183), Some(2)))
    );
    expect_empty(&mut on_bus[0], "bus 0 after a bus-2 frame");
    assert_eq!(
        master.send_on(4, &pattern_frame(0x080)),
        Err(BusError::Undelivered)
    );
    drop((master, on_bus, everything, samples, ipc, counter_ipc));
}

#[test]
fn a_frame_naming_no_bus_of_the_plan_is_invalid() {
    let rig = ShmRig::new("nobus");
    let mut rogue = rig_endpoint(&rig, "rogue");
    let mut listener = rig_endpoint(&rig, "listener");
    rogue
        .publish_raw(&CanWireFrame {
            bus: 4,
            ..wire(rogue.sender_id(), 0)
        })
        .unwrap();
    assert_eq!(
        listener.recv_timeout(Duration::from_secs(5)),
        Err(BusError::Invalid)
    );
    drop((rogue, listener));
}
