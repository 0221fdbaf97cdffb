//! Sustained throughput and frame-to-score latency of the `sono-scorer` process.
//!
//! Starts the scorer in a private namespace, feeds it pre-rendered 256 x 256 phantom frames and
//! reads its scores back:
//!
//! - `--mode 30hz`: one frame every 33.3 ms (the ultrasound machine's rate);
//! - `--mode flat`: frames back to back as fast as the publisher can loan them (the scorer
//!   takes the newest and the rest count as dropped; on 2 cores the feeder competes for CPU);
//! - `--mode closed`: the next frame as soon as the previous one's score arrives (the scorer's
//!   own maximum rate without a competing publisher).
//!
//! ```text
//! CARGO_TARGET_DIR=/work/target-scorer cargo build --release -p sono-scorer --examples --bin sono-scorer
//! /work/target-scorer/release/examples/feed --scorer /work/target-scorer/release/sono-scorer \
//!     --config config/sono.toml --mode 30hz --seconds 10
//! ```

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use sono_ipc::types::*;
use sono_ipc::{Ipc, IpcSettings, Publisher, Subscriber, now_ns};
use sono_phantom::{FORCE_RANGE_N, Frame, Phantom, Pose, RenderConfig, Renderer, balanced_dataset};

struct Args {
    scorer: PathBuf,
    config: PathBuf,
    mode: String,
    seconds: f64,
    frames: usize,
}

fn args() -> Args {
    let mut a = Args {
        scorer: "target/release/sono-scorer".into(),
        config: "config/sono.toml".into(),
        mode: "30hz".into(),
        seconds: 10.0,
        frames: 30,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = || it.next().unwrap_or_else(|| panic!("{arg} needs a value"));
        match arg.as_str() {
            "--scorer" => a.scorer = value().into(),
            "--config" => a.config = value().into(),
            "--mode" => a.mode = value(),
            "--seconds" => a.seconds = value().parse().expect("seconds"),
            "--frames" => a.frames = value().parse().expect("a count"),
            other => panic!("unknown argument {other}"),
        }
    }
    assert!(
        ["30hz", "flat", "closed"].contains(&a.mode.as_str()),
        "--mode 30hz|flat|closed"
    );
    a
}

fn frames(n: usize) -> Vec<(Frame, [f64; 3])> {
    let phantom = Phantom::random_variant(4242);
    let mut renderer = Renderer::new(RenderConfig::default());
    let poses = balanced_dataset(&phantom, n.div_ceil(5), FORCE_RANGE_N, 4242).expect("poses");
    poses
        .iter()
        .take(n)
        .enumerate()
        .map(|(i, p)| {
            let f = renderer.render(&phantom, Pose::new(p.x_m, p.y_m), p.force_n, i as u64);
            (f, [p.x_m, p.y_m, p.force_n])
        })
        .collect()
}

fn publish(publisher: &Publisher<UsFrame>, seq: u64, frame: &Frame, pose: [f64; 3]) -> bool {
    let stamp = now_ns();
    publisher
        .publish_in_place(|f| {
            f.header = Header::new(seq, stamp);
            f.width = frame.width as u32;
            f.height = frame.height as u32;
            f.source = FrameSource::Hil as u32;
            f.reserved = 0;
            f.pixel_spacing_m = [frame.pixel_spacing_m; 2];
            f.gain_db = frame.gain_db;
            let mut state = RobotState::new(Header::new(seq, stamp));
            state.region_pos_m = [pose[0], pose[1], 0.0];
            state.contact_force_n = pose[2];
            state.settled = 1;
            f.state = state;
            f.pixels[..frame.pixels.len()].copy_from_slice(&frame.pixels);
        })
        .is_ok()
}

fn wait_line(lines: &Receiver<String>, text: &str) -> String {
    loop {
        let line = lines
            .recv_timeout(Duration::from_secs(60))
            .unwrap_or_else(|_| panic!("scorer never printed {text:?}"));
        if line.contains(text) {
            return line;
        }
    }
}

