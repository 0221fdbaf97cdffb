//! `sono-hil bench-control`: the controller's loop timing and contact quality on the fake arm
//! (flat surface), both as real processes in a private namespace.
//!
//! It enables the arm, settles at 12 N, steps the target to 16 N (settling time and overshoot),
//! then holds 16 N for `--seconds` and prints
//! `{"wake_latency_us": {"p50", "p99", "max"}, "compute_us": {...}, "late_ticks",
//! "force_rms_error_n", "max_force_n", "position_rms_error_mm", "step": {"settle_s",
//! "overshoot_n"}, "rt", "seconds"}`. Loop statistics are the controller's own histograms
//! (from its start, bring-up included).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde_json::json;
use sono_ipc::{Ipc, IpcSettings, Subscriber, now_ns};
use sono_ipc_types::{
    CommandKind, ControlCommand, ControlMode, Header, Namespace, ProbeTarget, RobotState, topics,
};

/// Arguments of `bench-control`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Seconds of steady 16 N contact to measure.
    #[arg(long, value_parser = crate::util::seconds, default_value_t = 10.0)]
    seconds: f64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Deployment file to start from (namespace and report directory are replaced).
    #[arg(long, default_value = "config/sono.toml")]
    config: PathBuf,
    /// The controller's real-time set-up: required, best-effort or off.
    #[arg(long, default_value = "required")]
    rt: String,
}

const X: f64 = 0.075;
const Y: f64 = 0.075;
const FORCE_N: f64 = 16.0;

struct Processes(Vec<Child>);

