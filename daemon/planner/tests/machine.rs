//! The scan state machine with plain numbers: settling, the median of K, scores before settling,
//! timeouts (retried once, then Hold), faults, termination and the final move to the best pose.

use sono_bo::{BoConfig, Optimizer, Pose, Prior, SearchSpace, Termination};
use sono_ipc_types::{ControlMode, ScanState};
use sono_planner::machine::{MachineError, median};
use sono_planner::{Action, ScanMachine, ScoreSample, ScorerId, StateSample, Timing};

const TIMING: Timing = Timing {
    settle_timeout_ns: 10_000,
    score_timeout_ns: 5_000,
    samples_per_eval: 3,
};
const FIRST_SEQ: u64 = 100;
const MODEL: ScorerId = ScorerId {
    method: 0,
    model_id: 0x1234,
};

fn optimizer(max_evaluations: usize, quality_threshold: Option<f64>) -> Optimizer {
    let space = SearchSpace::xy_at_force(SearchSpace::paper_region(), 14.0).unwrap();
    let mut c = BoConfig::paper(space);
    c.max_evaluations = max_evaluations;
    c.quality_threshold = quality_threshold;
    c.ei_tolerance = 0.0;
    Optimizer::new(c, Prior::Zero).unwrap()
}

fn machine(max_evaluations: usize) -> ScanMachine {
    ScanMachine::new(optimizer(max_evaluations, None), TIMING, FIRST_SEQ)
}

fn state(stamp_ns: u64, target_seq: u64, settled: bool) -> StateSample {
    StateSample {
        stamp_ns,
        mode: ControlMode::Enabled,
        fault_bits: 0,
        settled,
        target_seq,
        hand_guided: false,
        held: false,
        lifted_off: false,
    }
}

fn score(q: f64, frame_stamp_ns: u64, settled_at_capture: bool) -> ScoreSample {
    ScoreSample {
        scorer: MODEL,
        q,
        frame_stamp_ns,
        settled_at_capture,
        region_pos_m: [0.07, 0.08, 0.0],
        contact_force_n: 14.0,
    }
}

fn move_to(a: Option<Action>) -> (u64, Pose) {
    match a {
        Some(Action::MoveTo { seq, pose }) => (seq, pose),
        other => panic!("expected MoveTo, got {other:?}"),
    }
}

/// Settles on `seq` at `t`, sends K scores of quality `q` after it, and returns the record.
fn evaluate(m: &mut ScanMachine, t: u64, seq: u64, q: f64) -> sono_planner::Evaluation {
    assert_eq!(m.on_state(t, &state(t, seq, true)), None);
    assert_eq!(m.on_score(t + 1, &score(q, t + 1, true)), None);
    assert_eq!(m.on_score(t + 2, &score(q, t + 2, true)), None);
    match m.on_score(t + 3, &score(q, t + 3, true)) {
        Some(Action::Record(e)) => e,
        other => panic!("expected Record, got {other:?}"),
    }
}

#[test]
fn waits_for_a_settled_state_that_echoes_its_target_before_scoring() {
    let mut m = machine(5);
    let (seq, pose) = move_to(m.start(0));
    assert_eq!(seq, FIRST_SEQ);
    // The previous target settled, ours not yet accepted, ours accepted but moving: keep waiting,
    // and scores meanwhile count for nothing.
    assert_eq!(m.on_state(1, &state(1, seq - 1, true)), None);
    assert_eq!(m.on_state(2, &state(2, seq, false)), None);
    assert_eq!(m.on_score(3, &score(0.9, 3, true)), None);
    assert_eq!(m.status().reason, "evaluation 1: moving to target");
    let e = evaluate(&mut m, 10, seq, 0.4);
    assert_eq!((e.index, e.pose, e.target_seq), (0, pose, seq));
    assert_eq!(e.scores, vec![0.4; 3]);
    assert_eq!(m.status().state, ScanState::Running);
}

#[test]
fn observes_the_median_of_the_k_scores() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    m.on_state(10, &state(10, seq, true));
    m.on_score(11, &score(0.2, 11, true));
    m.on_score(12, &score(0.9, 12, true));
    let Some(Action::Record(e)) = m.on_score(13, &score(0.5, 13, true)) else {
        panic!("expected a record");
    };
    assert_eq!(e.quality, 0.5);
    assert_eq!(e.scores, vec![0.2, 0.9, 0.5]);
    assert_eq!(median(&[0.1, 0.4, 0.2, 0.9]), Some(0.30000000000000004));
    assert_eq!(median(&[]), None);
}

