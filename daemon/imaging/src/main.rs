//! `sono-imaging`: publishes `UsFrame`s from a V4L2 grabber or a replay, stamped with the robot
//! state at capture.
//!
//! With `[imaging] source = "hil"` the HIL world (`sono-hil world`) publishes the frames itself;
//! this process then says so and exits 0, so a launcher may start it in every deployment.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, ValueEnum};
use sono_imaging::{Crop, FrameSource, ReplayOptions, ReplaySource, RunOptions};
use sono_ipc::{Ipc, IpcSettings};
use sono_ipc_types::Namespace;
use sono_rt_config::{Config, FrameSourceKind};
use tracing::info;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum SourceArg {
    V4l2,
    Replay,
}

/// `--version`: the version and the sources this build has (the V4L2 grabber is a cargo
/// feature; `deploy/install.sh` reads this line).
#[cfg(feature = "v4l2")]
const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), " (sources: v4l2, replay)");
#[cfg(not(feature = "v4l2"))]
const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (sources: replay; built without the v4l2 feature)"
);

/// Publishes ultrasound frames (topic `frames`) from a V4L2 grabber or a replay.
#[derive(Debug, Parser)]
#[command(name = "sono-imaging", version = VERSION)]
struct Args {
    /// Deployment file (config/sono.toml).
    #[arg(long)]
    config: PathBuf,
    /// IPC namespace (default: [ipc] namespace).
    #[arg(long)]
    namespace: Option<String>,
    /// Directory for iceoryx2's files (default: [ipc] root_dir).
    #[arg(long)]
    ipc_root_dir: Option<String>,
    /// Frame source (default: [imaging] source).
    #[arg(long, value_enum)]
    source: Option<SourceArg>,
    /// V4L2 device (default: [imaging] device).
    #[arg(long)]
    device: Option<String>,
    /// Directory of PNGs or recording to replay (default: [imaging] replay_path).
    #[arg(long)]
    replay: Option<PathBuf>,
    /// Frames per second (default: [imaging] frame_rate_hz).
    #[arg(long)]
    rate: Option<f64>,
    /// Replay in a loop (default: [imaging] replay_loop).
    #[arg(long = "loop")]
    looping: bool,
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sono-imaging: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let cfg = Config::load(&args.config)?;
    sono_rt_config::logging::init(&cfg.logging)?;
    let im = &cfg.imaging;
    let kind = match args.source {
        Some(SourceArg::V4l2) => FrameSourceKind::V4l2,
        Some(SourceArg::Replay) => FrameSourceKind::Replay,
        None => im.source,
    };
    let rate_hz = args.rate.unwrap_or(im.frame_rate_hz);
    anyhow::ensure!(
        rate_hz.is_finite() && (0.1..=240.0).contains(&rate_hz),
        "--rate {rate_hz}: must be within 0.1..=240 frames per second"
    );
    let crop = Crop::from_px(im.crop_px);
    let mut source: Box<dyn FrameSource> = match kind {
        FrameSourceKind::Hil => {
            info!(
                "{}: [imaging] source = \"hil\": the HIL world publishes the frames itself; nothing to do",
                args.config.display()
            );
            return Ok(());
        }
        FrameSourceKind::V4l2 => {
            let device = args.device.clone().or_else(|| im.device.clone()).context(
                "no V4L2 device: set [imaging] device (e.g. \"/dev/video0\") or pass --device",
            )?;
            sono_imaging::open_v4l2(&device, crop, rate_hz)?
        }
        FrameSourceKind::Replay => {
            let path = args
                .replay
                .clone()
                .or_else(|| im.replay_path.clone().map(PathBuf::from))
                .context("nothing to replay: set [imaging] replay_path or pass --replay")?;
            let options = ReplayOptions {
                rate_hz,
                looping: args.looping || im.replay_loop.unwrap_or(false),
                crop: Some(crop),
            };
            Box::new(ReplaySource::open(&path, options)?)
        }
    };
    let namespace = match &args.namespace {
        Some(ns) => Namespace::new(ns)?,
        None => cfg.namespace(),
    };
    let settings = IpcSettings {
        namespace,
        root_dir: args
            .ipc_root_dir
            .clone()
            .or_else(|| cfg.ipc.root_dir.clone()),
    };
    let ipc = Ipc::open(&settings, "sono-imaging")?;
    let options = RunOptions::for_rate(im.pixel_spacing_m, rate_hz);
    info!(
        "publishing {}/frames from {}",
        settings.namespace,
        source.describe()
    );
    let summary = sono_imaging::run(&ipc, source.as_mut(), &options)?;
    info!(
        "{} ({} frames published, {} not sent, {} stalls, {} invalid states)",
        if summary.finished {
            "replay finished"
        } else {
            "stopped by signal"
        },
        summary.published,
        summary.not_sent,
        summary.stalls,
        summary.invalid_states
    );
    Ok(())
}