fn main() {
    let a = args();
    let set = frames(a.frames);
    let ns = format!("feed{}", std::process::id());
    let dir = std::env::temp_dir().join(format!("sono-feed-{ns}"));
    std::fs::create_dir_all(&dir).unwrap();
    let settings = IpcSettings {
        namespace: Namespace::new(&ns).unwrap(),
        root_dir: Some(dir.display().to_string()),
    };
    let mut child = Command::new(&a.scorer)
        .arg("--config")
        .arg(&a.config)
        .args(["--namespace", &ns])
        .arg("--ipc-root-dir")
        .arg(&dir)
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the scorer");
    let stderr = BufReader::new(child.stderr.take().unwrap());
    let (tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in stderr.lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    println!("{}", wait_line(&lines, "ready"));
    let ipc = Ipc::open(&settings, "feed").unwrap();
    let publisher = ipc.publisher(topics::FRAMES).unwrap();
    let scores: Subscriber<QualityScore> = ipc.subscriber(topics::QUALITY).unwrap();
    // Warm up until the scorer answers (connections made, caches warm).
    let mut seq = 0u64;
    let warm = Instant::now();
    loop {
        seq += 1;
        let (f, p) = &set[seq as usize % set.len()];
        publish(&publisher, seq, f, *p);
        scores.wait(&ipc, Duration::from_millis(200));
        if scores.receive_all(|_| {}) > 0 && warm.elapsed() > Duration::from_secs(1) {
            break;
        }
    }
    let first = seq + 1;
    let mut latencies = Vec::new();
    let mut received = 0u64;
    let mut published = 0u64;
    let mut loan_failures = 0u64;
    let start = Instant::now();
    let run = Duration::from_secs_f64(a.seconds);
    let period = Duration::from_secs_f64(1.0 / 30.0);
    let mut next = start;
    let drain = |latencies: &mut Vec<u64>, received: &mut u64| {
        scores.receive_all(|s| {
            if s.frame_seq >= first {
                latencies.push(s.latency_ns);
                *received += 1;
            }
        });
    };
    while start.elapsed() < run {
        seq += 1;
        let (f, p) = &set[seq as usize % set.len()];
        if publish(&publisher, seq, f, *p) {
            published += 1;
        } else {
            loan_failures += 1;
        }
        match a.mode.as_str() {
            "30hz" => {
                next += period;
                while Instant::now() < next {
                    let left = next.saturating_duration_since(Instant::now());
                    scores.wait(&ipc, left.min(Duration::from_millis(5)));
                    drain(&mut latencies, &mut received);
                }
            }
            "flat" => {
                drain(&mut latencies, &mut received);
                std::thread::yield_now();
            }
            _ => {
                let before = received;
                let deadline = Instant::now() + Duration::from_secs(2);
                while received == before && Instant::now() < deadline {
                    scores.wait(&ipc, Duration::from_millis(20));
                    drain(&mut latencies, &mut received);
                }
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(200));
    drain(&mut latencies, &mut received);
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let stopped = wait_line(&lines, "stopped:");
    let status = child.wait().unwrap();
    drop(scores);
    drop(publisher);
    drop(ipc);
    let _ = Ipc::remove_namespace_files(&settings);
    let _ = std::fs::remove_dir_all(&dir);
    latencies.sort_unstable();
    let q = |p: f64| {
        let n = latencies.len();
        latencies[((p * n as f64).ceil() as usize).clamp(1, n) - 1] as f64 / 1e6
    };
    println!(
        "mode {}: {:.1} s, published {published} ({:.1}/s), scored {received} ({:.1}/s), not scored {}, loan failures {loan_failures}",
        a.mode,
        elapsed,
        published as f64 / elapsed,
        received as f64 / elapsed,
        published.saturating_sub(received)
    );
    if !latencies.is_empty() {
        println!(
            "frame-to-score latency: p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            q(0.5),
            q(0.9),
            q(0.99),
            q(1.0)
        );
    }
    println!("{stopped} (exit {status})");
}
