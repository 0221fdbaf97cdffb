//! The planner process: IPC in and out, the scan log, and the [`ScanMachine`] in between.
//!
//! One thread, one loop: take scan commands, controller states and quality scores, feed them to
//! the machine, carry out its actions (publish targets, log and commit evaluations, send Hold),
//! publish `ScanStatus` on every change and at 2 Hz, and wait up to 5 ms for the next score. On
//! SIGINT or SIGTERM the loop ends between two actions: every log line is whole and fsync'ed,
//! and the controller keeps holding its last target (the planner never commands a move on exit).
//!
//! Resume: an unfinished scan (a log without a final line, left by a killed planner or by an
//! aborted scan) is resumed by the next Start command with the same request (prior, vars,
//! budget, fixed force, demonstrations file); a Start with another request closes that log with
//! an `abandoned` line and begins a new scan. Resuming on a command rather than at start-up
//! keeps a person in the loop: a restarted planner never moves the probe by itself.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use sono_bo::Optimizer;
use sono_ipc::{Ipc, IpcSettings, Publisher, Subscriber, now_ns};
use sono_ipc_types::{
    CommandKind, ContactPhase, ControlCommand, ControlMode, FixedStr, Header, Namespace, PriorKind,
    ProbeTarget, QualityScore, RobotState, ScanCommand, ScanCommandKind, ScanState, ScanStatus,
    SearchVars, WireEnum, capture_reply, topics,
};
use sono_rt_config::Config;
use tracing::{error, info, warn};

use crate::demos;
use crate::log::{self, DemosSnapshot, Done, Ended, Header as LogHeader, Line, ScanLog};
use crate::machine::{Action, ScanMachine, ScoreSample, ScorerId, StateSample, Timing};
use crate::setup::{self, PriorChoice, ScanRequest, VarsChoice};

/// Command-line overrides of the deployment file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Options {
    /// Overrides `ipc.namespace`.
    pub namespace: Option<String>,
    /// Overrides `ipc.root_dir`.
    pub ipc_root_dir: Option<String>,
}

const STATUS_PERIOD_NS: u64 = 500_000_000;
const TOP_K: usize = 5;

/// How long a command's outcome stands in the status's reason, ns: 10 status periods, ample
/// for its client to read it, short enough not to hide why a scan ended.
const NOTICE_NS: u64 = 5_000_000_000;

/// A command's outcome in the status (see `Planner::notice`).
#[derive(Debug)]
struct Notice {
    text: String,
    /// The reason it stands in for.
    replaced: String,
    until_ns: u64,
}

impl Notice {
    /// The notice for `text`, noted at `now_ns` over the status reason `replaced`.
    fn new(text: String, replaced: String, now_ns: u64) -> Self {
        Self {
            text,
            replaced,
            until_ns: now_ns.saturating_add(NOTICE_NS),
        }
    }

    /// What the status shows at `now_ns` when its own reason is `reason`: the notice while it
    /// stands (`None` once it has expired or the reason it stood in for has changed).
    fn shown(&self, now_ns: u64, reason: &str) -> Option<&str> {
        (self.replaced == reason && now_ns < self.until_ns).then_some(self.text.as_str())
    }
}

struct Active {
    id: u64,
    request: ScanRequest,
    machine: ScanMachine,
    log: ScanLog,
}

