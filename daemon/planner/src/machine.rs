//! The scan state machine: one evaluation after another, as a pure object (no I/O, time passed
//! in), so every path (settling, the median of K, timeouts, faults, the final move) can be tested
//! with plain numbers.
//!
//! One evaluation: [`Action::MoveTo`] a target -> wait for a controller state that echoes the
//! target's sequence number with `settled` set (at most `settle_timeout`) -> collect K scores of
//! frames captured after that state's stamp and flagged settled at capture (at most
//! `score_timeout` from settling) -> [`Action::Record`] the median. The driver appends the
//! record to the scan log (fsync'ed) and only then calls [`ScanMachine::commit`], which feeds the
//! optimiser and decides the next step. When the optimiser stops, [`Action::Finish`] asks the
//! driver to log the result and move to the returned pose (`Optimizer::recommendation`, by
//! `planner.recommend`: `auto` as shipped, the best observed pose in the paper's loop); the scan
//! is Done once the controller has settled there.
//!
//! A timeout is retried once (same pose, new target sequence number); a second timeout, a
//! controller fault, or a controller that is not enabled aborts the scan with [`Action::Hold`]:
//! the planner never moves the probe on an error. Another client's target taking over aborts
//! it with [`Action::Yield`]: that client is in charge now, and a Hold would stop its move. So
//! does an operator hand-guiding the probe from the scan's own target (a retry's new target
//! would pull the probe out of the hand).

use serde::{Deserialize, Serialize};
use sono_bo::{BoError, Observation, Optimizer, Pose, Step, Termination};
use sono_ipc_types::{ControlMode, FAULT_BITS, ScanState};

/// How a state shows the probe taken by hand (see [`ScanMachine::taken_off_by`]).
const BY_HAND: &str = "the operator took the probe by hand";
/// How a state shows the probe lifted off.
const LIFTED_OFF: &str = "the probe was lifted off (a Retract or Disable command)";
/// How a state shows the probe held.
const HELD: &str = "the probe was held (a Hold command)";

/// Timing and sampling of one evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Time allowed from publishing a target to a settled state echoing it, ns.
    pub settle_timeout_ns: u64,
    /// Time allowed from settling to the K-th score, ns.
    pub score_timeout_ns: u64,
    /// K: scores per evaluation (at least 1).
    pub samples_per_eval: usize,
}

/// The parts of a controller state the machine looks at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSample {
    /// The state's stamp (`header.stamp_ns`), CLOCK_MONOTONIC ns.
    pub stamp_ns: u64,
    /// The controller's mode.
    pub mode: ControlMode,
    /// Latched fault bits (0 when healthy).
    pub fault_bits: u32,
    /// Position and force within tolerance for the settle time.
    pub settled: bool,
    /// Sequence number of the target being tracked.
    pub target_seq: u64,
    /// The controller follows a hand on the probe (phase `HandGuide`), not the target.
    pub hand_guided: bool,
    /// A Hold command keeps the probe where it braked (`RobotState::held`), not on the target.
    pub held: bool,
    /// The probe is lifting off or in the air (phase `Retract` or `Idle`), not approaching.
    pub lifted_off: bool,
}

/// The parts of a quality score the machine looks at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreSample {
    /// Which scorer (method and model) gave it.
    pub scorer: ScorerId,
    /// Quality in [0, 1].
    pub q: f64,
    /// Capture stamp of the scored frame, CLOCK_MONOTONIC ns.
    pub frame_stamp_ns: u64,
    /// The frame's `settled` flag at capture.
    pub settled_at_capture: bool,
    /// Probe tip at capture, region frame, m.
    pub region_pos_m: [f64; 3],
    /// Contact force at capture, N.
    pub contact_force_n: f64,
}

/// A scorer as its scores name it: the method and, for the learned one, the model file's id.
/// One scan's observations all come from one scorer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScorerId {
    /// `QualityMethod` code.
    pub method: u32,
    /// `QualityScore::model_id` (0 for the segmentation method).
    pub model_id: u64,
}

