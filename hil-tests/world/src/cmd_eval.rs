//! `sono-hil eval`: the in-process, faster-than-real-time evaluation harness. For each seed, the
//! planner's BO loop runs on a phantom: every evaluation renders K frames at the suggested pose
//! (speckle seeded from the run's seed), scores them with the shipped network (q_E) or the
//! segmentation baseline (q_S), observes the median, until N_max or negligible EI; then the
//! Table II metrics of DESIGN.md "Metrics" against the phantom's ground truth.

use std::path::PathBuf;

use anyhow::Context;
use serde_json::json;
use sono_bo::Recommend;

use crate::eval::quality::{QualityMethod, model_path};
use crate::eval::report::{median_metrics, table, truth_json};
use crate::eval::scan::{
    Evaluators, PriorChoice, Run, ScanSpec, Strategy, Truth, Vars, expert_prior, region_of,
    run_scan,
};
use crate::util::{default_threads, load_phantom, parallel_map};

/// Default demonstrations file of the expert prior (relative to the working directory).
pub const DEFAULT_DEMOS: &str = "config/demos.csv";

/// Arguments of `sono-hil eval`.
#[derive(Debug, clap::Args)]
#[command(after_help = "\
Each evaluation observes the median of --renders frames' scores (different speckle seeds).
Every scan spends all --max-evals evaluations (no quality threshold, no stop on negligible EI,
so that D_n and ZNCC see the whole budget): EI with --xi, then the last --exploit-last with
--exploit-xi. The paper's loop: --exploit-last 0 --returned best-observed --ard false. Metrics follow DESIGN.md \"Metrics\": top_quality is the
largest true q* among acquired poses; `returned` the pose the scan returns (--returned) with
its true q*; ZNCC between q* on 31 x 31 at f* and the posterior mean at the returned force;
evals_to_q90 null when never reached. Runs of different seeds go in parallel.")]
pub struct Args {
    /// Phantom file (TOML, e.g. hil-tests/phantoms/P1.toml).
    #[arg(long)]
    pub phantom: PathBuf,
    /// Demonstrations of the expert prior (x_m,y_m,force_n,quality,subject).
    #[arg(long, default_value = DEFAULT_DEMOS)]
    pub demos: PathBuf,
    /// Prior of the BO.
    #[arg(long, value_enum)]
    pub prior: PriorChoice,
    /// Quality observed: the shipped network, the segmentation baseline, or q* itself.
    #[arg(long, value_enum)]
    pub quality: QualityMethod,
    /// Variables searched: (x, y) at f* - 4 N, (x, y) at f*, or (x, y, f).
    #[arg(long, value_enum)]
    pub vars: Vars,
    /// N_max: evaluations per scan.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub max_evals: u32,
    /// Number of scans (seeds first-seed, first-seed + 1, ...).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=10000))]
    pub seeds: u32,
    /// The first seed.
    #[arg(long, default_value_t = 0)]
    pub first_seed: u64,
    /// How the BO spends its budget (shared with `table2`).
    #[command(flatten)]
    pub strategy: Strategy,
    /// Frames rendered and scored per evaluation (K); the median is observed.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub renders: u32,
    /// Which pose a scan returns as best (the paper's planner: best-observed).
    /// [default: with --planner-config the file's `recommend`; otherwise plateau-force-peak
    /// for learned and truth, plateau-centre for segmentation]
    #[arg(long, value_enum)]
    pub returned: Option<Recommend>,
    /// The network (ONNX; its sidecar .json next to it) for --quality learned.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Worker threads (default: all cores); the results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Run the planner's own optimiser set-up from this deployment file's `[planner]` (BO
    /// settings, quality threshold and EI stop, kernel, E(theta), the expert prior fitted as
    /// the planner fits it) instead of the harness's: what `sono-planner` would do on this
    /// phantom (with --vars xyf; --xi/--exploit-*/--returned/--ard/--zero-start are then the file's). The BO seed
    /// of each scan is planner.seed + the scan's seed.
    #[arg(long)]
    pub planner_config: Option<PathBuf>,
}