#[test]
fn ignores_scores_captured_before_settling_or_while_not_settled() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    assert_eq!(m.on_state(1000, &state(1000, seq, true)), None);
    // Captured before the settled state (in flight when it arrived), at its very stamp, or
    // flagged unsettled at capture: all ignored.
    assert_eq!(m.on_score(1001, &score(0.0, 900, true)), None);
    assert_eq!(m.on_score(1001, &score(0.0, 1000, true)), None);
    assert_eq!(m.on_score(1002, &score(0.0, 1100, false)), None);
    m.on_score(1003, &score(0.7, 1101, true));
    m.on_score(1004, &score(0.7, 1102, true));
    let Some(Action::Record(e)) = m.on_score(1005, &score(0.7, 1103, true)) else {
        panic!("expected a record");
    };
    assert_eq!(e.scores, vec![0.7; 3]);
}

#[test]
fn one_frame_counts_once_and_every_score_of_a_scan_comes_from_one_scorer() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    m.on_state(10, &state(10, seq, true));
    // A second scorer on the topic scores the same frames: each frame counts once.
    let other = ScorerId {
        method: 1,
        model_id: 0,
    };
    m.on_score(11, &score(0.5, 11, true));
    assert_eq!(m.on_score(11, &score(0.5, 11, true)), None);
    assert_eq!(m.status().reason, "evaluation 1: scoring (1/3)");
    m.on_score(12, &score(0.5, 12, true));
    let Some(Action::Record(e)) = m.on_score(13, &score(0.5, 13, true)) else {
        panic!("expected a record");
    };
    assert_eq!((e.scores.len(), e.scorer), (3, Some(MODEL)));
    let (seq, _) = move_to(Some(m.commit(14, &e).unwrap()));
    // The scorer restarted with another model (or the method changed): the scan ends, held,
    // rather than mixing its scores into the same map.
    m.on_state(20, &state(20, seq, true));
    let foreign = ScoreSample {
        scorer: other,
        ..score(0.9, 21, true)
    };
    match m.on_score(21, &foreign) {
        Some(Action::Hold { reason }) => assert!(
            reason.contains("segmentation") && reason.contains("model 0000000000001234"),
            "{reason}"
        ),
        a => panic!("expected Hold, got {a:?}"),
    }
    assert_eq!(m.status().state, ScanState::Aborted);
    // A resumed scan knows its scorer from its log.
    let mut resumed = machine(5).with_scorer(Some(MODEL));
    let (seq, _) = move_to(resumed.start(0));
    resumed.on_state(30, &state(30, seq, true));
    assert!(matches!(
        resumed.on_score(
            31,
            &ScoreSample {
                frame_stamp_ns: 31,
                ..foreign
            }
        ),
        Some(Action::Hold { .. })
    ));
}

#[test]
fn logs_before_the_optimiser_sees_an_observation() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    let e = evaluate(&mut m, 10, seq, 0.3);
    // Recorded but not committed: the optimiser has nothing yet, and more scores change nothing.
    assert!(m.optimizer().observations().is_empty());
    assert_eq!(m.on_score(20, &score(0.9, 20, true)), None);
    let mut other = e.clone();
    other.quality = 0.99;
    assert!(matches!(
        m.commit(21, &other),
        Err(MachineError::NothingToCommit { index: 0 })
    ));
    let (next, _) = move_to(Some(m.commit(22, &e).unwrap()));
    assert_eq!(next, seq + 1);
    assert_eq!(m.optimizer().observations().len(), 1);
    assert!(m.commit(23, &e).is_err(), "a record is committed once");
}