impl Drop for Processes {
    fn drop(&mut self) {
        for child in self.0.iter_mut().rev() {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        }
        for child in &mut self.0 {
            let deadline = Instant::now() + Duration::from_secs(10);
            while Instant::now() < deadline && !matches!(child.try_wait(), Ok(Some(_))) {
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let path = exe.with_file_name(name);
    if !path.exists() {
        bail!(
            "{} not found next to sono-hil: build the workspace (cargo build --release)",
            path.display()
        );
    }
    Ok(path)
}

fn wait(
    states: &Subscriber<RobotState>,
    ipc: &Ipc,
    what: &str,
    timeout: Duration,
    done: impl Fn(&RobotState) -> bool,
) -> anyhow::Result<RobotState> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Some(s) = states.receive_latest()
            && done(&s)
        {
            return Ok(*s);
        }
        if !ipc.sleep(Duration::from_millis(2)) {
            bail!("interrupted");
        }
    }
    bail!("timed out after {timeout:?} waiting for {what}")
}

/// Every state received for `duration` (the subscriber buffer is polled every millisecond).
fn record(states: &Subscriber<RobotState>, ipc: &Ipc, duration: Duration) -> Vec<RobotState> {
    let mut out = Vec::with_capacity((duration.as_secs_f64() * 1100.0) as usize);
    let start = Instant::now();
    while start.elapsed() < duration {
        states.receive_all(|s| out.push(*s));
        if !ipc.sleep(Duration::from_millis(1)) {
            break;
        }
    }
    out
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

/// Runs the benchmark.
pub fn run(args: Args) -> anyhow::Result<()> {
    let namespace = format!("bench-{}", std::process::id());
    let dir = std::env::temp_dir().join(format!("sono-{namespace}"));
    std::fs::create_dir_all(&dir)?;
    let text = std::fs::read_to_string(&args.config)
        .with_context(|| format!("reading {}", args.config.display()))?;
    let text = text
        .replacen(
            "namespace = \"sono\"",
            &format!("namespace = \"{namespace}\""),
            1,
        )
        .replacen(
            "fault_report_dir = \"/tmp/sono/faults\"",
            &format!("fault_report_dir = \"{}\"", dir.join("faults").display()),
            1,
        );
    let config = dir.join("sono.toml");
    std::fs::write(&config, text)?;
    let result = bench(&args, &namespace, &config, &dir);
    let settings = IpcSettings {
        namespace: Namespace::new(&namespace)?,
        root_dir: None,
    };
    let _ = sono_ipc::Ipc::remove_namespace_files(&settings);
    let _ = std::fs::remove_dir_all(&dir);
    let report = result?;
    if args.json {
        println!("{report}");
    } else {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(())
}

fn bench(
    args: &Args,
    namespace: &str,
    config: &Path,
    dir: &Path,
) -> anyhow::Result<serde_json::Value> {
    let cfg = config.display().to_string();
    let log = |name: &str| -> anyhow::Result<Stdio> {
        Ok(std::fs::File::create(dir.join(format!("{name}.log")))?.into())
    };
    let mut procs = Processes(Vec::new());
    procs.0.push(
        Command::new(sibling("sono-fake-arm")?)
            .args(["--config", &cfg])
            .stdout(log("arm")?)
            .stderr(log("arm-err")?)
            .spawn()?,
    );
    procs.0.push(
        Command::new(sibling("sono-control")?)
            .args(["--config", &cfg, "--rt", &args.rt])
            .stdout(log("control")?)
            .stderr(log("control-err")?)
            .spawn()?,
    );
    let settings = IpcSettings {
        namespace: Namespace::new(namespace)?,
        root_dir: None,
    };
    let ipc = Ipc::open(&settings, "bench-control")?;
    let states = ipc.subscriber(topics::STATE)?;
    let commands = ipc.publisher(topics::COMMAND)?;
    let targets = ipc.publisher(topics::TARGET)?;
    let outcome = (|| -> anyhow::Result<serde_json::Value> {
        wait(
            &states,
            &ipc,
            "the drives to be configured",
            Duration::from_secs(20),
            |s| s.mode == ControlMode::Disabled as u32,
        )?;
        commands.publish(&ControlCommand::new(
            Header::new(1, now_ns()),
            CommandKind::Enable,
        ))?;
        wait(&states, &ipc, "enable", Duration::from_secs(10), |s| {
            s.mode == ControlMode::Enabled as u32
        })?;
        targets.publish(&ProbeTarget::new(Header::new(1, now_ns()), X, Y, 12.0))?;
        wait(
            &states,
            &ipc,
            "settled at 12 N",
            Duration::from_secs(30),
            |s| s.target_seq == 1 && s.settled == 1,
        )?;
        // Step 12 -> 16 N.
        let step_ns = now_ns();
        targets.publish(&ProbeTarget::new(Header::new(2, step_ns), X, Y, FORCE_N))?;
        let step = record(&states, &ipc, Duration::from_millis(1500));
        let after: Vec<_> = step.iter().filter(|s| s.target_seq == 2).collect();
        let start_ns = after.first().map_or(step_ns, |s| s.header.stamp_ns);
        let last_out = after
            .iter()
            .rev()
            .find(|s| (s.contact_force_n - FORCE_N).abs() >= 0.5)
            .map_or(start_ns, |s| s.header.stamp_ns);
        let overshoot = after
            .iter()
            .map(|s| s.contact_force_n - FORCE_N)
            .fold(f64::MIN, f64::max)
            .max(0.0);
        // Steady contact.
        let steady = record(&states, &ipc, Duration::from_secs_f64(args.seconds));
        if steady.is_empty() {
            bail!("no state received while holding");
        }
        let n = steady.len() as f64;
        let force_rms = (steady
            .iter()
            .map(|s| (s.contact_force_n - FORCE_N).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let max_force = steady
            .iter()
            .chain(&step)
            .map(|s| s.contact_force_n)
            .fold(f64::MIN, f64::max);
        let pos_rms = (steady
            .iter()
            .map(|s| (s.region_pos_m[0] - X).powi(2) + (s.region_pos_m[1] - Y).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let last = steady.last().expect("non-empty");
        let l = &last.loop_stats;
        if last.fault_bits != 0 {
            bail!(
                "the controller faulted during the benchmark (fault bits {:#x})",
                last.fault_bits
            );
        }
        Ok(json!({
            "wake_latency_us": { "p50": us(l.wake_latency.p50_ns), "p99": us(l.wake_latency.p99_ns), "max": us(l.wake_latency.max_ns) },
            "compute_us": { "p50": us(l.compute.p50_ns), "p99": us(l.compute.p99_ns), "max": us(l.compute.max_ns) },
            "late_ticks": l.late_ticks,
            "longest_late_run": l.longest_late_run,
            "ticks": l.ticks,
            "force_rms_error_n": force_rms,
            "max_force_n": max_force,
            "position_rms_error_mm": pos_rms * 1e3,
            "step": { "from_n": 12.0, "to_n": FORCE_N, "settle_s": (last_out.saturating_sub(start_ns)) as f64 / 1e9, "overshoot_n": overshoot },
            "states_recorded": steady.len(),
            "rt": args.rt,
            "seconds": args.seconds,
        }))
    })();
    drop(commands);
    drop(targets);
    drop(states);
    drop(procs);
    drop(ipc);
    outcome
}
