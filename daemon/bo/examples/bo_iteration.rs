//! Times one full BO iteration in a 3-D (x, y, force) search with the expert prior: `observe`
//! (MAP of theta, residual-GP hyperparameter fit, MAP of theta again, conditioning) followed by
//! `suggest` (EI maximisation), at n = 10, 25 and 50 observations. The zero-prior iteration (no
//! MAP) is timed alongside as the baseline.
//!
//! Run: `CARGO_TARGET_DIR=/work/target-bo cargo run -p sono-bo --release --example bo_iteration`
//! (optional argument: repetitions per size, default 50).

use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sono_bo::{
    BoConfig, Demonstration, ExpertPrior, Observation, Optimizer, Pose, Prior, SearchSpace, Theta,
    ThetaPrior,
};

fn quality(p: &Pose) -> f64 {
    let region = SearchSpace::paper_region();
    let v = region.normalise(p);
    let c = [0.3, 0.7, 0.6];
    let r2: f64 = v.iter().zip(c).map(|(a, b)| (a - b) * (a - b)).sum();
    (-r2 / (2.0 * 0.2 * 0.2)).exp()
}

fn expert_prior(config: &BoConfig) -> Prior {
    let region = config.space.region;
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let demos: Vec<Demonstration> = (0..10)
        .map(|i| {
            let v = [
                (0.33 + rng.random_range(-0.1..0.1f64)).clamp(0.0, 1.0),
                (0.68 + rng.random_range(-0.1..0.1f64)).clamp(0.0, 1.0),
                (0.55 + rng.random_range(-0.1..0.1f64)).clamp(0.0, 1.0),
            ];
            let pose = region.denormalise(v);
            Demonstration {
                pose,
                quality: quality(&pose),
                subject: format!("s{}", i % 3),
            }
        })
        .collect();
    let theta = ThetaPrior::centred(Theta {
        dx_m: 0.02,
        dy_m: 0.02,
        df_n: 2.0,
        scale: 0.2,
    });
    Prior::Expert(Box::new(
        ExpertPrior::fit(region, &demos, theta, &config.hyper, 1).unwrap(),
    ))
}

/// `n - 1` past observations at random poses (the state before the timed iteration) and the
/// n-th observation.
fn history(n: usize, config: &BoConfig) -> (Vec<Observation>, Observation) {
    let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
    let mut obs: Vec<Observation> = (0..n)
        .map(|_| {
            let u: Vec<f64> = (0..3).map(|_| rng.random()).collect();
            let pose = config.space.denormalise(&u);
            Observation {
                pose,
                quality: quality(&pose) + 0.02 * (rng.random::<f64>() - 0.5),
            }
        })
        .collect();
    let last = obs.pop().unwrap();
    (obs, last)
}

fn stats(mut v: Vec<Duration>) -> String {
    v.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let p99 = v[((v.len() as f64 * 0.99).ceil() as usize).min(v.len()) - 1];
    format!(
        "median {:7.2} ms  p99 {:7.2} ms  max {:7.2} ms",
        ms(v[v.len() / 2]),
        ms(p99),
        ms(v[v.len() - 1])
    )
}

fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(50);
    let config = BoConfig::paper(SearchSpace::xyf(SearchSpace::paper_region()).unwrap());
    println!("one BO iteration (observe + suggest), d = 3, {reps} repetitions per row");
    for (name, prior) in [("expert", expert_prior(&config)), ("zero  ", Prior::Zero)] {
        for n in [10, 25, 50] {
            let (past, last) = history(n, &config);
            let base = Optimizer::restore(config, prior.clone(), &past).unwrap();
            let (mut fit, mut ei, mut total) = (Vec::new(), Vec::new(), Vec::new());
            for _ in 0..reps {
                let mut bo = base.clone();
                let t0 = Instant::now();
                bo.observe(last.pose, last.quality).unwrap();
                let t1 = Instant::now();
                let s = bo.suggest();
                let t2 = Instant::now();
                std::hint::black_box(s);
                fit.push(t1 - t0);
                ei.push(t2 - t1);
                total.push(t2 - t0);
            }
            println!("{name} n = {n:2}  total: {}", stats(total));
            println!("            observe (MAP + fit): {}", stats(fit));
            println!("            suggest (EI max):    {}", stats(ei));
        }
    }
}
