//! Synthetic worlds shared by the integration tests: a Gaussian quality bump in the box and
//! demonstrations made on a shifted and scaled copy of it.

#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sono_bo::{
    BoConfig, Demonstration, ExpertPrior, HyperMode, Optimizer, Pose, Prior, Region, SearchSpace,
    Step, Theta, ThetaPrior,
};

/// A Gaussian bump of height `peak` centred at `centre`, width `width` in unit-cube units.
#[derive(Debug, Clone, Copy)]
pub struct Bump {
    pub region: Region,
    pub centre: Pose,
    pub width: f64,
    pub peak: f64,
}

impl Bump {
    pub fn quality(&self, p: &Pose) -> f64 {
        let a = self.region.normalise(p);
        let c = self.region.normalise(&self.centre);
        let r2: f64 = a.iter().zip(&c).map(|(x, y)| (x - y) * (x - y)).sum();
        self.peak * (-r2 / (2.0 * self.width * self.width)).exp()
    }

    /// The same bump at a fixed force only varies in (x, y).
    pub fn quality_xy(&self, p: &Pose) -> f64 {
        self.quality(&Pose::new(p.x_m, p.y_m, self.centre.force_n))
    }
}

/// A bump with a seeded random centre off the middle of the box (where the zero prior starts)
/// and away from the edges.
pub fn random_bump(seed: u64) -> Bump {
    let region = SearchSpace::paper_region();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xB0B);
    let mut off_centre = || {
        let v: f64 = rng.random_range(0.15..0.35);
        if rng.random::<bool>() { v } else { 1.0 - v }
    };
    let v = [off_centre(), off_centre(), off_centre()];
    Bump {
        region,
        centre: region.denormalise(v),
        width: 0.2,
        peak: 1.0,
    }
}

/// The true bump shifted by `-theta` (so the MAP shift that maps the demos onto the true bump is
/// `theta`) and scaled by `1 / theta.scale`.
pub fn demo_bump(truth: &Bump, theta: &Theta) -> Bump {
    let c = truth.centre;
    Bump {
        centre: Pose::new(
            c.x_m - theta.dx_m,
            c.y_m - theta.dy_m,
            c.force_n - theta.df_n,
        ),
        peak: truth.peak / theta.scale,
        ..*truth
    }
}

/// Ten demonstrations around the bump's peak, as an expert would make them.
pub fn demonstrations(bump: &Bump, seed: u64) -> Vec<Demonstration> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xDE40);
    let c = bump.region.normalise(&bump.centre);
    (0..10)
        .map(|i| {
            let spread = if i < 6 { 0.08 } else { 0.3 };
            let v: [f64; 3] =
                std::array::from_fn(|a| (c[a] + rng.random_range(-spread..spread)).clamp(0.0, 1.0));
            let pose = bump.region.denormalise(v);
            Demonstration {
                pose,
                quality: bump.quality(&pose).clamp(0.0, 1.0),
                subject: format!("subject-{}", i % 3),
            }
        })
        .collect()
}

pub fn theta_prior() -> ThetaPrior {
    ThetaPrior::centred(Theta {
        dx_m: 0.02,
        dy_m: 0.02,
        df_n: 2.0,
        scale: 0.2,
    })
}

pub fn expert_prior(region: Region, demos: &[Demonstration]) -> Prior {
    let hyper = prior_hyper();
    Prior::Expert(Box::new(
        ExpertPrior::fit(region, demos, theta_prior(), &hyper, 7).unwrap(),
    ))
}

/// The prior GP's hyperparameters: fitted, like the residual GP's.
pub fn prior_hyper() -> HyperMode {
    BoConfig::paper(SearchSpace::xyf(SearchSpace::paper_region()).unwrap()).hyper
}

/// Runs a scan against `q` until it stops; returns the true qualities in acquisition order.
pub fn run_scan(bo: &mut Optimizer, q: impl Fn(&Pose) -> f64) -> Vec<f64> {
    let mut acquired = Vec::new();
    while let Step::Probe(s) = bo.step() {
        let v = q(&s.pose);
        acquired.push(v);
        bo.observe(s.pose, v).unwrap();
    }
    acquired
}
