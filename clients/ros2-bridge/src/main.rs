//! `sono-ros2-bridge --config FILE`: the rig on ROS 2 (see the README, "From ROS 2").
//!
//! A non-real-time client of the rig's IPC like any other (it never touches the 1 kHz loop: the
//! controller reads clients on its bridge thread, and a slow reader only loses the oldest
//! samples), on a pure-Rust DDS stack (`ros2-client`, RustDDS; no ROS installation). Out, on the
//! node `/sono/sono_bridge`:
//!
//! | topic | type | from |
//! |---|---|---|
//! | `/sono/joint_states` | `sensor_msgs/JointState` | robot state, at `--state-rate-hz` |
//! | `/sono/wrench` | `geometry_msgs/WrenchStamped` (`probe_tip`) | robot state |
//! | `/sono/probe_pose` | `geometry_msgs/PoseStamped` (`base_link`) | robot state |
//! | `/tf` | `tf2_msgs/TFMessage` (`base_link` -> `probe_tip`) | robot state |
//! | `/sono/image` | `sensor_msgs/Image` (`mono8`, sensor-data QoS) | frames |
//! | `/sono/quality` | `std_msgs/Float64` | quality scores |
//! | `/sono/scan_status` | `std_msgs/String` (JSON; latched) | scan status |
//!
//! In: `/sono/estop` (`std_msgs/Empty`: an EStop, on the rig's estop topic), `/sono/scan/start`
//! (`std_msgs/UInt32`: the evaluation budget, 0 for the planner's), `/sono/scan/stop`
//! (`std_msgs/Empty`).

mod convert;
mod msgs;

use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context as _;
use clap::Parser;
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
    qos::{Durability, History, WhenFull},
};
use serde::Serialize;
use serde::de::DeserializeOwned;
use sono_ipc::{Ipc, IpcSettings, now_ns};
use sono_ipc_types::{
    CommandKind, ControlCommand, FixedStr, Header as WireHeader, Namespace, PriorKind, ScanCommand,
    ScanCommandKind, SearchVars, topics,
};
use tracing::{info, warn};

use crate::convert::Clock;
use crate::msgs::{Empty, Float64, StringMsg, UInt32};

#[derive(Parser)]
#[command(name = "sono-ros2-bridge", version, about = "The sono rig on ROS 2")]
struct Cli {
    /// Deployment file (`[ipc]`, `[planner]`).
    #[arg(long)]
    config: std::path::PathBuf,
    /// Override the config's `ipc.namespace`.
    #[arg(long)]
    namespace: Option<String>,
    /// Override the config's `ipc.root_dir`.
    #[arg(long)]
    ipc_root_dir: Option<String>,
    /// Robot state rate on ROS (joint states, wrench, pose, tf), Hz; the rig's is 1000.
    #[arg(long, default_value_t = 100.0, value_parser = rate)]
    state_rate_hz: f64,
    /// DDS domain (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    domain_id: Option<u16>,
}

fn rate(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if (0.1..=1000.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} Hz: the rate must be within 0.1..=1000"))
    }
}

fn domain(cli: Option<u16>) -> anyhow::Result<u16> {
    if let Some(d) = cli {
        return Ok(d);
    }
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(v) if !v.trim().is_empty() => v
            .trim()
            .parse()
            .ok()
            .filter(|d| *d <= 232)
            .with_context(|| format!("ROS_DOMAIN_ID={v:?}: expected 0..=232")),
        _ => Ok(0),
    }
}

/// ROS 2's default QoS: reliable, volatile, the newest 10.
const DEFAULT_QOS: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::DEFAULT)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 10 });

fn topic(
    node: &Node,
    namespace: &str,
    name: &str,
    (package, ty): (&str, &str),
    qos: &QosProfile,
) -> anyhow::Result<ros2_client::dds::rustdds::Topic> {
    node.create_topic(
        &Name::new(namespace, name).map_err(|e| anyhow::anyhow!("topic {name}: {e:?}"))?,
        MessageTypeName::new(package, ty),
        qos,
    )
    .map_err(|e| anyhow::anyhow!("topic {name}: {e:?}"))
}

fn publisher<M: Serialize>(
    node: &mut Node,
    namespace: &str,
    name: &str,
    ty: (&str, &str),
    qos: QosProfile,
) -> anyhow::Result<Publisher<M>> {
    let topic = topic(node, namespace, name, ty, &qos)?;
    node.create_publisher(&topic, None)
        .map_err(|e| anyhow::anyhow!("publisher {name}: {e:?}"))
}