impl core::fmt::Display for ScorerId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.method {
            0 => write!(f, "model {:016x}", self.model_id),
            1 if self.model_id == 0 => write!(f, "segmentation"),
            1 => write!(f, "segmentation {:016x}", self.model_id),
            m => write!(f, "method {m}"),
        }
    }
}

/// One finished evaluation, as the scan log records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Evaluation {
    /// 0-based index of the evaluation in the scan.
    pub index: usize,
    /// The pose probed (the target the optimiser asked for).
    pub pose: Pose,
    /// The observation: the median of `scores`.
    pub quality: f64,
    /// The K quality scores, in arrival order.
    pub scores: Vec<f64>,
    /// Median measured probe position (region x, y, m) and contact force (N) of the K frames.
    pub measured: [f64; 3],
    /// Sequence number of the target that was settled on.
    pub target_seq: u64,
    /// The scorer of the K scores (absent in logs written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scorer: Option<ScorerId>,
}

impl Evaluation {
    /// The observation the optimiser receives.
    pub fn observation(&self) -> Observation {
        Observation {
            pose: self.pose,
            quality: self.quality,
        }
    }
}

/// What the driver must do after an event.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Publish a target with this sequence number.
    MoveTo {
        /// `header.seq` of the target.
        seq: u64,
        /// Where to go.
        pose: Pose,
    },
    /// Append this evaluation to the scan log (fsync'ed), then call [`ScanMachine::commit`].
    Record(Evaluation),
    /// The optimiser stopped: log the result, then publish the target to the returned pose.
    Finish {
        /// Why it stopped.
        termination: Termination,
        /// `header.seq` of the target.
        seq: u64,
        /// The returned pose (the optimiser's recommendation).
        pose: Pose,
    },
    /// Send `ControlCommand::Hold`: the scan aborted.
    Hold {
        /// Why.
        reason: String,
    },
    /// The scan aborted because another client's target took over: command nothing.
    Yield {
        /// Why.
        reason: String,
    },
}

