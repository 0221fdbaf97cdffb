//! `sono-can`: candump / cansend for the sono CAN buses, plus an echo peer for tests.
//!
//! ```text
//! sono-can dump --namespace rig                 # every frame on the shared-memory bus of `rig`
//! sono-can dump --namespace rig --bus 3         # ... on its fourth bus (the F/T sensor's)
//! sono-can dump --iface vcan0 --count 10        # the same for a SocketCAN interface
//! sono-can send --namespace rig 080# 601#4000100000000000
//! sono-can echo --namespace rig                 # sends every frame it receives back
//! sono-can dump --namespace rig --log rig.log --pcapng rig.pcapng   # also as candump -l, pcapng
//! sono-can replay --namespace rig rig.log       # a candump -l log back onto the bus, timed
//! ```
//!
//! Output of `dump` is candump's: `  <bus>  <ID>   [<len>]  <bytes>`; lines starting with `#`
//! are comments (the start-up banner, overruns, dropped malformed frames).

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Args, Parser, Subcommand};
use sono_canbus::{BusError, BusStats, CanBus, CanFrame, ShmBus, SocketCanBus, capture};
use sono_ipc::IpcSettings;
use sono_ipc_types::Namespace;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "candump/cansend for the sono CAN buses (shared memory or SocketCAN)"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Prints every frame other endpoints send, candump style.
    Dump {
        #[command(flatten)]
        bus: BusArgs,
        /// Exit after this many frames (exit status 1 if the timeout comes first).
        #[arg(long)]
        count: Option<u64>,
        /// Stop after this many seconds.
        #[arg(long)]
        timeout_s: Option<f64>,
        /// Prefix each frame with its CLOCK_MONOTONIC receive time in seconds.
        #[arg(long, short = 't')]
        timestamp: bool,
        /// The bus's bit rate, for the measured load printed at the end (`[arm] bitrate_bps`).
        #[arg(long, default_value_t = 1_000_000)]
        bitrate_bps: u32,
        /// Also write every frame to this file as a `candump -l` log (`canplayer`'s input;
        /// CLOCK_REALTIME stamps, as can-utils').
        #[arg(long)]
        log: Option<std::path::PathBuf>,
        /// Also write every frame to this file as pcapng, SocketCAN link type (Wireshark).
        #[arg(long)]
        pcapng: Option<std::path::PathBuf>,
    },
    /// Sends the frames of a `candump -l` log (every line read and checked first), keeping
    /// their spacing in time; lines starting with `#` and blank lines are passed over.
    Replay {
        #[command(flatten)]
        bus: BusArgs,
        /// The log.
        file: std::path::PathBuf,
        /// Send at once, without the log's spacing.
        #[arg(long)]
        fast: bool,
    },
    /// Sends frames given as cansend's `ID#DATA` (hex, 3-digit 11-bit id), in order.
    Send {
        #[command(flatten)]
        bus: BusArgs,
        /// Frames, e.g. `181#0102A0` or `080#`.
        #[arg(required = true)]
        frames: Vec<String>,
        /// Send the whole list this many times.
        #[arg(long, default_value_t = 1)]
        repeat: u64,
        /// Pause between frames, milliseconds.
        #[arg(long, default_value_t = 0.0)]
        interval_ms: f64,
    },
    /// Sends every frame it receives back unchanged (a test peer).
    Echo {
        #[command(flatten)]
        bus: BusArgs,
        /// Exit after echoing this many frames (exit status 1 if the timeout comes first).
        #[arg(long)]
        count: Option<u64>,
        /// Stop after this many seconds.
        #[arg(long)]
        timeout_s: Option<f64>,
    },
}

#[derive(Args, Debug)]
struct BusArgs {
    /// Shared-memory bus of this deployment namespace.
    #[arg(long, conflicts_with = "iface", required_unless_present = "iface")]
    namespace: Option<String>,
    /// iceoryx2 root directory for the namespace (default /tmp/iceoryx2/).
    #[arg(long, requires = "namespace")]
    root_dir: Option<String>,
    /// Which shared-memory bus of the namespace's bus plan (the index into `[arm] interfaces`;
    /// 0 is `<ns>/can`, then `can1`, `can2`, `can3`; all of them travel on the namespace's
    /// `can/master` and `can/devices` services, each frame naming its bus).
    #[arg(long, default_value_t = 0, requires = "namespace", value_parser = clap::value_parser!(u8).range(0..4))]
    bus: u8,
    /// SocketCAN interface instead (e.g. vcan0).
    #[arg(long)]
    iface: Option<String>,
    /// Keep the endpoint open this long after the last frame before exiting: on the
    /// shared-memory bus, frames of an endpoint that closes are lost to receivers that have not
    /// polled since it opened.
    #[arg(long, default_value_t = 200)]
    linger_ms: u64,
}

