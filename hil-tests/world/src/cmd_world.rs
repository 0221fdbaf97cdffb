//! `sono-hil world`: the simulated rig as one process the other binaries talk to exactly as they
//! would to the real one: the fake arm and force/torque sensor on the shared-memory CAN bus, the
//! phantom as their contact, and a frame source publishing B-mode `UsFrame`s (~30 Hz) of what the
//! probe sees, each stamped with the controller's `RobotState` at capture.
//!
//! One world state feeds both: the arm publishes its state (probe tip, contact force) on
//! `<ns>/hil/world` after every SYNC, and the frame thread renders from the newest one.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use sono_fake_arm::ipc::WORLD_TOPIC;
use sono_fake_arm::{ArmParams, FakeArm, FlatSpring};
use sono_ipc::{Ipc, IpcSettings, now_ns};
use sono_ipc_types::{FRAME_STATE_MAX_GAP_NS, FrameSource, Header, Namespace, RobotState, topics};
use sono_phantom::{Phantom, Pose, RenderConfig, Renderer};
use sono_rt_config::Config;

use crate::util;

/// Arguments of `world`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Phantom file (e.g. hil-tests/phantoms/P1.toml).
    #[arg(long)]
    phantom: PathBuf,
    /// Deployment file ([arm], [kinematics], [imaging], [ipc]).
    #[arg(long, default_value = "config/sono.toml")]
    config: PathBuf,
    /// IPC namespace (default: the config's).
    #[arg(long)]
    namespace: Option<String>,
    /// iceoryx2 root directory (default: the config's, else iceoryx2's).
    #[arg(long)]
    root_dir: Option<String>,
    /// Frames per second (default: [imaging] frame_rate_hz).
    #[arg(long, value_parser = util::finite_f64)]
    frame_rate_hz: Option<f64>,
    /// Seed of speckle, gain jitter and sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Force noise of the F/T sensor, N (standard deviation).
    #[arg(long, value_parser = util::finite_f64)]
    ft_noise_n: Option<f64>,
    /// Fault injection: every Nth frame goes out with a corrupt size (width 0).
    #[arg(long)]
    corrupt_frame_every: Option<u64>,
    /// Fault injection: the frame source stalls (publishes nothing) from this many seconds after start...
    #[arg(long, value_parser = util::seconds)]
    stall_frames_after_s: Option<f64>,
    /// ...for this many seconds.
    #[arg(long, value_parser = util::seconds, default_value_t = 5.0)]
    stall_frames_for_s: f64,
}

/// The phantom's compliance under the probe: base tissue in series with each gel layer.
fn phantom_spring(p: &Phantom) -> FlatSpring {
    let compliance = 1.0 / p.contact.surface_stiffness_n_per_m
        + f64::from(p.gel_layers) / p.contact.gel_stiffness_n_per_m;
    FlatSpring {
        surface_z_m: 0.0,
        stiffness_n_m: 1.0 / compliance,
        damping_n_s_m: 0.0,
    }
}

/// Runs the world until SIGINT/SIGTERM.
pub fn run(args: Args) -> anyhow::Result<()> {
    let phantom = util::load_phantom(&args.phantom)?;
    let cfg = Config::load(&args.config).map_err(|e| anyhow::anyhow!("{e}"))?;
    let settings = IpcSettings {
        namespace: Namespace::new(args.namespace.as_deref().unwrap_or(&cfg.ipc.namespace))?,
        root_dir: args.root_dir.clone().or_else(|| cfg.ipc.root_dir.clone()),
    };
    let mut params = ArmParams::from_config(&cfg)?;
    for d in &mut params.drives {
        // The drives' SYNC watchdog gets the rig's VM-stall margin, as the heartbeat does (their
        // RPDO deadline is the controller's: arm.rpdo_timeout_ms, written to 0x1400:05).
        d.comm_timeout_floor_us = u64::from(cfg.arm.heartbeat_timeout_ms) * 1000;
    }
    if let Some(n) = args.ft_noise_n {
        params.ft.force_noise_n = n;
    }
    params.ft.seed = args.seed;
    params.fault_seed = args.seed;
    let spring = phantom_spring(&phantom);
    let mut arm = FakeArm::new(params, spring);
    let ipc = Ipc::open(&settings, "sono-hil-world").context("opening the IPC node")?;
    let mut bus = sono_fake_arm::process::open_buses(&ipc, &cfg, true)
        .context("opening the shared-memory CAN buses")?;
    eprintln!(
        "sono-hil world: phantom {} ({} gel layers, contact stiffness {:.0} N/m), namespace {}",
        phantom.name, phantom.gel_layers, spring.stiffness_n_m, settings.namespace
    );

    let stop = Arc::new(AtomicBool::new(false));
    let frames = {
        let (stop, settings) = (stop.clone(), settings.clone());
        let rate = args.frame_rate_hz.unwrap_or(cfg.imaging.frame_rate_hz);
        let faults = FrameFaults {
            corrupt_every: args.corrupt_frame_every,
            stall_after: args.stall_frames_after_s.map(Duration::from_secs_f64),
            stall_for: Duration::from_secs_f64(args.stall_frames_for_s),
        };
        let seed = args.seed;
        std::thread::Builder::new()
            .name("frames".into())
            .spawn(move || publish_frames(&settings, &phantom, rate, seed, faults, &stop))?
    };
    let report = sono_fake_arm::process::run(
        &mut arm,
        &mut bus,
        &ipc,
        || frames.is_finished(),
        |e| {
            eprintln!("sono-hil world: fault command refused: {e}");
        },
    );
    stop.store(true, Ordering::Relaxed);
    let frames_result = frames
        .join()
        .map_err(|_| anyhow::anyhow!("the frame thread panicked"))?;
    eprintln!("sono-hil world: stopped; {:?}", report?);
    frames_result
}