struct Planner<'a> {
    cfg: &'a sono_rt_config::Planner,
    /// Where the quality scores come from (it picks the return rule under `recommend = "auto"`).
    scorer: sono_rt_config::ScorerMethod,
    log_dir: PathBuf,
    ipc: Ipc,
    targets: Publisher<ProbeTarget>,
    commands: Publisher<ControlCommand>,
    status_pub: Publisher<ScanStatus>,
    scan_commands: Subscriber<ScanCommand>,
    states: Subscriber<RobotState>,
    scores: Subscriber<QualityScore>,
    scan: Option<Active>,
    /// Shown when no scan is loaded: (scan id, state, iteration, max evals, reason).
    idle: (u64, ScanState, u32, u32, String),
    /// A command's outcome (a capture's answer, a refused command), shown in place of the
    /// scan's own reason for [`NOTICE_NS`] or until that reason changes; then the reason (why
    /// the last scan ended, say) is back.
    notice: Option<Notice>,
    latest_state: Option<RobotState>,
    /// Stamp of the state that first showed the current settled run (for CaptureDemo).
    settled_since_ns: Option<u64>,
    recent_scores: VecDeque<ScoreSample>,
    command_seq: u64,
    status_seq: u64,
    last_status: Option<ScanStatus>,
    last_status_ns: u64,
}

fn timing(p: &sono_rt_config::Planner) -> Timing {
    Timing {
        settle_timeout_ns: (p.settle_timeout_s * 1e9) as u64,
        score_timeout_ns: (p.score_timeout_s * 1e9) as u64,
        samples_per_eval: p.samples_per_eval as usize,
    }
}

fn state_sample(s: &RobotState) -> Option<StateSample> {
    s.validate().ok()?;
    Some(StateSample {
        stamp_ns: s.header.stamp_ns,
        mode: s.mode().ok()?,
        fault_bits: s.fault_bits,
        settled: s.is_settled().ok()?,
        target_seq: s.target_seq,
        hand_guided: s.phase == ContactPhase::HandGuide as u32,
        held: s.is_held().ok()?,
        lifted_off: s.phase == ContactPhase::Retract as u32 || s.phase == ContactPhase::Idle as u32,
    })
}

fn score_sample(s: &QualityScore) -> Option<ScoreSample> {
    s.validate().ok()?;
    Some(ScoreSample {
        scorer: ScorerId {
            method: s.method,
            model_id: s.model_id,
        },
        q: s.q,
        frame_stamp_ns: s.frame_stamp_ns,
        settled_at_capture: s.settled_at_capture == 1,
        region_pos_m: s.region_pos_m,
        contact_force_n: s.contact_force_n,
    })
}

/// Refuses a Start past its deadline (`now_ns`; 0: none): its client stopped waiting for it,
/// and a scan it was told had failed must never start on its own later.
fn in_time(deadline_ns: u64) -> Result<(), String> {
    let now = now_ns();
    if deadline_ns != 0 && now > deadline_ns {
        return Err(format!(
            "expired {} ms ago (its client stopped waiting): not started",
            (now - deadline_ns) / 1_000_000
        ));
    }
    Ok(())
}

fn unix_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// Runs the planner until SIGINT or SIGTERM.
pub fn run(config: &Config, options: &Options) -> anyhow::Result<()> {
    let namespace = match &options.namespace {
        Some(ns) => Namespace::new(ns)?,
        None => config.namespace(),
    };
    let settings = IpcSettings {
        namespace,
        root_dir: options
            .ipc_root_dir
            .clone()
            .or_else(|| config.ipc.root_dir.clone()),
    };
    // Held until the planner exits: a second planner on this directory (in this namespace or
    // another) is refused before it opens IPC or reads or writes a log.
    let log_dir = PathBuf::from(&config.planner.scan_log_dir);
    let _dir_lock = log::DirLock::acquire(&log_dir)?;
    let ipc = Ipc::open(&settings, "sono-planner")?;
    let mut p = Planner {
        cfg: &config.planner,
        scorer: config.scorer.method,
        log_dir,
        targets: ipc.publisher(topics::TARGET)?,
        commands: ipc.publisher(topics::COMMAND)?,
        status_pub: ipc.publisher(topics::SCAN_STATUS)?,
        scan_commands: ipc.subscriber(topics::SCAN_COMMAND)?,
        states: ipc.subscriber(topics::STATE)?,
        scores: ipc.subscriber(topics::QUALITY)?,
        ipc,
        scan: None,
        idle: (0, ScanState::Idle, 0, 0, "ready".to_string()),
        notice: None,
        latest_state: None,
        settled_since_ns: None,
        recent_scores: VecDeque::new(),
        command_seq: now_ns(),
        status_seq: 0,
        last_status: None,
        last_status_ns: 0,
    };
    p.announce_unfinished();
    info!(
        "ready in namespace {} (scan logs in {})",
        settings.namespace,
        p.log_dir.display()
    );
    while !p.ipc.shutdown_requested() {
        p.poll();
        p.publish_status(false);
        if p.scores.wait(&p.ipc, Duration::from_millis(5)) == sono_ipc::WaitOutcome::Interrupted {
            break;
        }
    }
    info!("shutting down; the controller keeps holding");
    Ok(())
}