#[test]
fn a_settle_timeout_is_retried_once_then_the_scan_aborts_with_hold() {
    let mut m = machine(5);
    let (seq, pose) = move_to(m.start(0));
    assert_eq!(m.on_tick(TIMING.settle_timeout_ns), None, "not yet");
    let (retry, retry_pose) = move_to(m.on_tick(TIMING.settle_timeout_ns + 1));
    assert_eq!(
        (retry, retry_pose),
        (seq + 1, pose),
        "same pose, new sequence number"
    );
    assert!(
        m.status().reason.contains("retrying"),
        "{}",
        m.status().reason
    );
    // A late echo of the first try does not count.
    assert_eq!(m.on_state(10_002, &state(10_002, seq, true)), None);
    let t = 2 * TIMING.settle_timeout_ns + 2;
    match m.on_tick(t) {
        Some(Action::Hold { reason }) => {
            assert!(
                reason.contains("not settled") && reason.contains("twice"),
                "{reason}"
            );
        }
        other => panic!("expected Hold, got {other:?}"),
    }
    let s = m.status();
    assert_eq!(s.state, ScanState::Aborted);
    assert!(s.reason.starts_with("aborted, holding"), "{}", s.reason);
    assert_eq!(
        m.on_tick(t + 1_000_000),
        None,
        "an aborted scan does nothing more"
    );
}

#[test]
fn a_score_timeout_is_retried_then_aborts_and_a_success_on_retry_goes_on() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    m.on_state(100, &state(100, seq, true));
    m.on_score(101, &score(0.5, 101, true));
    let (retry, _) = move_to(m.on_tick(100 + TIMING.score_timeout_ns + 1));
    assert!(
        m.status().reason.contains("1 of 3 settled scores"),
        "{}",
        m.status().reason
    );
    // The retry succeeds: one observation, from the retry's scores only.
    let e = evaluate(&mut m, 6_000, retry, 0.8);
    assert_eq!((e.target_seq, e.scores.clone()), (retry, vec![0.8; 3]));
    let (next, _) = move_to(Some(m.commit(6_010, &e).unwrap()));
    // The next evaluation has a retry of its own, and fails twice.
    m.on_state(6_020, &state(6_020, next, true));
    move_to(m.on_tick(6_020 + TIMING.score_timeout_ns + 1));
    let t = 6_020 + TIMING.score_timeout_ns + 1;
    m.on_state(t + 1, &state(t + 1, next + 1, true));
    assert!(matches!(
        m.on_tick(t + 1 + TIMING.score_timeout_ns + 1),
        Some(Action::Hold { .. })
    ));
    assert_eq!(m.status().state, ScanState::Aborted);
    assert_eq!(m.status().iteration, 1);
}

#[test]
fn a_controller_fault_estop_or_disable_aborts_at_once_with_hold() {
    let cases = [
        (ControlMode::Faulted, 1, "ForceTrip"),
        (ControlMode::EStopped, 1 << 4, "EStop"),
        (ControlMode::Disabled, 0, "Disabled"),
        (ControlMode::Enabled, 1 << 17, "DriveFault"),
    ];
    for (mode, fault_bits, needle) in cases {
        let mut m = machine(5);
        let (seq, _) = move_to(m.start(0));
        let s = StateSample {
            mode,
            fault_bits,
            ..state(5, seq, false)
        };
        match m.on_state(5, &s) {
            Some(Action::Hold { reason }) => assert!(reason.contains(needle), "{reason}"),
            other => panic!("{mode:?}: expected Hold, got {other:?}"),
        }
        assert_eq!(m.status().state, ScanState::Aborted);
    }
}

#[test]
fn another_target_taking_over_while_scoring_aborts_without_holding_it() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    m.on_state(10, &state(10, seq, true));
    // No Hold: it would stop the other client's move halfway.
    match m.on_state(11, &state(11, 7, false)) {
        Some(Action::Yield { reason }) => assert!(reason.contains("target 7"), "{reason}"),
        other => panic!("expected Yield, got {other:?}"),
    }
    assert_eq!(m.status().state, ScanState::Aborted);
}

#[test]
fn another_target_taking_over_while_moving_yields_instead_of_pulling_the_probe_back() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    // A state from before the controller took the scan's target shows the previous one: wait.
    assert_eq!(m.on_state(5, &state(5, 7, false)), None);
    assert_eq!(m.status().state, ScanState::Running);
    m.on_state(8, &state(8, seq, false));
    // An operator's goto on the way: no Hold (it would stop that move halfway), and no retry
    // at the settle timeout (its new target would pull the probe back).
    match m.on_state(11, &state(11, 9, false)) {
        Some(Action::Yield { reason }) => assert!(reason.contains("target 9"), "{reason}"),
        other => panic!("expected Yield, got {other:?}"),
    }
    assert_eq!(m.status().state, ScanState::Aborted);
    assert_eq!(m.on_tick(TIMING.settle_timeout_ns * 3), None);
}

