//! `sonoctl demo`: the whole product on the simulated rig with one command. It starts the HIL
//! world, the controller, the scorer and the planner as separate processes in a private IPC
//! namespace, runs a full autonomous scan with the shipped demonstrations while showing its
//! progress, and ends with a report and a folder holding the scan log, the quality-map PNG and
//! the best frame. It stops every process it started and removes the namespace's
//! shared-memory files, also when interrupted with Ctrl-C.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use sono_ipc::{Ipc, IpcSettings};
use sono_ipc_types::{CommandKind, ControlMode, Namespace, ScanState, topics};

use crate::exit::Exit;
use crate::link::Link;
use crate::{control, frames, map, scan};

/// Arguments of `sonoctl demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Phantom of the simulated patient.
    #[arg(long, default_value = "hil-tests/phantoms/P1.toml")]
    phantom: PathBuf,
    /// Evaluation budget of the scan (default: planner.max_evals, the paper's 50).
    #[arg(long)]
    max_evals: Option<u32>,
    /// Folder for the scan log, the map, the best frame, the report and the process logs.
    #[arg(long, default_value = "demo-out")]
    out: PathBuf,
    /// Also print the report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// `base`, or `base-2`, `base-3`, ... : the first that does not exist yet.
fn fresh_dir(base: &Path) -> PathBuf {
    (1..)
        .map(|k| {
            if k == 1 {
                base.to_path_buf()
            } else {
                PathBuf::from(format!("{}-{k}", base.display()))
            }
        })
        .find(|p| !p.exists())
        .expect("some suffix is free")
}

/// Runs a workspace binary installed next to sonoctl, passing its exit code on.
pub fn exec_sibling(name: &str, args: &[&str]) -> Result<(), Exit> {
    let status = Command::new(sibling(name)?)
        .args(args)
        .status()
        .map_err(|e| Exit::Failed(format!("{name}: {e}")))?;
    match status.code() {
        Some(0) => Ok(()),
        Some(code) => Err(Exit::Quiet(code.clamp(1, 255) as u8)),
        None => Err(Exit::Failed(format!("{name} was killed"))),
    }
}

fn sibling(name: &str) -> Result<PathBuf, Exit> {
    let exe = std::env::current_exe().map_err(|e| Exit::Failed(e.to_string()))?;
    let path = exe.with_file_name(name);
    if path.exists() {
        Ok(path)
    } else {
        Err(Exit::Failed(format!(
            "{} not found next to sonoctl: build the workspace (cargo build --release)",
            path.display()
        )))
    }
}

/// The processes of the demo, stopped in reverse order of start on drop: the planner first,
/// the controller (which retracts) before the world it talks to.
struct Processes {
    children: Vec<(String, Child)>,
}

impl Processes {
    fn spawn(&mut self, name: &str, args: &[&str], logs: &Path) -> Result<(), Exit> {
        let log = std::fs::File::create(logs.join(format!("{name}.log")))
            .map_err(|e| Exit::Failed(e.to_string()))?;
        let err = log.try_clone().map_err(|e| Exit::Failed(e.to_string()))?;
        let child = Command::new(sibling(name)?)
            .args(args)
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(err)
            .spawn()
            .map_err(|e| Exit::Failed(format!("starting {name}: {e}")))?;
        self.children.push((name.to_owned(), child));
        Ok(())
    }

    fn check_alive(&mut self) -> Result<(), Exit> {
        for (name, child) in &mut self.children {
            if let Ok(Some(status)) = child.try_wait() {
                return Err(Exit::Failed(format!(
                    "{name} exited early ({status}); see its log"
                )));
            }
        }
        Ok(())
    }

    fn stop(&mut self) -> usize {
        let mut stopped = 0;
        while let Some((name, mut child)) = self.children.pop() {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            let deadline = Instant::now() + Duration::from_secs(15);
            while Instant::now() < deadline && !matches!(child.try_wait(), Ok(Some(_))) {
                std::thread::sleep(Duration::from_millis(20));
            }
            if !matches!(child.try_wait(), Ok(Some(_))) {
                eprintln!("sonoctl demo: {name} did not stop on SIGTERM; killing it");
                let _ = child.kill();
                let _ = child.wait();
            }
            stopped += 1;
        }
        stopped
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        self.stop();
    }
}

