//! The BO loop (the paper's Algorithm 1) as a pure state object.
//!
//! [`Optimizer`] holds the configuration, the prior and the observations, and the model fitted to
//! them. The model is a pure function of (configuration, prior, observations): every random
//! choice is drawn from a ChaCha8 stream seeded by `config.seed` and the number of observations,
//! and nothing is warm-started from an earlier fit. So [`Optimizer::restore`] from a scan log
//! rebuilds exactly the state a live scan had, and [`Optimizer::suggest`] takes `&self`.
//!
//! On each [`Optimizer::observe`]: theta is MAP-estimated under the residual kernel with the
//! initial hyperparameters, the residual GP's hyperparameters are fitted to `q - mu_theta(p)`,
//! theta is re-estimated under the fitted kernel, and the residual GP is conditioned on the final
//! residuals (with the zero prior only the fit runs). [`Optimizer::suggest`] maximises EI of the
//! total posterior (prior mean plus residual GP) over the box. Before the first observation, the
//! suggestion is the maximum of the prior mean (the expert's best guess), or with the zero prior
//! the centre of the box or a seeded uniform draw ([`FirstPose`]).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::acquisition::{self, AcquisitionConfig, Objective, ei_with_partials};
use crate::gp::{Gp, HyperMode, Hyperparameters};
use crate::metrics::{MAP_RESOLUTION, QualityMap};
use crate::prior::{ExpertPrior, Prior, Theta};
use crate::space::{Bounds, ForceMode, Pose, SearchSpace};
use crate::{BoError, HyperBounds};

/// Everything the optimiser needs besides the prior.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoConfig {
    /// The box searched.
    pub space: SearchSpace,
    /// EI exploration margin `xi` (quality units; the paper uses 0.1).
    pub xi: f64,
    /// `N_max`: stop after this many evaluations (the paper uses 50).
    pub max_evaluations: usize,
    /// Stop once an observed quality reaches this (the quality needed for diagnosis); `None`
    /// never stops on quality.
    pub quality_threshold: Option<f64>,
    /// Stop when the maximum EI falls below this (quality units); 0 disables the criterion.
    pub ei_tolerance: f64,
    /// Hyperparameters of the residual GP: fixed or fitted.
    pub hyper: HyperMode,
    /// EI maximiser settings.
    pub acquisition: AcquisitionConfig,
    /// L-BFGS iterations per start of the MAP estimate of theta.
    pub theta_max_iters: u64,
    /// Seed of every random choice.
    pub seed: u64,
    /// A final exploitation phase (none in the paper's loop). Absent in logs of older scans.
    #[serde(default)]
    pub exploit: Exploit,
    /// Which pose a finished scan returns (the paper's: the best observed). Absent in logs of
    /// older scans.
    #[serde(default)]
    pub recommend: Recommend,
    /// Where a scan without a prior makes its first probe (EI is flat before any data). Absent
    /// in logs of older scans.
    #[serde(default)]
    pub first_pose: FirstPose,
}

/// The first probe of a scan with the zero prior: before any observation its posterior is the
/// same everywhere, so the choice carries no information from the model. With an expert prior
/// the first probe is always the prior mean's maximum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum FirstPose {
    /// The centre of the box. Where the operator centred the box on the expected anatomy this
    /// is already a good guess: knowledge that comes from the operator, not from the model.
    #[default]
    Centre,
    /// Uniform over the box, from the scan's seed (the usual uninformed initial design).
    Random,
}

impl FirstPose {
    /// The name used in config files and on command lines.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Centre => "centre",
            Self::Random => "random",
        }
    }
}

/// The last `evaluations` of the budget (at most half of it) maximise EI with margin `xi`
/// instead of [`BoConfig::xi`]: with `xi = 0` they refine the best region found rather than
/// explore. `evaluations = 0` is the paper's loop.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exploit {
    /// Evaluations at the end of the budget that use `xi`.
    pub evaluations: usize,
    /// EI margin of the exploitation phase (quality units).
    pub xi: f64,
}