#[derive(Debug, Clone, Copy)]
struct FrameFaults {
    corrupt_every: Option<u64>,
    stall_after: Option<Duration>,
    stall_for: Duration,
}

fn publish_frames(
    settings: &IpcSettings,
    phantom: &Phantom,
    rate_hz: f64,
    seed: u64,
    faults: FrameFaults,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let ipc = Ipc::open(settings, "sono-hil-frames")?;
    let worlds = ipc.subscriber(WORLD_TOPIC)?;
    let states = ipc.subscriber(topics::STATE)?;
    let publisher = ipc.publisher(topics::FRAMES)?;
    let mut renderer = Renderer::new(RenderConfig::default());
    let period = Duration::from_secs_f64(1.0 / rate_hz.clamp(0.1, 240.0));
    let start = Instant::now();
    let mut next = start;
    let mut seq = 0u64;
    let mut world = None;
    let mut state: Option<RobotState> = None;
    while !stop.load(Ordering::Relaxed) && !ipc.shutdown_requested() {
        let now = Instant::now();
        if now < next {
            std::thread::sleep((next - now).min(Duration::from_millis(5)));
            continue;
        }
        next += period;
        if let Some(w) = worlds.receive_latest() {
            world = Some(*w);
        }
        if let Some(s) = states.receive_latest()
            && s.validate().is_ok()
        {
            state = Some(*s);
        }
        let stalled = faults.stall_after.is_some_and(|after| {
            let t = start.elapsed();
            t >= after && t < after + faults.stall_for
        });
        let Some(w) = world else { continue };
        if stalled {
            continue;
        }
        seq += 1;
        let capture_ns = now_ns();
        let force = w.contact_force_n;
        let frame = renderer.render(
            phantom,
            Pose::new(w.tip_region_m[0], w.tip_region_m[1]),
            force,
            seed.wrapping_mul(1_000_003).wrapping_add(seq),
        );
        let corrupt = faults
            .corrupt_every
            .is_some_and(|n| n > 0 && seq.is_multiple_of(n));
        // As sono-imaging does: no state (not settled) rather than a silent controller's last.
        let robot = state
            .filter(|s| s.header.stamp_ns.abs_diff(capture_ns) <= FRAME_STATE_MAX_GAP_NS)
            .unwrap_or_else(|| RobotState::new(Header::new(0, capture_ns)));
        let sent = publisher.publish_in_place(|msg| {
            msg.header = Header::new(seq, capture_ns);
            msg.width = if corrupt { 0 } else { frame.width as u32 };
            msg.height = frame.height as u32;
            msg.source = FrameSource::Hil as u32;
            msg.reserved = 0;
            msg.pixel_spacing_m = [frame.pixel_spacing_m, frame.pixel_spacing_m];
            msg.gain_db = frame.gain_db;
            msg.state = robot;
            msg.pixels[..frame.pixels.len()].copy_from_slice(&frame.pixels);
        });
        if let Err(e) = sent {
            eprintln!("sono-hil world: frame {seq} not sent: {e}");
        }
    }
    Ok(())
}
