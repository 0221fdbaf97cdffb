//! Shared-memory CAN bus timing: one-way latency of a frame between two processes, and the
//! per-call cost of `send` and of an empty poll, against the raw `sono-ipc` publish/receive they
//! are built on (the baseline, same run, same machine).
//!
//! ```text
//! CARGO_TARGET_DIR=/work/target-canbus cargo run --release -p sono-canbus --example bus_latency
//! ```
//!
//! The latency frames carry their `CLOCK_MONOTONIC` send time in their 8 data bytes; the
//! receiving process busy-polls and subtracts. The 1 kHz loop polls once per tick instead, so
//! its frame latency is this plus up to one tick.

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use sono_canbus::{CanBus, CanFrame, ShmBus};
use sono_ipc::{Ipc, IpcSettings, now_ns};
use sono_ipc_types::{CanWireBatch, CanWireFrame, Header, Namespace, topics};

const LATENCY_FRAMES: usize = 10_000;
const STOP_ID: u32 = 0x7FF;

fn settings(ns: &str, dir: &str) -> IpcSettings {
    IpcSettings {
        namespace: Namespace::new(ns).expect("namespace"),
        root_dir: Some(dir.to_owned()),
    }
}

fn percentiles(name: &str, unit: &str, scale: f64, mut v: Vec<u64>) -> String {
    v.sort_unstable();
    let at = |q: f64| v[((v.len() - 1) as f64 * q) as usize] as f64 / scale;
    let mean = v.iter().sum::<u64>() as f64 / v.len() as f64 / scale;
    format!(
        "{name:<44} median {:>7.2} {unit}  p99 {:>7.2} {unit}  max {:>8.2} {unit}  mean {:>7.2} {unit}  (n={})",
        at(0.5),
        at(0.99),
        at(1.0),
        mean,
        v.len()
    )
}

/// The receiving process: busy-polls, records one-way latencies, drains until the stop frame.
fn receiver(ns: &str, dir: &str) {
    let mut bus = ShmBus::connect(&settings(ns, dir), "bench-receiver").expect("open");
    let mut lat = Vec::with_capacity(LATENCY_FRAMES);
    println!("ready");
    std::io::stdout().flush().expect("stdout");
    loop {
        match bus.recv_timeout(Duration::ZERO) {
            Ok(Some(f)) if u32::from(f.id()) == STOP_ID => break,
            Ok(Some(f)) if f.dlc() == 8 && lat.len() < LATENCY_FRAMES => {
                let now = now_ns();
                let sent = u64::from_le_bytes(f.padded());
                lat.push(now.saturating_sub(sent));
            }
            Ok(_) => core::hint::spin_loop(),
            Err(_) => {} // counted in the stats printed below
        }
    }
    println!(
        "{}",
        percentiles("one-way latency, 2 processes", "us", 1e3, lat)
    );
    let s = bus.stats();
    println!(
        "receiver stats: received {}, lost {} in {} overrun(s), invalid {}",
        s.received, s.lost, s.overruns, s.invalid
    );
}