/// Errors the driver can make in using the machine.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MachineError {
    /// [`ScanMachine::commit`] without a pending [`Action::Record`], or with another one.
    #[error("commit of evaluation {index} without a matching pending record")]
    NothingToCommit {
        /// The index given.
        index: usize,
    },
    /// The optimiser refused the observation.
    #[error("optimiser: {0}")]
    Optimiser(#[from] BoError),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Goal {
    /// Evaluation number `index`.
    Probe,
    /// The final move to the returned pose.
    Best(Termination),
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Target {
    seq: u64,
    pose: Pose,
    goal: Goal,
    /// 0 for the first try, 1 for the retry.
    attempt: u8,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    /// Created or restored; [`ScanMachine::start`] not called yet.
    Ready,
    /// Waiting for a settled state that echoes the target.
    Moving { target: Target, since_ns: u64 },
    /// Settled (the state stamped `settled_stamp_ns`, seen at `since_ns`); collecting scores.
    Scoring {
        target: Target,
        settled_stamp_ns: u64,
        since_ns: u64,
        scores: Vec<ScoreSample>,
    },
    /// Waiting for the driver to log the evaluation and commit it.
    Recording {
        target: Target,
        evaluation: Evaluation,
    },
    /// Holding the returned pose.
    Done(Termination),
    /// Stopped on an error or by the user; the controller holds.
    Aborted,
}

/// What the scan looks like from outside (for `ScanStatus`).
#[derive(Debug, Clone, PartialEq)]
pub struct StatusView {
    /// Running, Done or Aborted.
    pub state: ScanState,
    /// Observations so far.
    pub iteration: usize,
    /// The best observation so far.
    pub best: Option<Observation>,
    /// The pose being acquired or moved to.
    pub current_target: Option<Pose>,
    /// What it is doing or why it ended.
    pub reason: String,
}

/// One scan: the optimiser and the evaluation in progress.
#[derive(Debug)]
pub struct ScanMachine {
    optimizer: Optimizer,
    timing: Timing,
    next_seq: u64,
    phase: Phase,
    reason: String,
    /// Why the latest controller state forbids moving (fault, e-stop, disabled), if it does.
    unhealthy: Option<String>,
    /// The controller has shown the current target's sequence number: what it does from then
    /// on (hand guiding, which renumbers the target 0) follows our target, not an older one.
    target_taken: bool,
    /// The latest controller state showed hand guiding.
    hand_guided: bool,
    /// Sequence number of the scan's first target: the scan's own are `first_seq..next_seq`.
    first_seq: u64,
    /// The controller has taken one of this scan's targets.
    controlled: bool,
    /// How a state showed the probe taken off the scan's targets (by a hand, a Hold, a
    /// Retract or another client's target), latched: the scan yields to it, and no later
    /// target or retry of the scan may move the probe again.
    taken_off: Option<String>,
    /// Before the controller took any of the scan's targets: the first state the scan saw.
    /// Only a change from it is someone else's doing then (a scan may start in the air, during
    /// a retract, or from the hold of an earlier scan's abort).
    baseline: Option<StateSample>,
    /// Since the controller took one of the scan's targets, a state showed the probe not lifted
    /// off: only from then on is a lift-off someone's Retract (a scan started during a retract
    /// sees the retract end in the air, and its retry starts the approach).
    seen_down: bool,
    /// The target that was on its way when the scan yielded: if the controller takes it after
    /// all (it was already sent), it undid the operator's Hold or guiding, and the scan holds.
    in_flight: Option<u64>,
    /// The scorer of the scan's observations: the first score taken fixes it (a resumed scan:
    /// the one in its log). A score of another is the end of the scan.
    scorer: Option<ScorerId>,
}

/// The median (mean of the two middle values for an even count); `None` when empty.
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Names of the set fault bits, e.g. `ForceTrip|EStop`.
pub fn fault_names(bits: u32) -> String {
    let names: Vec<&str> = FAULT_BITS
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, n)| *n)
        .collect();
    let known = FAULT_BITS.iter().fold(0, |a, (b, _)| a | b);
    let mut s = names.join("|");
    if bits & !known != 0 {
        if !s.is_empty() {
            s.push('|');
        }
        s.push_str(&format!("0x{:x}", bits & !known));
    }
    s
}

fn termination_text(t: &Termination) -> String {
    match t {
        Termination::MaxEvaluations { evaluations } => {
            format!("budget of {evaluations} evaluations used")
        }
        Termination::QualityReached { quality } => format!("quality {quality:.3} reached"),
        Termination::NegligibleImprovement {
            expected_improvement,
        } => format!("expected improvement {expected_improvement:.1e} negligible"),
    }
}

impl ScanMachine {
    /// A scan over `optimizer` (new, or restored from a log); target sequence numbers start at
    /// `first_seq` (use something unique across restarts, such as the monotonic clock, so that a
    /// stale echo of an earlier planner's target is never mistaken for ours).
    pub fn new(optimizer: Optimizer, timing: Timing, first_seq: u64) -> Self {
        Self {
            optimizer,
            timing: Timing {
                samples_per_eval: timing.samples_per_eval.max(1),
                ..timing
            },
            next_seq: first_seq.max(1),
            first_seq: first_seq.max(1),
            phase: Phase::Ready,
            reason: String::new(),
            unhealthy: None,
            target_taken: false,
            hand_guided: false,
            controlled: false,
            taken_off: None,
            baseline: None,
            seen_down: false,
            in_flight: None,
            scorer: None,
        }
    }

    /// Fixes the scorer of the scan's observations (a resumed scan's, from its log).
    pub fn with_scorer(mut self, scorer: Option<ScorerId>) -> Self {
        self.scorer = scorer;
        self
    }

