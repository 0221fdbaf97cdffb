//! The expert prior: the prior map follows the demonstrations, and the MAP estimate of theta
//! recovers a known shift and scale from observations of a shifted, scaled copy of the prior.

mod common;

use common::*;
use sono_bo::{BoConfig, ExpertPrior, Optimizer, Pose, Prior, SearchSpace, Theta};

fn bump_at(x: f64, y: f64, f: f64) -> Bump {
    Bump {
        region: SearchSpace::paper_region(),
        centre: Pose::new(x, y, f),
        width: 0.2,
        peak: 0.9,
    }
}

fn fitted(bump: &Bump) -> ExpertPrior {
    let demos = demonstrations(bump, 1);
    ExpertPrior::fit(bump.region, &demos, theta_prior(), &prior_hyper(), 3).unwrap()
}

/// The peak of the prior mean over a fine grid at the bump's force.
fn prior_peak(p: &ExpertPrior, force_n: f64) -> Pose {
    let mut best = (f64::MIN, Pose::new(0.0, 0.0, force_n));
    for i in 0..=60 {
        for j in 0..=60 {
            let pose = Pose::new(0.15 * i as f64 / 60.0, 0.15 * j as f64 / 60.0, force_n);
            let m = p.mean(&pose, &Theta::IDENTITY);
            if m > best.0 {
                best = (m, pose);
            }
        }
    }
    best.1
}

#[test]
fn the_prior_map_peaks_where_the_expert_demonstrated_and_moves_with_the_demonstrations() {
    let a = fitted(&bump_at(0.05, 0.06, 14.0));
    let b = fitted(&bump_at(0.10, 0.09, 14.0));
    let pa = prior_peak(&a, 14.0);
    let pb = prior_peak(&b, 14.0);
    assert!((pa.x_m - 0.05).hypot(pa.y_m - 0.06) < 0.01, "peak a {pa:?}");
    assert!((pb.x_m - 0.10).hypot(pb.y_m - 0.09) < 0.01, "peak b {pb:?}");
    // The prior is high at the demonstrations and low far from them.
    assert!(a.mean(&Pose::new(0.05, 0.06, 14.0), &Theta::IDENTITY) > 0.7);
    assert!(a.mean(&Pose::new(0.14, 0.14, 14.0), &Theta::IDENTITY) < 0.1);
}

#[test]
fn theta_shifts_and_scales_the_prior_map() {
    let p = fitted(&bump_at(0.05, 0.06, 14.0));
    let t = Theta {
        dx_m: 0.02,
        dy_m: -0.01,
        df_n: 1.0,
        scale: 1.2,
    };
    let at = Pose::new(0.07, 0.05, 15.0);
    let want = 1.2 * p.mean(&Pose::new(0.05, 0.06, 14.0), &Theta::IDENTITY);
    assert!((p.mean(&at, &t) - want).abs() < 1e-12);
}

#[test]
fn map_estimate_recovers_a_known_theta_from_synthetic_observations() {
    let demo_bump = bump_at(0.06, 0.07, 13.0);
    let prior = fitted(&demo_bump);
    let truth = Theta {
        dx_m: 0.015,
        dy_m: -0.012,
        df_n: 1.5,
        scale: 1.1,
    };
    // Observations of q(p) = s * mu(p - d): the shifted, scaled prior itself.
    let space = SearchSpace::xyf(demo_bump.region).unwrap();
    let mut config = BoConfig::paper(space);
    config.seed = 11;
    let mut bo = Optimizer::new(config, Prior::Expert(Box::new(prior.clone()))).unwrap();
    let mut rng_grid = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            let f = if (i + j) % 2 == 0 { 12.5 } else { 15.5 };
            rng_grid.push(Pose::new(
                0.04 + 0.01 * i as f64,
                0.035 + 0.01 * j as f64,
                f,
            ));
        }
    }
    for pose in rng_grid {
        bo.observe(pose, prior.mean(&pose, &truth)).unwrap();
    }
    let got = bo.theta().unwrap();
    assert!((got.dx_m - truth.dx_m).abs() < 2e-3, "{got:?}");
    assert!((got.dy_m - truth.dy_m).abs() < 2e-3, "{got:?}");
    assert!((got.df_n - truth.df_n).abs() < 0.3, "{got:?}");
    assert!((got.scale - truth.scale).abs() < 0.03, "{got:?}");
}
