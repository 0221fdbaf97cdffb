//! `sono-fake-arm`: the HIL world's fake arm as a process on the shared-memory CAN bus.
//!
//! ```text
//! sono-fake-arm [--config config/sono.toml] [--namespace NS] [--root-dir DIR]
//!               [--comm-timeout-floor-ms MS] [--ft-noise-n STD] [--seed N]
//!               [--ft-mount-rpy-deg ROLL,PITCH,YAW]
//! sono-fake-arm inject [--config FILE] [--namespace NS] [--root-dir DIR]
//!               <clear|drop|delay|freeze|mute|stop-heartbeats|ft-noise|force-spike|drive-fault|
//!                hand-push-x|hand-push-y>
//!               [VALUE] [--nodes 1,2,16] [--duration-ms MS]
//! ```
//!
//! Runs six CiA 402 drives and the F/T sensor of `[arm]` until SIGINT/SIGTERM; `inject`
//! publishes one [`FaultCommand`] on `<ns>/hil/fault` (see `sono_fake_arm::ipc` for the
//! values) and exits.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand, ValueEnum};
use sono_canopen::NodeId;
use sono_fake_arm::ipc::{FAULT_TOPIC, FaultCommand, FaultKind};
use sono_fake_arm::{ArmParams, FakeArm, FlatSpring, NodeMask};
use sono_ipc::{Ipc, IpcSettings};
use sono_ipc_types::{Header, Namespace};
use sono_rt_config::Config;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "The HIL world's fake arm: CiA 402 drives and an F/T sensor on the shared-memory CAN bus"
)]
struct Cli {
    /// Deployment file ([arm], [kinematics], [ipc]).
    #[arg(long, global = true, default_value = "config/sono.toml")]
    config: PathBuf,
    /// IPC namespace (default: [ipc] namespace of the config).
    #[arg(long, global = true)]
    namespace: Option<String>,
    /// iceoryx2 root directory (default: [ipc] root_dir of the config, else iceoryx2's).
    #[arg(long, global = true)]
    root_dir: Option<String>,
    /// Lower bound of the drives' SYNC watchdog, ms (default: [arm] heartbeat_timeout_ms, the
    /// rig's VM-stall margin; 0: exactly 3 x 0x1006). Their RPDO deadline is the controller's.
    #[arg(long)]
    comm_timeout_floor_ms: Option<u64>,
    /// Force noise of the F/T sensor, N (standard deviation).
    #[arg(long)]
    ft_noise_n: Option<f64>,
    /// Seed of the sensor noise and of the frame-drop injection.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// How the F/T sensor is really mounted, roll, pitch, yaw in degrees (default: as the
    /// config's [kinematics] ft_sensor_rpy_deg says). Another value rehearses a sensor mounted
    /// otherwise than the controller's config says.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    ft_mount_rpy_deg: Option<Vec<f64>>,
    /// Take a bus plan that `config check` refuses for its load (as `sono-control
    /// --force-overloaded-bus`): the simulated wire then shows what it does.
    #[arg(long, global = true)]
    force_overloaded_bus: bool,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Publishes one fault command to a running fake arm.
    // Negative values are values (a push along -y, `ft-noise -1`), not flags.
    #[command(allow_negative_numbers = true)]
    Inject {
        /// What to do.
        fault: Injection,
        /// Its value (see `sono_fake_arm::ipc`); default 1 for on/off switches, 0 otherwise.
        value: Option<f64>,
        /// Node ids the switches act on (default: keep the current selection).
        #[arg(long, value_delimiter = ',')]
        nodes: Vec<u8>,
        /// Duration of a force spike, ms.
        #[arg(long, default_value_t = 100.0)]
        duration_ms: f64,
    },
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum Injection {
    Clear,
    Drop,
    Delay,
    Freeze,
    Mute,
    StopHeartbeats,
    FtNoise,
    ForceSpike,
    DriveFault,
    HandPushX,
    HandPushY,
}

impl Injection {
    fn kind(self) -> FaultKind {
        match self {
            Injection::Clear => FaultKind::Clear,
            Injection::Drop => FaultKind::Drop,
            Injection::Delay => FaultKind::Delay,
            Injection::Freeze => FaultKind::Freeze,
            Injection::Mute => FaultKind::Mute,
            Injection::StopHeartbeats => FaultKind::StopHeartbeats,
            Injection::FtNoise => FaultKind::FtNoise,
            Injection::ForceSpike => FaultKind::ForceSpike,
            Injection::DriveFault => FaultKind::DriveFault,
            Injection::HandPushX => FaultKind::HandPushX,
            Injection::HandPushY => FaultKind::HandPushY,
        }
    }
}

fn settings(cli: &Cli, cfg: &Config) -> anyhow::Result<IpcSettings> {
    let ns = cli.namespace.as_deref().unwrap_or(&cfg.ipc.namespace);
    Ok(IpcSettings {
        namespace: Namespace::new(ns)?,
        root_dir: cli.root_dir.clone().or_else(|| cfg.ipc.root_dir.clone()),
    })
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let cfg = if cli.force_overloaded_bus {
        let (cfg, refused) =
            Config::load_with_overloaded_buses(&cli.config).map_err(|e| anyhow::anyhow!("{e}"))?;
        for r in refused {
            eprintln!("sono-fake-arm: --force-overloaded-bus: running although {r}");
        }
        cfg
    } else {
        Config::load(&cli.config).map_err(|e| anyhow::anyhow!("{e}"))?
    };
    let settings = settings(&cli, &cfg)?;
    match &cli.command {
        Some(Command::Inject {
            fault,
            value,
            nodes,
            duration_ms,
        }) => inject(&cfg, &settings, *fault, *value, nodes, *duration_ms),
        None => run(&cli, &cfg, &settings),
    }
}

fn inject(
    cfg: &Config,
    settings: &IpcSettings,
    fault: Injection,
    value: Option<f64>,
    nodes: &[u8],
    duration_ms: f64,
) -> anyhow::Result<()> {
    let mut mask = 0u8;
    for id in nodes {
        let slot = if *id == cfg.arm.ft_sensor_node_id {
            Some(6)
        } else {
            cfg.arm.drive_node_ids.iter().position(|d| d == id)
        };
        let Some(slot) = slot else {
            bail!(
                "node {id} is neither a drive nor the F/T sensor of {:?}",
                cfg.arm.drive_node_ids
            );
        };
        mask |= 1 << slot;
    }
    let kind = fault.kind();
    let on_off = matches!(
        kind,
        FaultKind::Freeze | FaultKind::Mute | FaultKind::StopHeartbeats
    );
    let value = value.unwrap_or(if on_off { 1.0 } else { 0.0 });
    let ipc = Ipc::open(settings, "sono-fake-arm-inject")?;
    let publisher = ipc.publisher(FAULT_TOPIC)?;
    let cmd = FaultCommand {
        header: Header::new(1, sono_ipc::now_ns()),
        ..FaultCommand::new(kind, NodeMask(mask), value, duration_ms)
    };
    publisher
        .publish(&cmd)
        .map_err(|e| anyhow::anyhow!("publishing on {}: {e}", FAULT_TOPIC.name))?;
    // Stay a moment, so that the arm (which reads every millisecond) surely takes the sample
    // before this process and its publisher go away.
    std::thread::sleep(std::time::Duration::from_millis(200));
    println!(
        "{kind:?} value {value} nodes {mask:#04x} -> {}/{}",
        settings.namespace, FAULT_TOPIC.name
    );
    Ok(())
}

fn run(cli: &Cli, cfg: &Config, settings: &IpcSettings) -> anyhow::Result<()> {
    let mut params = ArmParams::from_config(cfg)?;
    let floor_ms = cli
        .comm_timeout_floor_ms
        .unwrap_or(u64::from(cfg.arm.heartbeat_timeout_ms));
    for d in &mut params.drives {
        d.comm_timeout_floor_us = floor_ms * 1000;
    }
    if let Some(n) = cli.ft_noise_n {
        params.ft.force_noise_n = n;
    }
    params.ft.seed = cli.seed;
    params.fault_seed = cli.seed;
    if let Some(rpy) = &cli.ft_mount_rpy_deg {
        let rpy: [f64; 3] = rpy
            .as_slice()
            .try_into()
            .ok()
            .filter(|a: &[f64; 3]| a.iter().all(|v| v.is_finite()))
            .with_context(|| format!("--ft-mount-rpy-deg {rpy:?}: expected three finite angles"))?;
        params.ft_mount = sono_motion::sensor_axes::mounting(rpy);
        eprintln!("sono-fake-arm: F/T sensor mounted at roll, pitch, yaw {rpy:?} degrees");
    }
    let mut arm = FakeArm::new(params, FlatSpring::default());
    let ipc = Ipc::open(settings, "sono-fake-arm").context("opening the IPC node")?;
    let mut bus = sono_fake_arm::process::open_buses(&ipc, cfg, true)
        .context("opening the shared-memory CAN buses")?;
    let ids: Vec<NodeId> = cfg
        .arm
        .drive_node_ids
        .iter()
        .filter_map(|i| NodeId::new(*i).ok())
        .collect();
    eprintln!(
        "sono-fake-arm: drives {ids:?}, F/T sensor {}, namespace {}, watchdog floor {floor_ms} ms",
        cfg.arm.ft_sensor_node_id, settings.namespace
    );
    // Real drives answer in hardware whatever the PC is doing: take real-time priority where
    // the OS grants it, so that a busy machine does not look like a dead arm.
    if let Err(e) = sono_rt_config::rt::set_fifo_priority(70) {
        eprintln!("sono-fake-arm: running without real-time priority ({e})");
    }
    let report = sono_fake_arm::process::run(
        &mut arm,
        &mut bus,
        &ipc,
        || false,
        |e| {
            eprintln!("sono-fake-arm: fault command refused: {e}");
        },
    )?;
    eprintln!("sono-fake-arm: stopped; {report:?}");
    Ok(())
}