impl Planner<'_> {
    fn announce_unfinished(&mut self) {
        match log::newest_unfinished(&self.log_dir) {
            Ok(Some((path, c))) => {
                if let Some(w) = &c.warning {
                    warn!("{w}");
                }
                let h = &c.header;
                self.idle = (
                    h.scan_id,
                    ScanState::Idle,
                    c.evaluations.len() as u32,
                    h.request.max_evals as u32,
                    format!(
                        "scan {} unfinished ({}/{}): Start with the same settings resumes it",
                        h.scan_id,
                        c.evaluations.len(),
                        h.request.max_evals
                    ),
                );
                info!("{} ({})", self.idle.4, path.display());
            }
            Ok(None) => {}
            Err(e) => {
                warn!("{e}");
                self.idle.4 = format!("newest scan log unreadable: {e}");
            }
        }
    }

    fn poll(&mut self) {
        // States first: a Start checks the newest (hand guiding, health).
        self.take_states();
        let mut commands = Vec::new();
        self.scan_commands.receive_all(|c| commands.push(*c));
        for c in commands {
            self.on_command(&c);
        }
        self.take_states();
        let mut scores = Vec::new();
        self.scores.receive_all(|s| scores.push(*s));
        for s in scores {
            let Some(sample) = score_sample(&s) else {
                continue;
            };
            self.recent_scores.push_back(sample);
            while self.recent_scores.len() > self.cfg.samples_per_eval as usize {
                self.recent_scores.pop_front();
            }
            let action = self
                .scan
                .as_mut()
                .and_then(|a| a.machine.on_score(now_ns(), &sample));
            self.act(action);
        }
        let action = self.scan.as_mut().and_then(|a| a.machine.on_tick(now_ns()));
        self.act(action);
    }

    /// Feeds the controller states that arrived to the scan.
    fn take_states(&mut self) {
        let mut states = Vec::new();
        self.states.receive_all(|s| states.push(*s));
        for s in states {
            let Some(sample) = state_sample(&s) else {
                continue;
            };
            let prev = self.latest_state.as_ref().and_then(state_sample);
            let same_run = prev.is_some_and(|p| p.settled && p.target_seq == sample.target_seq);
            if !sample.settled {
                self.settled_since_ns = None;
            } else if !same_run || self.settled_since_ns.is_none() {
                self.settled_since_ns = Some(sample.stamp_ns);
            }
            self.latest_state = Some(s);
            let action = self
                .scan
                .as_mut()
                .and_then(|a| a.machine.on_state(now_ns(), &sample));
            self.act(action);
        }
    }

    /// Carries out an action and the ones it leads to.
    fn act(&mut self, mut action: Option<Action>) {
        while let Some(a) = action.take() {
            action = self.act_once(a);
        }
    }

    fn act_once(&mut self, action: Action) -> Option<Action> {
        match action {
            Action::MoveTo { seq, pose } | Action::Finish { seq, pose, .. } => {
                if let Action::Finish { termination, .. } = action {
                    let a = self.scan.as_mut()?;
                    let done = Line::Done(Box::new(Done {
                        termination,
                        result: a.machine.optimizer().result(TOP_K),
                    }));
                    if let Err(e) = a.log.append(&done) {
                        return Some(a.machine.stop(&format!("aborted, holding: {e}")));
                    }
                    info!(
                        "scan {} stopped after {} evaluations ({termination:?}); moving to the \
                         returned pose ({:.4}, {:.4}) m, {:.2} N",
                        a.id,
                        a.machine.optimizer().observations().len(),
                        pose.x_m,
                        pose.y_m,
                        pose.force_n
                    );
                }
                let t =
                    ProbeTarget::new(Header::new(seq, now_ns()), pose.x_m, pose.y_m, pose.force_n);
                if let Err(e) = self.targets.publish(&t) {
                    error!("publishing target {seq} failed: {e}");
                }
                None
            }
            Action::Record(evaluation) => {
                let a = self.scan.as_mut()?;
                let p = evaluation.pose;
                info!(
                    "scan {} evaluation {}: q {:.3} at ({:.4}, {:.4}) m, {:.2} N",
                    a.id,
                    evaluation.index + 1,
                    evaluation.quality,
                    p.x_m,
                    p.y_m,
                    p.force_n
                );
                if let Err(e) = a.log.append(&Line::Observation(evaluation.clone())) {
                    return Some(a.machine.stop(&format!("aborted, holding: {e}")));
                }
                // What the controller did while the log was synced (an operator's Hold, say)
                // decides the next step: its target must not undo it.
                self.take_states();
                let a = self.scan.as_mut()?;
                match a.machine.commit(now_ns(), &evaluation) {
                    Ok(next) => Some(next),
                    Err(e) => Some(a.machine.stop(&format!("aborted, holding: {e}"))),
                }
            }
            Action::Yield { reason } => {
                warn!("scan {}: {reason}", self.scan.as_ref().map_or(0, |a| a.id));
                None
            }
            Action::Hold { reason } => {
                warn!("scan {}: {reason}", self.scan.as_ref().map_or(0, |a| a.id));
                self.command_seq += 1;
                let c =
                    ControlCommand::new(Header::new(self.command_seq, now_ns()), CommandKind::Hold);
                if let Err(e) = self.commands.publish(&c) {
                    error!("publishing Hold failed: {e}");
                }
                None
            }
        }
    }

    fn current_reason(&self) -> String {
        match &self.scan {
            Some(a) => a.machine.status().reason,
            None => self.idle.4.clone(),
        }
    }

    fn note(&mut self, text: String) {
        info!("{text}");
        self.notice = Some(Notice::new(text, self.current_reason(), now_ns()));
    }

    fn on_command(&mut self, c: &ScanCommand) {
        let kind = match c.validate() {
            Ok(k) => k,
            Err(e) => return self.note(format!("command rejected: {e}")),
        };
        match kind {
            ScanCommandKind::Start => self.on_start(c),
            ScanCommandKind::Stop => self.on_stop(),
            ScanCommandKind::CaptureDemo => self.on_capture(c),
        }
    }

    fn on_stop(&mut self) {
        let Some(a) = self.scan.as_mut().filter(|a| a.machine.is_active()) else {
            return self.note("Stop: no scan running".to_string());
        };
        let ended = Line::Stopped(Ended {
            reason: "stopped by user".to_string(),
            evaluations: a.machine.optimizer().observations().len(),
        });
        let reason = match a.log.append(&ended) {
            Ok(()) => "stopped by user; holding".to_string(),
            Err(e) => format!("stopped by user; holding ({e})"),
        };
        let hold = a.machine.stop(&reason);
        self.notice = None;
        self.act(Some(hold));
    }

    fn request(&self, c: &ScanCommand) -> ScanRequest {
        let prior = PriorChoice::from(PriorKind::from_code(c.prior).unwrap_or(PriorKind::Zero));
        let vars = VarsChoice::from(SearchVars::from_code(c.vars).unwrap_or(SearchVars::Xyf));
        // A name the client gave only names the demonstrations it sent (never a file to open).
        let sent = !c.demos_csv.as_str().unwrap_or("").is_empty();
        let name = c.demos_path.as_str().unwrap_or("").trim();
        ScanRequest {
            prior,
            vars,
            max_evals: c.max_evals as usize,
            fixed_force_n: (vars == VarsChoice::Xy).then_some(c.fixed_force_n),
            demos_path: (prior == PriorChoice::Expert).then(|| match (sent, name) {
                (false, _) => self.cfg.demos_path.clone(),
                (true, "") => "(sent by the client)".to_string(),
                (true, name) => name.to_string(),
            }),
        }
    }

    fn on_start(&mut self, c: &ScanCommand) {
        if self.scan.as_ref().is_some_and(|a| a.machine.is_active()) {
            let id = self.scan.as_ref().map_or(0, |a| a.id);
            return self.note(format!(
                "Start rejected: scan {id} is running (Stop it first)"
            ));
        }
        if self
            .latest_state
            .is_some_and(|s| s.phase == ContactPhase::HandGuide as u32)
        {
            // The scan's first target would pull the probe out of the operator's hand.
            return self.note(
                "Start rejected: the probe is being hand-guided (`sonoctl hold` first)".into(),
            );
        }
        let request = self.request(c);
        let started = self
            .demos(c, &request)
            .and_then(|demos| self.start(request, demos, c.deadline_ns));
        match started {
            Ok(action) => {
                self.notice = None;
                self.act(action);
            }
            Err(reason) => {
                self.scan = None;
                self.idle.1 = ScanState::Aborted;
                self.note(format!("Start rejected: {reason}"));
            }
        }
    }

    /// The demonstrations a Start's expert prior is fitted to: the ones the client sent (read
    /// by the client: the planner opens no file a client names), else the configured file's.
    fn demos(
        &self,
        c: &ScanCommand,
        request: &ScanRequest,
    ) -> Result<Option<DemosSnapshot>, String> {
        let Some(path) = &request.demos_path else {
            return Ok(None);
        };
        let sent = c.demos_csv.as_str().unwrap_or("");
        let text = if sent.is_empty() {
            setup::read_demos(path).map_err(|e| e.to_string())?
        } else {
            sent.to_string()
        };
        Ok(Some(DemosSnapshot {
            path: path.clone(),
            fnv1a64: setup::fnv1a64(text.as_bytes()),
            text,
        }))
    }

    /// Resumes the newest unfinished scan when it has the same request, demonstrations and
    /// configuration, else starts a new one. A newest log that cannot be read is never passed
    /// over (its observations would be lost to resuming): the Start is refused, naming it.
    /// Nothing starts or resumes after `deadline_ns` (0: none): its client stopped waiting.
    fn start(
        &mut self,
        request: ScanRequest,
        demos: Option<DemosSnapshot>,
        deadline_ns: u64,
    ) -> Result<Option<Action>, String> {
        in_time(deadline_ns)?;
        let timing = timing(self.cfg);
        let newest = match log::newest_unfinished(&self.log_dir) {
            Err(e @ log::LogError::NoHeader { .. }) => {
                warn!("{e}: passed over");
                None
            }
            // (The status reason holds 128 bytes: the remedy first, the file and line next.)
            Err(e) => return Err(format!("mend or move aside {e}")),
            Ok(found) => found,
        };
        let changed = match &newest {
            Some((_, c)) if c.header.request == request => {
                let logged = c.evaluations.last().and_then(|e| e.scorer);
                let scorer = self.recent_scores.back().map(|s| s.scorer);
                match (logged, scorer) {
                    (Some(logged), Some(now)) if logged != now => {
                        Some(format!("the scorer, {logged} -> {now}"))
                    }
                    _ if c.header.demos.as_ref().map(|d| &d.fnv1a64)
                        != demos.as_ref().map(|d| &d.fnv1a64) =>
                    {
                        Some("the demonstrations".to_string())
                    }
                    _ => self.config_change(&c.header, &request, &timing)?,
                }
            }
            _ => None,
        };
        match newest {
            Some((path, contents)) if contents.header.request == request && changed.is_none() => {
                if let Some(w) = &contents.warning {
                    warn!("{w}");
                }
                let h = &contents.header;
                let demos = h.demos.as_ref().map(|d| (d.path.as_str(), d.text.as_str()));
                let prior = setup::prior(h.request.prior, demos, &h.bo_config, h.theta_prior)
                    .map_err(|e| e.to_string())?;
                let optimizer = Optimizer::restore(h.bo_config, prior, &contents.observations())
                    .map_err(|e| format!("restoring scan {}: {e}", h.scan_id))?;
                in_time(deadline_ns)?;
                let log = ScanLog::reopen(&path, &contents).map_err(|e| e.to_string())?;
                info!(
                    "resuming scan {} after {} evaluations",
                    h.scan_id,
                    contents.evaluations.len()
                );
                let machine = ScanMachine::new(optimizer, timing, now_ns())
                    .with_scorer(contents.evaluations.last().and_then(|e| e.scorer));
                let (machine, action) = self.begin(machine);
                self.scan = Some(Active {
                    id: h.scan_id,
                    request,
                    machine,
                    log,
                });
                Ok(action)
            }
            Some((path, contents)) => {
                let reason = match changed {
                    Some(what) => format!("a Start after a change of {what} replaced it"),
                    None => "a Start with another request replaced it".to_string(),
                };
                info!("scan {}: {reason}", contents.header.scan_id);
                let ended = Line::Abandoned(Ended {
                    reason,
                    evaluations: contents.evaluations.len(),
                });
                let mut old = ScanLog::reopen(&path, &contents).map_err(|e| e.to_string())?;
                old.append(&ended).map_err(|e| e.to_string())?;
                self.start_new(request, demos, timing, deadline_ns)
            }
            None => self.start_new(request, demos, timing, deadline_ns),
        }
    }

    /// What of the configuration that decides a scan's observations differs from what scan
    /// `header` was started with (None: it can be resumed as it was).
    fn config_change(
        &self,
        header: &LogHeader,
        request: &ScanRequest,
        timing: &Timing,
    ) -> Result<Option<String>, String> {
        let bo_config =
            setup::bo_config(self.cfg, self.scorer, request).map_err(|e| e.to_string())?;
        let mut what = Vec::new();
        if header.bo_config != bo_config {
            what.push("the optimiser's settings");
        }
        if header.theta_prior != setup::theta_prior(self.cfg) {
            what.push("E(theta)");
        }
        if header.samples_per_eval != timing.samples_per_eval {
            what.push("scores per evaluation");
        }
        Ok((!what.is_empty()).then(|| what.join(", ")))
    }

    /// Shows the machine the latest controller state (so a faulted or disabled controller gets
    /// no target at all), then starts it.
    fn begin(&self, mut machine: ScanMachine) -> (ScanMachine, Option<Action>) {
        if let Some(s) = self.latest_state.as_ref().and_then(state_sample) {
            machine.on_state(now_ns(), &s);
        }
        let action = machine.start(now_ns());
        (machine, action)
    }

    fn start_new(
        &mut self,
        request: ScanRequest,
        demos: Option<DemosSnapshot>,
        timing: Timing,
        deadline_ns: u64,
    ) -> Result<Option<Action>, String> {
        let bo_config =
            setup::bo_config(self.cfg, self.scorer, &request).map_err(|e| e.to_string())?;
        let theta_prior = setup::theta_prior(self.cfg);
        let prior = setup::prior(
            request.prior,
            demos.as_ref().map(|d| (d.path.as_str(), d.text.as_str())),
            &bo_config,
            theta_prior,
        )
        .map_err(|e| e.to_string())?;
        let optimizer = Optimizer::new(bo_config, prior).map_err(|e| e.to_string())?;
        // The fit may have taken long: a client that stopped waiting gets no scan.
        in_time(deadline_ns)?;
        let id = log::scan_ids(&self.log_dir)
            .map_err(|e| e.to_string())?
            .last()
            .map_or(Some(1), |l| l.checked_add(1))
            .ok_or_else(|| {
                format!(
                    "no scan id left after the logs in {}",
                    self.log_dir.display()
                )
            })?;
        let header = LogHeader {
            version: log::LOG_VERSION,
            scan_id: id,
            started_unix_s: unix_s(),
            request: request.clone(),
            bo_config,
            theta_prior,
            demos,
            samples_per_eval: timing.samples_per_eval,
        };
        let log = ScanLog::create(&self.log_dir, &header).map_err(|e| e.to_string())?;
        info!("scan {id} started, log {}", log.path().display());
        let machine = ScanMachine::new(optimizer, timing, now_ns());
        let (machine, action) = self.begin(machine);
        self.scan = Some(Active {
            id,
            request,
            machine,
            log,
        });
        Ok(action)
    }

    /// The file a CaptureDemo appends to: the configured `planner.demos_path`, or a `.csv`
    /// file the client names in that file's directory (no other: a client must not make the
    /// planner write where the client itself may not).
    fn capture_file(&self, c: &ScanCommand) -> Result<String, String> {
        let name = c.demos_path.as_str().unwrap_or("").trim();
        if name.is_empty() {
            return Ok(self.cfg.demos_path.clone());
        }
        let dir_of = |p: &Path| match p.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let configured = dir_of(Path::new(&self.cfg.demos_path));
        let allowed = std::fs::canonicalize(&configured);
        let wanted = Path::new(name);
        let inside = match (&allowed, std::fs::canonicalize(dir_of(wanted))) {
            (Ok(a), Ok(w)) => a == &w,
            _ => false,
        };
        let plain = wanted.extension().is_some_and(|e| e == "csv")
            && std::fs::symlink_metadata(wanted).map_or(true, |m| m.file_type().is_file());
        if inside && plain {
            Ok(name.to_string())
        } else {
            Err(format!(
                "{name}: demonstrations are written only to .csv files in {} (the directory \
                 of planner.demos_path)",
                configured.display()
            ))
        }
    }

    /// CaptureDemo, answered in the status reason as [`capture_reply`] says.
    fn on_capture(&mut self, c: &ScanCommand) {
        let tag = capture_reply(c.header.seq);
        if self.scan.as_ref().is_some_and(|a| a.machine.is_active()) {
            return self.note(format!("{tag} rejected: a scan is running"));
        }
        let subject = c.subject.as_str().unwrap_or("").trim().to_string();
        if let Err(e) = demos::check_subject(&subject) {
            return self.note(format!("{tag} rejected: {e}"));
        }
        let Some(state) = self.latest_state else {
            return self.note(format!("{tag} rejected: no controller state"));
        };
        let healthy = state.mode() == Ok(ControlMode::Enabled) && state.fault_bits == 0;
        let (true, true, Some(since)) = (healthy, state.settled == 1, self.settled_since_ns) else {
            return self.note(format!("{tag} rejected: the probe is not settled"));
        };
        let k = self.cfg.samples_per_eval as usize;
        let qs: Vec<f64> = self
            .recent_scores
            .iter()
            // One scorer's (the newest score's), as in a scan.
            .filter(|s| {
                self.recent_scores
                    .back()
                    .is_some_and(|l| l.scorer == s.scorer)
            })
            .filter(|s| s.settled_at_capture && s.frame_stamp_ns > since)
            .map(|s| s.q)
            .collect();
        if qs.len() < k {
            return self.note(format!(
                "{tag} rejected: {} of {k} settled scores since settling; wait and retry",
                qs.len()
            ));
        }
        let capture = demos::Capture {
            x_m: state.region_pos_m[0],
            y_m: state.region_pos_m[1],
            force_n: state.contact_force_n,
            quality: crate::machine::median(&qs).unwrap_or(0.0),
            subject,
        };
        let path = match self.capture_file(c) {
            Ok(p) => p,
            Err(e) => return self.note(format!("{tag} rejected: {e}")),
        };
        match demos::append(Path::new(&path), &capture) {
            // The CSV line before the path: a long path, not the line, is what the 128-byte
            // reason cuts.
            Ok(()) => self.note(format!("{tag} ok: {} in {path}", demos::csv_line(&capture))),
            Err(e) => self.note(format!("{tag} failed: {path}: {e}")),
        }
    }

    fn status(&mut self, now_ns: u64) -> ScanStatus {
        let mut s = ScanStatus {
            header: Header::new(0, 0),
            scan_id: self.idle.0,
            state: self.idle.1 as u32,
            iteration: self.idle.2,
            max_evals: self.idle.3,
            vars: SearchVars::Xyf as u32,
            best_q: 0.0,
            best_pose: [0.0; 3],
            current_target: [0.0; 3],
            reason: FixedStr::new(&self.idle.4),
            reserved: 0,
        };
        if let Some(a) = &self.scan {
            let v = a.machine.status();
            s.scan_id = a.id;
            s.state = v.state as u32;
            s.iteration = v.iteration as u32;
            s.max_evals = a.request.max_evals as u32;
            s.vars = a.request.vars.wire() as u32;
            if let Some(b) = v.best {
                s.best_q = b.quality.clamp(0.0, 1.0);
                s.best_pose = [b.pose.x_m, b.pose.y_m, b.pose.force_n];
            }
            if let Some(t) = v.current_target {
                s.current_target = [t.x_m, t.y_m, t.force_n];
            }
            s.reason = FixedStr::new(&v.reason);
        }
        let reason = self.current_reason();
        match self.notice.as_ref().map(|n| n.shown(now_ns, &reason)) {
            Some(Some(text)) => s.reason = FixedStr::new(text),
            Some(None) => self.notice = None,
            None => {}
        }
        s
    }

    fn publish_status(&mut self, force: bool) {
        let now = now_ns();
        let s = self.status(now);
        let changed = self.last_status.is_none_or(|l| {
            ScanStatus {
                header: s.header,
                ..l
            } != s
        });
        if !(force || changed || now.saturating_sub(self.last_status_ns) >= STATUS_PERIOD_NS) {
            return;
        }
        self.status_seq += 1;
        let out = ScanStatus {
            header: Header::new(self.status_seq, now),
            ..s
        };
        if self.status_pub.publish(&out).is_ok() {
            self.last_status = Some(s);
            self.last_status_ns = now;
        }
    }
}

