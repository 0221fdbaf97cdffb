//! Validation rejects each bad case; good messages pass.

use crate::*;

const NOW: u64 = 1_000_000_000;

fn limits() -> TargetLimits {
    TargetLimits {
        x_m: [0.0, 0.15],
        y_m: [0.0, 0.15],
        force_n: [8.0, 20.0],
        max_speed_m_s: 0.05,
    }
}

fn header() -> Header {
    Header::new(1, NOW)
}

#[test]
fn accepts_a_target_inside_the_envelope() {
    assert_eq!(
        ProbeTarget::new(header(), 0.05, 0.10, 16.0).validate(&limits()),
        Ok(())
    );
}

#[test]
fn rejects_a_target_of_another_wire_version() {
    let mut target = ProbeTarget::new(header(), 0.05, 0.10, 16.0);
    target.header.wire_version = WIRE_VERSION + 1;
    assert_eq!(
        target.validate(&limits()),
        Err(ValidationError::WrongVersion {
            expected: WIRE_VERSION,
            got: WIRE_VERSION + 1
        })
    );
}

#[test]
fn rejects_nan_and_infinite_target_fields() {
    for (x, y, f) in [
        (f64::NAN, 0.1, 16.0),
        (0.1, f64::INFINITY, 16.0),
        (0.1, 0.1, f64::NAN),
    ] {
        let err = ProbeTarget::new(header(), x, y, f)
            .validate(&limits())
            .unwrap_err();
        assert!(matches!(err, ValidationError::NonFinite { .. }), "{err}");
    }
}

#[test]
fn rejects_targets_outside_the_workspace_and_force_range() {
    let cases = [
        (-0.01, 0.1, 16.0, "x_m"),
        (0.1, 0.16, 16.0, "y_m"),
        (0.1, 0.1, 25.0, "force_n"),
        (0.1, 0.1, 7.9, "force_n"),
    ];
    for (x, y, f, name) in cases {
        match ProbeTarget::new(header(), x, y, f).validate(&limits()) {
            Err(ValidationError::OutOfRange { field, .. }) => assert_eq!(field, name),
            other => panic!("{x} {y} {f}: {other:?}"),
        }
    }
}

#[test]
fn rejects_a_target_faster_or_slower_than_allowed_or_with_a_bad_orientation() {
    let mut target = ProbeTarget::new(header(), 0.05, 0.05, 16.0);
    for bad in [0.2, -0.01, 1e-300, f64::NAN] {
        target.max_speed_m_s = bad;
        assert!(
            matches!(
                target.validate(&limits()),
                Err(ValidationError::OutOfRange {
                    field: "max_speed_m_s",
                    ..
                } | ValidationError::NonFinite { .. })
            ),
            "{bad}"
        );
    }
    for good in [0.0, MIN_MOVE_SPEED_M_S, 0.01] {
        target.max_speed_m_s = good;
        assert_eq!(target.validate(&limits()), Ok(()), "{good}");
    }
    let mut target = ProbeTarget::new(header(), 0.05, 0.05, 16.0);
    target.has_orientation = 1;
    target.orientation_wxyz = [2.0, 0.0, 0.0, 0.0];
    assert!(target.validate(&limits()).is_err());
    target.has_orientation = 7;
    assert_eq!(
        target.validate(&limits()),
        Err(ValidationError::UnknownCode {
            field: "has_orientation",
            code: 7
        })
    );
}

#[test]
fn rejects_stale_and_future_messages() {
    let h = Header::new(1, NOW);
    assert_eq!(h.check_age(NOW + 5_000_000, 10_000_000), Ok(()));
    assert!(matches!(
        h.check_age(NOW + 50_000_000, 10_000_000),
        Err(ValidationError::Stale { .. })
    ));
    assert!(
        matches!(h.check_age(NOW - 50_000_000, 10_000_000), Err(ValidationError::Stale { age_ns, .. }) if age_ns < 0)
    );
}

