//! One scan of the evaluation harness: the BO loop of the planner (Algorithm 1) run in-process
//! on a phantom, faster than real time, and its Table II metrics (DESIGN.md "Metrics").

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use sono_bo::metrics::{
    TARGET_QUALITY, d_n, evaluations_to_quality, force_accuracy, position_accuracy, top_quality,
    zncc,
};
use sono_bo::{
    BoConfig, Bounds, ExpertPrior, Exploit, FirstPose, HyperMode, Optimizer, Pose, Prior,
    QualityMap, Recommend, Region, SearchSpace, Step, Termination, Theta, ThetaPrior,
    parse_demonstrations,
};
use sono_phantom::{FORCE_RANGE_N, Phantom, optimum, q_star, truth_map};

use super::quality::{Evaluator, QualityMethod};

/// Points per axis of the ground-truth and estimated maps.
pub const MAP_N: usize = 31;

/// How much lower than the best force the `xy-low` variant presses, N (the paper's f* - 4 N).
pub const LOW_FORCE_OFFSET_N: f64 = 4.0;

/// Which variables a scan searches (the paper's three cases).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Vars {
    /// (x, y) at f* - 4 N.
    XyLow,
    /// (x, y) at f*.
    XyBest,
    /// (x, y, f).
    Xyf,
}

impl Vars {
    /// All three, in Table II's order.
    pub const ALL: [Vars; 3] = [Vars::XyLow, Vars::XyBest, Vars::Xyf];

    /// The spelling on the command line and in the JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::XyLow => "xy-low",
            Self::XyBest => "xy-best",
            Self::Xyf => "xyf",
        }
    }

    /// Table II's label of the row.
    pub fn paper_label(self) -> &'static str {
        match self {
            Self::XyLow => "x, y, f < f*",
            Self::XyBest => "x, y, f = f*",
            Self::Xyf => "x, y, f",
        }
    }
}

/// The prior of a scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PriorChoice {
    /// Zero mean: plain BO.
    Zero,
    /// The expert prior fitted to the demonstrations.
    Expert,
}

impl PriorChoice {
    /// The spelling on the command line and in the JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Zero => "zero",
            Self::Expert => "expert",
        }
    }
}

/// The phantom's reference: its optimum and the GT map q* on 31 x 31 at f*.
#[derive(Debug, Clone)]
pub struct Truth {
    /// The optimum pose.
    pub optimum: Pose,
    /// q* there.
    pub q: f64,
    /// The GT map at the optimum's force.
    pub map: QualityMap,
}

impl Truth {
    /// The reference of `phantom` (optimum by grid + compass search, the GT map on its grid).
    pub fn of(phantom: &Phantom) -> Self {
        let o = optimum(phantom);
        let grid = truth_map(phantom, o.force_n, MAP_N);
        Self {
            optimum: Pose::new(o.x_m, o.y_m, o.force_n),
            q: o.q,
            map: QualityMap {
                force_n: o.force_n,
                xs_m: grid.x_m,
                ys_m: grid.y_m,
                values: grid.q,
            },
        }
    }
}

/// The search region A of a phantom: its (x, y) region and the planner's force range.
pub fn region_of(phantom: &Phantom) -> anyhow::Result<Region> {
    Ok(Region::new(
        Bounds::new("x_m", 0.0, phantom.region_m[0])?,
        Bounds::new("y_m", 0.0, phantom.region_m[1])?,
        Bounds::new("force_n", FORCE_RANGE_N.0, FORCE_RANGE_N.1)?,
    )?)
}

/// `E(theta)` of the expert prior: the shipped `[planner.prior_sigma]` of config/sono.toml
/// (3 cm, 3 cm, 3 N, 0.3), so that the harness scores the prior the planner uses.
pub fn theta_prior() -> ThetaPrior {
    ThetaPrior::centred(Theta {
        dx_m: 0.03,
        dy_m: 0.03,
        df_n: 3.0,
        scale: 0.3,
    })
}

/// Reads a demonstrations file and fits the expert prior on `region` (the errors name the file
/// and the line).
pub fn expert_prior(path: &Path, region: Region) -> anyhow::Result<Prior> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the demonstrations {}", path.display()))?;
    let demos = parse_demonstrations(&text)
        .with_context(|| format!("demonstrations {}", path.display()))?;
    let hyper = BoConfig::paper(SearchSpace::xyf(region)?).hyper;
    let prior = ExpertPrior::fit(region, &demos, theta_prior(), &hyper, 0)
        .with_context(|| format!("fitting the expert prior to {}", path.display()))?;
    Ok(Prior::Expert(Box::new(prior)))
}

