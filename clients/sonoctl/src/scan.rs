//! Scan commands (start with a live progress line, status, stop) and expert demonstrations
//! (capture, list, fit): requests to the planner over IPC.

use std::io::Write;
use std::time::{Duration, Instant};

use sono_ipc::{Subscriber, now_ns};
use sono_ipc_types::{
    ControlMode, DEMOS_CSV_BYTES, FixedStr, Header, PriorKind, RobotState, ScanCommand,
    ScanCommandKind, ScanState, ScanStatus, SearchVars, WireEnum, capture_reply, topics,
};

use crate::exit::Exit;
use crate::link::Link;

/// What `scan start` asks for.
pub struct StartRequest<'a> {
    /// Demonstrations file (None: the planner's configured one).
    pub demos: Option<&'a str>,
    /// Zero prior instead of the expert prior.
    pub zero_prior: bool,
    /// x, y, force or x, y at `force_n`.
    pub xyf: bool,
    /// Force of an x, y scan.
    pub force_n: Option<f64>,
    /// Evaluation budget.
    pub max_evals: Option<u32>,
    /// Return once the planner took the scan.
    pub detach: bool,
    /// Print the final status as JSON.
    pub json: bool,
}

fn latest_status(
    link: &Link,
    statuses: &Subscriber<ScanStatus>,
    timeout: Duration,
) -> Result<ScanStatus, Exit> {
    let start = Instant::now();
    loop {
        if let Some(s) = statuses.receive_latest()
            && s.validate().is_ok()
        {
            return Ok(*s);
        }
        if start.elapsed() > timeout {
            return Err(Exit::NoDaemon(format!(
                "no scan status on {} within {timeout:?}: is sono-planner running in this namespace?",
                link.ipc.namespace().service_name(topics::SCAN_STATUS.name)
            )));
        }
        if !link.ipc.sleep(Duration::from_millis(10)) {
            return Err(Exit::Failed("interrupted".into()));
        }
    }
}

fn send(link: &Link, command: ScanCommand) -> Result<(), Exit> {
    link.scan_commands()?
        .publish(&command)
        .map_err(|e| Exit::Failed(format!("sending the scan command: {e}")))
}

fn command(kind: ScanCommandKind) -> ScanCommand {
    ScanCommand {
        header: Header::new(now_ns(), now_ns()),
        kind: kind as u32,
        prior: PriorKind::Expert as u32,
        vars: SearchVars::Xyf as u32,
        max_evals: 1,
        fixed_force_n: 0.0,
        deadline_ns: 0,
        demos_path: FixedStr::EMPTY,
        demos_csv: FixedStr::EMPTY,
        subject: FixedStr::EMPTY,
        reserved: 0,
    }
}

fn state_name(s: &ScanStatus) -> String {
    ScanState::from_code(s.state).map_or("?".to_owned(), |st| format!("{st:?}"))
}

/// The status as JSON.
pub fn status_json(s: &ScanStatus) -> serde_json::Value {
    serde_json::json!({
        "scan_id": s.scan_id,
        "state": state_name(s),
        "iteration": s.iteration,
        "max_evals": s.max_evals,
        "vars": SearchVars::from_code(s.vars).map_or("?".to_owned(), |v| format!("{v:?}")),
        "best_q": s.best_q,
        "best_pose": { "x_m": s.best_pose[0], "y_m": s.best_pose[1], "force_n": s.best_pose[2] },
        "current_target": { "x_m": s.current_target[0], "y_m": s.current_target[1], "force_n": s.current_target[2] },
        "reason": s.reason.as_str().unwrap_or(""),
    })
}

fn progress_line(s: &ScanStatus, robot: Option<&RobotState>) -> String {
    let pose = robot.map_or(String::new(), |r| {
        format!(
            " | probe x {:.3} y {:.3} m, {:5.2} N",
            r.region_pos_m[0], r.region_pos_m[1], r.contact_force_n
        )
    });
    let width = 20usize;
    let done = if s.max_evals == 0 {
        0
    } else {
        (s.iteration as usize * width / s.max_evals as usize).min(width)
    };
    format!(
        "scan {} [{}{}] {:>2}/{} | best q {:.3}{} | {}",
        s.scan_id,
        "#".repeat(done),
        "-".repeat(width - done),
        s.iteration,
        s.max_evals,
        s.best_q,
        pose,
        s.reason.as_str().unwrap_or("")
    )
}