#[test]
fn a_hold_or_a_retract_from_an_operator_ends_the_scan_instead_of_a_retry_moving_the_probe_again() {
    for (lifted_off, held, said) in [(true, false, "lifted off"), (false, true, "held")] {
        for scoring in [false, true] {
            let mut m = machine(5);
            let (seq, _) = move_to(m.start(0));
            m.on_state(8, &state(8, seq, scoring));
            let off = StateSample {
                lifted_off,
                held,
                ..state(11, seq, false)
            };
            match m.on_state(11, &off) {
                Some(Action::Yield { reason }) => assert!(reason.contains(said), "{reason}"),
                other => panic!("expected Yield ({said}, scoring {scoring}), got {other:?}"),
            }
            assert_eq!(m.status().state, ScanState::Aborted);
            // No retry: after a retract its target would bring the probe down again.
            assert_eq!(m.on_tick(TIMING.settle_timeout_ns * 3), None);
        }
    }
}

#[test]
fn a_retract_or_hold_that_came_as_the_next_target_was_refused_ends_the_scan_with_no_retry() {
    for (lifted_off, held) in [(true, false), (false, true)] {
        let mut m = machine(5);
        let (seq, _) = move_to(m.start(0));
        let e = evaluate(&mut m, 100, seq, 0.4);
        let (next, _) = move_to(Some(m.commit(110, &e).unwrap()));
        // The controller refused `next` (a Retract or Hold asked in the same tick, or `next`
        // too old): it still shows `seq`, lifted off or held.
        let off = StateSample {
            lifted_off,
            held,
            ..state(120, seq, false)
        };
        match m.on_state(120, &off) {
            Some(Action::Yield { .. }) => {}
            other => panic!("expected Yield, not a wait for a retry of {next}: {other:?}"),
        }
        assert_eq!(m.status().state, ScanState::Aborted);
        assert_eq!(m.on_tick(110 + TIMING.settle_timeout_ns * 3), None);
    }
}

#[test]
fn a_hold_while_an_evaluation_is_logged_stops_the_scan_before_its_next_target() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    let e = evaluate(&mut m, 100, seq, 0.4);
    // Recording: the driver fsyncs the log, and a Hold arrives meanwhile.
    let held = StateSample {
        held: true,
        ..state(105, seq, true)
    };
    assert_eq!(m.on_state(105, &held), None);
    // The observation counts; the next target, which would resume the held probe, is not sent.
    match m.commit(110, &e) {
        Ok(Action::Yield { reason }) => assert!(reason.contains("held"), "{reason}"),
        other => panic!("expected Yield, got {other:?}"),
    }
    assert_eq!(m.optimizer().observations().len(), 1);
    assert_eq!(m.status().state, ScanState::Aborted);
}

#[test]
fn a_hold_before_the_final_target_was_taken_ends_the_scan_done() {
    let mut m = machine(1);
    let (seq, _) = move_to(m.start(0));
    let e = evaluate(&mut m, 100, seq, 0.6);
    let Action::Finish { .. } = m.commit(110, &e).unwrap() else {
        panic!("expected Finish");
    };
    // Held before the controller showed the final target (e.g. it was refused).
    let held = StateSample {
        held: true,
        ..state(120, seq, false)
    };
    assert_eq!(m.on_state(120, &held), None);
    assert_eq!(m.on_tick(110 + TIMING.settle_timeout_ns * 3), None);
    let status = m.status();
    assert_eq!(status.state, ScanState::Done);
    assert!(status.reason.contains("held"), "{}", status.reason);
}

#[test]
fn a_retract_before_the_controller_took_the_first_target_ends_the_scan_with_no_retry() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    // In contact on an earlier client's target 7; the scan's first target was refused.
    assert_eq!(m.on_state(5, &state(5, 7, true)), None);
    let lifting = StateSample {
        lifted_off: true,
        ..state(8, 7, false)
    };
    match m.on_state(8, &lifting) {
        Some(Action::Yield { reason }) => assert!(reason.contains("lifted off"), "{reason}"),
        other => panic!("expected Yield, not a wait for a retry of {seq}: {other:?}"),
    }
    assert_eq!(m.on_tick(TIMING.settle_timeout_ns * 3), None);
}