#[test]
fn rejects_unknown_command_kinds_and_checks_goto_arguments() {
    let mut cmd = ControlCommand::new(header(), CommandKind::Enable);
    assert_eq!(cmd.validate(&limits()), Ok(CommandKind::Enable));
    cmd.kind = 99;
    assert_eq!(
        cmd.validate(&limits()),
        Err(ValidationError::UnknownCode {
            field: "kind",
            code: 99
        })
    );
    assert_eq!(
        ControlCommand::goto(header(), 0.1, 0.1, 16.0).validate(&limits()),
        Ok(CommandKind::Goto)
    );
    assert!(
        ControlCommand::goto(header(), 0.1, 0.1, f64::NAN)
            .validate(&limits())
            .is_err()
    );
    assert!(
        ControlCommand::goto(header(), 0.3, 0.1, 16.0)
            .validate(&limits())
            .is_err()
    );
}

fn frame() -> Box<UsFrame> {
    // Built on the heap field by field, as a publisher writes it into a loan.
    let mut frame: Box<core::mem::MaybeUninit<UsFrame>> = Box::new_uninit();
    let p = frame.as_mut_ptr();
    // SAFETY: every field is written before `assume_init`; `pixels` is a byte array written by
    // `write_bytes` and the rest are plain values.
    unsafe {
        core::ptr::addr_of_mut!((*p).header).write(header());
        core::ptr::addr_of_mut!((*p).width).write(256);
        core::ptr::addr_of_mut!((*p).height).write(256);
        core::ptr::addr_of_mut!((*p).source).write(FrameSource::Hil as u32);
        core::ptr::addr_of_mut!((*p).reserved).write(0);
        core::ptr::addr_of_mut!((*p).pixel_spacing_m).write([2e-4, 2e-4]);
        core::ptr::addr_of_mut!((*p).gain_db).write(0.0);
        core::ptr::addr_of_mut!((*p).state).write(RobotState::new(header()));
        core::ptr::addr_of_mut!((*p).pixels).write_bytes(0, 1);
        frame.assume_init()
    }
}

#[test]
fn accepts_a_good_frame_and_rejects_impossible_sizes() {
    let mut f = frame();
    assert_eq!(f.validate(), Ok(()));
    assert_eq!(f.image().map(<[u8]>::len), Some(256 * 256));
    for (w, h) in [
        (0, 256),
        (256, 0),
        (1025, 16),
        (16, 4096),
        (u32::MAX, u32::MAX),
    ] {
        f.width = w;
        f.height = h;
        assert!(
            matches!(
                f.validate(),
                Err(ValidationError::ImpossibleFrameSize { .. })
            ),
            "{w}x{h}"
        );
        assert_eq!(f.image(), None);
    }
}

#[test]
fn rejects_a_frame_with_bad_spacing_source_or_embedded_state() {
    let mut f = frame();
    f.pixel_spacing_m = [f64::NAN, 1e-4];
    assert!(f.validate().is_err());
    let mut f = frame();
    f.source = 42;
    assert!(f.validate().is_err());
    let mut f = frame();
    f.state.contact_force_n = f64::INFINITY;
    assert!(f.validate().is_err());
}

#[test]
fn rejects_robot_states_with_unknown_codes_or_too_many_joints() {
    let good = RobotState::new(header());
    assert_eq!(good.validate(), Ok(()));
    let mut s = good;
    s.mode = 17;
    assert!(s.validate().is_err());
    let mut s = good;
    s.settled = 2;
    assert!(s.validate().is_err());
    let mut s = good;
    s.held = 2;
    assert!(s.validate().is_err());
    let mut s = good;
    s.joint_count = 9;
    assert!(s.validate().is_err());
    let mut s = good;
    s.joint_pos_rad[3] = f64::NAN;
    assert!(s.validate().is_err());
}

fn score(q: f64, probs: [f64; 5]) -> QualityScore {
    QualityScore {
        header: header(),
        frame_seq: 1,
        frame_stamp_ns: NOW,
        q,
        probs,
        latency_ns: 1000,
        model_id: 7,
        method: QualityMethod::Learned as u32,
        settled_at_capture: 1,
        region_pos_m: [0.05, 0.05, 0.0],
        contact_force_n: 16.0,
    }
}