/// Watches a scan until it ends, drawing a progress line (on a terminal) or one line per change.
pub fn follow(link: &Link, scan_id: Option<u64>, json: bool) -> Result<ScanStatus, Exit> {
    let statuses = link.ipc.subscriber(topics::SCAN_STATUS)?;
    let states = link.states()?;
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut last_line = String::new();
    let mut robot: Option<RobotState> = None;
    let mut last_seen = Instant::now();
    loop {
        if let Some(r) = states.receive_latest() {
            robot = Some(*r);
        }
        if let Some(s) = statuses.receive_latest()
            && s.validate().is_ok()
            && scan_id.is_none_or(|id| s.scan_id == id)
        {
            last_seen = Instant::now();
            let line = progress_line(&s, robot.as_ref());
            if line != last_line && !json {
                if tty {
                    eprint!("\r{line:<120}");
                } else {
                    eprintln!("{line}");
                }
                let _ = std::io::stderr().flush();
                last_line = line;
            }
            match ScanState::from_code(s.state) {
                Some(ScanState::Done) | Some(ScanState::Aborted) => {
                    if tty && !json {
                        eprintln!();
                    }
                    return Ok(*s);
                }
                _ => {}
            }
        }
        if last_seen.elapsed() > Duration::from_secs(10) {
            return Err(Exit::NoDaemon(
                "the planner stopped publishing its scan status".into(),
            ));
        }
        if !link.ipc.sleep(Duration::from_millis(50)) {
            return Err(Exit::Failed(
                "interrupted (the scan goes on; `sonoctl scan stop` stops it)".into(),
            ));
        }
    }
}

/// `scan start`.
pub fn start(link: &Link, request: &StartRequest<'_>) -> Result<(), Exit> {
    // Read here, with this user's rights, and before any IPC: the planner opens no file a
    // client names.
    let demos = match request.demos {
        Some(path) => Some((path, read_demos(path)?)),
        None => None,
    };
    let states = link.states()?;
    let robot = link.latest_state(&states, Duration::from_secs(3))?;
    if robot.mode().ok() != Some(ControlMode::Enabled) {
        return Err(crate::control::not_enabled("scan", &robot));
    }
    let statuses = link.ipc.subscriber(topics::SCAN_STATUS)?;
    let before = latest_status(link, &statuses, Duration::from_secs(3))?;
    let planner = &link.config.planner;
    let mut cmd = command(ScanCommandKind::Start);
    cmd.prior = if request.zero_prior {
        PriorKind::Zero
    } else {
        PriorKind::Expert
    } as u32;
    cmd.vars = if request.xyf {
        SearchVars::Xyf
    } else {
        SearchVars::Xy
    } as u32;
    cmd.max_evals = request.max_evals.unwrap_or(planner.max_evals);
    cmd.fixed_force_n = request
        .force_n
        .unwrap_or((planner.force_n[0] + planner.force_n[1]) / 2.0);
    if let Some((path, text)) = demos {
        if text.len() > DEMOS_CSV_BYTES {
            return Err(Exit::BadInput(format!(
                "demonstrations file {path}: {} bytes; a scan request carries at most \
                 {DEMOS_CSV_BYTES} (remove comments, or demonstrations)",
                text.len()
            )));
        }
        cmd.demos_csv = FixedStr::new(&text);
        let absolute = std::fs::canonicalize(path)
            .map_err(|e| Exit::BadInput(format!("demonstrations file {path}: {e}")))?;
        cmd.demos_path = demos_field(&absolute)?;
    }
    // The planner refuses the scan once this client would have stopped waiting for it.
    cmd.deadline_ns = cmd.header.stamp_ns + START_PATIENCE.as_nanos() as u64;
    cmd.validate()
        .map_err(|e| Exit::BadInput(format!("scan request: {e}")))?;
    send(link, cmd)?;
    // The planner takes it when its status shows a new scan running (or says why not).
    let start = Instant::now();
    let taken = loop {
        if let Some(s) = statuses.receive_latest()
            && s.validate().is_ok()
        {
            let reason = s.reason.as_str().unwrap_or("");
            if s.header.stamp_ns > cmd.header.stamp_ns
                && (reason.starts_with("Start rejected") || reason.starts_with("command rejected"))
            {
                return Err(Exit::Refused(format!(
                    "the planner refused the scan: {reason}"
                )));
            }
            if (s.scan_id != before.scan_id || s.header.stamp_ns > cmd.header.stamp_ns)
                && s.state != ScanState::Idle as u32
            {
                break *s;
            }
        }
        if start.elapsed() > START_PATIENCE {
            return Err(Exit::Timeout(format!(
                "the planner did not take the scan within {} s (it will not start it later)",
                START_PATIENCE.as_secs()
            )));
        }
        if !link.ipc.sleep(Duration::from_millis(10)) {
            return Err(Exit::Failed("interrupted".into()));
        }
    };
    if taken.state == ScanState::Aborted as u32 {
        return Err(Exit::Refused(format!(
            "the planner refused the scan: {}",
            taken.reason.as_str().unwrap_or("")
        )));
    }
    if request.detach {
        println!("scan {} started", taken.scan_id);
        return Ok(());
    }
    let end = follow(link, Some(taken.scan_id), request.json)?;
    report_end(&end, request.json)
}

