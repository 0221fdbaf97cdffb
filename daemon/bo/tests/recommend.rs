//! The final exploitation phase and the recommended pose of a finished scan.

use sono_bo::{
    BoConfig, Exploit, FirstPose, HyperMode, Hyperparameters, Optimizer, Pose, Prior, Recommend,
    SearchSpace,
};

fn space() -> SearchSpace {
    SearchSpace::xy_at_force(SearchSpace::paper_region(), 14.0).unwrap()
}

/// A smooth bump peaking at 0.9 at (0.07, 0.08).
fn bump(x: f64, y: f64) -> f64 {
    0.9 * (-((x - 0.07).powi(2) + (y - 0.08).powi(2)) / (2.0 * 0.02f64.powi(2))).exp()
}

#[test]
fn the_exploitation_phase_uses_its_margin_for_the_last_evaluations_only() {
    let mut c = BoConfig::paper(space());
    c.max_evaluations = 50;
    c.exploit = Exploit {
        evaluations: 20,
        xi: 0.0,
    };
    assert_eq!(c.xi_after(0), 0.1);
    assert_eq!(c.xi_after(29), 0.1);
    assert_eq!(c.xi_after(30), 0.0);
    assert_eq!(c.xi_after(49), 0.0);
    // Never more than half the budget.
    c.max_evaluations = 10;
    assert_eq!(c.xi_after(4), 0.1);
    assert_eq!(c.xi_after(5), 0.0);
    // The paper's loop.
    assert_eq!(BoConfig::paper(space()).xi_after(49), 0.1);
    c.exploit.xi = f64::NAN;
    assert!(c.validate().is_err());
}

#[test]
fn one_over_scored_frame_wins_best_observed_but_not_the_posterior_maximum() {
    let mut c = BoConfig::paper(space());
    c.hyper = HyperMode::Fixed(Hyperparameters::isotropic(0.1, 0.15, 0.01));
    let mut observations = Vec::new();
    for i in 0..6 {
        for j in 0..6 {
            let (x, y) = (0.0125 + 0.025 * i as f64, 0.0125 + 0.025 * j as f64);
            observations.push((x, y, bump(x, y)));
        }
    }
    // An outlier: the scorer overrated one frame at a poor pose, among poor neighbours.
    observations.push((0.02, 0.02, 0.95));
    for rule in [
        Recommend::BestObserved,
        Recommend::PosteriorMax,
        Recommend::ObservedPosteriorMax,
    ] {
        c.recommend = rule;
        let mut bo = Optimizer::new(c, Prior::Zero).unwrap();
        for &(x, y, q) in &observations {
            bo.observe(Pose::new(x, y, 14.0), q).unwrap();
        }
        let r = bo.recommendation().unwrap();
        assert_eq!(r.rule, rule);
        let off_peak = (r.pose.x_m - 0.07).hypot(r.pose.y_m - 0.08);
        match rule {
            Recommend::BestObserved => {
                assert_eq!((r.pose.x_m, r.pose.y_m), (0.02, 0.02));
            }
            Recommend::PosteriorMax => {
                assert!(off_peak < 0.01, "{r:?}: {off_peak} m from the peak");
                let (at_outlier, _) = bo.predict(&Pose::new(0.02, 0.02, 14.0));
                assert!(r.mean > at_outlier, "{r:?} vs {at_outlier}");
                assert_eq!(r.pose.force_n, 14.0);
            }
            Recommend::ObservedPosteriorMax => {
                assert!(
                    observations
                        .iter()
                        .any(|&(x, y, _)| (x, y) == (r.pose.x_m, r.pose.y_m)),
                    "{r:?} is not a probed pose"
                );
                assert!(off_peak < 0.015, "{r:?}: {off_peak} m from the peak");
            }
            Recommend::PlateauCentre | Recommend::PlateauForcePeak => {
                unreachable!("not in this list")
            }
        }
    }
}

#[test]
fn no_recommendation_before_the_first_observation() {
    let bo = Optimizer::new(BoConfig::ours(space()), Prior::Zero).unwrap();
    assert!(bo.recommendation().is_none());
}