fn rewrite_config(shipped: &str, namespace: &str, out: &Path) -> String {
    let mut text = String::with_capacity(shipped.len() + 256);
    for line in shipped.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        let replaced = match key {
            "namespace" => format!("namespace = \"{namespace}\""),
            "scan_log_dir" => format!("scan_log_dir = \"{}\"", out.join("scans").display()),
            "fault_report_dir" => {
                format!("fault_report_dir = \"{}\"", out.join("faults").display())
            }
            _ => line.to_owned(),
        };
        text.push_str(&replaced);
        text.push('\n');
    }
    text
}

/// Runs the demo.
pub fn run(config: &Path, args: &Args) -> Result<(), Exit> {
    let shipped = std::fs::read_to_string(config)
        .map_err(|e| Exit::BadInput(format!("{}: {e}", config.display())))?;
    sono_rt_config::Config::from_toml(&config.display().to_string(), &shipped)
        .map_err(|e| Exit::BadInput(e.to_string()))?;
    if !args.phantom.exists() {
        return Err(Exit::BadInput(format!(
            "phantom file {} not found",
            args.phantom.display()
        )));
    }
    let namespace = format!("demo-{}", std::process::id());
    std::fs::create_dir_all(args.out.join("logs"))
        .map_err(|e| Exit::Failed(format!("{}: {e}", args.out.display())))?;
    let out = std::fs::canonicalize(&args.out).map_err(|e| Exit::Failed(e.to_string()))?;
    let demo_config = out.join("sono.toml");
    std::fs::write(&demo_config, rewrite_config(&shipped, &namespace, &out))
        .map_err(|e| Exit::Failed(e.to_string()))?;
    let settings = IpcSettings {
        namespace: Namespace::new(&namespace).map_err(|e| Exit::Failed(e.to_string()))?,
        root_dir: None,
    };
    eprintln!(
        "sonoctl demo: namespace {namespace}, phantom {}, output in {}",
        args.phantom.display(),
        out.display()
    );

    let mut procs = Processes {
        children: Vec::new(),
    };
    let result = drive(&demo_config, args, &out, &mut procs);
    let stopped = procs.stop();
    drop(procs);
    let cleaned = Ipc::remove_namespace_files(&settings);
    let left = Ipc::shm_files(&settings.namespace);
    eprintln!(
        "sonoctl demo: stopped {stopped} processes; {}",
        if left.is_empty() && cleaned.is_ok() {
            "no shared-memory files left".to_owned()
        } else {
            format!("left behind: {left:?} ({cleaned:?})")
        }
    );
    result
}