fn report_end(s: &ScanStatus, json: bool) -> Result<(), Exit> {
    if json {
        println!("{}", status_json(s));
    } else if s.iteration == 0 {
        // No observation: there is no best pose to report (the status's is all zeros).
        println!(
            "scan {} {} before its first evaluation ({})",
            s.scan_id,
            state_name(s),
            s.reason.as_str().unwrap_or("")
        );
    } else {
        println!(
            "scan {} {}: best q {:.3} observed at x {:.4} m, y {:.4} m, {:.2} N after {} evaluations ({})",
            s.scan_id,
            state_name(s),
            s.best_q,
            s.best_pose[0],
            s.best_pose[1],
            s.best_pose[2],
            s.iteration,
            s.reason.as_str().unwrap_or("")
        );
        if s.state == ScanState::Done as u32 {
            println!(
                "returned pose: x {:.4} m, y {:.4} m, {:.2} N (the probe holds it)",
                s.current_target[0], s.current_target[1], s.current_target[2]
            );
        }
    }
    if s.state == ScanState::Aborted as u32 {
        Err(Exit::Quiet(1))
    } else {
        Ok(())
    }
}

/// `scan status`.
pub fn status(link: &Link, json: bool, watch: bool) -> Result<(), Exit> {
    let statuses = link.ipc.subscriber(topics::SCAN_STATUS)?;
    let s = latest_status(link, &statuses, Duration::from_secs(3))?;
    // Only a running scan can be followed: an idle planner would be watched for ever, and an
    // old aborted scan would read as this command's failure.
    if watch && s.state == ScanState::Running as u32 {
        drop(statuses);
        let end = follow(link, Some(s.scan_id), json)?;
        return report_end(&end, json);
    }
    if json {
        println!("{}", status_json(&s));
    } else {
        println!("{}", progress_line(&s, None));
    }
    Ok(())
}

/// The running scan's id, if a planner runs and says one does.
pub fn running_scan(link: &Link) -> Option<u64> {
    let statuses = link.ipc.subscriber(topics::SCAN_STATUS).ok()?;
    if statuses.publisher_count() == 0 {
        return None;
    }
    // A new subscriber gets the topic's history (the last status) when the planner next
    // publishes (2 Hz, from the thread that also runs the optimiser): 3 s covers a loaded
    // machine. A planner silent for that long sends no targets either.
    let s = latest_status(link, &statuses, Duration::from_secs(3)).ok()?;
    (s.state == ScanState::Running as u32).then_some(s.scan_id)
}