fn subscription<M: DeserializeOwned + 'static>(
    node: &mut Node,
    namespace: &str,
    name: &str,
    ty: (&str, &str),
) -> anyhow::Result<Subscription<M>> {
    let topic = topic(node, namespace, name, ty, &DEFAULT_QOS)?;
    node.create_subscription(&topic, None)
        .map_err(|e| anyhow::anyhow!("subscription {name}: {e:?}"))
}

fn clock() -> Clock {
    let wall = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    Clock {
        realtime_minus_monotonic_ns: wall - i128::from(now_ns()),
    }
}

/// Takes every waiting message of a ROS subscription (a bad one is logged and skipped).
fn take_all<M: DeserializeOwned + 'static>(sub: &Subscription<M>, what: &str) -> Vec<M> {
    let mut out = Vec::new();
    loop {
        match sub.take() {
            Ok(Some((m, _))) => out.push(m),
            Ok(None) => return out,
            Err(e) => {
                warn!("{what}: a message that does not decode: {e:?}");
                return out;
            }
        }
    }
}

fn run(cli: &Cli) -> anyhow::Result<()> {
    let config = sono_rt_config::Config::load(&cli.config)?;
    sono_rt_config::logging::init(&config.logging)?;
    let settings = IpcSettings {
        namespace: match &cli.namespace {
            Some(ns) => Namespace::new(ns)?,
            None => config.namespace(),
        },
        root_dir: cli
            .ipc_root_dir
            .clone()
            .or_else(|| config.ipc.root_dir.clone()),
    };
    let domain_id = domain(cli.domain_id)?;
    let ipc = Ipc::open(&settings, "sono-ros2-bridge")?;
    let states = ipc.subscriber(topics::STATE)?;
    let frames = ipc.subscriber(topics::FRAMES)?;
    let qualities = ipc.subscriber(topics::QUALITY)?;
    let statuses = ipc.subscriber(topics::SCAN_STATUS)?;
    let estops = ipc.publisher(topics::ESTOP)?;
    let scan_commands = ipc.publisher(topics::SCAN_COMMAND)?;

    let context = Context::with_options(ContextOptions::new().domain_id(domain_id))
        .map_err(|e| anyhow::anyhow!("DDS domain {domain_id}: {e:?}"))?;
    let mut node = context
        .new_node(
            NodeName::new("/sono", "sono_bridge").map_err(|e| anyhow::anyhow!("{e:?}"))?,
            NodeOptions::new(),
        )
        .map_err(|e| anyhow::anyhow!("ROS node: {e:?}"))?;
    let sensor_qos = QosProfile::publisher_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 });
    let latched = DEFAULT_QOS
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 });
    let joint_pub = publisher(
        &mut node,
        "/sono",
        "joint_states",
        ("sensor_msgs", "JointState"),
        DEFAULT_QOS,
    )?;
    let wrench_pub = publisher(
        &mut node,
        "/sono",
        "wrench",
        ("geometry_msgs", "WrenchStamped"),
        DEFAULT_QOS,
    )?;
    let pose_pub = publisher(
        &mut node,
        "/sono",
        "probe_pose",
        ("geometry_msgs", "PoseStamped"),
        DEFAULT_QOS,
    )?;
    let tf_pub = publisher(
        &mut node,
        "/",
        "tf",
        ("tf2_msgs", "TFMessage"),
        DEFAULT_QOS.history(History::KeepLast { depth: 100 }),
    )?;
    let image_pub = publisher(
        &mut node,
        "/sono",
        "image",
        ("sensor_msgs", "Image"),
        sensor_qos,
    )?;
    let quality_pub = publisher(
        &mut node,
        "/sono",
        "quality",
        ("std_msgs", "Float64"),
        DEFAULT_QOS,
    )?;
    let status_pub = publisher(
        &mut node,
        "/sono",
        "scan_status",
        ("std_msgs", "String"),
        latched,
    )?;
    let estop_sub = subscription::<Empty>(&mut node, "/sono", "estop", ("std_msgs", "Empty"))?;
    let start_sub =
        subscription::<UInt32>(&mut node, "/sono/scan", "start", ("std_msgs", "UInt32"))?;
    let stop_sub = subscription::<Empty>(&mut node, "/sono/scan", "stop", ("std_msgs", "Empty"))?;
    info!(
        "bridging namespace {} to ROS 2 domain {domain_id} (node /sono/sono_bridge, state at {} Hz)",
        settings.namespace, cli.state_rate_hz
    );

    let names = convert::joint_names(sono_ipc_types::MAX_JOINTS);
    let state_period = Duration::from_secs_f64(1.0 / cli.state_rate_hz);
    let mut next_state = Instant::now();
    let mut seq = 0u64;
    let mut sent_status_stamp = 0u64;
    let mut bad = 0u64;
    let planner = &config.planner;
    while ipc.sleep(Duration::from_millis(1)) {
        let clock = clock();
        // Out: the newest state at the configured rate; every frame, score and status change.
        if Instant::now() >= next_state {
            next_state += state_period;
            if next_state < Instant::now() {
                next_state = Instant::now() + state_period;
            }
            if let Some(s) = states.receive_latest() {
                if s.validate().is_ok() {
                    let _ = joint_pub.publish(convert::joint_state(&s, &clock, &names));
                    let _ = wrench_pub.publish(convert::wrench(&s, &clock));
                    let _ = pose_pub.publish(convert::pose(&s, &clock));
                    let _ = tf_pub.publish(convert::tf(&s, &clock));
                } else {
                    bad += 1;
                }
            }
        }
        while let Some(f) = frames.receive() {
            match convert::image(&f, &clock) {
                Some(image) if f.validate().is_ok() => {
                    let _ = image_pub.publish(image);
                }
                _ => bad += 1,
            }
        }
        while let Some(q) = qualities.receive() {
            if q.validate().is_ok() {
                let _ = quality_pub.publish(Float64 { data: q.q });
            } else {
                bad += 1;
            }
        }
        if let Some(s) = statuses.receive_latest()
            && s.validate().is_ok()
            && s.header.stamp_ns != sent_status_stamp
        {
            sent_status_stamp = s.header.stamp_ns;
            let _ = status_pub.publish(StringMsg {
                data: convert::scan_status_json(&s),
            });
        }
        // In: stops first.
        for _ in take_all(&estop_sub, "/sono/estop") {
            seq += 1;
            let estop = ControlCommand::new(WireHeader::new(seq, now_ns()), CommandKind::EStop);
            match estops.publish(&estop) {
                Ok(()) => warn!("EStop from ROS (/sono/estop) sent to the controller"),
                Err(e) => tracing::error!("EStop from ROS could not be sent: {e}"),
            }
        }
        for _ in take_all(&stop_sub, "/sono/scan/stop") {
            let _ = scan_commands.publish(&scan_command(ScanCommandKind::Stop, 1, planner));
            info!("scan stop from ROS");
        }
        for start in take_all(&start_sub, "/sono/scan/start") {
            let evals = if start.data == 0 {
                planner.max_evals
            } else {
                start.data
            };
            let cmd = scan_command(ScanCommandKind::Start, evals, planner);
            match cmd.validate() {
                Ok(_) => {
                    let _ = scan_commands.publish(&cmd);
                    info!("scan start from ROS: {evals} evaluations");
                }
                Err(e) => warn!("scan start from ROS refused: {e}"),
            }
        }
    }
    info!("stopped ({bad} invalid messages from the rig skipped)");
    Ok(())
}

/// A scan request as `sonoctl scan start` makes one with no options: the expert prior on the
/// planner's demonstrations, x, y and force; refused by the planner 10 s after it was sent.
fn scan_command(kind: ScanCommandKind, max_evals: u32, p: &sono_rt_config::Planner) -> ScanCommand {
    let now = now_ns();
    ScanCommand {
        header: WireHeader::new(now, now),
        kind: kind as u32,
        prior: PriorKind::Expert as u32,
        vars: SearchVars::Xyf as u32,
        max_evals,
        fixed_force_n: (p.force_n[0] + p.force_n[1]) / 2.0,
        deadline_ns: now + 10_000_000_000,
        demos_path: FixedStr::EMPTY,
        demos_csv: FixedStr::EMPTY,
        subject: FixedStr::EMPTY,
        reserved: 0,
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sono-ros2-bridge: {e:#}");
            ExitCode::FAILURE
        }
    }
}