    /// The scorer of the scan's observations, once one was taken.
    pub fn scorer(&self) -> Option<ScorerId> {
        self.scorer
    }

    /// The optimiser (observations so far, result).
    pub fn optimizer(&self) -> &Optimizer {
        &self.optimizer
    }

    /// True while the scan is moving, scoring or recording (not Ready, Done or Aborted).
    pub fn is_active(&self) -> bool {
        matches!(
            self.phase,
            Phase::Moving { .. } | Phase::Scoring { .. } | Phase::Recording { .. }
        )
    }

    /// True once Done or Aborted.
    pub fn is_finished(&self) -> bool {
        matches!(self.phase, Phase::Done(_) | Phase::Aborted)
    }

    /// Starts (or resumes) the scan at `now_ns`: the next step of the optimiser.
    pub fn start(&mut self, now_ns: u64) -> Option<Action> {
        if self.phase != Phase::Ready {
            return None;
        }
        Some(self.next_step(now_ns))
    }

    fn seq(&mut self) -> u64 {
        let s = self.next_seq;
        self.next_seq += 1;
        s
    }

    fn next_step(&mut self, now_ns: u64) -> Action {
        if let Some(why) = self.unhealthy.clone() {
            return self.abort(format!("aborted, holding: {why}"));
        }
        if let Some(how) = self.taken_off.clone() {
            // Taken off while the last evaluation was recorded: its observation is logged, and
            // the next target would undo what the operator did.
            return self.yield_with(&how, None);
        }
        match self.optimizer.step() {
            Step::Probe(s) => {
                let target = Target {
                    seq: self.seq(),
                    pose: s.pose,
                    goal: Goal::Probe,
                    attempt: 0,
                };
                self.reason = format!(
                    "evaluation {}: moving to target",
                    self.optimizer.observations().len() + 1
                );
                self.move_to(target, now_ns)
            }
            Step::Stop(termination) => {
                let returned = self
                    .optimizer
                    .recommendation()
                    .expect("the optimiser stops only after observing");
                let target = Target {
                    seq: self.seq(),
                    pose: returned.pose,
                    goal: Goal::Best(termination),
                    attempt: 0,
                };
                self.reason = format!(
                    "{}; moving to the {} pose (predicted q {:.3})",
                    termination_text(&termination),
                    returned.rule.as_str(),
                    returned.mean
                );
                self.target_taken = false;
                self.phase = Phase::Moving {
                    target,
                    since_ns: now_ns,
                };
                Action::Finish {
                    termination,
                    seq: target.seq,
                    pose: target.pose,
                }
            }
        }
    }

    fn move_to(&mut self, target: Target, now_ns: u64) -> Action {
        self.target_taken = false;
        self.phase = Phase::Moving {
            target,
            since_ns: now_ns,
        };
        Action::MoveTo {
            seq: target.seq,
            pose: target.pose,
        }
    }

    /// How `s` shows the probe taken off the scan's targets, if it does. `first_sight`: `s` is
    /// the first state that shows the current target; the tick that took it may still show the
    /// hold from before (when the law could not use that tick's reading).
    fn taken_off_by(&self, s: &StateSample, first_sight: bool) -> Option<String> {
        let ours = (self.first_seq..self.next_seq).contains(&s.target_seq);
        Some(if s.hand_guided || s.target_seq == 0 {
            BY_HAND.to_string()
        } else if !ours {
            format!("target {} of another client took over", s.target_seq)
        } else if s.lifted_off && self.seen_down {
            LIFTED_OFF.to_string()
        } else if s.held && !first_sight {
            HELD.to_string()
        } else {
            return None;
        })
    }