/// The bus a command runs on.
enum AnyBus {
    Shm(Box<ShmBus>),
    Socket(SocketCanBus),
}

impl AnyBus {
    fn bus(&mut self) -> &mut dyn CanBus {
        match self {
            AnyBus::Shm(b) => b.as_mut(),
            AnyBus::Socket(b) => b,
        }
    }

    /// SIGINT/SIGTERM seen. Polling it also arms iceoryx2's signal handling, without which
    /// SIGTERM kills like SIGKILL and leaves files behind.
    fn stop_requested(&self) -> bool {
        match self {
            AnyBus::Shm(b) => b.ipc().is_some_and(|ipc| ipc.shutdown_requested()),
            AnyBus::Socket(_) => false,
        }
    }

    fn stats(&self) -> BusStats {
        match self {
            AnyBus::Shm(b) => b.stats(),
            AnyBus::Socket(b) => b.stats(),
        }
    }
}

/// An open bus and what to call it in the output.
struct Opened {
    bus: AnyBus,
    name: String,
    banner: String,
    linger: Duration,
}

impl Drop for Opened {
    fn drop(&mut self) {
        if matches!(self.bus, AnyBus::Shm(_)) && !self.bus.stop_requested() {
            std::thread::sleep(self.linger);
        }
    }
}

fn open(args: &BusArgs, role: &str) -> anyhow::Result<Opened> {
    if let Some(iface) = &args.iface {
        let bus = SocketCanBus::open(iface)?;
        return Ok(Opened {
            bus: AnyBus::Socket(bus),
            name: iface.clone(),
            banner: format!("SocketCAN {iface}"),
            linger: Duration::ZERO,
        });
    }
    let Some(ns) = &args.namespace else {
        bail!("give --namespace or --iface");
    };
    let settings = IpcSettings {
        namespace: Namespace::new(ns)?,
        root_dir: args.root_dir.clone(),
    };
    let node = format!("sono-can-{role}-{}", std::process::id());
    let index = usize::from(args.bus);
    // A device-side endpoint: it hears both directions of the bus, and what it sends reaches
    // the master and the devices alike.
    let bus = ShmBus::connect_bus(&settings, &node, index, sono_canbus::Side::Device)
        .with_context(|| format!("namespace {ns}"))?;
    let cleaned = bus.ipc().map_or(0, |ipc| ipc.cleanup_report().removed);
    // The name a bus goes by in the output: `can`, `can1`, `can2`, `can3`.
    let topic = match index {
        0 => "can".to_owned(),
        i => format!("can{i}"),
    };
    let banner = format!(
        "{ns}/{topic} (sender_id {:#x}, dead nodes cleaned: {cleaned})",
        bus.sender_id()
    );
    Ok(Opened {
        bus: AnyBus::Shm(Box::new(bus)),
        name: format!("{ns}/{topic}"),
        banner,
        linger: Duration::from_millis(args.linger_ms),
    })
}

/// Parses cansend's `ID#DATA` ([`capture::parse_cansend`]).
fn parse_frame(text: &str) -> anyhow::Result<CanFrame> {
    Ok(capture::parse_cansend(text)?)
}

/// The most frames a replayed log may hold (read whole before anything is sent).
const MAX_REPLAY_FRAMES: usize = 10_000_000;

/// Reads a `candump -l` log whole: every line checked before a frame is sent.
fn read_log(path: &std::path::Path) -> anyhow::Result<Vec<capture::LogRecord>> {
    use std::io::BufRead;
    let file = std::fs::File::open(path).with_context(|| format!("{}", path.display()))?;
    let mut records = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("{}:{}", path.display(), i + 1))?;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if records.len() == MAX_REPLAY_FRAMES {
            bail!("{}: more than {MAX_REPLAY_FRAMES} frames", path.display());
        }
        records.push(
            capture::parse_candump_log_line(line)
                .with_context(|| format!("{}:{}", path.display(), i + 1))?,
        );
    }
    Ok(records)
}