fn drive(config: &Path, args: &Args, out: &Path, procs: &mut Processes) -> Result<(), Exit> {
    let cfg = config.display().to_string();
    let phantom = std::fs::canonicalize(&args.phantom)
        .map_err(|e| Exit::BadInput(e.to_string()))?
        .display()
        .to_string();
    let logs = out.join("logs");
    procs.spawn(
        "sono-hil",
        &["world", "--phantom", &phantom, "--config", &cfg],
        &logs,
    )?;
    procs.spawn(
        "sono-control",
        &["--config", &cfg, "--rt", "best-effort"],
        &logs,
    )?;
    procs.spawn("sono-scorer", &["--config", &cfg], &logs)?;
    procs.spawn("sono-planner", &["--config", &cfg], &logs)?;
    let link = Link::open(config, None, None)?;
    let states = link.states()?;
    let started = Instant::now();
    eprintln!("sonoctl demo: starting the rig (world, controller, scorer, planner)...");
    loop {
        procs.check_alive()?;
        if let Some(s) = states.receive_latest()
            && s.mode == ControlMode::Disabled as u32
        {
            break;
        }
        if started.elapsed() > Duration::from_secs(30) {
            return Err(Exit::Timeout(
                "the controller did not configure the drives within 30 s; see the logs".into(),
            ));
        }
        if !link.ipc.sleep(Duration::from_millis(20)) {
            return Err(Exit::Failed("interrupted".into()));
        }
    }
    control::send(&link, CommandKind::Enable)?;
    control::wait_for(
        &link,
        &states,
        Duration::from_secs(10),
        "the drives to enable",
        |s| s.mode == ControlMode::Enabled as u32,
    )?;
    wait_for_scores(&link)?;
    eprintln!(
        "sonoctl demo: drives enabled, scorer running; scanning with the shipped demonstrations"
    );
    let request = scan::StartRequest {
        demos: Some(&link.config.planner.demos_path),
        zero_prior: false,
        xyf: true,
        force_n: None,
        max_evals: args.max_evals,
        detach: true,
        json: false,
    };
    scan::start(&link, &request)?;
    procs.check_alive()?;
    let end = scan::follow(&link, None, false)?;
    if end.state != ScanState::Done as u32 {
        return Err(Exit::Failed(format!(
            "the scan ended {:?}: {}",
            end.state,
            end.reason.as_str().unwrap_or("")
        )));
    }
    // The planner ends by moving to the pose it returns and holding it: take the frame there.
    let best = end.current_target;
    control::wait_for(
        &link,
        &states,
        Duration::from_secs(30),
        "the probe to settle at the returned pose",
        |s| {
            s.settled == 1
                && (s.target_x_m - best[0]).abs() < 1e-6
                && (s.target_y_m - best[1]).abs() < 1e-6
        },
    )?;
    std::thread::sleep(Duration::from_millis(300));
    // One recording per scan: a recording is never overwritten, and the demo may run again
    // into the same folder (the scan log's numbering continues there).
    let frame_dir = fresh_dir(&out.join("best-frame").join(format!("scan-{}", end.scan_id)));
    frames::capture(
        &link,
        &frame_dir,
        frames::Until::Frames(1),
        Duration::from_secs(10),
    )?;
    let recorded = sono_imaging::recording::read_recording(&frame_dir)
        .map_err(|e| Exit::Failed(e.to_string()))?;
    let best_png = out.join("best-frame.png");
    std::fs::copy(frame_dir.join(&recorded[0].file), &best_png)
        .map_err(|e| Exit::Failed(e.to_string()))?;
    let log_path = out
        .join("scans")
        .join(format!("scan-{}.jsonl", end.scan_id));
    let scan_map = map::read(&log_path.display().to_string(), "")?;
    let map_png = out.join("quality-map.png");
    map::draw(&scan_map)
        .save(&map_png)
        .map_err(|e| Exit::Failed(e.to_string()))?;
    let truth = true_quality(&args.phantom, best)?;
    let robot = link.latest_state(&states, Duration::from_secs(2))?;
    let l = robot.loop_stats;
    let report = serde_json::json!({
        "phantom": args.phantom.display().to_string(),
        "scan_id": end.scan_id,
        "evaluations": end.iteration,
        "best": { "x_m": best[0], "y_m": best[1], "force_n": best[2], "q_true": truth.0 },
        "best_observed": { "x_m": end.best_pose[0], "y_m": end.best_pose[1], "force_n": end.best_pose[2], "q_observed": end.best_q },
        "optimum": { "x_m": truth.1[0], "y_m": truth.1[1], "force_n": truth.1[2], "q_true": truth.1[3] },
        "held": { "x_m": robot.region_pos_m[0], "y_m": robot.region_pos_m[1], "force_n": robot.contact_force_n },
        "loop": {
            "ticks": l.ticks, "late_ticks": l.late_ticks,
            "wake_latency_us": { "p50": l.wake_latency.p50_ns as f64 / 1e3, "p99": l.wake_latency.p99_ns as f64 / 1e3, "max": l.wake_latency.max_ns as f64 / 1e3 },
            "compute_us": { "p50": l.compute.p50_ns as f64 / 1e3, "p99": l.compute.p99_ns as f64 / 1e3, "max": l.compute.max_ns as f64 / 1e3 },
        },
        "files": { "scan_log": log_path.display().to_string(), "quality_map": map_png.display().to_string(), "best_frame": best_png.display().to_string() },
        "reason": end.reason.as_str().unwrap_or(""),
    });
    std::fs::write(out.join("report.json"), format!("{report:#}\n"))
        .map_err(|e| Exit::Failed(e.to_string()))?;
    println!(
        "\nDemo report ({})\n  returned pose  x {:.4} m, y {:.4} m, force {:.2} N\n  its true q*    {:.3} (best observed score {:.3}); the phantom's optimum q* = {:.3} at x {:.4}, y {:.4}, {:.2} N\n  evaluations    {}\n  holding        x {:.4} m, y {:.4} m, {:.2} N\n  control loop   {} ticks, {} late; wake p50/p99/max {:.0}/{:.0}/{:.0} us; compute p50/p99/max {:.0}/{:.0}/{:.0} us\n  files          {}",
        args.phantom.display(),
        best[0],
        best[1],
        best[2],
        truth.0,
        end.best_q,
        truth.1[3],
        truth.1[0],
        truth.1[1],
        truth.1[2],
        end.iteration,
        robot.region_pos_m[0],
        robot.region_pos_m[1],
        robot.contact_force_n,
        l.ticks,
        l.late_ticks,
        l.wake_latency.p50_ns as f64 / 1e3,
        l.wake_latency.p99_ns as f64 / 1e3,
        l.wake_latency.max_ns as f64 / 1e3,
        l.compute.p50_ns as f64 / 1e3,
        l.compute.p99_ns as f64 / 1e3,
        l.compute.max_ns as f64 / 1e3,
        out.display()
    );
    if args.json {
        println!("{report}");
    }
    // Leave the surface before the processes go.
    let _ = control::send(&link, CommandKind::Disable);
    let _ = control::wait_for(
        &link,
        &states,
        Duration::from_secs(15),
        "retract and disable",
        |s| s.mode != ControlMode::Enabled as u32,
    );
    Ok(())
}