#[test]
fn a_scan_started_in_the_air_is_not_taken_for_a_retracted_one() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    let idle = |t, target_seq| StateSample {
        lifted_off: true,
        ..state(t, target_seq, false)
    };
    assert_eq!(m.on_state(5, &idle(5, 0)), None);
    // The tick that took the target may still show Idle (an input-rejected tick).
    assert_eq!(m.on_state(6, &idle(6, seq)), None);
    assert_eq!(m.on_state(7, &state(7, seq, false)), None);
    let e = evaluate(&mut m, 100, seq, 0.4);
    assert!(matches!(m.commit(110, &e), Ok(Action::MoveTo { .. })));
    assert_eq!(m.status().state, ScanState::Running);
}

#[test]
fn a_target_already_sent_when_the_operator_held_the_probe_is_answered_with_a_hold() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    let e = evaluate(&mut m, 100, seq, 0.4);
    let (next, _) = move_to(Some(m.commit(110, &e).unwrap()));
    // The operator's Hold shows before `next` reached the controller.
    let held = StateSample {
        held: true,
        ..state(115, seq, true)
    };
    assert!(matches!(m.on_state(115, &held), Some(Action::Yield { .. })));
    // `next` was already on its way: taken, it resumed the probe. The scan stops it again.
    match m.on_state(120, &state(120, next, false)) {
        Some(Action::Hold { reason }) => assert!(reason.contains("already sent"), "{reason}"),
        other => panic!("expected Hold, got {other:?}"),
    }
    assert_eq!(m.on_state(125, &state(125, next, false)), None, "once");
    assert_eq!(m.status().state, ScanState::Aborted);
}

#[test]
fn a_scan_target_that_arrives_after_an_operators_goto_is_stopped_with_a_hold() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    let e = evaluate(&mut m, 100, seq, 0.4);
    let (next, _) = move_to(Some(m.commit(110, &e).unwrap()));
    // The operator's goto (target 9) reached the controller before `next`, already sent.
    assert!(matches!(
        m.on_state(115, &state(115, 9, false)),
        Some(Action::Yield { .. })
    ));
    assert_eq!(m.on_state(118, &state(118, 9, false)), None);
    // `next` replaced the operator's target: the scan stops the probe there.
    assert!(matches!(
        m.on_state(120, &state(120, next, false)),
        Some(Action::Hold { .. })
    ));
}

#[test]
fn a_scan_started_while_a_retract_ends_retries_in_the_air_instead_of_blaming_the_operator() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    let lifted = |t, target_seq| StateSample {
        lifted_off: true,
        ..state(t, target_seq, false)
    };
    // Still retracting when the scan started; the controller took the target during it, and
    // the retract ended in the air (phase Idle) without an approach.
    assert_eq!(m.on_state(5, &lifted(5, 7)), None);
    assert_eq!(m.on_state(6, &lifted(6, seq)), None);
    assert_eq!(m.on_state(900, &lifted(900, seq)), None);
    assert_eq!(m.status().state, ScanState::Running);
    // The retry from the air starts the approach.
    let (retry, _) = move_to(m.on_tick(TIMING.settle_timeout_ns + 1));
    assert_ne!(retry, seq);
}

#[test]
fn another_clients_target_or_a_hand_before_the_first_target_was_taken_ends_the_scan() {
    for (target_seq, hand_guided, said) in [(9, false, "target 9"), (7, true, "hand-guiding")] {
        let mut m = machine(5);
        let (seq, _) = move_to(m.start(0));
        assert_eq!(m.on_state(5, &state(5, 7, true)), None);
        let other = StateSample {
            hand_guided,
            ..state(8, if hand_guided { 0 } else { target_seq }, false)
        };
        match m.on_state(8, &other) {
            Some(Action::Yield { reason }) => assert!(reason.contains(said), "{reason}"),
            other => panic!("expected Yield, not a retry of {seq}: {other:?}"),
        }
    }
}