#[test]
fn quality_from_probabilities_is_the_expected_class_rescaled() {
    assert_eq!(QualityScore::q_from_probs(&[1.0, 0.0, 0.0, 0.0, 0.0]), 0.0);
    assert_eq!(QualityScore::q_from_probs(&[0.0, 0.0, 0.0, 0.0, 1.0]), 1.0);
    assert!((QualityScore::q_from_probs(&[0.0, 0.5, 0.5, 0.0, 0.0]) - 0.375).abs() < 1e-12);
}

#[test]
fn rejects_scores_out_of_range_or_with_probabilities_not_summing_to_one() {
    assert_eq!(score(0.5, [0.2; 5]).validate(), Ok(()));
    assert!(score(1.5, [0.2; 5]).validate().is_err());
    assert!(score(f64::NAN, [0.2; 5]).validate().is_err());
    assert!(score(0.5, [0.5; 5]).validate().is_err());
    assert!(score(0.5, [-0.2, 0.4, 0.4, 0.2, 0.2]).validate().is_err());
    let mut s = score(0.5, [0.0; 5]);
    s.method = QualityMethod::Segmentation as u32;
    assert_eq!(s.validate(), Ok(()));
}

#[test]
fn validates_scan_commands_and_status() {
    let start = ScanCommand {
        header: header(),
        kind: ScanCommandKind::Start as u32,
        prior: PriorKind::Expert as u32,
        vars: SearchVars::Xyf as u32,
        max_evals: 50,
        fixed_force_n: 0.0,
        deadline_ns: 0,
        demos_path: FixedStr::new("config/demos.csv"),
        demos_csv: FixedStr::EMPTY,
        subject: FixedStr::EMPTY,
        reserved: 0,
    };
    assert_eq!(start.validate(), Ok(ScanCommandKind::Start));
    assert!(
        ScanCommand {
            max_evals: 0,
            ..start
        }
        .validate()
        .is_err()
    );
    assert!(ScanCommand { prior: 5, ..start }.validate().is_err());
    assert!(
        ScanCommand {
            vars: SearchVars::Xy as u32,
            fixed_force_n: f64::NAN,
            ..start
        }
        .validate()
        .is_err()
    );

    let status = ScanStatus {
        header: header(),
        scan_id: 3,
        state: ScanState::Running as u32,
        iteration: 4,
        max_evals: 50,
        vars: SearchVars::Xyf as u32,
        best_q: 0.7,
        best_pose: [0.05, 0.06, 15.0],
        current_target: [0.07, 0.08, 14.0],
        reason: FixedStr::new("settling"),
        reserved: 0,
    };
    assert_eq!(status.validate(), Ok(ScanState::Running));
    assert!(
        ScanStatus {
            best_q: 2.0,
            ..status
        }
        .validate()
        .is_err()
    );
    assert!(ScanStatus { state: 9, ..status }.validate().is_err());
}

#[test]
fn fixed_str_truncates_on_char_boundaries_and_rejects_bad_bytes() {
    let s = FixedStr::<4>::new("aé€");
    assert_eq!(s.as_str(), Some("aé"));
    let mut bad = FixedStr::<4>::new("ab");
    // SAFETY: FixedStr is repr(C) { len: u32, bytes: [u8; 4] }; we corrupt it as a sender could.
    unsafe { (&mut bad as *mut FixedStr<4> as *mut u32).write(99) };
    assert_eq!(bad.as_str(), None);
}

#[test]
fn rejects_can_frames_with_extended_ids_or_long_data() {
    let good = CanWireFrame {
        header: header(),
        sender_id: 1,
        can_id: 0x181,
        dlc: 6,
        bus: 0,
        reserved: [0; 2],
        data: [0; 8],
    };
    assert_eq!(good.validate(), Ok(()));
    assert!(
        CanWireFrame {
            can_id: 0x800,
            ..good
        }
        .validate()
        .is_err()
    );
    assert!(CanWireFrame { dlc: 9, ..good }.validate().is_err());
    assert!(
        CanWireFrame {
            bus: CAN_BUSES as u8 - 1,
            ..good
        }
        .validate()
        .is_ok()
    );
    assert!(
        CanWireFrame {
            bus: CAN_BUSES as u8,
            ..good
        }
        .validate()
        .is_err()
    );
}