/// Which pose a finished scan recommends ([`Optimizer::recommendation`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Recommend {
    /// The pose of the best observation (the paper's). A single over-scored frame wins.
    #[default]
    BestObserved,
    /// The maximum of the posterior mean over the box: it weighs every observation, so one
    /// noisy high score does not decide, and it may lie between probed poses (or, early in a
    /// scan, where only the prior mean is high).
    PosteriorMax,
    /// The probed pose with the highest posterior mean: robust to one over-scored frame like
    /// the posterior maximum, and always a pose the scan has seen.
    ObservedPosteriorMax,
    /// The centre of the posterior mean's plateau: the mean-weighted centroid of the connected
    /// region, around the maximum, where the mean is within 0.03 (`PLATEAU_DEPTH`) of it. A scorer
    /// that saturates (every frame of the top class scores ~1) makes the top of the mean flat,
    /// and its argmax lands anywhere on it; the plateau's centre is where the quality falls off
    /// least in every direction.
    PlateauCentre,
    /// The plateau centre's (x, y), at the force where the posterior mean peaks there
    /// (`Optimizer::force_peak_at`). The centroid suits the flat, elongated directions of the
    /// map (x, along the imaging plane); along force the quality rises and falls unevenly (more
    /// slowly above the best force, where the bladder is compressed), so that axis's centroid
    /// leans toward the slow side, and the 1-D maximum does not.
    PlateauForcePeak,
}

/// Depth below the posterior-mean maximum that [`Recommend::PlateauCentre`] counts as the
/// plateau (quality units).
pub const PLATEAU_DEPTH: f64 = 0.03;

impl Recommend {
    /// The name used in config files and logs.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::BestObserved => "best-observed",
            Self::PosteriorMax => "posterior-max",
            Self::ObservedPosteriorMax => "observed-posterior-max",
            Self::PlateauCentre => "plateau-centre",
            Self::PlateauForcePeak => "plateau-force-peak",
        }
    }
}

/// The pose a scan recommends, with the posterior there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Recommendation {
    /// The pose.
    pub pose: Pose,
    /// Posterior mean of the quality there.
    pub mean: f64,
    /// Posterior standard deviation there.
    pub std: f64,
    /// The rule that chose it.
    pub rule: Recommend,
}

/// Default residual-GP hyperparameters, unit-cube units: signal variance 0.1 (quality std
/// ~0.3), length scale 0.2 of the box, noise variance 0.004 (the paper's `alpha`).
pub const DEFAULT_HYPERPARAMETERS: Hyperparameters = Hyperparameters::isotropic(0.1, 0.2, 0.004);

/// Default bounds of the hyperparameter fit. The lower bound of the signal variance (std 0.14)
/// is domain knowledge, not a numerical guard: qualities span `[0, 1]`, and when most early
/// probes see nothing, the likelihood alone shrinks the signal variance until EI with
/// `xi = 0.1` vanishes everywhere and the search degenerates into noise-driven picks.
pub const DEFAULT_HYPER_BOUNDS: HyperBounds = HyperBounds {
    signal_variance: Bounds { lo: 0.02, hi: 1.0 },
    lengthscale: Bounds { lo: 0.05, hi: 0.3 },
    noise_variance: Bounds { lo: 1e-6, hi: 0.01 },
};

impl BoConfig {
    /// The paper's settings (xi = 0.1, N_max = 50) on `space`, with hyperparameters fitted from
    /// [`DEFAULT_HYPERPARAMETERS`] inside [`DEFAULT_HYPER_BOUNDS`] (2 starts, 40 iterations,
    /// from 3 observations on), EI tolerance 1e-6, no quality threshold, seed 0.
    pub fn paper(space: SearchSpace) -> Self {
        Self {
            space,
            xi: 0.1,
            max_evaluations: 50,
            quality_threshold: None,
            ei_tolerance: 1e-6,
            hyper: HyperMode::Fit {
                initial: DEFAULT_HYPERPARAMETERS,
                bounds: DEFAULT_HYPER_BOUNDS,
                starts: 2,
                max_iters: 40,
                min_points: 3,
                ard: false,
            },
            acquisition: AcquisitionConfig {
                candidates: 256,
                local_starts: 4,
                max_iters: 30,
            },
            theta_max_iters: 50,
            seed: 0,
            exploit: Exploit::default(),
            recommend: Recommend::BestObserved,
            first_pose: FirstPose::Centre,
        }
    }