#[test]
fn a_held_state_from_before_the_scans_target_was_taken_is_no_reason_to_stop() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    // The previous scan's abort held the probe; the new target ends that hold.
    let before = StateSample {
        held: true,
        ..state(5, seq - 1, false)
    };
    assert_eq!(m.on_state(5, &before), None);
    assert_eq!(m.on_state(8, &state(8, seq, false)), None);
    assert_eq!(m.status().state, ScanState::Running);
}

#[test]
fn another_target_on_the_way_to_the_returned_pose_ends_the_scan_done() {
    let mut m = machine(1);
    let (seq, _) = move_to(m.start(0));
    let e = evaluate(&mut m, 100, seq, 0.6);
    let Action::Finish { seq, .. } = m.commit(110, &e).unwrap() else {
        panic!("expected Finish");
    };
    m.on_state(120, &state(120, seq, false));
    assert_eq!(m.on_state(130, &state(130, seq + 50, false)), None);
    let status = m.status();
    assert_eq!(status.state, ScanState::Done);
    assert!(
        status
            .reason
            .contains(&format!("target {} of another client", seq + 50)),
        "{}",
        status.reason
    );
    assert_eq!(m.on_tick(TIMING.settle_timeout_ns * 3), None);
}

#[test]
fn an_operator_hand_guiding_from_the_scans_target_aborts_it_without_a_hold() {
    for settled_first in [false, true] {
        let mut m = machine(5);
        let (seq, _) = move_to(m.start(0));
        // A state from before the controller took the target still shows the guiding (the
        // controller numbers a hand-guided target 0): no abort.
        let before = StateSample {
            hand_guided: true,
            ..state(5, 0, false)
        };
        assert_eq!(m.on_state(5, &before), None);
        if settled_first {
            m.on_state(10, &state(10, seq, true));
        }
        if !settled_first {
            m.on_state(8, &state(8, seq, false));
        }
        // The controller renumbers a hand-guided target 0.
        let guided = StateSample {
            hand_guided: true,
            ..state(11, 0, false)
        };
        match m.on_state(11, &guided) {
            Some(Action::Yield { reason }) => assert!(reason.contains("hand-guiding"), "{reason}"),
            other => panic!("expected Yield, got {other:?}"),
        }
        assert_eq!(m.status().state, ScanState::Aborted);
    }
}

#[test]
fn a_timeout_while_hand_guided_yields_instead_of_retrying() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    // The controller never showed the target (refused, or its echo missed): guided all along.
    let guided = StateSample {
        hand_guided: true,
        ..state(5, 0, false)
    };
    assert_eq!(m.on_state(5, &guided), None);
    match m.on_tick(TIMING.settle_timeout_ns + 1) {
        Some(Action::Yield { reason }) => assert!(reason.contains("hand-guiding"), "{reason}"),
        other => panic!("expected Yield, not a retry to {seq}'s pose: {other:?}"),
    }
    assert_eq!(m.status().state, ScanState::Aborted);
}

#[test]
fn hand_guiding_on_the_way_to_the_returned_pose_ends_the_scan_done() {
    for taken_first in [false, true] {
        let mut m = machine(2);
        let mut a = m.start(0);
        let mut t = 0;
        for q in [0.3, 0.7] {
            let (seq, _) = move_to(a);
            t += 100;
            let e = evaluate(&mut m, t, seq, q);
            a = Some(m.commit(t + 10, &e).unwrap());
        }
        let Some(Action::Finish { seq, .. }) = a else {
            panic!("expected Finish, got {a:?}");
        };
        if taken_first {
            assert_eq!(m.on_state(t + 20, &state(t + 20, seq, false)), None);
            assert_eq!(m.status().state, ScanState::Running);
        }
        // Guiding shown before the final target was taken is guiding all the same (it began
        // while the last evaluation was logged): the scan is over either way.
        let guided = StateSample {
            hand_guided: true,
            ..state(t + 40, 0, false)
        };
        assert_eq!(m.on_state(t + 40, &guided), None, "no Hold, no Yield");
        let status = m.status();
        assert_eq!(status.state, ScanState::Done);
        assert!(status.reason.contains("by hand"), "{}", status.reason);
        assert_eq!(m.on_tick(t + TIMING.settle_timeout_ns * 3), None);
    }
}