/// How a scan is run (the same for every seed).
#[derive(Debug, Clone, Copy)]
pub struct ScanSpec {
    /// The variables searched.
    pub vars: Vars,
    /// The quality observed.
    pub quality: QualityMethod,
    /// The prior (the fitted expert prior is passed separately).
    pub prior: PriorChoice,
    /// N_max.
    pub max_evals: usize,
    /// Which pose is returned (with `base` too).
    pub returned: Recommend,
    /// The search's strategy.
    pub strategy: Strategy,
    /// The planner's own configuration (`--planner-config`): used as it is, with the budget,
    /// a per-scan seed and `returned`, instead of `BoConfig::paper` and `strategy`.
    pub base: Option<BoConfig>,
}

/// How the BO spends its budget: EI with margin `xi` (the paper's 0.1), then, for the last
/// `exploit_last` evaluations (at most half the budget), EI with margin `exploit_xi` (a final
/// exploitation phase around the best region found; 0 evaluations is the paper's loop): the
/// optimiser's [`sono_bo::Exploit`], as the planner runs it.
/// Also the command-line options of `sono-hil eval` and `table2` (flattened into both).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, clap::Args)]
pub struct Strategy {
    /// EI exploration margin xi (the paper's 0.1).
    #[arg(long, default_value_t = 0.1, value_parser = crate::util::finite_f64)]
    pub xi: f64,
    /// Evaluations at the end of the budget spent exploiting, EI with --exploit-xi (at most
    /// half the budget; 0 = the paper's loop).
    #[arg(long, default_value_t = 20)]
    pub exploit_last: usize,
    /// EI margin of the final exploitation phase.
    #[arg(long, default_value_t = 0.0, value_parser = crate::util::finite_f64)]
    pub exploit_xi: f64,
    /// First probe of the zero-prior scans: the centre of the box, or uniform over it from the
    /// scan's seed (an uninformed start; P0-P2 have their optimum 5 mm from the centre).
    #[arg(long, value_enum, default_value_t = FirstPose::Centre)]
    pub zero_start: FirstPose,
    /// One fitted length scale per axis (ARD) for the scans' GPs; false: the paper's isotropic
    /// RBF.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub ard: bool,
}

/// The search space of `vars` on `region` for a phantom whose best force is `best_force_n`.
pub fn space_of(vars: Vars, region: Region, best_force_n: f64) -> anyhow::Result<SearchSpace> {
    let f = region.force_n;
    Ok(match vars {
        Vars::XyLow => {
            SearchSpace::xy_at_force(region, (best_force_n - LOW_FORCE_OFFSET_N).max(f.lo))?
        }
        Vars::XyBest => SearchSpace::xy_at_force(region, best_force_n.clamp(f.lo, f.hi))?,
        Vars::Xyf => SearchSpace::xyf(region)?,
    })
}

/// A pose the scan acquired.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Acquired {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Contact force, N.
    pub force_n: f64,
    /// The quality the scan observed (median of the K scores).
    pub q_measured: f64,
    /// The true quality q* there.
    pub q_true: f64,
}

/// The pose a scan returns with its true quality.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Returned {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Contact force, N.
    pub force_n: f64,
    /// q* there.
    pub q_true: f64,
}

/// The metrics of one scan (DESIGN.md "Metrics"), the keys of a run and of the median.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Metrics {
    /// Evaluations made.
    pub evaluations: f64,
    /// Largest q* among the acquired poses.
    pub top_quality: f64,
    /// q* of the returned pose.
    pub returned_q_true: f64,
    /// D_1.
    pub d1: f64,
    /// D_5.
    pub d5: f64,
    /// D_10.
    pub d10: f64,
    /// D_20.
    pub d20: f64,
    /// ZNCC of the GT map and the estimated map.
    pub zncc: f64,
    /// 100 (1 - |(x, y)_returned - (x, y)*| / 0.15 m).
    pub position_accuracy_pct: f64,
    /// 100 (1 - |f_returned - f*| / f*).
    pub force_accuracy_pct: f64,
    /// Evaluations to first acquire q* >= 0.9 (`None`: never).
    pub evals_to_q90: Option<f64>,
    /// Wall time of the scan, s.
    pub wall_s: f64,
}

/// One scan: its seed, metrics, returned pose, acquisitions and estimated map.
#[derive(Debug, Clone, Serialize)]
pub struct Run {
    /// The seed (BO multi-starts and the speckle of every frame).
    pub seed: u64,
    /// The metrics.
    #[serde(flatten)]
    pub metrics: Metrics,
    /// The returned pose.
    pub returned: Returned,
    /// Why the scan stopped.
    pub termination: String,
    /// The acquired poses in order.
    pub acquired: Vec<Acquired>,
    /// The estimated map (posterior mean on 31 x 31 at the returned force).
    #[serde(skip)]
    pub estimated_map: QualityMap,
}

/// Per-thread evaluators, created on first use (the network is loaded only if a scan needs it).
pub struct Evaluators {
    model: PathBuf,
    renders: usize,
    by_method: HashMap<QualityMethod, Evaluator>,
}

