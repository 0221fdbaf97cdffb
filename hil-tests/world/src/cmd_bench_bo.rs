//! `sono-hil bench-bo`: the pieces of the optimiser benchmark against scikit-optimize and
//! BoTorch (hil-tests/world/bench/): the timed BO iteration on a shared history, and q* of a
//! phantom as a line-oriented server, so that the Python optimisers maximise the same objective.

use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use sono_bo::{BoConfig, Observation, Optimizer, Pose, Prior, SearchSpace};
use sono_phantom::{Phantom, q_star};

use crate::cmd_eval::DEFAULT_DEMOS;
use crate::eval::quality::median;
use crate::eval::scan::{expert_prior, region_of};
use crate::util::load_phantom;

/// Arguments of `sono-hil bench-bo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to run.
    #[command(subcommand)]
    pub what: What,
}

/// The benchmark's parts.
#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// Time one BO iteration (observe: MAP of theta + GP fit; suggest: EI maximisation) at n
    /// observations in (x, y, f), and write the histories for the Python baselines.
    Iteration(IterationArgs),
    /// Read `x_m y_m force_n` lines on stdin, write q* of each on stdout (one line each).
    Qstar(QstarArgs),
    /// Write the random phantom variant of a seed as a phantom file (bladders off the centre,
    /// where a search that starts at the centre of the box gets no head start).
    Variant(VariantArgs),
}

/// Arguments of `bench-bo variant`.
#[derive(Debug, clap::Args)]
pub struct VariantArgs {
    /// Seed of `Phantom::random_variant` (the shipped demonstrations use 7001-7006).
    #[arg(long)]
    pub seed: u64,
    /// Output phantom file (TOML).
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `bench-bo iteration`.
#[derive(Debug, clap::Args)]
pub struct IterationArgs {
    /// Phantom whose q* gives the observed qualities.
    #[arg(long)]
    pub phantom: PathBuf,
    /// Demonstrations of the expert prior.
    #[arg(long, default_value = DEFAULT_DEMOS)]
    pub demos: PathBuf,
    /// Observation counts n (the n-th observation is the timed one).
    #[arg(long, value_delimiter = ',', default_value = "10,25,50")]
    pub sizes: Vec<usize>,
    /// Timed repetitions per size.
    #[arg(long, default_value_t = 30)]
    pub reps: usize,
    /// Write the histories here (JSON: {"<n>": [[x_m, y_m, force_n, q], ...]}).
    #[arg(long)]
    pub history_out: PathBuf,
}

/// Arguments of `bench-bo qstar`.
#[derive(Debug, clap::Args)]
pub struct QstarArgs {
    /// Phantom file.
    #[arg(long)]
    pub phantom: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Iteration(a) => iteration(a),
        What::Qstar(a) => qstar(a),
        What::Variant(a) => {
            let mut p = Phantom::random_variant(a.seed);
            p.name = format!("V{}", a.seed);
            std::fs::write(&a.out, p.to_toml_string())
                .with_context(|| format!("cannot write {}", a.out.display()))
        }
    }
}

fn qstar(args: QstarArgs) -> anyhow::Result<()> {
    let phantom = load_phantom(&args.phantom)?;
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    for (i, line) in stdin.lock().lines().enumerate() {
        let line = line.context("reading stdin")?;
        let v: Vec<f64> = line
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .with_context(|| format!("line {}: expected `x_m y_m force_n`", i + 1))?;
        if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
            bail!(
                "line {}: expected three finite numbers `x_m y_m force_n`",
                i + 1
            );
        }
        writeln!(out, "{}", q_star(&phantom, v[0], v[1], v[2]))?;
        out.flush()?;
    }
    Ok(())
}

fn iteration(args: IterationArgs) -> anyhow::Result<()> {
    let phantom = load_phantom(&args.phantom)?;
    let region = region_of(&phantom)?;
    // The shipped kernel (ARD, `BoConfig::ours`) and the paper's isotropic one: the fit of the
    // per-axis length scales is most of the difference.
    let ours = BoConfig::ours(SearchSpace::xyf(region)?);
    let config = BoConfig::paper(ours.space);
    let expert = expert_prior(&args.demos, region)?;
    let mut histories = serde_json::Map::new();
    let mut rows = Vec::new();
    for &n in &args.sizes {
        if n < 2 {
            bail!("--sizes: each n must be at least 2");
        }
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
        let obs: Vec<Observation> = (0..n)
            .map(|_| {
                let u: Vec<f64> = (0..3).map(|_| rng.random()).collect();
                let pose: Pose = config.space.denormalise(&u);
                Observation {
                    pose,
                    quality: q_star(&phantom, pose.x_m, pose.y_m, pose.force_n),
                }
            })
            .collect();
        histories.insert(
            n.to_string(),
            json!(
                obs.iter()
                    .map(|o| [o.pose.x_m, o.pose.y_m, o.pose.force_n, o.quality])
                    .collect::<Vec<_>>()
            ),
        );
        let (past, last) = obs.split_at(n - 1);
        let runs = [
            ("expert prior", ours, expert.clone()),
            ("zero prior", ours, Prior::Zero),
            ("expert prior, isotropic", config, expert.clone()),
            ("zero prior, isotropic", config, Prior::Zero),
        ];
        for (name, config, prior) in runs {
            let base = Optimizer::restore(config, prior, past)?;
            let mut total = Vec::with_capacity(args.reps);
            for _ in 0..args.reps.max(1) {
                let mut bo = base.clone();
                let t0 = Instant::now();
                bo.observe(last[0].pose, last[0].quality)?;
                std::hint::black_box(bo.suggest());
                total.push(t0.elapsed().as_secs_f64() * 1e3);
            }
            let mut sorted = total.clone();
            sorted.sort_by(f64::total_cmp);
            rows.push(json!({
                "optimizer": format!("sono-bo ({name})"),
                "n": n,
                "median_ms": median(&mut total),
                "min_ms": sorted[0],
                "max_ms": sorted[sorted.len() - 1],
                "reps": sorted.len(),
            }));
        }
    }
    std::fs::write(&args.history_out, serde_json::to_string(&histories)? + "\n")
        .with_context(|| format!("cannot write {}", args.history_out.display()))?;
    println!("{}", json!({ "phantom": phantom.name, "rows": rows }));
    Ok(())
}