#[test]
fn stops_at_the_budget_moves_to_the_best_pose_and_is_done_once_settled_there() {
    let mut m = machine(3);
    let mut a = m.start(0);
    let mut t = 0;
    let qs = [0.2, 0.8, 0.5];
    for q in qs {
        let (seq, _) = move_to(a);
        t += 100;
        let e = evaluate(&mut m, t, seq, q);
        a = Some(m.commit(t + 10, &e).unwrap());
    }
    let best = m.optimizer().best().unwrap();
    assert_eq!(best.quality, 0.8);
    let Some(Action::Finish {
        termination,
        seq,
        pose,
    }) = a
    else {
        panic!("expected Finish, got {a:?}");
    };
    assert_eq!(termination, Termination::MaxEvaluations { evaluations: 3 });
    assert_eq!(pose, best.pose);
    assert_eq!(
        m.status().state,
        ScanState::Running,
        "still moving to the best pose"
    );
    assert_eq!(m.on_state(t + 20, &state(t + 20, seq, true)), None);
    let s = m.status();
    assert_eq!((s.state, s.iteration), (ScanState::Done, 3));
    assert_eq!(s.current_target, Some(best.pose));
    assert!(
        s.reason.contains("budget of 3 evaluations used"),
        "{}",
        s.reason
    );
    assert!(
        s.reason
            .contains("holding the returned (best-observed) pose"),
        "{}",
        s.reason
    );
    assert_eq!(m.termination(), Some(termination));
}

#[test]
fn stops_when_the_quality_threshold_is_reached() {
    let mut m = ScanMachine::new(optimizer(10, Some(0.85)), TIMING, 1);
    let (seq, _) = move_to(m.start(0));
    let e = evaluate(&mut m, 10, seq, 0.9);
    match m.commit(20, &e).unwrap() {
        Action::Finish { termination, .. } => {
            assert_eq!(termination, Termination::QualityReached { quality: 0.9 });
        }
        other => panic!("expected Finish, got {other:?}"),
    }
}

#[test]
fn a_failed_final_move_is_retried_then_aborts_with_hold() {
    let mut m = ScanMachine::new(optimizer(1, None), TIMING, 1);
    let (seq, _) = move_to(m.start(0));
    let e = evaluate(&mut m, 10, seq, 0.4);
    assert!(matches!(m.commit(20, &e).unwrap(), Action::Finish { .. }));
    move_to(m.on_tick(20 + TIMING.settle_timeout_ns + 1));
    match m.on_tick(20 + 2 * TIMING.settle_timeout_ns + 3) {
        Some(Action::Hold { reason }) => assert!(reason.contains("final move"), "{reason}"),
        other => panic!("expected Hold, got {other:?}"),
    }
}

#[test]
fn a_user_stop_aborts_with_hold() {
    let mut m = machine(5);
    move_to(m.start(0));
    assert_eq!(
        m.stop("stopped by user; holding"),
        Action::Hold {
            reason: "stopped by user; holding".to_string()
        }
    );
    assert!(!m.is_active() && m.is_finished());
}

#[test]
fn a_fault_while_recording_stops_the_scan_at_the_commit_instead_of_moving() {
    let mut m = machine(5);
    let (seq, _) = move_to(m.start(0));
    let e = evaluate(&mut m, 10, seq, 0.4);
    let faulted = StateSample {
        mode: ControlMode::Faulted,
        fault_bits: 1,
        ..state(20, seq, false)
    };
    assert_eq!(m.on_state(20, &faulted), None, "the evaluation is complete");
    match m.commit(21, &e).unwrap() {
        Action::Hold { reason } => assert!(reason.contains("ForceTrip"), "{reason}"),
        other => panic!("expected Hold, got {other:?}"),
    }
    assert_eq!(
        m.optimizer().observations().len(),
        1,
        "the observation is kept"
    );
}

#[test]
fn a_scan_started_on_a_disabled_controller_publishes_no_target() {
    let mut m = machine(5);
    let disabled = StateSample {
        mode: ControlMode::Disabled,
        ..state(1, 0, false)
    };
    assert_eq!(m.on_state(1, &disabled), None);
    assert!(matches!(m.start(2), Some(Action::Hold { .. })));
    assert_eq!(m.status().state, ScanState::Aborted);
}
