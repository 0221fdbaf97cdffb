//! The scan log: round trip, creation in a new directory, a truncated last line ignored and cut
//! off before the next append, corrupt lines reported, and a resume that reproduces the
//! optimiser's state exactly (same next suggestion as the uninterrupted scan).

use std::path::PathBuf;

use sono_bo::{
    BoConfig, Optimizer, Pose, Prior, SearchSpace, Step, Termination, Theta, ThetaPrior,
};
use sono_planner::log::{self, DemosSnapshot, Done, Header, Line, LogError, ScanLog};
use sono_planner::setup::{self, PriorChoice, ScanRequest, VarsChoice};
use sono_planner::{Evaluation, ScorerId};

struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let d =
            std::env::temp_dir().join(format!("sono-planner-log-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        Self(d)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const DEMOS: &str = "x_m,y_m,force_n,quality,subject\n0.07,0.08,14,0.9,a\n0.06,0.07,13,0.7,a\n0.09,0.08,15,0.85,b\n0.08,0.09,14,0.6,b\n";

fn header(id: u64, prior: PriorChoice) -> Header {
    let space = SearchSpace::xy_at_force(SearchSpace::paper_region(), 14.0).unwrap();
    let mut bo_config = BoConfig::paper(space);
    bo_config.max_evaluations = 10;
    bo_config.seed = 3;
    bo_config.ei_tolerance = 0.0;
    let expert = prior == PriorChoice::Expert;
    Header {
        version: log::LOG_VERSION,
        scan_id: id,
        started_unix_s: 0,
        request: ScanRequest {
            prior,
            vars: VarsChoice::Xy,
            max_evals: 10,
            fixed_force_n: Some(14.0),
            demos_path: expert.then(|| "demos.csv".to_string()),
        },
        bo_config,
        theta_prior: ThetaPrior::centred(Theta {
            dx_m: 0.03,
            dy_m: 0.03,
            df_n: 3.0,
            scale: 0.3,
        }),
        demos: expert.then(|| DemosSnapshot {
            path: "demos.csv".to_string(),
            fnv1a64: setup::fnv1a64(DEMOS.as_bytes()),
            text: DEMOS.to_string(),
        }),
        samples_per_eval: 3,
    }
}

fn evaluation(index: usize, pose: Pose, quality: f64) -> Evaluation {
    Evaluation {
        index,
        pose,
        quality,
        scores: vec![
            (quality - 0.01).max(0.0),
            quality,
            (quality + 0.01).min(1.0),
        ],
        measured: [pose.x_m + 1e-4, pose.y_m, pose.force_n - 0.1],
        target_seq: 1000 + index as u64,
        scorer: Some(ScorerId {
            method: 0,
            model_id: 0xabc,
        }),
    }
}

fn bump(p: &Pose) -> f64 {
    (-((p.x_m - 0.09).powi(2) + (p.y_m - 0.06).powi(2)) / (2.0 * 0.03f64.powi(2))).exp()
}

fn prior_of(h: &Header) -> Prior {
    let demos = h.demos.as_ref().map(|d| (d.path.as_str(), d.text.as_str()));
    setup::prior(h.request.prior, demos, &h.bo_config, h.theta_prior).unwrap()
}

#[test]
fn a_log_round_trips_header_observations_and_result() {
    let dir = TempDir::new("round-trip");
    let nested = dir.0.join("a/b");
    let h = header(7, PriorChoice::Zero);
    let mut log = ScanLog::create(&nested, &h).unwrap();
    assert_eq!(log.path(), log::path_of(&nested, 7));
    let mut bo = Optimizer::new(h.bo_config, Prior::Zero).unwrap();
    let mut evals = Vec::new();
    for i in 0..3 {
        let Step::Probe(s) = bo.step() else { panic!() };
        let e = evaluation(i, s.pose, bump(&s.pose));
        log.append(&Line::Observation(e.clone())).unwrap();
        bo.observe(e.pose, e.quality).unwrap();
        evals.push(e);
    }
    let done = Done {
        termination: Termination::MaxEvaluations { evaluations: 3 },
        result: bo.result(5),
    };
    log.append(&Line::Done(Box::new(done.clone()))).unwrap();
    let c = log::read(log.path()).unwrap();
    assert_eq!(c.header, h);
    assert_eq!(c.evaluations, evals);
    assert_eq!(c.end, Some(Line::Done(Box::new(done))));
    assert_eq!(c.warning, None);
    assert_eq!(c.result_map_len(), 31 * 31);
    assert_eq!(log::scan_ids(&nested).unwrap(), vec![7]);
    assert!(
        log::newest_unfinished(&nested).unwrap().is_none(),
        "finished"
    );
    // Lines are one JSON object each, the kind as the only key.
    let text = std::fs::read_to_string(log.path()).unwrap();
    assert!(text.ends_with('\n'));
    assert!(
        text.lines()
            .next()
            .unwrap()
            .starts_with("{\"header\":{\"version\":1,\"scan_id\":7")
    );
    assert!(
        text.lines()
            .nth(1)
            .unwrap()
            .starts_with("{\"observation\":{\"index\":0,\"pose\":")
    );
    assert!(
        text.lines()
            .last()
            .unwrap()
            .starts_with("{\"done\":{\"termination\":")
    );
    // A second log with the same id is refused, never overwritten.
    assert!(matches!(
        ScanLog::create(&nested, &h),
        Err(LogError::Io { .. })
    ));
}

trait MapLen {
    fn result_map_len(&self) -> usize;
}

impl MapLen for log::Contents {
    fn result_map_len(&self) -> usize {
        match &self.end {
            Some(Line::Done(d)) => d.result.map.values.len(),
            _ => 0,
        }
    }
}

#[test]
fn a_truncated_last_line_is_ignored_with_a_warning_and_cut_off_before_the_next_append() {
    let dir = TempDir::new("truncated");
    let h = header(2, PriorChoice::Zero);
    let mut log = ScanLog::create(&dir.0, &h).unwrap();
    let p = Pose::new(0.05, 0.05, 14.0);
    log.append(&Line::Observation(evaluation(0, p, 0.3)))
        .unwrap();
    log.append(&Line::Observation(evaluation(1, p, 0.4)))
        .unwrap();
    let path = log.path().to_path_buf();
    drop(log);
    // Killed in the middle of writing the third line.
    let mut text = std::fs::read_to_string(&path).unwrap();
    let full = serde_json::to_string(&Line::Observation(evaluation(2, p, 0.5))).unwrap();
    text.push_str(&full[..full.len() / 2]);
    std::fs::write(&path, &text).unwrap();
    let (found, c) = log::newest_unfinished(&dir.0).unwrap().unwrap();
    assert_eq!(found, path);
    assert_eq!(c.evaluations.len(), 2);
    let w = c.warning.clone().unwrap();
    assert!(
        w.contains("line 4") && w.contains("truncated last line ignored"),
        "{w}"
    );
    // A whole last line that lacks only its newline is also not trusted.
    let no_newline = format!("{}{}", &text[..c.valid_len as usize], full);
    let c2 = log::parse("x", &no_newline).unwrap();
    assert_eq!((c2.evaluations.len(), c2.warning.is_some()), (2, true));
    // Resuming cuts the garbage off, and the next line lands on a line of its own.
    let mut log = ScanLog::reopen(&path, &c).unwrap();
    log.append(&Line::Observation(evaluation(2, p, 0.5)))
        .unwrap();
    let c = log::read(&path).unwrap();
    assert_eq!(c.evaluations.len(), 3);
    assert_eq!(c.warning, None);
}

#[test]
fn a_corrupt_line_before_the_last_or_a_gap_in_the_indices_is_an_error() {
    let h = serde_json::to_string(&Line::Header(Box::new(header(1, PriorChoice::Zero)))).unwrap();
    let p = Pose::new(0.05, 0.05, 14.0);
    let obs = |i| serde_json::to_string(&Line::Observation(evaluation(i, p, 0.3))).unwrap();
    let corrupt = format!("{h}\n{{\"observ\n{}\n", obs(0));
    match log::parse("scan-1.jsonl", &corrupt) {
        Err(LogError::Corrupt { line: 2, path, .. }) => assert_eq!(path, "scan-1.jsonl"),
        other => panic!("expected Corrupt at line 2, got {other:?}"),
    }
    let gap = format!("{h}\n{}\n{}\n", obs(0), obs(2));
    assert!(matches!(
        log::parse("x", &gap),
        Err(LogError::Corrupt { line: 3, .. })
    ));
    let headless = format!("{}\n", obs(0));
    assert!(matches!(
        log::parse("x", &headless),
        Err(LogError::Corrupt { line: 1, .. })
    ));
    assert!(matches!(
        log::parse("x", ""),
        Err(LogError::NoHeader { .. })
    ));
}

#[test]
fn a_complete_last_line_that_does_not_parse_is_an_error_and_a_torn_one_may_hold_any_bytes() {
    let h = serde_json::to_string(&Line::Header(Box::new(header(1, PriorChoice::Zero)))).unwrap();
    let p = Pose::new(0.05, 0.05, 14.0);
    let obs = |i| serde_json::to_string(&Line::Observation(evaluation(i, p, 0.3))).unwrap();
    // A line is written with its newline last: a whole line that does not parse was not torn
    // by a kill (it may be a finished scan's result an older planner cannot read).
    let bad_end = format!("{h}\n{}\n{{\"done\": 7}}\n", obs(0));
    assert!(matches!(
        log::parse("x", &bad_end),
        Err(LogError::Corrupt { line: 3, .. })
    ));
    // A torn tail is ignored whatever its bytes; a whole line that is not UTF-8 is an error.
    let mut torn = format!("{h}\n{}\n", obs(0)).into_bytes();
    let valid = torn.len() as u64;
    torn.extend_from_slice(b"{\"observation\": \xff\xfe");
    let c = log::parse("x", &torn).unwrap();
    assert_eq!((c.evaluations.len(), c.valid_len), (1, valid));
    torn.push(b'\n');
    assert!(matches!(
        log::parse("x", &torn),
        Err(LogError::Corrupt { line: 3, .. })
    ));
    // An observation written before the scorer was recorded reads, without one.
    let mut old: serde_json::Value = serde_json::from_str(&obs(0)).unwrap();
    old["observation"]
        .as_object_mut()
        .unwrap()
        .remove("scorer")
        .unwrap();
    let c = log::parse("x", format!("{h}\n{old}\n")).unwrap();
    assert_eq!(c.evaluations[0].scorer, None);
    // Killed while writing the header: nothing was recorded.
    assert!(matches!(
        log::parse("x", &h[..h.len() / 2]),
        Err(LogError::NoHeader { .. })
    ));
    // A log of another version is not read as this one.
    let mut other = header(1, PriorChoice::Zero);
    other.version = log::LOG_VERSION + 1;
    let other = serde_json::to_string(&Line::Header(Box::new(other))).unwrap();
    match log::parse("x", format!("{other}\n")) {
        Err(LogError::Corrupt {
            line: 1, reason, ..
        }) => {
            assert!(reason.contains("log version"), "{reason}")
        }
        r => panic!("{r:?}"),
    }
}

#[test]
fn only_the_file_names_the_planner_writes_are_scan_logs() {
    let dir = TempDir::new("names");
    std::fs::create_dir_all(&dir.0).unwrap();
    for name in [
        "scan-3.jsonl",
        "scan-007.jsonl",
        "scan-+4.jsonl",
        "scan-5.jsonl.bak",
    ] {
        std::fs::write(dir.0.join(name), "").unwrap();
    }
    assert_eq!(log::scan_ids(&dir.0).unwrap(), vec![3]);
}

/// Runs `n` evaluations live (logging each before observing it), then restores from the log.
fn resume_matches_the_live_scan(prior: PriorChoice) {
    let dir = TempDir::new(&format!("resume-{prior:?}"));
    let h = header(5, prior);
    let mut log = ScanLog::create(&dir.0, &h).unwrap();
    let mut live = Optimizer::new(h.bo_config, prior_of(&h)).unwrap();
    for i in 0..5 {
        let Step::Probe(s) = live.step() else {
            panic!()
        };
        let e = evaluation(i, s.pose, bump(&s.pose));
        log.append(&Line::Observation(e.clone())).unwrap();
        live.observe(e.pose, e.quality).unwrap();
    }
    drop(log);
    let (_, c) = log::newest_unfinished(&dir.0).unwrap().unwrap();
    let restored =
        Optimizer::restore(c.header.bo_config, prior_of(&c.header), &c.observations()).unwrap();
    assert_eq!(restored.observations(), live.observations());
    assert_eq!(restored.theta(), live.theta());
    assert_eq!(restored.hyperparameters(), live.hyperparameters());
    assert_eq!(
        restored.step(),
        live.step(),
        "same next suggestion, bit for bit"
    );
}

#[test]
fn a_resumed_zero_prior_scan_suggests_what_the_uninterrupted_one_would() {
    resume_matches_the_live_scan(PriorChoice::Zero);
}

#[test]
fn a_resumed_expert_prior_scan_suggests_what_the_uninterrupted_one_would() {
    resume_matches_the_live_scan(PriorChoice::Expert);
}

#[test]
fn a_second_planner_on_the_same_log_directory_is_refused_until_the_first_ends() {
    let dir = TempDir::new("dir-lock");
    let first = log::DirLock::acquire(&dir.0).unwrap();
    let err = log::DirLock::acquire(&dir.0).unwrap_err();
    assert!(matches!(err, LogError::InUse { .. }));
    let text = err.to_string();
    assert!(
        text.contains("in use by another sono-planner") && text.contains(log::LOCK_FILE),
        "{text}"
    );
    // The lock file is not a scan log.
    assert_eq!(log::scan_ids(&dir.0).unwrap(), Vec::<u64>::new());
    drop(first);
    let _again = log::DirLock::acquire(&dir.0).unwrap();
}

#[test]
fn impossible_values_and_a_foreign_header_are_refused_on_resume() {
    let dir = TempDir::new("impossible");
    let h = header(1, PriorChoice::Zero);
    let mut log = ScanLog::create(&dir.0, &h).unwrap();
    log.append(&Line::Observation(evaluation(
        0,
        Pose::new(0.05, 0.05, 14.0),
        0.5,
    )))
    .unwrap();
    let path = log.path().to_path_buf();
    let good = std::fs::read_to_string(&path).unwrap();
    log::read(&path).unwrap();
    // An observation no scorer can give (quality 5.0), a pose outside the region: a resume
    // would restore them and could move the probe to them.
    let corrupt = |text: String| {
        std::fs::write(&path, text).unwrap();
        match log::newest_unfinished(&dir.0) {
            Err(LogError::Corrupt { line, reason, .. }) => (line, reason),
            other => panic!("{other:?}"),
        }
    };
    let (line, reason) = corrupt(good.replace("\"quality\":0.5", "\"quality\":5.0"));
    assert_eq!(line, 2);
    assert!(reason.contains("quality 5 is outside [0, 1]"), "{reason}");
    let (_, reason) = corrupt(good.replace("\"x_m\":0.05", "\"x_m\":3.0"));
    assert!(
        reason.contains("outside the scan's search region"),
        "{reason}"
    );
    // Scan 7's header inside scan-1.jsonl.
    let (line, reason) = corrupt(good.replace("\"scan_id\":1", "\"scan_id\":7"));
    assert_eq!(line, 1);
    assert!(
        reason.contains("header scan_id 7 in the log of scan 1"),
        "{reason}"
    );
    // A corrupt line of a megabyte is not quoted whole.
    let long = format!("{good}{{\"observation\":\"{}\"}}\n", "z".repeat(1 << 20));
    let (line, reason) = corrupt(long);
    assert_eq!(line, 3);
    assert!(reason.len() < 400, "{} bytes", reason.len());
}
