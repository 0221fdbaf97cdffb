//! From the deployment file's `[planner]` section and a Start request to the optimiser's
//! configuration and prior; loading demonstrations with errors that name the file and line.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sono_bo::{
    BoConfig, Bounds, ExpertPrior, Exploit, HyperMode, Hyperparameters, Prior, Recommend, Region,
    SearchSpace, Theta, ThetaPrior, optimizer::DEFAULT_HYPER_BOUNDS, parse_demonstration_lines,
};
use sono_ipc_types::{PriorKind, SearchVars};
use sono_rt_config::{Planner, RecommendRule, ScorerMethod};

/// Which prior a scan uses (the log's spelling of [`PriorKind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorChoice {
    /// The expert prior fitted to the demonstrations.
    Expert,
    /// Zero mean.
    Zero,
}

/// Which variables a scan searches (the log's spelling of [`SearchVars`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VarsChoice {
    /// x, y at `fixed_force_n`.
    Xy,
    /// x, y and force.
    Xyf,
}

impl From<PriorKind> for PriorChoice {
    fn from(k: PriorKind) -> Self {
        match k {
            PriorKind::Expert => Self::Expert,
            PriorKind::Zero => Self::Zero,
        }
    }
}

impl From<SearchVars> for VarsChoice {
    fn from(v: SearchVars) -> Self {
        match v {
            SearchVars::Xy => Self::Xy,
            SearchVars::Xyf => Self::Xyf,
        }
    }
}

impl VarsChoice {
    /// The wire code.
    pub fn wire(self) -> SearchVars {
        match self {
            Self::Xy => SearchVars::Xy,
            Self::Xyf => SearchVars::Xyf,
        }
    }
}

/// What a Start command asks for, resolved (the demonstrations file is the configured one when
/// the command names none). A resumed scan must ask for the same.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanRequest {
    /// Expert or zero prior.
    pub prior: PriorChoice,
    /// 2-D or 3-D search.
    pub vars: VarsChoice,
    /// Evaluation budget N_max.
    pub max_evals: usize,
    /// Force of a 2-D search, N (`None` for a 3-D search).
    pub fixed_force_n: Option<f64>,
    /// Demonstrations file (`None` with the zero prior).
    pub demos_path: Option<String>,
}

