//! `sono-ipc bench`: one-way latency of 64 B and 1 MiB messages between two processes through
//! iceoryx2 (polling and blocking on an event) against a Unix domain socket pair carrying the
//! same bytes, measured in the same run.
//!
//! Method: the parent fills a message, stamps it with `CLOCK_MONOTONIC` as the last write, and
//! sends it; the peer process stamps its arrival (after receiving all bytes, for the socket) and
//! acknowledges, and the parent sends the next one only after the acknowledgement, so every
//! message travels on an idle channel. Latency = arrival stamp - send stamp.

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{Context, bail};
use iceoryx2::prelude::ZeroCopySend;
use serde_json::json;
use sono_ipc::types::{Header, Message, PlainData, Qos, Topic};
use sono_ipc::{Ipc, IpcSettings, Subscriber, WaitOutcome, now_ns};
use sono_ipc_types::Namespace;

/// A 64-byte message.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::bench::Small")]
struct Small {
    header: Header,
    data: [u8; 40],
}

/// A 1 MiB message.
#[derive(Debug, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::bench::Large")]
struct Large {
    header: Header,
    data: [u8; LARGE - 24],
}

const SMALL: usize = 64;
const LARGE: usize = 1 << 20;

impl Message for Small {
    fn header(&self) -> &Header {
        &self.header
    }
}
impl Message for Large {
    fn header(&self) -> &Header {
        &self.header
    }
}
// SAFETY: repr(C), a Header and a byte array, no padding (sizes checked below).
unsafe impl PlainData for Small {}
// SAFETY: as above.
unsafe impl PlainData for Large {}
const _: () = assert!(size_of::<Small>() == SMALL && size_of::<Large>() == LARGE);

const QOS: Qos = Qos {
    max_publishers: 1,
    max_subscribers: 1,
    subscriber_max_buffer_size: 2,
    history_size: 0,
    max_loans: 1,
    max_nodes: 4,
};
const SMALL_POLLED: Topic<Small> = Topic::polled("bench/small", QOS);
const SMALL_EVENT: Topic<Small> = Topic::new("bench/small-event", QOS);
const LARGE_POLLED: Topic<Large> = Topic::polled("bench/large", QOS);
const ACK: Topic<Small> = Topic::polled("bench/ack", QOS);

/// Arguments of `bench`.
#[derive(clap::Args)]
pub struct Args {
    /// Messages per case (after 100 warm-up messages).
    #[arg(long, default_value_t = 10_000)]
    iterations: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// Arguments of the peer process.
#[derive(clap::Args)]
pub struct PeerArgs {
    /// Case to run.
    #[arg(long)]
    case: String,
    #[arg(long)]
    namespace: String,
    #[arg(long)]
    root_dir: String,
    #[arg(long)]
    socket: String,
    #[arg(long)]
    count: usize,
}

const WARMUP: usize = 100;
const CASES: [(&str, &str); 5] = [
    ("iceoryx2_poll_64B", "iceoryx2, 64 B, subscriber polling"),
    ("uds_64B", "Unix domain socket, 64 B, blocking read"),
    ("iceoryx2_poll_1MiB", "iceoryx2, 1 MiB, subscriber polling"),
    ("uds_1MiB", "Unix domain socket, 1 MiB, blocking read"),
    (
        "iceoryx2_event_64B",
        "iceoryx2, 64 B, subscriber blocked on an event (wake-up)",
    ),
];

/// Runs every case and prints the results.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("sono-ipc-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let namespace = format!("bench-{}", std::process::id());
    let settings = IpcSettings {
        namespace: Namespace::new(&namespace)?,
        root_dir: Some(dir.display().to_string()),
    };
    let ipc = Ipc::open(&settings, "bench-parent")?;
    let mut results = serde_json::Map::new();
    for (case, _) in CASES {
        let socket = dir.join(format!("{case}.sock"));
        let count = args.iterations + WARMUP;
        let listener = if case.starts_with("uds") {
            Some(UnixListener::bind(&socket)?)
        } else {
            None
        };
        let peer = Command::new(std::env::current_exe()?)
            .args([
                "bench-peer",
                "--case",
                case,
                "--namespace",
                &namespace,
                "--root-dir",
            ])
            .arg(&dir)
            .arg("--socket")
            .arg(&socket)
            .args(["--count", &count.to_string()])
            .stdout(Stdio::piped())
            .spawn()?;
        match (case, listener) {
            (_, Some(listener)) => {
                let size = if case.ends_with("1MiB") { LARGE } else { SMALL };
                send_uds(&listener.accept()?.0, size, count)?
            }
            ("iceoryx2_poll_64B", None) => send_ice(&ipc, SMALL_POLLED, count)?,
            ("iceoryx2_event_64B", None) => send_ice(&ipc, SMALL_EVENT, count)?,
            (_, None) => send_ice(&ipc, LARGE_POLLED, count)?,
        }
        let output = peer.wait_with_output()?;
        if !output.status.success() {
            bail!("bench peer for {case} failed: {}", output.status);
        }
        let stats: serde_json::Value =
            serde_json::from_slice(&output.stdout).context("peer output")?;
        results.insert(case.to_owned(), stats);
    }
    drop(ipc);
    Ipc::remove_namespace_files(&settings)?;
    let _ = std::fs::remove_dir_all(&dir);
    let report = json!({ "iterations": args.iterations, "cases": results });
    if args.json {
        println!("{report}");
    } else {
        println!("| case | median (us) | p99 (us) | max (us) |\n|---|---:|---:|---:|");
        for (case, label) in CASES {
            let s = &report["cases"][case];
            println!(
                "| {label} | {:.1} | {:.1} | {:.1} |",
                s["p50_us"].as_f64().unwrap_or(f64::NAN),
                s["p99_us"].as_f64().unwrap_or(f64::NAN),
                s["max_us"].as_f64().unwrap_or(f64::NAN)
            );
        }
    }
    Ok(())
}

