//! `sono-ipc listen`: print each message of one topic with its validation result.

use std::io::Write;
use std::time::Duration;

use anyhow::bail;
use sono_ipc::types::{Message, TargetLimits, topics};
use sono_ipc::{Ipc, Subscriber, WaitOutcome};

use crate::NsArgs;

/// Arguments of `listen`.
#[derive(clap::Args)]
pub struct Args {
    /// Topic: state, target, command, frames, quality, scan/status, scan/command, can/master
    /// or can/devices (every bus of the plan, one line per batch of frames).
    topic: String,
    #[command(flatten)]
    ns: NsArgs,
    /// Exit after this many messages (default: run until Ctrl-C).
    #[arg(long)]
    count: Option<u64>,
    /// Give up after this many seconds without a message.
    #[arg(long)]
    timeout_s: Option<f64>,
}

/// Targets are shown as valid when they lie in the paper's region and force range; the
/// controller checks them against its own config.
const SHOW_LIMITS: TargetLimits = TargetLimits {
    x_m: [0.0, 0.15],
    y_m: [0.0, 0.15],
    force_n: [8.0, 20.0],
    max_speed_m_s: 1.0,
};

/// Opens the topic and prints messages until done.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let ipc = Ipc::open(&args.ns.settings()?, "sono-ipc-listen")?;
    let cleanup = ipc.cleanup_report();
    // The first line tells a test (or a person) that the subscriber is connected.
    println!(
        "listening on {} (dead nodes cleaned: {})",
        ipc.namespace().service_name(&args.topic),
        cleanup.removed
    );
    match args.topic.as_str() {
        "state" => listen(&ipc, args, ipc.subscriber(topics::STATE)?, |m| {
            (m.validate().err(), format!("{m:?}"))
        }),
        "target" => listen(&ipc, args, ipc.subscriber(topics::TARGET)?, |m| {
            (m.validate(&SHOW_LIMITS).err(), format!("{m:?}"))
        }),
        "command" => listen(&ipc, args, ipc.subscriber(topics::COMMAND)?, |m| {
            (m.validate(&SHOW_LIMITS).err(), format!("{m:?}"))
        }),
        "frames" => listen(&ipc, args, ipc.subscriber(topics::FRAMES)?, |m| {
            let checksum: u64 = m
                .image()
                .map_or(0, |px| px.iter().map(|p| u64::from(*p)).sum());
            (
                m.validate().err(),
                format!(
                    "UsFrame {}x{} checksum {checksum} state.seq {}",
                    m.width, m.height, m.state.header.seq
                ),
            )
        }),
        "quality" => listen(&ipc, args, ipc.subscriber(topics::QUALITY)?, |m| {
            (m.validate().err(), format!("{m:?}"))
        }),
        "scan/status" => listen(&ipc, args, ipc.subscriber(topics::SCAN_STATUS)?, |m| {
            (m.validate().err(), format!("{m:?}"))
        }),
        "scan/command" => listen(&ipc, args, ipc.subscriber(topics::SCAN_COMMAND)?, |m| {
            (m.validate().err(), format!("{m:?}"))
        }),
        "can/master" => listen(
            &ipc,
            args,
            ipc.subscriber(topics::CAN_FROM_MASTER)?,
            describe_batch,
        ),
        "can/devices" => listen(
            &ipc,
            args,
            ipc.subscriber(topics::CAN_FROM_DEVICES)?,
            describe_batch,
        ),
        other => bail!(
            "unknown topic {other:?}: expected state, target, command, frames, quality, scan/status, scan/command, can/master or can/devices"
        ),
    }
}

fn listen<T: Message, E: std::fmt::Display>(
    ipc: &Ipc,
    args: &Args,
    subscriber: Subscriber<T>,
    describe: impl Fn(&T) -> (Option<E>, String),
) -> anyhow::Result<()> {
    let mut seen = 0;
    let mut out = std::io::stdout().lock();
    let idle_limit = args
        .timeout_s
        .map(|s| {
            Duration::try_from_secs_f64(s).map_err(|_| {
                anyhow::anyhow!("--timeout-s {s}: must be a non-negative number of seconds")
            })
        })
        .transpose()?;
    let mut idle = Duration::ZERO;
    while args.count.is_none_or(|count| seen < count) {
        let step = Duration::from_millis(100);
        match subscriber.wait(ipc, step) {
            WaitOutcome::Interrupted => break,
            WaitOutcome::TimedOut => {
                idle += step;
                if idle_limit.is_some_and(|limit| idle >= limit) {
                    bail!("no message on {} for {:?}", args.topic, idle);
                }
                continue;
            }
            WaitOutcome::Notified => idle = Duration::ZERO,
        }
        while let Some(message) = subscriber.receive() {
            let (error, text) = describe(&message);
            let verdict = error.map_or_else(|| "valid".to_owned(), |e| format!("INVALID ({e})"));
            writeln!(out, "seq {} {verdict}: {text}", message.header().seq)?;
            out.flush()?;
            seen += 1;
            if args.count.is_some_and(|count| seen >= count) {
                break;
            }
        }
    }
    Ok(())
}

/// A CAN batch: its first invalid frame (or a `len` past its capacity), and its frames.
fn describe_batch(
    m: &sono_ipc::types::CanWireBatch,
) -> (Option<sono_ipc::types::ValidationError>, String) {
    let Some(frames) = m.frames() else {
        return (
            Some(sono_ipc::types::ValidationError::OutOfRange {
                field: "len",
                value: f64::from(m.len),
                min: 0.0,
                max: sono_ipc::types::CAN_BATCH_FRAMES as f64,
            }),
            format!("CanWireBatch len {}", m.len),
        );
    };
    let error = m
        .header
        .validate()
        .err()
        .or_else(|| frames.iter().find_map(|f| f.validate().err()));
    (error, format!("CanWireBatch {frames:?}"))
}