    /// [`Self::paper`] with our improvements (RESULTS.md, "ours"): one fitted length scale per
    /// axis (ARD), the last 20 evaluations exploit (EI with xi = 0), and the scan returns the
    /// centre of the posterior mean's plateau at the force where the mean peaks there.
    pub fn ours(space: SearchSpace) -> Self {
        let mut c = Self {
            exploit: Exploit {
                evaluations: 20,
                xi: 0.0,
            },
            recommend: Recommend::PlateauForcePeak,
            ..Self::paper(space)
        };
        if let HyperMode::Fit { ard, .. } = &mut c.hyper {
            *ard = true;
        }
        c
    }

    /// The EI margin for the next evaluation after `observed` ones.
    pub fn xi_after(&self, observed: usize) -> f64 {
        let exploit = self.exploit.evaluations.min(self.max_evaluations / 2);
        if exploit > 0 && observed >= self.max_evaluations - exploit {
            self.exploit.xi
        } else {
            self.xi
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), BoError> {
        self.space.validate()?;
        self.hyper.validate()?;
        let bad = |key, value, expected| {
            Err(BoError::InvalidConfig {
                key,
                value,
                expected,
            })
        };
        if !(self.xi.is_finite() && self.xi >= 0.0) {
            return bad("xi", self.xi, "finite and >= 0");
        }
        if self.max_evaluations == 0 {
            return bad("max_evaluations", 0.0, "at least 1");
        }
        if !(self.ei_tolerance.is_finite() && self.ei_tolerance >= 0.0) {
            return bad("ei_tolerance", self.ei_tolerance, "finite and >= 0");
        }
        if let Some(t) = self.quality_threshold
            && !t.is_finite()
        {
            return bad("quality_threshold", t, "finite");
        }
        if !(self.exploit.xi.is_finite() && self.exploit.xi >= 0.0) {
            return bad("exploit.xi", self.exploit.xi, "finite and >= 0");
        }
        if self.acquisition.candidates == 0 {
            return bad("acquisition.candidates", 0.0, "at least 1");
        }
        Ok(())
    }
}

/// One evaluation: the pose probed and the quality scored there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    /// The pose (clamped into the box; the fixed force in a 2-D search).
    pub pose: Pose,
    /// The image quality.
    pub quality: f64,
}

/// The next pose to probe and why.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Suggestion {
    /// Where to probe.
    pub pose: Pose,
    /// EI there (0 for the first suggestion, which maximises the prior mean).
    pub expected_improvement: f64,
    /// Posterior mean of the quality there.
    pub mean: f64,
    /// Posterior standard deviation of the quality there.
    pub std: f64,
}

/// Why a scan stops.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Termination {
    /// `N_max` evaluations were made.
    MaxEvaluations {
        /// Evaluations made.
        evaluations: usize,
    },
    /// An observed quality reached the diagnosis threshold.
    QualityReached {
        /// The best observed quality.
        quality: f64,
    },
    /// The largest EI over the box is below the tolerance.
    NegligibleImprovement {
        /// The largest EI found.
        expected_improvement: f64,
    },
}

/// What to do next.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Step {
    /// Probe here and [`Optimizer::observe`] the quality.
    Probe(Suggestion),
    /// Stop: move to [`Optimizer::recommendation`]'s pose.
    Stop(Termination),
}

/// The outcome of a scan (or of the scan so far).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoResult {
    /// The top-k observations by quality, best first.
    pub top: Vec<Observation>,
    /// The estimated quality map: the posterior mean on a 31 x 31 grid over (x, y), at the fixed
    /// force in a 2-D search and at the recommended pose's force in a 3-D search.
    pub map: QualityMap,
    /// Theta in use (`None` with the zero prior).
    pub theta: Option<Theta>,
    /// Residual-GP hyperparameters in use.
    pub hyperparameters: Hyperparameters,
    /// Number of evaluations.
    pub evaluations: usize,
    /// The pose the scan returns (`None` before any observation, and in logs of older scans).
    #[serde(default)]
    pub recommendation: Option<Recommendation>,
}