fn wait_for_scores(link: &Link) -> Result<(), Exit> {
    let quality = link.ipc.subscriber(topics::QUALITY)?;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) {
        if quality.receive_latest().is_some() {
            return Ok(());
        }
        if !link.ipc.sleep(Duration::from_millis(20)) {
            return Err(Exit::Failed("interrupted".into()));
        }
    }
    Err(Exit::Timeout(
        "no quality scores within 30 s: is the scorer's model in place?".into(),
    ))
}

/// q* at `best` and the phantom's optimum (x, y, f, q), from `sono-hil truth`.
fn true_quality(phantom: &Path, best: [f64; 3]) -> Result<(f64, [f64; 4]), Exit> {
    let out = Command::new(sibling("sono-hil")?)
        .args(["truth", "--json", "--phantom"])
        .arg(phantom)
        .arg("--at")
        .args(best.iter().map(|v| v.to_string()))
        .output()
        .map_err(|e| Exit::Failed(format!("sono-hil truth: {e}")))?;
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).map_err(|e| {
        Exit::Failed(format!(
            "sono-hil truth output: {e}: {}",
            String::from_utf8_lossy(&out.stderr)
        ))
    })?;
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    Ok((
        v["at"]["q"].as_f64().unwrap_or(f64::NAN),
        [f("x_m"), f("y_m"), f("force_n"), f("q")],
    ))
}

#[cfg(test)]
mod tests {
    use super::fresh_dir;

    #[test]
    fn a_second_demo_into_the_same_folder_gets_a_fresh_recording_folder() {
        let root = std::env::temp_dir().join(format!("sonoctl-fresh-{}", std::process::id()));
        let base = root.join("best-frame").join("scan-1");
        assert_eq!(fresh_dir(&base), base);
        std::fs::create_dir_all(&base).unwrap();
        let second = fresh_dir(&base);
        assert_eq!(second, root.join("best-frame").join("scan-1-2"));
        std::fs::create_dir_all(&second).unwrap();
        assert_eq!(fresh_dir(&base), root.join("best-frame").join("scan-1-3"));
        std::fs::remove_dir_all(&root).unwrap();
    }
}
