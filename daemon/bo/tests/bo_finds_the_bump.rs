//! End-to-end BO on smooth synthetic quality functions, for both priors and both search spaces.

mod common;

use common::*;
use sono_bo::metrics::evaluations_to_quality;
use sono_bo::{BoConfig, Optimizer, Prior, SearchSpace, Theta};

const SEEDS: u64 = 15;
const BUDGET: usize = 30;

/// Evaluations to reach `fraction` of the max, per seed, for a 2-D or 3-D scan.
fn evaluations(three_d: bool, expert: bool, fraction: f64) -> Vec<Option<usize>> {
    (0..SEEDS)
        .map(|seed| {
            let bump = random_bump(seed);
            let region = bump.region;
            let space = if three_d {
                SearchSpace::xyf(region).unwrap()
            } else {
                SearchSpace::xy_at_force(region, bump.centre.force_n).unwrap()
            };
            let mut config = BoConfig::paper(space);
            config.max_evaluations = BUDGET;
            config.ei_tolerance = 0.0;
            config.seed = seed;
            let prior = if expert {
                // The expert demonstrated on a similar subject: offset by about a centimetre and
                // a newton, and slightly less bright.
                let offset = Theta {
                    dx_m: 0.012,
                    dy_m: -0.01,
                    df_n: 1.0,
                    scale: 1.1,
                };
                expert_prior(region, &demonstrations(&demo_bump(&bump, &offset), seed))
            } else {
                Prior::Zero
            };
            let mut bo = Optimizer::new(config, prior).unwrap();
            let acquired = if three_d {
                run_scan(&mut bo, |p| bump.quality(p))
            } else {
                run_scan(&mut bo, |p| bump.quality_xy(p))
            };
            evaluations_to_quality(&acquired, fraction * bump.peak)
        })
        .collect()
}

fn median(v: &[Option<usize>]) -> usize {
    let mut s: Vec<usize> = v.iter().map(|e| e.unwrap_or(usize::MAX)).collect();
    s.sort();
    s[s.len() / 2]
}

fn hits(v: &[Option<usize>]) -> usize {
    v.iter().filter(|e| e.is_some()).count()
}

/// Every scan reaches the diagnostic 0.9 of the max; the expert prior reaches 0.95 in every scan;
/// the zero prior does in at least 80 % of them (with the paper's xi = 0.1, a zero-prior scan that
/// has found 0.94 spends its next evaluations on the box's unexplored corners, which in 3-D can
/// outlast the budget); and the expert prior needs fewer evaluations on median.
fn check(three_d: bool) {
    for expert in [false, true] {
        let to_90 = evaluations(three_d, expert, 0.9);
        assert_eq!(
            hits(&to_90),
            to_90.len(),
            "expert {expert}: 0.9 missed: {to_90:?}"
        );
    }
    let zero = evaluations(three_d, false, 0.95);
    let expert = evaluations(three_d, true, 0.95);
    eprintln!("3-D: {three_d}; to 0.95: zero prior {zero:?}; expert prior {expert:?}");
    assert_eq!(
        hits(&expert),
        expert.len(),
        "expert prior missed within {BUDGET}: {expert:?}"
    );
    assert!(
        5 * hits(&zero) >= 4 * zero.len(),
        "zero prior missed within {BUDGET}: {zero:?}"
    );
    assert!(
        median(&expert) < median(&zero),
        "zero {zero:?} vs expert {expert:?}"
    );
}

#[test]
fn bo_reaches_95_percent_of_a_2d_bump_within_30_evaluations_and_the_expert_prior_is_faster() {
    check(false);
}

#[test]
fn bo_reaches_95_percent_of_a_3d_bump_within_30_evaluations_and_the_expert_prior_is_faster() {
    check(true);
}