/// The BO state: configuration, prior, observations and the model fitted to them.
#[derive(Debug, Clone)]
pub struct Optimizer {
    config: BoConfig,
    prior: Prior,
    observations: Vec<Observation>,
    theta: Theta,
    gp: Gp,
}

/// The total posterior `mu_theta + residual GP` as a function on the search space's unit cube.
struct Posterior<'a> {
    space: &'a SearchSpace,
    prior: Option<(&'a ExpertPrior, [f64; 4])>,
    gp: &'a Gp,
}

impl Posterior<'_> {
    fn prior_mean(&self, u: &[f64]) -> (f64, [f64; 3]) {
        match self.prior {
            Some((p, t)) => p.mean_normalised(self.space.to_region(u), &t),
            None => (0.0, [0.0; 3]),
        }
    }

    fn mean_std(&self, u: &[f64]) -> (f64, f64) {
        let (m, v) = self.gp.predict(u);
        (self.prior_mean(u).0 + m, v.sqrt())
    }
}

/// EI of the total posterior.
struct Ei<'a> {
    post: Posterior<'a>,
    best: f64,
    xi: f64,
}

impl Objective for Ei<'_> {
    fn value(&self, u: &[f64]) -> f64 {
        let (m, s) = self.post.mean_std(u);
        ei_with_partials(m, s, self.best, self.xi).0
    }

    fn value_with_gradient(&self, u: &[f64]) -> (f64, Vec<f64>) {
        let p = self.post.gp.predict_with_gradient(u);
        let (pm, pg) = self.post.prior_mean(u);
        let s = p.variance.sqrt();
        let (ei, dm, ds) = ei_with_partials(pm + p.mean, s, self.best, self.xi);
        let g = (0..u.len())
            .map(|a| {
                let dstd = if s > 1e-12 {
                    p.variance_gradient[a] / (2.0 * s)
                } else {
                    0.0
                };
                dm * (p.mean_gradient[a] + pg[a]) + ds * dstd
            })
            .collect();
        (ei, g)
    }
}

/// The prior mean alone (the first suggestion maximises it).
struct PriorMean<'a>(&'a Posterior<'a>);

impl Objective for PriorMean<'_> {
    fn value(&self, u: &[f64]) -> f64 {
        self.0.prior_mean(u).0
    }

    fn value_with_gradient(&self, u: &[f64]) -> (f64, Vec<f64>) {
        let (m, g) = self.0.prior_mean(u);
        (m, g[..u.len()].to_vec())
    }
}

/// The posterior mean on a regular grid over the box, for the recommendations: `N x N` over
/// (x, y) at the fixed force, or at `NF` forces in a 3-D search. Cell index
/// `(k * n + j) * n + i` for x step i, y step j, force step k.
struct MeanGrid {
    space: SearchSpace,
    n: usize,
    nf: usize,
    values: Vec<f64>,
}

impl MeanGrid {
    /// Steps along x and y (2 mm over the paper's 0.15 m).
    const N: usize = 41;
    /// Force steps in a 3-D search (1 N over 8-20 N).
    const NF: usize = 13;

    fn pose(&self, cell: usize) -> Pose {
        let (n, r) = (self.n, self.space.region);
        let (i, j, k) = (cell % n, (cell / n) % n, cell / (n * n));
        let step = |idx: usize, count: usize| idx as f64 / (count - 1).max(1) as f64;
        let f = match self.space.force {
            ForceMode::Fixed(f) => f,
            ForceMode::Free => r.force_n.denormalise(step(k, self.nf)),
        };
        Pose::new(
            r.x_m.denormalise(step(i, n)),
            r.y_m.denormalise(step(j, n)),
            f,
        )
    }

    /// The first cell with the largest value.
    fn argmax(&self) -> usize {
        let mut top = 0;
        for (cell, v) in self.values.iter().enumerate() {
            if *v > self.values[top] {
                top = cell;
            }
        }
        top
    }