/// Why a scan cannot be set up; the text goes into `ScanStatus::reason`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetupError {
    /// The demonstrations file cannot be read.
    #[error("demos {path}: {reason}")]
    DemosUnreadable {
        /// The file.
        path: String,
        /// What the OS said.
        reason: String,
    },
    /// The demonstrations file does not parse.
    #[error("demos {path} line {line}: {reason}")]
    DemosInvalid {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The optimiser or the prior rejected the configuration (e.g. a fixed force outside the
    /// region's force range).
    #[error("{0}")]
    Bo(#[from] sono_bo::BoError),
}

/// The region A of the `[planner]` section.
pub fn region(p: &Planner) -> Result<Region, SetupError> {
    Ok(Region::new(
        Bounds::new("x_m", p.x_m[0], p.x_m[1])?,
        Bounds::new("y_m", p.y_m[0], p.y_m[1])?,
        Bounds::new("force_n", p.force_n[0], p.force_n[1])?,
    )?)
}

/// The kernel hyperparameters of `[planner.kernel]`: fitted (from these values, inside the
/// optimiser's default bounds) or fixed.
pub fn hyper_mode(p: &Planner) -> HyperMode {
    let initial = Hyperparameters::isotropic(
        p.kernel.signal_var,
        p.kernel.lengthscale,
        p.kernel.noise_var,
    );
    if p.kernel.fit {
        HyperMode::Fit {
            initial,
            bounds: DEFAULT_HYPER_BOUNDS,
            starts: 2,
            max_iters: 40,
            min_points: 3,
            ard: p.kernel.ard,
        }
    } else {
        HyperMode::Fixed(initial)
    }
}

/// `E(theta)` of `[planner.prior_sigma]`, centred on no shift and unit scale.
pub fn theta_prior(p: &Planner) -> ThetaPrior {
    ThetaPrior::centred(Theta {
        dx_m: p.prior_sigma.dx_m,
        dy_m: p.prior_sigma.dy_m,
        df_n: p.prior_sigma.df_n,
        scale: p.prior_sigma.s_q,
    })
}

/// The optimiser's return rule for `[planner] recommend`, with `auto` resolved for the
/// deployment's `[scorer] method`.
pub fn recommend(rule: RecommendRule, scorer: ScorerMethod) -> Recommend {
    match rule {
        RecommendRule::Auto => recommend(scorer.return_rule(), scorer),
        RecommendRule::PosteriorMax => Recommend::PosteriorMax,
        RecommendRule::ObservedPosteriorMax => Recommend::ObservedPosteriorMax,
        RecommendRule::PlateauCentre => Recommend::PlateauCentre,
        RecommendRule::PlateauForcePeak => Recommend::PlateauForcePeak,
        RecommendRule::BestObserved => Recommend::BestObserved,
    }
}

/// The optimiser's configuration for `request` under `[planner]`, for a deployment whose
/// quality scores come from `scorer`.
pub fn bo_config(
    p: &Planner,
    scorer: ScorerMethod,
    request: &ScanRequest,
) -> Result<BoConfig, SetupError> {
    let region = region(p)?;
    let space = match (request.vars, request.fixed_force_n) {
        (VarsChoice::Xy, Some(f)) => SearchSpace::xy_at_force(region, f)?,
        (VarsChoice::Xy, None) => SearchSpace::xy_at_force(region, f64::NAN)?,
        (VarsChoice::Xyf, _) => SearchSpace::xyf(region)?,
    };
    let mut c = BoConfig::paper(space);
    c.xi = p.xi;
    c.max_evaluations = request.max_evals;
    c.quality_threshold = Some(p.quality_threshold);
    c.ei_tolerance = p.ei_tolerance;
    c.hyper = hyper_mode(p);
    c.seed = p.seed;
    c.exploit = Exploit {
        evaluations: p.exploit_evals as usize,
        xi: p.exploit_xi,
    };
    c.recommend = recommend(p.recommend, scorer);
    c.validate()?;
    Ok(c)
}

/// A relative path is taken relative to the working directory, as given.
pub fn resolve(path: &str) -> PathBuf {
    Path::new(path).to_path_buf()
}

/// The largest demonstrations file read (far more than
/// [`sono_bo::prior::MAX_DEMONSTRATIONS`] lines need, comments included).
pub const DEMOS_FILE_BYTES: u64 = 64 * 1024;

/// Reads a demonstrations file: a regular file of at most [`DEMOS_FILE_BYTES`], UTF-8.
pub fn read_demos(path: &str) -> Result<String, SetupError> {
    use std::io::Read;
    let bad = |reason: String| SetupError::DemosUnreadable {
        path: path.to_string(),
        reason,
    };
    let file = std::fs::File::open(resolve(path)).map_err(|e| bad(e.to_string()))?;
    if !file.metadata().map_err(|e| bad(e.to_string()))?.is_file() {
        return Err(bad("not a regular file".into()));
    }
    let mut bytes = Vec::new();
    file.take(DEMOS_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| bad(e.to_string()))?;
    if bytes.len() as u64 > DEMOS_FILE_BYTES {
        return Err(bad(format!(
            "more than the {DEMOS_FILE_BYTES} bytes a demonstrations file may have"
        )));
    }
    String::from_utf8(bytes).map_err(|_| bad("not UTF-8 text".into()))
}

/// Fits the expert prior to demonstrations text (`path` names it in errors).
pub fn expert_prior(
    path: &str,
    text: &str,
    region: Region,
    theta_prior: ThetaPrior,
    hyper: &HyperMode,
    seed: u64,
) -> Result<ExpertPrior, SetupError> {
    let lined = parse_demonstration_lines(text).map_err(|e| SetupError::DemosInvalid {
        path: path.to_string(),
        line: e.line,
        reason: e.kind.to_string(),
    })?;
    // A pose outside the search region (a file in millimetres, another rig's) would leave the
    // prior's mean about 0 over the whole box: the expert prior silently the zero prior.
    for (line, d) in &lined {
        let p = d.pose;
        if !(region.x_m.admits(p.x_m)
            && region.y_m.admits(p.y_m)
            && region.force_n.admits(p.force_n))
        {
            return Err(SetupError::DemosInvalid {
                path: path.to_string(),
                line: *line,
                reason: format!(
                    "pose x {} m, y {} m, {} N lies outside the search region x [{}, {}] m, \
                     y [{}, {}] m, [{}, {}] N (metres and newtons, this rig's region frame)",
                    p.x_m,
                    p.y_m,
                    p.force_n,
                    region.x_m.lo,
                    region.x_m.hi,
                    region.y_m.lo,
                    region.y_m.hi,
                    region.force_n.lo,
                    region.force_n.hi
                ),
            });
        }
    }
    let demos: Vec<_> = lined.into_iter().map(|(_, d)| d).collect();
    if demos.is_empty() {
        return Err(SetupError::DemosInvalid {
            path: path.to_string(),
            line: text.lines().count().max(1),
            reason: "no demonstrations after the header".to_string(),
        });
    }
    Ok(ExpertPrior::fit(region, &demos, theta_prior, hyper, seed)?)
}

/// The prior of a scan: zero, or the expert prior fitted to `demos` (path and text).
pub fn prior(
    choice: PriorChoice,
    demos: Option<(&str, &str)>,
    config: &BoConfig,
    theta_prior: ThetaPrior,
) -> Result<Prior, SetupError> {
    match (choice, demos) {
        (PriorChoice::Zero, _) => Ok(Prior::Zero),
        (PriorChoice::Expert, Some((path, text))) => Ok(Prior::Expert(Box::new(expert_prior(
            path,
            text,
            config.space.region,
            theta_prior,
            &prior_fit_mode(&config.hyper),
            config.seed,
        )?))),
        (PriorChoice::Expert, None) => Err(SetupError::DemosUnreadable {
            path: String::new(),
            reason: "the expert prior needs a demonstrations file".to_string(),
        }),
    }
}

/// Starts of the hyperparameter fit of the expert prior's GP (at least).
pub const PRIOR_FIT_STARTS: usize = 8;

/// The hyperparameter mode of the expert prior's fit: the scan's, with at least
/// [`PRIOR_FIT_STARTS`] starts. The prior is fitted once per scan, and its likelihood has
/// several local optima on a handful of demonstrations from different subjects: with 2 starts
/// the planner's seed decided which one (seed 1 of config/sono.toml found an interpolating fit,
/// noise 1e-6, whose mean peaks at 1.03 between the subjects' clusters, and scans of P1 then
/// missed the bladder in 4 of 12 seeds); 8 starts find the same optimum for every seed tried.
pub fn prior_fit_mode(hyper: &HyperMode) -> HyperMode {
    let mut mode = *hyper;
    if let HyperMode::Fit { starts, ard, .. } = &mut mode {
        *starts = (*starts).max(PRIOR_FIT_STARTS);
        // One length scale: ten demonstrations from several subjects do not determine one per
        // axis.
        *ard = false;
    }
    mode
}

/// FNV-1a, 64 bits, as 16 hex digits: identifies a demonstrations file's content in the log.
pub fn fnv1a64(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}