/// `scan stop`.
pub fn stop(link: &Link) -> Result<(), Exit> {
    let statuses = link.ipc.subscriber(topics::SCAN_STATUS)?;
    // Stopping what is not running is no error, but "scan 2 Aborted" would read as if this
    // command had stopped it.
    let before = latest_status(link, &statuses, Duration::from_secs(3))?;
    if before.state != ScanState::Running as u32 {
        println!(
            "no scan running (scan {} {})",
            before.scan_id,
            state_name(&before)
        );
        return Ok(());
    }
    send(link, command(ScanCommandKind::Stop))?;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(5) {
        if let Some(s) = statuses.receive_latest()
            && s.state != ScanState::Running as u32
        {
            println!("scan {} {}", s.scan_id, state_name(&s));
            return Ok(());
        }
        if !link.ipc.sleep(Duration::from_millis(10)) {
            break;
        }
    }
    Err(Exit::Timeout(
        "the planner did not confirm the stop within 5 s".into(),
    ))
}

/// How long `scan start` waits for the planner to take the scan; the request's deadline.
const START_PATIENCE: Duration = Duration::from_secs(10);

/// Reads a demonstrations file with the planner's own reader (a regular file, bounded) and
/// checks it with the planner's own parser, so that what the planner would refuse is bad input
/// here.
fn read_demos(path: &str) -> Result<String, Exit> {
    let text = sono_planner::setup::read_demos(path).map_err(|e| Exit::BadInput(e.to_string()))?;
    sono_bo::parse_demonstrations(&text)
        .map_err(|e| Exit::BadInput(format!("demonstrations file {path}: {e}")))?;
    Ok(text)
}

/// A demonstrations path as the planner (another process, another working directory) takes
/// it: absolute, at most 256 bytes.
fn demos_field(absolute: &std::path::Path) -> Result<FixedStr<256>, Exit> {
    let text = absolute.display().to_string();
    if text.len() > 256 {
        return Err(Exit::BadInput(format!(
            "demonstrations path {text} is longer than 256 bytes"
        )));
    }
    Ok(FixedStr::new(&text))
}

/// How long `demo capture` keeps asking while the planner has too few settled scores yet.
const CAPTURE_PATIENCE: Duration = Duration::from_secs(10);

/// Below this quality (the middle of the 5-level scale) a captured view is most likely a
/// mistake (no bladder in view, no coupling): the capture says so.
const LOW_DEMO_QUALITY: f64 = 0.5;

/// The quality of a capture from the planner's answer `ROW in PATH` (ROW: a line of the
/// demonstrations file, read as the planner's prior reads it).
fn captured_quality(answer: &str) -> Option<f64> {
    let (row, _) = answer.split_once(" in ")?;
    let text = format!("{}\n{row}", sono_bo::prior::DEMONSTRATIONS_HEADER);
    let demos = sono_bo::prior::parse_demonstrations(&text).ok()?;
    demos.first().map(|d| d.quality)
}