/// Sequence number of the peer's "connected" acknowledgement.
const HELLO: u64 = u64::MAX;

/// Waits for the acknowledgement of message `seq` (or for a hello when `seq` is [`HELLO`]).
fn wait_for_ack(ipc: &Ipc, acks: &Subscriber<Small>, seq: u64) -> anyhow::Result<()> {
    let give_up = now_ns() + 10_000_000_000;
    loop {
        if acks.receive().is_some_and(|ack| ack.header.seq == seq) {
            return Ok(());
        }
        if now_ns() > give_up || ipc.shutdown_requested() {
            bail!("the bench peer stopped answering");
        }
        std::hint::spin_loop();
    }
}

fn send_ice<T: PlainData>(ipc: &Ipc, topic: Topic<T>, count: usize) -> anyhow::Result<()> {
    let publisher = ipc.publisher(topic)?;
    let acks = ipc.subscriber(ACK)?;
    // The peer acknowledges once when it is connected, then once per message.
    wait_for_ack(ipc, &acks, HELLO)?;
    for seq in 0..count as u64 {
        publisher.publish_in_place(|message| {
            // SAFETY: T is one of the bench types: a Header at offset 0, then bytes.
            let bytes = unsafe {
                std::slice::from_raw_parts_mut((message as *mut T).cast::<u8>(), size_of::<T>())
            };
            bytes[24..].fill(seq as u8);
            let header = Header::new(seq, now_ns());
            // SAFETY: as above; Header is repr(C) at offset 0.
            unsafe { (message as *mut T).cast::<Header>().write(header) };
        })?;
        wait_for_ack(ipc, &acks, seq)?;
    }
    Ok(())
}

fn send_uds(mut stream: &UnixStream, size: usize, count: usize) -> anyhow::Result<()> {
    let mut buffer = vec![0u8; size];
    let mut ack = [0u8; 1];
    for seq in 0..count as u64 {
        buffer[24..].fill(seq as u8);
        buffer[..8].copy_from_slice(&now_ns().to_le_bytes());
        stream.write_all(&buffer)?;
        stream.read_exact(&mut ack)?;
    }
    Ok(())
}

/// The peer: receives `count` messages, acknowledges each, prints latency statistics as JSON.
pub fn peer(args: &PeerArgs) -> anyhow::Result<()> {
    let mut latencies = Vec::with_capacity(args.count);
    if args.case.starts_with("uds") {
        let size = if args.case.ends_with("1MiB") {
            LARGE
        } else {
            SMALL
        };
        let mut stream = UnixStream::connect(&args.socket)?;
        let mut buffer = vec![0u8; size];
        for _ in 0..args.count {
            stream.read_exact(&mut buffer)?;
            let arrived = now_ns();
            let sent = u64::from_le_bytes(buffer[..8].try_into()?);
            latencies.push(arrived.saturating_sub(sent));
            stream.write_all(&[buffer[size - 1]])?;
        }
    } else {
        let settings = IpcSettings {
            namespace: Namespace::new(&args.namespace)?,
            root_dir: Some(args.root_dir.clone()),
        };
        let ipc = Ipc::open(&settings, "bench-peer")?;
        match args.case.as_str() {
            "iceoryx2_poll_64B" => {
                receive_ice(&ipc, SMALL_POLLED, false, args.count, &mut latencies)?
            }
            "iceoryx2_event_64B" => {
                receive_ice(&ipc, SMALL_EVENT, true, args.count, &mut latencies)?
            }
            "iceoryx2_poll_1MiB" => {
                receive_ice(&ipc, LARGE_POLLED, false, args.count, &mut latencies)?
            }
            other => bail!("unknown case {other}"),
        }
    }
    let mut measured = latencies.split_off(WARMUP.min(latencies.len()));
    measured.sort_unstable();
    let at = |q: f64| measured[((measured.len() - 1) as f64 * q).round() as usize] as f64 / 1e3;
    println!(
        "{}",
        json!({ "p50_us": at(0.5), "p99_us": at(0.99), "max_us": at(1.0), "n": measured.len() })
    );
    Ok(())
}

fn receive_ice<T: PlainData>(
    ipc: &Ipc,
    topic: Topic<T>,
    block: bool,
    count: usize,
    latencies: &mut Vec<u64>,
) -> anyhow::Result<()> {
    let subscriber = ipc.subscriber(topic)?;
    let acks = ipc.publisher(ACK)?;
    let ack = |seq| Small {
        header: Header::new(seq, now_ns()),
        data: [0; 40],
    };
    // Retry the "connected" ack until the parent's first message shows it was seen.
    let mut received = 0;
    let mut last_hello = 0;
    while received < count {
        if block {
            if subscriber.wait(ipc, Duration::from_millis(10)) == WaitOutcome::Interrupted {
                bail!("interrupted");
            }
        } else if ipc.shutdown_requested() {
            bail!("interrupted");
        }
        match subscriber.receive() {
            Some(sample) => {
                let arrived = now_ns();
                latencies.push(arrived.saturating_sub(sample.header().stamp_ns));
                received += 1;
                acks.publish(&ack(sample.header().seq))?;
            }
            None if received == 0 && now_ns() - last_hello > 20_000_000 => {
                acks.publish(&ack(HELLO))?;
                last_hello = now_ns();
            }
            None => std::hint::spin_loop(),
        }
    }
    Ok(())
}
