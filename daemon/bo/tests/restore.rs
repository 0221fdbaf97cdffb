//! Restoring from a scan log rebuilds exactly the live scan's state.

mod common;

use common::*;
use sono_bo::{BoConfig, Optimizer, Prior, SearchSpace, Theta};

fn scan(prior: Prior, bump: &Bump, n: usize) -> Optimizer {
    let mut config = BoConfig::paper(SearchSpace::xyf(bump.region).unwrap());
    config.seed = 42;
    config.max_evaluations = n;
    let mut bo = Optimizer::new(config, prior).unwrap();
    run_scan(&mut bo, |p| bump.quality(p));
    bo
}

fn assert_same_state(live: &Optimizer, restored: &Optimizer) {
    assert_eq!(live.observations(), restored.observations());
    assert_eq!(live.hyperparameters(), restored.hyperparameters());
    assert_eq!(live.theta(), restored.theta());
    assert_eq!(live.suggest(), restored.suggest());
    assert_eq!(live.result(5), restored.result(5));
}

#[test]
fn restore_reproduces_the_state_of_a_zero_prior_scan() {
    let bump = random_bump(3);
    let live = scan(Prior::Zero, &bump, 12);
    let restored = Optimizer::restore(*live.config(), Prior::Zero, live.observations()).unwrap();
    assert_same_state(&live, &restored);
}

#[test]
fn restore_reproduces_the_state_of_an_expert_prior_scan() {
    let bump = random_bump(5);
    let offset = Theta {
        dx_m: 0.01,
        dy_m: 0.01,
        df_n: -1.0,
        scale: 1.0,
    };
    let prior = expert_prior(bump.region, &demonstrations(&demo_bump(&bump, &offset), 5));
    let live = scan(prior.clone(), &bump, 12);
    let restored = Optimizer::restore(*live.config(), prior, live.observations()).unwrap();
    assert_same_state(&live, &restored);
}

#[test]
fn the_same_seed_gives_the_same_scan() {
    let bump = random_bump(8);
    let a = scan(Prior::Zero, &bump, 8);
    let b = scan(Prior::Zero, &bump, 8);
    assert_eq!(a.observations(), b.observations());
}

#[test]
fn result_reports_top_poses_best_first_and_a_31_by_31_map_at_the_best_force() {
    let bump = random_bump(1);
    let bo = scan(Prior::Zero, &bump, 10);
    let r = bo.result(3);
    assert_eq!(r.top.len(), 3);
    assert!(r.top[0].quality >= r.top[1].quality && r.top[1].quality >= r.top[2].quality);
    assert_eq!(r.map.values.len(), 31 * 31);
    assert_eq!(r.map.force_n, r.top[0].pose.force_n);
    assert_eq!(r.evaluations, 10);
}