    /// Before the controller took any of the scan's targets: how `s` differs from the first
    /// state the scan saw in a way only someone else can have caused (a Retract, a Hold, a
    /// hand, another client's target).
    fn changed_from_baseline(&mut self, s: &StateSample) -> Option<String> {
        let b = *self.baseline.get_or_insert(*s);
        let ours = (self.first_seq..self.next_seq).contains(&s.target_seq);
        if s.hand_guided && !b.hand_guided {
            Some(BY_HAND.to_string())
        } else if s.target_seq != b.target_seq && s.target_seq != 0 && !ours {
            Some(format!(
                "target {} of another client took over",
                s.target_seq
            ))
        } else if s.lifted_off && !b.lifted_off {
            Some(LIFTED_OFF.to_string())
        } else if s.held && !b.held {
            Some(HELD.to_string())
        } else {
            None
        }
    }

    /// Remembers the current target if it was sent but not yet taken (see `in_flight`).
    fn note_in_flight(&mut self) {
        if let Some(t) = self.target()
            && !self.target_taken
        {
            self.in_flight = Some(t.seq);
        }
    }

    /// Aborts without a Hold: the probe is someone else's now (`how`, during the step
    /// `during` for a timeout's reason).
    fn yield_with(&mut self, how: &str, during: Option<&str>) -> Action {
        self.note_in_flight();
        let how = if how == BY_HAND {
            "the operator is hand-guiding the probe"
        } else {
            how
        };
        let reason = match during {
            Some(step) => format!("aborted: {step}: {how}"),
            None => format!("aborted: {how}"),
        };
        self.abort(reason.clone());
        Action::Yield { reason }
    }

    /// The probe was taken off the scan's targets (`how`): on the way to the returned pose the
    /// scan is over and logged, so Done; before, it yields.
    fn give_way(&mut self, goal: Goal, how: &str, during: Option<&str>) -> Option<Action> {
        let Goal::Best(t) = goal else {
            return Some(self.yield_with(how, during));
        };
        self.note_in_flight();
        self.reason = format!(
            "{} after {} evaluations; {how} on its way to the returned pose",
            termination_text(&t),
            self.optimizer.observations().len()
        );
        self.phase = Phase::Done(t);
        None
    }

    fn abort(&mut self, reason: String) -> Action {
        self.phase = Phase::Aborted;
        self.reason = reason.clone();
        Action::Hold { reason }
    }

    /// A timeout: retry once with a new sequence number, then abort.
    fn fail(&mut self, target: Target, what: String, now_ns: u64) -> Option<Action> {
        let what_for = match target.goal {
            Goal::Probe => format!("evaluation {}", self.optimizer.observations().len() + 1),
            Goal::Best(_) => "final move to the returned pose".to_string(),
        };
        // Whether or not the controller ever showed our target: a retry's new one would pull
        // the probe out of the operator's hand, or bring it down again after a retract (asked
        // in the tick that refused our target).
        let how = match &self.taken_off {
            Some(how) => Some(how.clone()),
            None => self.hand_guided.then(|| BY_HAND.to_string()),
        };
        if let Some(how) = how {
            return self.give_way(target.goal, &how, Some(&what_for));
        }
        Some(if target.attempt == 0 {
            let retry = Target {
                seq: self.seq(),
                attempt: 1,
                ..target
            };
            self.reason = format!("{what_for}: {what}; retrying");
            self.move_to(retry, now_ns)
        } else {
            self.abort(format!("aborted, holding: {what_for}: {what} twice"))
        })
    }

    fn target(&self) -> Option<Target> {
        match &self.phase {
            Phase::Moving { target, .. }
            | Phase::Scoring { target, .. }
            | Phase::Recording { target, .. } => Some(*target),
            _ => None,
        }
    }