#[test]
fn a_batch_hands_out_only_the_frames_in_use_and_none_past_its_capacity() {
    let mut batch = CanWireBatch::new(header());
    assert_eq!(batch.frames().map(<[_]>::len), Some(0));
    batch.len = 3;
    assert_eq!(batch.frames().map(<[_]>::len), Some(3));
    batch.len = CAN_BATCH_FRAMES as u32;
    assert_eq!(batch.frames().map(<[_]>::len), Some(CAN_BATCH_FRAMES));
    batch.len = CAN_BATCH_FRAMES as u32 + 1;
    assert_eq!(batch.frames(), None);
    batch.len = u32::MAX;
    assert_eq!(batch.frames(), None);
}

#[test]
fn namespaces_are_checked_and_build_service_names() {
    let ns = Namespace::new("rig-1").unwrap();
    assert_eq!(ns.service_name(topics::STATE.name), "rig-1/state");
    assert_eq!(ns.file_prefix(), "sono_rig-1_");
    for bad in ["", "Rig", "a/b", "-x", "a b", &"x".repeat(33)] {
        assert!(Namespace::new(bad).is_err(), "{bad:?}");
    }
}

#[test]
fn wire_enums_round_trip_and_reject_unknown_codes() {
    for kind in CommandKind::ALL {
        assert_eq!(CommandKind::from_code(kind.code()), Some(*kind));
    }
    assert_eq!(ControlMode::from_code(1000), None);
    assert_eq!(RejectReason::ALL.len(), REJECT_REASONS);
}

#[test]
fn plain_data_messages_have_no_padding() {
    use core::mem::size_of;
    // Sum of field sizes == struct size means no implicit padding anywhere.
    assert_eq!(size_of::<Header>(), 4 + 4 + 8 + 8);
    assert_eq!(size_of::<LoopStats>(), 8 * 8 + 2 * 24);
    assert_eq!(
        size_of::<RobotState>(),
        24 + 6 * 4
            + (3 + 4 + 3 + 3 + 3 + 1 + 1) * 8
            + 8
            + 3 * 8
            + 2 * 8 * MAX_JOINTS
            + 4 * REJECT_REASONS
            + 5 * 4
            + 4 * 2
            + size_of::<LoopStats>()
    );
    assert_eq!(size_of::<ProbeTarget>(), 24 + 4 * 8 + 4 * 8 + 8);
    assert_eq!(size_of::<ControlCommand>(), 24 + 8 + 4 * 8);
    assert_eq!(
        size_of::<UsFrame>(),
        24 + 16 + 3 * 8 + size_of::<RobotState>() + FRAME_PIXEL_CAPACITY
    );
    assert_eq!(
        size_of::<QualityScore>(),
        24 + 8 + 8 + 8 + 5 * 8 + 8 + 8 + 4 + 4 + 3 * 8 + 8
    );
    assert_eq!(size_of::<FixedStr<128>>(), 4 + 128);
    assert_eq!(
        size_of::<ScanCommand>(),
        24 + 16 + 8 + 8 + (4 + 256) + (4 + DEMOS_CSV_BYTES) + (4 + 32) + 4
    );
    assert_eq!(
        size_of::<ScanStatus>(),
        24 + 8 + 16 + 8 + 48 + (4 + 128) + 4
    );
    assert_eq!(size_of::<CanWireFrame>(), 24 + 8 + 4 + 1 + 3 + 8);
    assert_eq!(
        size_of::<CanWireBatch>(),
        24 + 4 + 4 + CAN_BATCH_FRAMES * size_of::<CanWireFrame>()
    );
}