/// The planner's BO configuration and prior from a deployment file (see `--planner-config`).
fn planner_setup(
    file: &std::path::Path,
    args: &Args,
) -> anyhow::Result<(sono_bo::BoConfig, Option<sono_bo::Prior>)> {
    use sono_planner::setup::{self, PriorChoice as P, ScanRequest, VarsChoice};
    anyhow::ensure!(args.vars == Vars::Xyf, "--planner-config needs --vars xyf");
    let config = sono_rt_config::Config::load(file)?;
    let p = &config.planner;
    let request = ScanRequest {
        prior: match args.prior {
            PriorChoice::Expert => P::Expert,
            PriorChoice::Zero => P::Zero,
        },
        vars: VarsChoice::Xyf,
        max_evals: args.max_evals as usize,
        fixed_force_n: None,
        demos_path: Some(args.demos.display().to_string()),
    };
    // `recommend = "auto"` follows the quality this evaluation observes, not the file's scorer.
    let bo = setup::bo_config(p, args.quality.scorer_method(), &request)?;
    let prior = match args.prior {
        PriorChoice::Zero => None,
        PriorChoice::Expert => {
            let path = args.demos.display().to_string();
            let text = setup::read_demos(&path)?;
            Some(setup::prior(
                request.prior,
                Some((&path, &text)),
                &bo,
                setup::theta_prior(p),
            )?)
        }
    };
    Ok((bo, prior))
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let phantom = load_phantom(&args.phantom)?;
    let region = region_of(&phantom)?;
    let (base, expert) = match &args.planner_config {
        Some(file) => {
            let (bo, prior) = planner_setup(file, &args)?;
            (Some(bo), prior)
        }
        None => (
            None,
            match args.prior {
                PriorChoice::Expert => Some(expert_prior(&args.demos, region)?),
                PriorChoice::Zero => None,
            },
        ),
    };
    // An explicit --returned wins; else the deployment file's rule (with --planner-config),
    // else the quality method's default. Every scan returns by `spec.returned`.
    let returned = match (args.returned, &base) {
        (Some(rule), _) => rule,
        (None, Some(b)) => b.recommend,
        (None, None) => args.quality.default_returned(),
    };
    let truth = Truth::of(&phantom);
    let spec = ScanSpec {
        vars: args.vars,
        quality: args.quality,
        prior: args.prior,
        max_evals: args.max_evals as usize,
        returned,
        strategy: args.strategy,
        base,
    };
    let model = model_path(&args.model);
    // Fail early (and once) on a missing network rather than in every worker.
    if args.quality == QualityMethod::Learned {
        crate::eval::quality::load_model(&model)?;
    }
    let seeds: Vec<u64> = (0..u64::from(args.seeds))
        .map(|i| args.first_seed + i)
        .collect();
    let threads = args.threads.unwrap_or_else(default_threads);
    let results = parallel_map(
        seeds.len(),
        threads,
        || Evaluators::new(model.clone(), args.renders as usize),
        |evs, i| -> anyhow::Result<Run> {
            let ev = evs.get(spec.quality)?;
            run_scan(&phantom, &truth, &spec, expert.as_ref(), ev, seeds[i])
                .with_context(|| format!("scan with seed {}", seeds[i]))
        },
    );
    let runs: Vec<Run> = results.into_iter().collect::<anyhow::Result<_>>()?;
    let metrics: Vec<_> = runs.iter().map(|r| &r.metrics).collect();
    let median = median_metrics(&metrics).context("no runs")?;
    if args.json {
        let out = json!({
            "phantom": phantom.name,
            "prior": args.prior.name(),
            "quality": args.quality.name(),
            "vars": args.vars.name(),
            "renders_per_evaluation": args.renders,
            "returned_pose": spec.returned,
            "strategy": spec.strategy,
            "truth": truth_json(&truth),
            "runs": runs,
            "median": median,
        });
        println!("{out}");
    } else {
        println!(
            "phantom {} ({}): optimum x = {:.4} m, y = {:.4} m, f = {:.2} N, q* = {:.3}",
            phantom.name,
            args.phantom.display(),
            truth.optimum.x_m,
            truth.optimum.y_m,
            truth.optimum.force_n,
            truth.q
        );
        println!(
            "{} prior, {} quality (median of {} frames), vars {}, N_max {}, returned: {}, {:?}",
            args.prior.name(),
            args.quality.name(),
            args.renders,
            args.vars.name(),
            args.max_evals,
            spec.returned.as_str(),
            spec.strategy
        );
        print!("{}", table(&runs, &median));
    }
    Ok(())
}