/// CLOCK_REALTIME now, ns (capture files are read by people and by tools on other machines).
fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn candump_line(bus: &str, frame: &CanFrame, stamp: Option<f64>) -> String {
    let mut line = String::new();
    if let Some(s) = stamp {
        line.push_str(&format!("({s:.6}) "));
    }
    line.push_str(&format!("  {bus}  {:03X}   [{}] ", frame.id(), frame.dlc()));
    for b in frame.data() {
        line.push_str(&format!(" {b:02X}"));
    }
    line
}

/// Reports (overrun, malformed frame) are printed as comments; anything else ends the run.
fn report(out: &mut (impl Write + ?Sized), e: BusError) -> anyhow::Result<()> {
    if e.is_report() {
        writeln!(out, "# {e}")?;
        Ok(())
    } else {
        bail!("bus error: {e}")
    }
}

/// Receives until `count` frames, the timeout or a stop signal, calling `each` per frame;
/// `Ok(true)` when the count was reached (or none was asked), `Ok(false)` when it was not.
fn receive_loop(
    opened: &mut Opened,
    count: Option<u64>,
    timeout_s: Option<f64>,
    out: &mut impl Write,
    mut each: impl FnMut(&mut dyn CanBus, &CanFrame, &mut dyn Write) -> anyhow::Result<()>,
) -> anyhow::Result<bool> {
    let start = Instant::now();
    let limit = timeout_s
        .map(|s| {
            Duration::try_from_secs_f64(s).map_err(|_| {
                anyhow::anyhow!("--timeout-s {s}: must be a non-negative number of seconds")
            })
        })
        .transpose()?;
    let mut seen = 0u64;
    loop {
        if count.is_some_and(|n| seen >= n) {
            return Ok(true);
        }
        if limit.is_some_and(|l| start.elapsed() >= l) || opened.bus.stop_requested() {
            return Ok(count.is_none());
        }
        match opened.bus.bus().recv_timeout(Duration::from_millis(10)) {
            Ok(Some(frame)) => {
                seen += 1;
                each(opened.bus.bus(), &frame, out)?;
            }
            Ok(None) => {}
            Err(e) => report(out, e)?,
        }
    }
}

fn print_stats(opened: &Opened) {
    let s = opened.bus.stats();
    eprintln!(
        "# {}: received {}, sent {}, invalid {}, lost {} in {} overrun(s), own skipped {}, send failures {}, controller error frames {}",
        opened.name,
        s.received,
        s.sent,
        s.invalid,
        s.lost,
        s.overruns,
        s.own_skipped,
        s.send_failed,
        s.error_frames
    );
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let ok = run(cli.command, &mut out)?;
    out.flush()?;
    if !ok {
        std::process::exit(1);
    }
    Ok(())
}