    /// A controller state arrived.
    pub fn on_state(&mut self, now_ns: u64, s: &StateSample) -> Option<Action> {
        self.unhealthy = if s.fault_bits != 0
            || matches!(s.mode, ControlMode::Faulted | ControlMode::EStopped)
        {
            Some(format!(
                "controller {:?}, faults {}",
                s.mode,
                if s.fault_bits == 0 {
                    "none".to_string()
                } else {
                    fault_names(s.fault_bits)
                }
            ))
        } else if s.mode == ControlMode::Disabled {
            Some("controller Disabled (enable it, then Start)".to_string())
        } else {
            None
        };
        self.hand_guided = s.hand_guided;
        if let Some(seq) = self.in_flight
            && self.is_finished()
            && s.target_seq == seq
        {
            // A target sent before the scan saw the operator's action reached the controller
            // after it (even after another client's target), and resumed a held probe, ended
            // the guiding or replaced that target.
            self.in_flight = None;
            return Some(Action::Hold {
                reason: format!(
                    "{}; target {seq}, already sent, arrived after it: holding",
                    self.reason
                ),
            });
        }
        let target = self.target()?;
        let first_sight = !self.target_taken && s.target_seq == target.seq;
        self.target_taken |= first_sight;
        self.controlled |= self.target_taken;
        if self.taken_off.is_none() {
            // Latched in every active phase, Recording included: the next target must not
            // resume a Hold or end a hand's guiding that came while an evaluation was logged.
            self.taken_off = if self.controlled {
                self.taken_off_by(s, first_sight)
            } else {
                self.changed_from_baseline(s)
            };
        }
        self.seen_down |= self.controlled && !s.lifted_off;
        if matches!(self.phase, Phase::Recording { .. }) {
            // The evaluation is complete; a fault or an operator's action now stops the scan
            // at its next move.
            return None;
        }
        if let Some(why) = &self.unhealthy {
            return Some(self.abort(format!("aborted, holding: {why}")));
        }
        match &mut self.phase {
            // Anything that took the probe off the scan's targets is an operator's (or another
            // client's) doing: the scan yields to it. A scan that waited out its timeout
            // instead would retry, and its new target would move the probe again (onto the
            // patient, after a retract).
            Phase::Moving { .. } | Phase::Scoring { .. } if self.taken_off.is_some() => {
                let how = self.taken_off.clone().unwrap_or_default();
                self.give_way(target.goal, &how, None)
            }
            Phase::Moving { .. } if s.target_seq == target.seq && s.settled => {
                match target.goal {
                    Goal::Probe => {
                        self.reason = format!(
                            "evaluation {}: settled, scoring",
                            self.optimizer.observations().len() + 1
                        );
                        self.phase = Phase::Scoring {
                            target,
                            settled_stamp_ns: s.stamp_ns,
                            since_ns: now_ns,
                            scores: Vec::with_capacity(self.timing.samples_per_eval),
                        };
                    }
                    Goal::Best(t) => {
                        self.reason = format!(
                            "{} after {} evaluations; holding the returned ({}) pose",
                            termination_text(&t),
                            self.optimizer.observations().len(),
                            self.optimizer.config().recommend.as_str()
                        );
                        self.phase = Phase::Done(t);
                    }
                }
                None
            }
            _ => None,
        }
    }