    /// The up to 6 face neighbours of `cell`.
    fn neighbours(&self, cell: usize) -> [Option<usize>; 6] {
        let n = self.n;
        let (i, j, k) = (cell % n, (cell / n) % n, cell / (n * n));
        let at = |i: usize, j: usize, k: usize| (k * n + j) * n + i;
        [
            (i > 0).then(|| at(i - 1, j, k)),
            (i + 1 < n).then(|| at(i + 1, j, k)),
            (j > 0).then(|| at(i, j - 1, k)),
            (j + 1 < n).then(|| at(i, j + 1, k)),
            (k > 0).then(|| at(i, j, k - 1)),
            (k + 1 < self.nf).then(|| at(i, j, k + 1)),
        ]
    }
}

/// Stream ids of the seeded generator, one per use, so uses never share random numbers.
const STREAM_HYPER: u64 = 0;
const STREAM_ACQUISITION: u64 = 1;

impl Optimizer {
    /// A scan with no observations yet.
    pub fn new(config: BoConfig, prior: Prior) -> Result<Self, BoError> {
        config.validate()?;
        let theta = match &prior {
            Prior::Zero => Theta::IDENTITY,
            Prior::Expert(p) => p.theta_prior().mean,
        };
        let gp = Gp::new(config.space.dim(), &[], &[], config.hyper.initial())?;
        Ok(Self {
            config,
            prior,
            observations: Vec::new(),
            theta,
            gp,
        })
    }

    /// Rebuilds the state of a scan from its past observations, in the order they were observed
    /// (as the scan log holds them); the result equals, bit for bit, the state of the live scan
    /// after the same observations with the same configuration and prior.
    pub fn restore(
        config: BoConfig,
        prior: Prior,
        observations: &[Observation],
    ) -> Result<Self, BoError> {
        let mut s = Self::new(config, prior)?;
        for o in observations {
            s.push(o.pose, o.quality)?;
        }
        s.refit()?;
        Ok(s)
    }

    /// Records the quality `quality` measured at `pose` and refits the model.
    pub fn observe(&mut self, pose: Pose, quality: f64) -> Result<(), BoError> {
        self.push(pose, quality)?;
        if let Err(e) = self.refit() {
            self.observations.pop();
            self.refit()?;
            return Err(e);
        }
        Ok(())
    }

    fn push(&mut self, pose: Pose, quality: f64) -> Result<(), BoError> {
        if !quality.is_finite() {
            return Err(BoError::NonFiniteQuality { quality });
        }
        let pose = self.config.space.clamp_pose(&pose)?;
        self.observations.push(Observation { pose, quality });
        Ok(())
    }