/// Runs one command; `Ok(false)` when a requested count was not reached.
fn run(cmd: Cmd, out: &mut impl Write) -> anyhow::Result<bool> {
    match cmd {
        Cmd::Dump {
            bus,
            count,
            timeout_s,
            timestamp,
            bitrate_bps,
            log,
            pcapng,
        } => {
            let create = |p: &std::path::Path| {
                std::fs::File::create(p)
                    .map(std::io::BufWriter::new)
                    .with_context(|| format!("creating {}", p.display()))
            };
            let mut log = log.as_deref().map(create).transpose()?;
            let mut opened = open(&bus, "dump")?;
            let mut pcapng = match pcapng.as_deref() {
                Some(p) => Some(capture::PcapngWriter::new(create(p)?, &opened.name)?),
                None => None,
            };
            writeln!(out, "# sono-can dump on {}", opened.banner)?;
            out.flush()?;
            let name = opened.name.clone();
            let started = Instant::now();
            let mut bits = 0u64;
            let ok = receive_loop(&mut opened, count, timeout_s, out, |_, frame, out| {
                bits += u64::from(sono_canopen::bus_load::frame_bits_worst(frame.dlc()));
                let stamp = timestamp.then(|| sono_ipc::now_ns() as f64 * 1e-9);
                writeln!(out, "{}", candump_line(&name, frame, stamp))?;
                out.flush()?;
                let wall = wall_ns();
                if let Some(log) = &mut log {
                    writeln!(log, "{}", capture::candump_log_line(wall, &name, frame))?;
                }
                if let Some(p) = &mut pcapng {
                    p.write(wall, frame)?;
                }
                Ok(())
            })?;
            if let Some(log) = &mut log {
                log.flush()?;
            }
            if let Some(p) = &mut pcapng {
                p.flush()?;
            }
            print_stats(&opened);
            // What this endpoint heard is every other endpoint's traffic: the bus's load.
            let seconds = started.elapsed().as_secs_f64();
            if seconds > 0.0 {
                eprintln!(
                    "# {name}: measured load {:.1} % of {bitrate_bps} bit/s over {seconds:.1} s \
                     (worst-case bit stuffing, {bits} bits)",
                    100.0 * bits as f64 / (f64::from(bitrate_bps) * seconds)
                );
            }
            Ok(ok)
        }
        Cmd::Send {
            bus,
            frames,
            repeat,
            interval_ms,
        } => {
            let frames = frames
                .iter()
                .map(|f| parse_frame(f))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let pause = Duration::try_from_secs_f64(interval_ms / 1000.0).map_err(|_| {
                anyhow::anyhow!("--interval-ms {interval_ms}: must be a non-negative number")
            })?;
            let mut opened = open(&bus, "send")?;
            for _ in 0..repeat {
                for frame in &frames {
                    opened
                        .bus
                        .bus()
                        .send(frame)
                        .map_err(|e| anyhow::anyhow!("sending {frame:?}: {e}"))?;
                    if !pause.is_zero() {
                        std::thread::sleep(pause);
                    }
                }
            }
            Ok(true)
        }
        Cmd::Echo {
            bus,
            count,
            timeout_s,
        } => {
            let mut opened = open(&bus, "echo")?;
            writeln!(out, "# sono-can echo on {}", opened.banner)?;
            out.flush()?;
            let ok = receive_loop(&mut opened, count, timeout_s, out, |bus, frame, out| {
                if let Err(e) = bus.send(frame) {
                    report(out, e)?;
                }
                Ok(())
            })?;
            print_stats(&opened);
            Ok(ok)
        }
        Cmd::Replay { bus, file, fast } => {
            let records = read_log(&file)?;
            let mut opened = open(&bus, "replay")?;
            let (Some(first), start) = (records.first().map(|r| r.stamp_ns), Instant::now()) else {
                return Ok(true);
            };
            for r in &records {
                if !fast {
                    // The log's spacing; a stamp earlier than the first is sent at once.
                    let due = Duration::from_nanos(r.stamp_ns.saturating_sub(first));
                    if let Some(wait) = due.checked_sub(start.elapsed()) {
                        std::thread::sleep(wait);
                    }
                }
                if opened.bus.stop_requested() {
                    return Ok(false);
                }
                opened
                    .bus
                    .bus()
                    .send(&r.frame)
                    .map_err(|e| anyhow::anyhow!("sending {:?}: {e}", r.frame))?;
                // A batching bus publishes on flush: one frame at a time, as logged.
                let _ = opened.bus.bus().flush();
            }
            writeln!(
                out,
                "# replayed {} frames of {}",
                records.len(),
                file.display()
            )?;
            Ok(true)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_cansend_frames() {
        let f = parse_frame("181#0102A0").unwrap();
        assert_eq!((f.id(), f.data()), (0x181, &[1, 2, 0xA0][..]));
        assert_eq!(parse_frame("080#").unwrap().dlc(), 0);
        assert_eq!(parse_frame("7FF#01.02").unwrap().data(), &[1, 2]);
        assert!(parse_frame("800#").is_err());
        assert!(parse_frame("181#010").is_err());
        assert!(parse_frame("181#010203040506070809").is_err());
        assert!(parse_frame("181").is_err());
    }

    #[test]
    fn prints_frames_like_candump() {
        let f = CanFrame::new(0x181, &[1, 0xAB]).unwrap();
        assert_eq!(
            candump_line("rig/can", &f, None),
            "  rig/can  181   [2]  01 AB"
        );
        let empty = CanFrame::new(0x80, &[]).unwrap();
        assert_eq!(candump_line("vcan0", &empty, None), "  vcan0  080   [0] ");
    }
}