/// Fits the expert prior of a demonstrations file under the deployment file's `[planner]`
/// section (region, kernel, E(theta), seed) and summarises it.
pub fn fit_prior(config: &Config, demos_path: &str) -> anyhow::Result<demos::PriorSummary> {
    let p = &config.planner;
    let text = setup::read_demos(demos_path)?;
    let region = setup::region(p)?;
    let prior = setup::expert_prior(
        demos_path,
        &text,
        region,
        setup::theta_prior(p),
        &setup::prior_fit_mode(&setup::hyper_mode(p)),
        p.seed,
    )
    .with_context(|| "fitting the expert prior".to_string())?;
    Ok(demos::summarise(demos_path, &prior))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_notice_stands_for_its_time_then_the_reason_is_back() {
        let n = Notice::new("CaptureDemo #4 ok".into(), "scan 2 Done".into(), 1_000);
        assert_eq!(n.shown(1_000, "scan 2 Done"), Some("CaptureDemo #4 ok"));
        assert_eq!(
            n.shown(1_000 + NOTICE_NS - 1, "scan 2 Done"),
            Some("CaptureDemo #4 ok")
        );
        assert_eq!(n.shown(1_000 + NOTICE_NS, "scan 2 Done"), None, "expired");
        assert_eq!(
            n.shown(2_000, "scan 3 Running"),
            None,
            "a new reason replaces it at once"
        );
    }
}