fn time_each(n: usize, mut f: impl FnMut()) -> Vec<u64> {
    let mut v = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        f();
        v.push(t.elapsed().as_nanos() as u64);
    }
    v
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() == 4 && args[1] == "--receiver" {
        receiver(&args[2], &args[3]);
        return;
    }
    let ns = format!("bench-{}", std::process::id());
    let dir = std::env::temp_dir().join(format!("sono-canbus-{ns}"));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let dir = dir.display().to_string();
    let settings = settings(&ns, &dir);
    let mut bus = ShmBus::connect(&settings, "bench-sender").expect("open");

    let mut child = Command::new(std::env::current_exe().expect("exe"))
        .args(["--receiver", &ns, &dir])
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn receiver");
    let mut out = BufReader::new(child.stdout.take().expect("stdout"));
    let mut line = String::new();
    out.read_line(&mut line).expect("ready");
    assert_eq!(line.trim(), "ready");

    // 1. One-way latency, paced (~50 us sleep between frames) so the queue never backs up.
    for _ in 0..LATENCY_FRAMES {
        let frame = CanFrame::new(0x181, &now_ns().to_le_bytes()).expect("frame");
        bus.send(&frame).expect("send");
        std::thread::sleep(Duration::from_micros(50));
    }

    // 2. Per-call cost of send (to the live receiver, in batches it drains in between).
    let frame = CanFrame::new(0x201, &[1, 2, 3, 4]).expect("frame");
    let mut send_ns = Vec::new();
    for _ in 0..400 {
        send_ns.extend(time_each(100, || bus.send(&frame).expect("send")));
        std::thread::sleep(Duration::from_millis(3));
    }

    // 3. Per-call cost of an empty poll (nobody sends to this endpoint).
    let poll_ns = time_each(200_000, || {
        assert_eq!(bus.recv_timeout(Duration::ZERO), Ok(None));
    });

    // Baseline: the raw sono-ipc publish / receive on the same topic, same receiver.
    let ipc = Ipc::open(&settings, "bench-baseline").expect("open");
    let publisher = ipc.publisher(topics::CAN_FROM_DEVICES).expect("publisher");
    let subscriber = ipc
        .subscriber(topics::CAN_FROM_DEVICES)
        .expect("subscriber");
    let mut wire = CanWireBatch::new(Header::new(0, now_ns()));
    wire.len = 1;
    wire.frames[0] = CanWireFrame {
        header: Header::new(0, now_ns()),
        sender_id: 1,
        can_id: 0x201,
        dlc: 4,
        bus: 0,
        reserved: [0; 2],
        data: [1, 2, 3, 4, 0, 0, 0, 0],
    };
    let mut raw_send_ns = Vec::new();
    for _ in 0..400 {
        raw_send_ns.extend(time_each(100, || {
            publisher.publish(&wire).expect("publish");
        }));
        std::thread::sleep(Duration::from_millis(3));
        while subscriber.receive().is_some() {} // its own frames
    }
    while subscriber.receive().is_some() {}
    let raw_poll_ns = time_each(200_000, || assert!(subscriber.receive().is_none()));
    // Drain what the baseline ports put into this endpoint's queue, then stop the receiver.
    while let Ok(Some(_)) | Err(_) = bus.recv_timeout(Duration::ZERO) {}
    bus.send(&CanFrame::new(STOP_ID, &[]).expect("frame"))
        .expect("send");

    let mut report = Vec::new();
    for line in out.lines() {
        report.push(line.expect("receiver output"));
    }
    assert!(child.wait().expect("receiver").success());
    let s = bus.stats();
    drop((publisher, subscriber, ipc, bus));
    Ipc::remove_namespace_files(&settings).expect("clean up");
    let _ = std::fs::remove_dir_all(&dir);

    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "ShmBus timing ({LATENCY_FRAMES} latency frames ~50 us apart, receiver busy-polling; {} CPUs, load average {}):",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        load.split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
    for line in &report {
        println!("{line}");
    }
    let send_med = {
        let mut v = send_ns.clone();
        v.sort_unstable();
        v[v.len() / 2]
    };
    let poll_med = {
        let mut v = poll_ns.clone();
        v.sort_unstable();
        v[v.len() / 2]
    };
    println!(
        "{}",
        percentiles(
            "ShmBus::send (per call, timer included)",
            "ns",
            1.0,
            send_ns
        )
    );
    println!(
        "{}",
        percentiles(
            "  baseline sono-ipc Publisher::publish",
            "ns",
            1.0,
            raw_send_ns
        )
    );
    println!(
        "{}",
        percentiles("ShmBus::recv_timeout(ZERO), empty bus", "ns", 1.0, poll_ns)
    );
    println!(
        "{}",
        percentiles(
            "  baseline sono-ipc Subscriber::receive, empty",
            "ns",
            1.0,
            raw_poll_ns
        )
    );
    println!(
        "1 kHz tick with 7 sends + 8 polls: about {:.1} us of 1000 us (medians)",
        (7 * send_med + 8 * poll_med) as f64 / 1e3
    );
    println!(
        "sender stats: sent {}, own skipped {}, send failures {}",
        s.sent, s.own_skipped, s.send_failed
    );
}
