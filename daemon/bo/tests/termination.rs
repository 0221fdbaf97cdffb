//! The scan stops at N_max, at the diagnosis threshold, and on negligible EI; bad inputs are
//! rejected.

mod common;

use common::*;
use sono_bo::{
    BoConfig, BoError, FirstPose, Optimizer, Pose, Prior, SearchSpace, Step, Termination,
};

fn config() -> BoConfig {
    BoConfig::paper(SearchSpace::xy_at_force(SearchSpace::paper_region(), 14.0).unwrap())
}

#[test]
fn stops_after_max_evaluations() {
    let mut c = config();
    c.max_evaluations = 4;
    c.ei_tolerance = 0.0;
    let mut bo = Optimizer::new(c, Prior::Zero).unwrap();
    let bump = random_bump(0);
    let acquired = run_scan(&mut bo, |p| bump.quality_xy(p));
    assert_eq!(acquired.len(), 4);
    assert_eq!(
        bo.step(),
        Step::Stop(Termination::MaxEvaluations { evaluations: 4 })
    );
}

#[test]
fn stops_once_the_diagnosis_threshold_is_reached() {
    let mut c = config();
    c.quality_threshold = Some(0.5);
    let mut bo = Optimizer::new(c, Prior::Zero).unwrap();
    bo.observe(Pose::new(0.07, 0.07, 14.0), 0.6).unwrap();
    assert_eq!(
        bo.step(),
        Step::Stop(Termination::QualityReached { quality: 0.6 })
    );
}

#[test]
fn stops_when_no_improvement_is_expected() {
    let mut c = config();
    c.ei_tolerance = 1e-3;
    c.hyper = sono_bo::HyperMode::Fixed(sono_bo::Hyperparameters::isotropic(1e-4, 0.3, 1e-6));
    let mut bo = Optimizer::new(c, Prior::Zero).unwrap();
    bo.observe(Pose::new(0.07, 0.07, 14.0), 0.9).unwrap();
    assert!(matches!(
        bo.step(),
        Step::Stop(Termination::NegligibleImprovement { .. })
    ));
}

#[test]
fn rejects_non_finite_qualities_and_poses_far_outside_the_box() {
    let mut bo = Optimizer::new(config(), Prior::Zero).unwrap();
    assert!(matches!(
        bo.observe(Pose::new(0.07, 0.07, 14.0), f64::NAN),
        Err(BoError::NonFiniteQuality { .. })
    ));
    assert!(matches!(
        bo.observe(Pose::new(0.5, 0.07, 14.0), 0.3),
        Err(BoError::PoseOutsideSpace { .. })
    ));
    assert!(bo.observations().is_empty());
}

#[test]
fn duplicate_observations_keep_the_model_usable() {
    let mut bo = Optimizer::new(config(), Prior::Zero).unwrap();
    for q in [0.4, 0.41, 0.39, 0.4, 0.4, 0.42] {
        bo.observe(Pose::new(0.05, 0.05, 14.0), q).unwrap();
    }
    let s = bo.suggest();
    assert!(s.pose.x_m.is_finite() && s.expected_improvement >= 0.0);
    let (m, sd) = bo.predict(&Pose::new(0.05, 0.05, 14.0));
    assert!((m - 0.403).abs() < 0.02 && sd < 0.1, "mean {m} sd {sd}");
}

#[test]
fn the_first_expert_suggestion_is_the_demonstrated_optimum() {
    let bump = random_bump(2);
    let prior = expert_prior(bump.region, &demonstrations(&bump, 2));
    let c = BoConfig::paper(SearchSpace::xyf(bump.region).unwrap());
    let bo = Optimizer::new(c, prior).unwrap();
    let s = bo.suggest();
    assert!(
        bump.quality(&s.pose) > 0.9,
        "{:?} vs centre {:?}",
        s.pose,
        bump.centre
    );
}

#[test]
fn the_first_zero_prior_probe_is_the_centre_or_drawn_from_the_seed() {
    let space = SearchSpace::xyf(SearchSpace::paper_region()).unwrap();
    let first = |first_pose, seed| {
        let mut c = BoConfig::paper(space);
        c.first_pose = first_pose;
        c.seed = seed;
        Optimizer::new(c, Prior::Zero).unwrap().suggest().pose
    };
    let centre = first(FirstPose::Centre, 3);
    assert_eq!(centre, first(FirstPose::Centre, 4));
    assert!((centre.x_m - 0.075).abs() < 1e-12 && (centre.y_m - 0.075).abs() < 1e-12);
    assert!((centre.force_n - 14.0).abs() < 1e-12, "{centre:?}");
    let drawn: Vec<Pose> = (0..20).map(|s| first(FirstPose::Random, s)).collect();
    assert_eq!(
        drawn[7],
        first(FirstPose::Random, 7),
        "the same seed draws the same pose"
    );
    for p in &drawn {
        assert!(
            (0.0..=0.15).contains(&p.x_m) && (0.0..=0.15).contains(&p.y_m),
            "{p:?}"
        );
        assert!((8.0..=20.0).contains(&p.force_n), "{p:?}");
    }
    // Spread over the box, not stuck at one place.
    let far = drawn
        .iter()
        .filter(|p| (p.x_m - 0.075).hypot(p.y_m - 0.075) > 0.03)
        .count();
    assert!(far >= 5, "{drawn:?}");
}