impl Evaluators {
    /// None yet; `model` is the network file, `renders` the frames per evaluation.
    pub fn new(model: PathBuf, renders: usize) -> Self {
        Self {
            model,
            renders,
            by_method: HashMap::new(),
        }
    }

    /// The evaluator of `method`, created on first use.
    pub fn get(&mut self, method: QualityMethod) -> anyhow::Result<&mut Evaluator> {
        if !self.by_method.contains_key(&method) {
            let e = Evaluator::new(method, &self.model, self.renders)?;
            self.by_method.insert(method, e);
        }
        Ok(self.by_method.get_mut(&method).expect("inserted above"))
    }
}

fn termination_text(t: &Termination) -> String {
    match t {
        Termination::MaxEvaluations { evaluations } => format!("max evaluations ({evaluations})"),
        Termination::QualityReached { quality } => format!("quality reached ({quality:.3})"),
        Termination::NegligibleImprovement {
            expected_improvement,
        } => format!("negligible EI ({expected_improvement:.2e})"),
    }
}

/// Runs one scan and computes its metrics. `prior` is the fitted expert prior (used when
/// `spec.prior` is expert).
pub fn run_scan(
    phantom: &Phantom,
    truth: &Truth,
    spec: &ScanSpec,
    expert: Option<&Prior>,
    evaluator: &mut Evaluator,
    seed: u64,
) -> anyhow::Result<Run> {
    let t0 = Instant::now();
    let region = region_of(phantom)?;
    let config = match spec.base {
        Some(mut c) => {
            c.max_evaluations = spec.max_evals;
            c.recommend = spec.returned;
            c.seed = c.seed.wrapping_add(seed);
            c
        }
        None => {
            let mut config = BoConfig::paper(space_of(spec.vars, region, truth.optimum.force_n)?);
            config.max_evaluations = spec.max_evals;
            config.seed = seed;
            config.xi = spec.strategy.xi;
            // Every scan spends its whole budget (the paper's N_max = 50 behind Table II's D_n
            // and ZNCC): no quality threshold, no stop on negligible EI.
            config.ei_tolerance = 0.0;
            config.exploit = Exploit {
                evaluations: spec.strategy.exploit_last,
                xi: spec.strategy.exploit_xi,
            };
            config.recommend = spec.returned;
            config.first_pose = spec.strategy.zero_start;
            if let HyperMode::Fit { ard, .. } = &mut config.hyper {
                *ard = spec.strategy.ard;
            }
            config
        }
    };
    let space = config.space;
    let prior = match spec.prior {
        PriorChoice::Zero => Prior::Zero,
        PriorChoice::Expert => expert
            .context("the expert prior needs demonstrations (--demos)")?
            .clone(),
    };
    let mut bo = Optimizer::new(config, prior)?;
    let mut acquired = Vec::with_capacity(spec.max_evals);
    let termination = loop {
        match bo.step() {
            Step::Stop(t) => break t,
            Step::Probe(s) => {
                let p = space.clamp_pose(&s.pose)?;
                let q =
                    evaluator.measure(phantom, p.x_m, p.y_m, p.force_n, seed, acquired.len())?;
                bo.observe(p, q)?;
                acquired.push(Acquired {
                    x_m: p.x_m,
                    y_m: p.y_m,
                    force_n: p.force_n,
                    q_measured: q,
                    q_true: q_star(phantom, p.x_m, p.y_m, p.force_n),
                });
            }
        }
    };
    let pose = bo
        .recommendation()
        .context("the scan made no evaluation")?
        .pose;
    let estimated_map = bo.quality_map(pose.force_n, MAP_N);
    let q_true: Vec<f64> = acquired.iter().map(|a| a.q_true).collect();
    let returned = Returned {
        x_m: pose.x_m,
        y_m: pose.y_m,
        force_n: pose.force_n,
        q_true: q_star(phantom, pose.x_m, pose.y_m, pose.force_n),
    };
    let metrics = Metrics {
        evaluations: acquired.len() as f64,
        top_quality: top_quality(&q_true).unwrap_or(0.0),
        returned_q_true: returned.q_true,
        d1: d_n(&truth.map.values, &q_true, 1)?,
        d5: d_n(&truth.map.values, &q_true, 5)?,
        d10: d_n(&truth.map.values, &q_true, 10)?,
        d20: d_n(&truth.map.values, &q_true, 20)?,
        // A constant estimate (nothing learnt) correlates with nothing.
        zncc: zncc(&truth.map.values, &estimated_map.values).unwrap_or(0.0),
        position_accuracy_pct: position_accuracy(&pose, &truth.optimum),
        force_accuracy_pct: force_accuracy(&pose, &truth.optimum),
        evals_to_q90: evaluations_to_quality(&q_true, TARGET_QUALITY).map(|n| n as f64),
        wall_s: t0.elapsed().as_secs_f64(),
    };
    Ok(Run {
        seed,
        metrics,
        returned,
        termination: termination_text(&termination),
        acquired,
        estimated_map,
    })
}