    /// A quality score arrived.
    pub fn on_score(&mut self, _now_ns: u64, score: &ScoreSample) -> Option<Action> {
        let k = self.timing.samples_per_eval;
        let n_obs = self.optimizer.observations().len();
        let Phase::Scoring {
            settled_stamp_ns,
            scores,
            ..
        } = &self.phase
        else {
            return None;
        };
        if !score.settled_at_capture
            || score.frame_stamp_ns <= *settled_stamp_ns
            || !score.q.is_finite()
            // One score per frame (a second scorer on the topic would count each frame twice).
            || scores.last().is_some_and(|l| score.frame_stamp_ns <= l.frame_stamp_ns)
        {
            return None;
        }
        match self.scorer {
            Some(ours) if ours != score.scorer => {
                let why = format!(
                    "aborted, holding: evaluation {}: a score of {} in a scan scored by {ours} \
                     (the scorer was changed or a second one runs)",
                    n_obs + 1,
                    score.scorer
                );
                return Some(self.abort(why));
            }
            Some(_) => {}
            None => self.scorer = Some(score.scorer),
        }
        let Phase::Scoring { target, scores, .. } = &mut self.phase else {
            return None;
        };
        scores.push(*score);
        if scores.len() < k {
            self.reason = format!("evaluation {}: scoring ({}/{k})", n_obs + 1, scores.len());
            return None;
        }
        let qs: Vec<f64> = scores.iter().map(|s| s.q).collect();
        let col = |f: &dyn Fn(&ScoreSample) -> f64| {
            median(&scores.iter().map(f).collect::<Vec<_>>()).unwrap_or(f64::NAN)
        };
        let evaluation = Evaluation {
            index: n_obs,
            pose: target.pose,
            quality: median(&qs).unwrap_or(0.0),
            measured: [
                col(&|s| s.region_pos_m[0]),
                col(&|s| s.region_pos_m[1]),
                col(&|s| s.contact_force_n),
            ],
            scores: qs,
            target_seq: target.seq,
            scorer: self.scorer,
        };
        let target = *target;
        self.reason = format!("evaluation {}: recording", n_obs + 1);
        self.phase = Phase::Recording {
            target,
            evaluation: evaluation.clone(),
        };
        Some(Action::Record(evaluation))
    }

    /// Time passed: checks the timeouts.
    pub fn on_tick(&mut self, now_ns: u64) -> Option<Action> {
        match &self.phase {
            Phase::Moving { target, since_ns }
                if now_ns.saturating_sub(*since_ns) > self.timing.settle_timeout_ns =>
            {
                let what = format!(
                    "not settled within {:.1} s (target {})",
                    self.timing.settle_timeout_ns as f64 * 1e-9,
                    target.seq
                );
                self.fail(*target, what, now_ns)
            }
            Phase::Scoring {
                target,
                since_ns,
                scores,
                ..
            } if now_ns.saturating_sub(*since_ns) > self.timing.score_timeout_ns => {
                let what = format!(
                    "{} of {} settled scores within {:.1} s",
                    scores.len(),
                    self.timing.samples_per_eval,
                    self.timing.score_timeout_ns as f64 * 1e-9
                );
                self.fail(*target, what, now_ns)
            }
            _ => None,
        }
    }

    /// The driver logged `evaluation` (fsync'ed): feed it to the optimiser and take the next step.
    pub fn commit(&mut self, now_ns: u64, evaluation: &Evaluation) -> Result<Action, MachineError> {
        match &self.phase {
            Phase::Recording { evaluation: e, .. } if e == evaluation => {}
            _ => {
                return Err(MachineError::NothingToCommit {
                    index: evaluation.index,
                });
            }
        }
        if let Err(e) = self.optimizer.observe(evaluation.pose, evaluation.quality) {
            self.abort(format!(
                "aborted, holding: optimiser refused observation: {e}"
            ));
            return Err(e.into());
        }
        Ok(self.next_step(now_ns))
    }

    /// The user stopped the scan (or the planner shuts down): abort, hold.
    pub fn stop(&mut self, reason: &str) -> Action {
        self.abort(reason.to_string())
    }

    /// What the scan looks like from outside.
    pub fn status(&self) -> StatusView {
        let state = match self.phase {
            Phase::Done(_) => ScanState::Done,
            Phase::Aborted => ScanState::Aborted,
            _ => ScanState::Running,
        };
        StatusView {
            state,
            iteration: self.optimizer.observations().len(),
            best: self.optimizer.best(),
            current_target: self.target().map(|t| t.pose).or(match self.phase {
                Phase::Done(_) => self.optimizer.recommendation().map(|r| r.pose),
                _ => None,
            }),
            reason: self.reason.clone(),
        }
    }

    /// Why the scan stopped, once Done.
    pub fn termination(&self) -> Option<Termination> {
        match self.phase {
            Phase::Done(t) => Some(t),
            _ => None,
        }
    }
}