/// `demo capture`: the planner records the current pose, force and quality, into `demos` (a
/// file that need not exist yet; default: the planner's `planner.demos_path`). Asked right
/// after the probe settled, the planner may not have its K settled scores yet: the request
/// is repeated until it has, for up to 10 s.
pub fn capture(link: &Link, subject: &str, demos: Option<&str>) -> Result<(), Exit> {
    let mut cmd = command(ScanCommandKind::CaptureDemo);
    if subject.len() > 32 {
        return Err(Exit::BadInput("--subject is at most 32 bytes".into()));
    }
    // What the planner would refuse (the file's format) is bad input here, before any IPC.
    sono_bo::prior::check_subject(subject)
        .map_err(|e| Exit::BadInput(format!("--subject: {e}")))?;
    cmd.subject = FixedStr::new(subject);
    if let Some(path) = demos {
        let path = std::path::Path::new(path);
        let name = path.file_name().ok_or_else(|| {
            Exit::BadInput(format!("--demos {}: not a file name", path.display()))
        })?;
        let parent = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => std::path::Path::new("."),
        };
        let dir = std::fs::canonicalize(parent)
            .map_err(|e| Exit::BadInput(format!("--demos {}: {e}", path.display())))?;
        cmd.demos_path = demos_field(&dir.join(name))?;
    }
    let statuses = link.ipc.subscriber(topics::SCAN_STATUS)?;
    // No planner answering is exit 3 at once, not a 10 s wait for an answer.
    latest_status(link, &statuses, Duration::from_secs(3))?;
    let start = Instant::now();
    let mut last = None;
    'ask: while start.elapsed() < CAPTURE_PATIENCE {
        // A fresh sequence number per request: the answer names it.
        cmd.header = Header::new(now_ns(), now_ns());
        // The space: "#12" must not pass for "#1".
        let tag = format!("{} ", capture_reply(cmd.header.seq));
        send(link, cmd)?;
        while start.elapsed() < CAPTURE_PATIENCE {
            if let Some(s) = statuses.receive_latest()
                && let Some(reason) = s.reason.as_str()
                && let Some(answer) = reason.strip_prefix(&tag)
            {
                if answer.ends_with("wait and retry") {
                    last = Some(reason.to_owned());
                    if !link.ipc.sleep(Duration::from_millis(200)) {
                        return Err(Exit::Failed("interrupted".into()));
                    }
                    continue 'ask;
                }
                return if let Some(line) = answer.strip_prefix("ok: ") {
                    println!("{reason}");
                    if let Some(q) = captured_quality(line).filter(|q| *q < LOW_DEMO_QUALITY) {
                        eprintln!(
                            "warning: this view scored q {q:.3}: a demonstration is meant to \
                             show a good view (the expert prior is fitted to these); if it was \
                             a mistake, delete its line from the file"
                        );
                    }
                    Ok(())
                } else {
                    Err(Exit::Refused(reason.to_owned()))
                };
            }
            if !link.ipc.sleep(Duration::from_millis(10)) {
                return Err(Exit::Failed("interrupted".into()));
            }
        }
    }
    Err(Exit::Timeout(match last {
        Some(reason) => format!(
            "no capture within {} s; the planner's last answer: {reason}",
            CAPTURE_PATIENCE.as_secs()
        ),
        None => format!(
            "the planner did not answer the capture within {} s",
            CAPTURE_PATIENCE.as_secs()
        ),
    }))
}

/// `demo list`: the demonstrations file as a table.
pub fn list(path: &str, json: bool) -> Result<(), Exit> {
    // The planner's own parser: what it lists is what a scan's prior would be fitted to.
    let text = read_demos(path)?;
    let demos =
        sono_bo::parse_demonstrations(&text).map_err(|e| Exit::BadInput(format!("{path}: {e}")))?;
    if json {
        let items: Vec<_> = demos
            .iter()
            .map(|d| {
                serde_json::json!({
                    "x_m": d.pose.x_m,
                    "y_m": d.pose.y_m,
                    "force_n": d.pose.force_n,
                    "quality": d.quality,
                    "subject": d.subject,
                })
            })
            .collect();
        println!("{}", serde_json::Value::Array(items));
    } else {
        println!(
            "{:>8} {:>8} {:>8} {:>8}  subject",
            "x_m", "y_m", "force_n", "quality"
        );
        for d in &demos {
            println!(
                "{:>8.4} {:>8.4} {:>8.2} {:>8.3}  {}",
                d.pose.x_m, d.pose.y_m, d.pose.force_n, d.quality, d.subject
            );
        }
        println!("{} demonstrations in {path}", demos.len());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::captured_quality;

    #[test]
    fn the_quality_is_read_from_the_planners_capture_answer() {
        let line = "0.07012,0.08100,14.020,0.0020,s1 in /var/lib/sono/demos.csv";
        assert_eq!(captured_quality(line), Some(0.002));
        assert_eq!(captured_quality("0.07,0.08,14.0 in x"), None);
        assert_eq!(captured_quality("0.07,0.08,14.0,high,s1 in x"), None);
        assert_eq!(captured_quality("0.07,0.08,14.0,0.9,s1"), None, "no path");
    }
}