#[test]
fn configs_logged_before_these_fields_existed_still_load_as_the_paper_loop() {
    let c = BoConfig::ours(space());
    let mut v = serde_json::to_value(c).unwrap();
    let map = v.as_object_mut().unwrap();
    map.remove("exploit");
    map.remove("recommend");
    map.remove("first_pose");
    // The kernel's ARD switch and per-axis length scales are newer still.
    let fit = map["hyper"]["fit"].as_object_mut().unwrap();
    assert_eq!(fit.remove("ard"), Some(serde_json::Value::Bool(true)));
    assert!(
        fit["initial"].get("ard").is_none(),
        "isotropic start values omit ard"
    );
    let old: BoConfig = serde_json::from_value(v).unwrap();
    assert_eq!(old.exploit, Exploit::default());
    assert_eq!(old.recommend, Recommend::BestObserved);
    assert_eq!(old.first_pose, FirstPose::Centre);
    assert!(matches!(old.hyper, HyperMode::Fit { ard: false, .. }));
    let ours = serde_json::to_value(c).unwrap();
    assert_eq!(ours["recommend"], "plateau-force-peak");
}

#[test]
fn the_plateau_centre_finds_the_middle_of_a_saturated_top() {
    // A scorer that saturates: every pose within ~2.4 cm of (0.07, 0.08) scores about 1, with a
    // tilt across the top (like a network that scores one side of its top class a little
    // higher). The centre of the plateau stays at the middle of the saturated region. (On
    // this smooth synthetic top the argmax stays near too; on the phantoms' scans, where the
    // scores scatter, the plateau centre returned far better poses: RESULTS.md.)
    let saturated = |x: f64, y: f64| {
        let q = (1.6 * bump(x, y) / 0.9).min(1.0);
        q - 0.08 * (q - 0.6).max(0.0) / 0.4 * (0.07 - x) / 0.024
    };
    let mut c = BoConfig::paper(space());
    c.hyper = HyperMode::Fixed(Hyperparameters::isotropic(0.1, 0.15, 0.001));
    c.recommend = Recommend::PlateauCentre;
    let mut bo = Optimizer::new(c, Prior::Zero).unwrap();
    for i in 0..8 {
        for j in 0..8 {
            let (x, y) = (0.01 + 0.018 * i as f64, 0.01 + 0.018 * j as f64);
            bo.observe(Pose::new(x, y, 14.0), saturated(x, y)).unwrap();
        }
    }
    let r = bo.recommendation().unwrap();
    let off = (r.pose.x_m - 0.07).hypot(r.pose.y_m - 0.08);
    assert!(off < 0.006, "{r:?}: {off} m from the plateau's centre");
    assert!(r.mean > 0.9, "{r:?}");
    assert_eq!(r.rule.as_str(), "plateau-centre");
}

#[test]
fn the_force_peak_takes_the_lean_out_of_the_plateau_centre_on_an_uneven_force_curve() {
    // A smooth force curve that peaks at 14 N and falls faster below it than above (as on the
    // phantoms, where a compressed bladder degrades slowly): u e^(1 - u), u = (f - 8) / 6.
    // The plateau's force centroid leans above 14 N (a little on this clean curve; 0.3-0.6 N
    // on the scans' noisy posterior means, RESULTS.md); the force where the mean peaks at the
    // plateau centre's x, y does not.
    let force_curve = |f: f64| {
        let u = (f - 8.0) / 6.0;
        u * (1.0 - u).exp()
    };
    let space = SearchSpace::xyf(SearchSpace::paper_region()).unwrap();
    let mut c = BoConfig::paper(space);
    // One length scale per axis, as the shipped kernel fits them: long along x and y, 1.2 N
    // along force.
    c.hyper = HyperMode::Fixed(Hyperparameters {
        ard: Some([0.15, 0.15, 0.1]),
        ..Hyperparameters::isotropic(0.1, 0.15, 1e-6)
    });
    let mut recommended = Vec::new();
    for rule in [Recommend::PlateauCentre, Recommend::PlateauForcePeak] {
        c.recommend = rule;
        let mut bo = Optimizer::new(c, Prior::Zero).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let (x, y) = (0.06 + 0.01 * i as f64, 0.07 + 0.01 * j as f64);
                for k in 0..25 {
                    let f = 8.0 + 0.5 * k as f64;
                    bo.observe(Pose::new(x, y, f), bump(x, y) * force_curve(f))
                        .unwrap();
                }
            }
        }
        let r = bo.recommendation().unwrap();
        assert_eq!(r.rule, rule);
        recommended.push(r.pose);
    }
    let (centre, peak) = (recommended[0], recommended[1]);
    assert!(centre.force_n > 14.02, "the centroid leans: {centre:?}");
    assert!((peak.force_n - 14.0).abs() < 0.01, "{peak:?}");
    assert_eq!((peak.x_m, peak.y_m), (centre.x_m, centre.y_m));
    assert!(
        (peak.x_m - 0.07).abs() < 0.003 && (peak.y_m - 0.08).abs() < 0.003,
        "{peak:?}"
    );
}