    fn rng(&self, stream: u64) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed);
        rng.set_stream(stream * 1_000_003 + self.observations.len() as u64);
        rng
    }

    fn refit(&mut self) -> Result<(), BoError> {
        let space = &self.config.space;
        let d = space.dim();
        let xs: Vec<Vec<f64>> = self
            .observations
            .iter()
            .map(|o| space.normalise(&o.pose))
            .collect();
        let q: Vec<f64> = self.observations.iter().map(|o| o.quality).collect();
        let mut rng = self.rng(STREAM_HYPER);
        match &self.prior {
            Prior::Zero => {
                self.gp = Gp::fit(d, &xs, &q, &self.config.hyper, &mut rng)?;
            }
            Prior::Expert(p) => {
                let vs: Vec<[f64; 3]> = xs.iter().map(|u| space.to_region(u)).collect();
                let residual = |theta: &Theta| -> Vec<f64> {
                    let t = p.normalise_theta(theta);
                    vs.iter()
                        .zip(&q)
                        .map(|(v, qi)| qi - p.mean_normalised(*v, &t).0)
                        .collect()
                };
                let iters = self.config.theta_max_iters;
                let k0 = Gp::new(d, &xs, &vec![0.0; q.len()], self.config.hyper.initial())?;
                let mut theta = p.map_theta(&vs, &q, &k0, None, iters);
                let fitted = Gp::fit(d, &xs, &residual(&theta), &self.config.hyper, &mut rng)?;
                if fitted.hyperparameters() != self.config.hyper.initial() {
                    theta = p.map_theta(&vs, &q, &fitted, Some(theta), iters);
                }
                self.gp = Gp::new(d, &xs, &residual(&theta), fitted.hyperparameters())?;
                self.theta = theta;
            }
        }
        Ok(())
    }

    fn posterior(&self) -> Posterior<'_> {
        let prior = match &self.prior {
            Prior::Zero => None,
            Prior::Expert(p) => Some((p.as_ref(), p.normalise_theta(&self.theta))),
        };
        Posterior {
            space: &self.config.space,
            prior,
            gp: &self.gp,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &BoConfig {
        &self.config
    }

    /// The observations so far, in arrival order.
    pub fn observations(&self) -> &[Observation] {
        &self.observations
    }

    /// The best observation so far.
    pub fn best(&self) -> Option<Observation> {
        self.observations
            .iter()
            .copied()
            .max_by(|a, b| a.quality.total_cmp(&b.quality))
    }

    /// Theta in use (`None` with the zero prior).
    pub fn theta(&self) -> Option<Theta> {
        matches!(self.prior, Prior::Expert(_)).then_some(self.theta)
    }

    /// The residual GP's hyperparameters in use.
    pub fn hyperparameters(&self) -> Hyperparameters {
        self.gp.hyperparameters()
    }

    /// Posterior mean and standard deviation of the quality at `pose`.
    pub fn predict(&self, pose: &Pose) -> (f64, f64) {
        self.posterior()
            .mean_std(&self.config.space.normalise(pose))
    }

    /// The next pose: the maximiser of EI (or of the prior mean before any observation).
    pub fn suggest(&self) -> Suggestion {
        let space = &self.config.space;
        let d = space.dim();
        let post = self.posterior();
        let mut rng = self.rng(STREAM_ACQUISITION);
        let Some(best) = self.best() else {
            let u = match post.prior {
                None => match self.config.first_pose {
                    FirstPose::Centre => vec![0.5; d],
                    FirstPose::Random => (0..d).map(|_| rng.random::<f64>()).collect(),
                },
                Some((p, _)) => {
                    let demos: Vec<Vec<f64>> = p
                        .demonstrations()
                        .iter()
                        .map(|dm| space.normalise(&dm.pose))
                        .collect();
                    let obj = PriorMean(&post);
                    acquisition::maximise(d, &obj, &self.config.acquisition, &demos, &mut rng).0
                }
            };
            let (mean, std) = post.mean_std(&u);
            return Suggestion {
                pose: space.denormalise(&u),
                expected_improvement: 0.0,
                mean,
                std,
            };
        };
        // The best few observations seed the local searches too (EI often peaks near them).
        let mut sorted = self.observations.clone();
        sorted.sort_by(|a, b| b.quality.total_cmp(&a.quality));
        let extra: Vec<Vec<f64>> = sorted
            .iter()
            .take(3)
            .map(|o| space.normalise(&o.pose))
            .collect();
        let ei = Ei {
            post,
            best: best.quality,
            xi: self.config.xi_after(self.observations.len()),
        };
        let (u, v) = acquisition::maximise(d, &ei, &self.config.acquisition, &extra, &mut rng);
        let (mean, std) = ei.post.mean_std(&u);
        Suggestion {
            pose: space.denormalise(&u),
            expected_improvement: v,
            mean,
            std,
        }
    }

    /// Why the scan should stop before probing again, from the counts alone (`N_max`, quality
    /// threshold); [`Self::step`] adds the EI criterion.
    pub fn termination(&self) -> Option<Termination> {
        let n = self.observations.len();
        if n >= self.config.max_evaluations {
            return Some(Termination::MaxEvaluations { evaluations: n });
        }
        if let (Some(t), Some(b)) = (self.config.quality_threshold, self.best())
            && b.quality >= t
        {
            return Some(Termination::QualityReached { quality: b.quality });
        }
        None
    }

    /// One step of Algorithm 1: stop (N_max, quality threshold, negligible EI) or probe.
    pub fn step(&self) -> Step {
        if let Some(t) = self.termination() {
            return Step::Stop(t);
        }
        let s = self.suggest();
        if !self.observations.is_empty() && s.expected_improvement < self.config.ei_tolerance {
            return Step::Stop(Termination::NegligibleImprovement {
                expected_improvement: s.expected_improvement,
            });
        }
        Step::Probe(s)
    }

    /// The posterior mean on a `resolution x resolution` grid over (x, y) at `force_n`.
    pub fn quality_map(&self, force_n: f64, resolution: usize) -> QualityMap {
        let space = &self.config.space;
        let post = self.posterior();
        QualityMap::from_fn(&space.region, force_n, resolution, |p| {
            let pose = Pose::new(p.x_m, p.y_m, force_n);
            post.mean_std(&space.normalise(&pose)).0
        })
    }

    /// The pose a scan that stops now returns, by [`BoConfig::recommend`]; `None` before the
    /// first observation.
    pub fn recommendation(&self) -> Option<Recommendation> {
        let best = self.best()?;
        let pose = match self.config.recommend {
            Recommend::BestObserved => best.pose,
            Recommend::PosteriorMax => self.posterior_max(),
            Recommend::PlateauCentre => self.plateau_centre(PLATEAU_DEPTH),
            Recommend::PlateauForcePeak => self.force_peak_at(self.plateau_centre(PLATEAU_DEPTH)),
            Recommend::ObservedPosteriorMax => {
                let mean = |o: &Observation| self.predict(&o.pose).0;
                self.observations
                    .iter()
                    .max_by(|a, b| mean(a).total_cmp(&mean(b)))
                    .map_or(best.pose, |o| o.pose)
            }
        };
        let (mean, std) = self.predict(&pose);
        Some(Recommendation {
            pose,
            mean,
            std,
            rule: self.config.recommend,
        })
    }

    /// The posterior mean on the recommendation grid (see [`MeanGrid`]).
    fn mean_grid(&self) -> MeanGrid {
        let space = self.config.space;
        let post = self.posterior();
        let n = MeanGrid::N;
        let nf = match space.force {
            ForceMode::Fixed(_) => 1,
            ForceMode::Free => MeanGrid::NF,
        };
        let mut grid = MeanGrid {
            space,
            n,
            nf,
            values: Vec::with_capacity(n * n * nf),
        };
        for cell in 0..n * n * nf {
            let v = post.mean_std(&space.normalise(&grid.pose(cell))).0;
            grid.values.push(v);
        }
        grid
    }

    /// The mean-weighted centroid of the connected region of the grid (6-neighbourhood), around
    /// the posterior-mean maximum, where the mean is within `depth` of it (weights: height above
    /// the cut). Falls back to [`Self::posterior_max`] when the centroid itself lies off the
    /// plateau (a bent region).
    pub fn plateau_centre(&self, depth: f64) -> Pose {
        let grid = self.mean_grid();
        let top = grid.argmax();
        let cut = grid.values[top] - depth;
        let mut seen = vec![false; grid.values.len()];
        let mut stack = vec![top];
        seen[top] = true;
        let (mut w, mut c) = (0.0, [0.0; 3]);
        while let Some(cell) = stack.pop() {
            let p = grid.pose(cell);
            let weight = grid.values[cell] - cut;
            w += weight;
            c[0] += weight * p.x_m;
            c[1] += weight * p.y_m;
            c[2] += weight * p.force_n;
            for next in grid.neighbours(cell).into_iter().flatten() {
                if !seen[next] && grid.values[next] >= cut {
                    seen[next] = true;
                    stack.push(next);
                }
            }
        }
        let centre = Pose::new(c[0] / w, c[1] / w, c[2] / w);
        let space = &self.config.space;
        if w > 0.0 && self.posterior().mean_std(&space.normalise(&centre)).0 >= cut {
            centre
        } else {
            self.refine_max(&grid)
        }
    }

    /// `pose` with its force moved to where the posterior mean peaks at its (x, y): the best of
    /// a 0.1 N grid over the force range (and `pose`'s own force), then a compass search down to
    /// steps of 1 mN. `pose` itself when the force is fixed.
    pub fn force_peak_at(&self, pose: Pose) -> Pose {
        let space = &self.config.space;
        if !matches!(space.force, ForceMode::Free) {
            return pose;
        }
        let range = space.region.force_n;
        let post = self.posterior();
        let mean = |f: f64| {
            post.mean_std(&space.normalise(&Pose::new(pose.x_m, pose.y_m, f)))
                .0
        };
        let cells = ((range.width() / 0.1).ceil() as usize).max(1);
        let spacing = range.width() / cells as f64;
        let (mut f, mut m) = (pose.force_n, mean(pose.force_n));
        for i in 0..=cells {
            let g = range.lo + spacing * i as f64;
            let v = mean(g);
            if v > m {
                (f, m) = (g, v);
            }
        }
        self.climb(
            Pose::new(pose.x_m, pose.y_m, f),
            &[2],
            [0.0, 0.0, spacing / 2.0],
            1e-3,
        )
    }

    /// The maximum of the posterior mean over the box: the best point of the grid, then a
    /// compass search from it down to steps of 10 um.
    pub fn posterior_max(&self) -> Pose {
        self.refine_max(&self.mean_grid())
    }

    /// The compass search of [`Self::posterior_max`] from the best point of `grid`.
    fn refine_max(&self, grid: &MeanGrid) -> Pose {
        let r = self.config.space.region;
        let axes: &[usize] = if matches!(self.config.space.force, ForceMode::Free) {
            &[0, 1, 2]
        } else {
            &[0, 1]
        };
        let step = [
            r.x_m.width() / 80.0,
            r.y_m.width() / 80.0,
            r.force_n.width() / 24.0,
        ];
        self.climb(grid.pose(grid.argmax()), axes, step, 1e-5)
    }

    /// Compass search for a maximum of the posterior mean from `start` along `axes` (0: x,
    /// 1: y, 2: force) within the box: each round steps every axis both ways from the best
    /// pose so far, and halves all steps when none improves, until the first axis's step is
    /// at most `min_step`.
    fn climb(&self, start: Pose, axes: &[usize], mut step: [f64; 3], min_step: f64) -> Pose {
        let space = &self.config.space;
        let r = space.region;
        let post = self.posterior();
        let mean = |p: &Pose| post.mean_std(&space.normalise(p)).0;
        let (mut m, mut p) = (mean(&start), start);
        while step[axes[0]] > min_step {
            let mut improved = false;
            for &axis in axes {
                for sign in [-1.0, 1.0] {
                    let mut q = p;
                    match axis {
                        0 => q.x_m = (q.x_m + sign * step[0]).clamp(r.x_m.lo, r.x_m.hi),
                        1 => q.y_m = (q.y_m + sign * step[1]).clamp(r.y_m.lo, r.y_m.hi),
                        _ => {
                            q.force_n =
                                (q.force_n + sign * step[2]).clamp(r.force_n.lo, r.force_n.hi)
                        }
                    }
                    let v = mean(&q);
                    if v > m {
                        (m, p, improved) = (v, q, true);
                    }
                }
            }
            if !improved {
                step = step.map(|s| s * 0.5);
            }
        }
        p
    }

    /// The top-k observations and the estimated 31 x 31 quality map (see [`BoResult`]).
    pub fn result(&self, top_k: usize) -> BoResult {
        let mut top = self.observations.clone();
        top.sort_by(|a, b| b.quality.total_cmp(&a.quality));
        top.truncate(top_k);
        // One recommendation (each is a grid of ~22000 posterior means in a 3-D search).
        let recommendation = self.recommendation();
        let force_n = match self.config.space.force {
            ForceMode::Fixed(f) => f,
            ForceMode::Free => recommendation.map_or(
                0.5 * (self.config.space.region.force_n.lo + self.config.space.region.force_n.hi),
                |r| r.pose.force_n,
            ),
        };
        BoResult {
            top,
            map: self.quality_map(force_n, MAP_RESOLUTION),
            theta: self.theta(),
            hyperparameters: self.hyperparameters(),
            evaluations: self.observations.len(),
            recommendation,
        }
    }
}
