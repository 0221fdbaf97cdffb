//! `sono-hil table2`: the whole of the paper's Table II on the HIL phantoms: 3 phantoms x 2
//! quality methods x 3 variants x {zero, expert} prior, `--seeds` scans each (all scans in
//! parallel), with the paper's numbers beside ours, the quality-map figures (Fig. 4) and the
//! force statistics (Fig. 5).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde_json::{Value, json};
use sono_bo::Recommend;

use crate::cmd_eval::DEFAULT_DEMOS;
use crate::eval::plot::{ForceGroup, five_numbers, force_figure, map_figure};
use crate::eval::quality::{QualityMethod, load_model, model_path};
use crate::eval::report::{median_metrics, truth_json};
use crate::eval::scan::{
    Evaluators, Metrics, PriorChoice, Run, ScanSpec, Strategy, Truth, Vars, expert_prior,
    region_of, run_scan,
};
use crate::util::{default_threads, load_phantom, parallel_map};

/// The paper's Table II: `[quality][vars][prior]` -> D1, D5, D10, D20, top quality, ZNCC
/// (quality: segmentation, learned; vars: f < f*, f = f*, free; prior: zero, expert).
const PAPER: [[[[f64; 6]; 2]; 3]; 2] = [
    [
        [
            [0.382, 0.944, 1.430, 1.931, 0.684, 0.689],
            [0.291, 0.692, 0.941, 1.205, 0.782, 0.782],
        ],
        [
            [0.132, 0.609, 0.963, 1.651, 0.911, 0.811],
            [0.103, 0.531, 0.785, 1.308, 0.911, 0.920],
        ],
        [
            [0.396, 1.016, 1.919, 3.336, 0.711, 0.733],
            [0.404, 0.991, 1.379, 2.158, 0.799, 0.801],
        ],
    ],
    [
        [
            [0.280, 0.370, 0.600, 1.030, 0.690, 0.717],
            [0.130, 0.290, 0.570, 1.010, 0.750, 0.817],
        ],
        [
            [0.120, 0.240, 0.390, 0.710, 0.950, 0.876],
            [0.050, 0.090, 0.180, 0.970, 0.980, 0.959],
        ],
        [
            [0.130, 0.270, 0.820, 1.320, 0.823, 0.821],
            [0.040, 0.280, 0.760, 1.600, 0.910, 0.889],
        ],
    ],
];

/// The reproduction targets of the headline row (expert prior, learned quality, (x, y, f)).
struct Targets;

impl Targets {
    const TOP: f64 = 0.95;
    const ZNCC: f64 = 0.92;
    const D: [f64; 4] = [0.03, 0.20, 0.50, 1.20];
    const POSITION_PCT: f64 = 99.3;
    const FORCE_PCT: f64 = 99.0;
    const EVALS_TO_Q90: f64 = 15.0;
}

/// Arguments of `sono-hil table2`.
#[derive(Debug, clap::Args)]
#[command(after_help = "\
Writes DIR/table2.md (medians over phantoms and seeds beside the paper's Table II, accuracies,
per-phantom rows, force statistics), DIR/table2.json (every run with its acquired poses),
DIR/maps/<phantom>_<quality>_<vars>_<prior>.png (GT map | estimated map, first seed) and
DIR/forces.png (acquired forces of the (x, y, f) scans).")]
pub struct Args {
    /// Output directory (created if missing; files in it are replaced).
    #[arg(long)]
    pub out: PathBuf,
    /// Scans per (phantom, quality, variant, prior).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub seeds: u32,
    /// N_max: evaluations per scan.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub max_evals: u32,
    /// The phantoms.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "hil-tests/phantoms/P0.toml,hil-tests/phantoms/P1.toml,hil-tests/phantoms/P2.toml"
    )]
    pub phantoms: Vec<PathBuf>,
    /// Quality methods (Table II has segmentation and learned).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "segmentation,learned"
    )]
    pub qualities: Vec<QualityMethod>,
    /// Demonstrations of the expert prior.
    #[arg(long, default_value = DEFAULT_DEMOS)]
    pub demos: PathBuf,
    /// The network for the learned quality.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Frames rendered and scored per evaluation (K); the median is observed.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub renders: u32,
    /// Which pose a scan returns as best (the paper's planner: best-observed).
    /// [default: plateau-force-peak for learned and truth, plateau-centre for segmentation]
    #[arg(long, value_enum)]
    pub returned: Option<Recommend>,
    /// The first seed.
    #[arg(long, default_value_t = 0)]
    pub first_seed: u64,
    /// How the BO spends its budget (shared with `eval`).
    #[command(flatten)]
    pub strategy: Strategy,
    /// Worker threads (default: all cores); the results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

struct Job {
    phantom: usize,
    spec: ScanSpec,
    seed: u64,
}

struct Done {
    job: Job,
    run: Run,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let phantoms = args
        .phantoms
        .iter()
        .map(|p| load_phantom(p).with_context(|| p.display().to_string()))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let truths: Vec<Truth> = phantoms.iter().map(Truth::of).collect();
    let region = region_of(&phantoms[0])?;
    let expert = expert_prior(&args.demos, region)?;
    let model = model_path(&args.model);
    if args.qualities.contains(&QualityMethod::Learned) {
        load_model(&model)?;
    }
    let strategy = args.strategy;
    let mut jobs = Vec::new();
    for phantom in 0..phantoms.len() {
        for &quality in &args.qualities {
            for vars in Vars::ALL {
                for prior in [PriorChoice::Zero, PriorChoice::Expert] {
                    for s in 0..u64::from(args.seeds) {
                        jobs.push(Job {
                            phantom,
                            spec: ScanSpec {
                                vars,
                                quality,
                                prior,
                                max_evals: args.max_evals as usize,
                                returned: args.returned.unwrap_or(quality.default_returned()),
                                strategy,
                                base: None,
                            },
                            seed: args.first_seed + s,
                        });
                    }
                }
            }
        }
    }
    let threads = args.threads.unwrap_or_else(default_threads);
    eprintln!("table2: {} scans on {threads} threads", jobs.len());
    let results = parallel_map(
        jobs.len(),
        threads,
        || Evaluators::new(model.clone(), args.renders as usize),
        |evs, i| -> anyhow::Result<Run> {
            let j = &jobs[i];
            let ev = evs.get(j.spec.quality)?;
            let (p, t) = (&phantoms[j.phantom], &truths[j.phantom]);
            run_scan(p, t, &j.spec, Some(&expert), ev, j.seed).with_context(|| {
                format!(
                    "{} {} {} {} seed {}",
                    p.name,
                    j.spec.quality.name(),
                    j.spec.vars.name(),
                    j.spec.prior.name(),
                    j.seed
                )
            })
        },
    );
    let mut done = Vec::with_capacity(jobs.len());
    for (job, r) in jobs.into_iter().zip(results) {
        done.push(Done { job, run: r? });
    }
    let wall_s = t0.elapsed().as_secs_f64();
    std::fs::create_dir_all(args.out.join("maps"))
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let names: Vec<&str> = phantoms.iter().map(|p| p.name.as_str()).collect();
    write_maps(&args.out, &done, &names, &truths)?;
    let force_rows = write_forces(&args.out, &done, &names, &truths, &args.qualities)?;
    let json = table_json(&args, &done, &names, &truths, wall_s);
    std::fs::write(
        args.out.join("table2.json"),
        serde_json::to_string(&json)? + "\n",
    )
    .context("cannot write table2.json")?;
    let md = markdown(&args, &done, &names, &truths, &force_rows, wall_s);
    std::fs::write(args.out.join("table2.md"), &md).context("cannot write table2.md")?;
    print!("{md}");
    Ok(())
}

fn select(
    done: &[Done],
    quality: QualityMethod,
    vars: Vars,
    prior: PriorChoice,
    phantom: Option<usize>,
) -> Vec<&Metrics> {
    done.iter()
        .filter(|d| {
            d.job.spec.quality == quality
                && d.job.spec.vars == vars
                && d.job.spec.prior == prior
                && phantom.is_none_or(|p| p == d.job.phantom)
        })
        .map(|d| &d.run.metrics)
        .collect()
}

fn write_maps(out: &Path, done: &[Done], names: &[&str], truths: &[Truth]) -> anyhow::Result<()> {
    let first = done.iter().map(|d| d.job.seed).min().unwrap_or(0);
    for d in done.iter().filter(|d| d.job.seed == first) {
        let s = &d.job.spec;
        let file = format!(
            "{}_{}_{}_{}.png",
            names[d.job.phantom],
            s.quality.name(),
            s.vars.name(),
            s.prior.name()
        );
        let t = &truths[d.job.phantom];
        map_figure(
            &out.join("maps").join(file),
            &t.map,
            &d.run.estimated_map,
            &d.run.acquired,
            &d.run.returned,
            &t.optimum,
        )?;
    }
    Ok(())
}

/// One row of the force statistics.
struct ForceRow {
    phantom: String,
    quality: QualityMethod,
    prior: PriorChoice,
    best_n: f64,
    acquired: [f64; 5],
    mean: f64,
    sd: f64,
    returned_mean: f64,
    accuracy_pct: f64,
}

fn write_forces(
    out: &Path,
    done: &[Done],
    names: &[&str],
    truths: &[Truth],
    qualities: &[QualityMethod],
) -> anyhow::Result<Vec<ForceRow>> {
    let mut groups = Vec::new();
    let mut rows = Vec::new();
    for (p, name) in names.iter().enumerate() {
        for &quality in qualities {
            for prior in [PriorChoice::Zero, PriorChoice::Expert] {
                let runs: Vec<&Run> = done
                    .iter()
                    .filter(|d| {
                        d.job.phantom == p
                            && d.job.spec.quality == quality
                            && d.job.spec.vars == Vars::Xyf
                            && d.job.spec.prior == prior
                    })
                    .map(|d| &d.run)
                    .collect();
                let forces: Vec<f64> = runs
                    .iter()
                    .flat_map(|r| r.acquired.iter().map(|a| a.force_n))
                    .collect();
                let best_n = truths[p].optimum.force_n;
                if let Some(five) = five_numbers(&forces) {
                    let n = forces.len() as f64;
                    let mean = forces.iter().sum::<f64>() / n;
                    let sd = (forces.iter().map(|f| (f - mean).powi(2)).sum::<f64>()
                        / (n - 1.0).max(1.0))
                    .sqrt();
                    let ret: Vec<f64> = runs.iter().map(|r| r.returned.force_n).collect();
                    let returned_mean = ret.iter().sum::<f64>() / ret.len() as f64;
                    rows.push(ForceRow {
                        phantom: name.to_string(),
                        quality,
                        prior,
                        best_n,
                        acquired: five,
                        mean,
                        sd,
                        returned_mean,
                        accuracy_pct: 100.0 * (1.0 - (mean - best_n).abs() / best_n),
                    });
                }
                groups.push(ForceGroup {
                    forces_n: forces,
                    best_n,
                });
            }
        }
    }
    force_figure(&out.join("forces.png"), &groups, (8.0, 20.0))?;
    Ok(rows)
}

fn table_json(args: &Args, done: &[Done], names: &[&str], truths: &[Truth], wall_s: f64) -> Value {
    let runs: Vec<Value> = done
        .iter()
        .map(|d| {
            let s = &d.job.spec;
            let mut v = serde_json::to_value(&d.run).expect("runs serialise");
            let o = v.as_object_mut().expect("a run is an object");
            o.insert("phantom".into(), json!(names[d.job.phantom]));
            o.insert("quality".into(), json!(s.quality.name()));
            o.insert("vars".into(), json!(s.vars.name()));
            o.insert("prior".into(), json!(s.prior.name()));
            v
        })
        .collect();
    let mut rows = Vec::new();
    for &q in &args.qualities {
        for vars in Vars::ALL {
            for prior in [PriorChoice::Zero, PriorChoice::Expert] {
                rows.push(json!({
                    "quality": q.name(),
                    "vars": vars.name(),
                    "prior": prior.name(),
                    "median": median_metrics(&select(done, q, vars, prior, None)),
                }));
            }
        }
    }
    json!({
        "seeds": args.seeds,
        "first_seed": args.first_seed,
        "max_evals": args.max_evals,
        "renders_per_evaluation": args.renders,
        "returned_pose": args.returned.map_or("per-quality", Recommend::as_str),
        "xi": args.strategy.xi,
        "exploit_last": args.strategy.exploit_last,
        "exploit_xi": args.strategy.exploit_xi,
        "zero_start": args.strategy.zero_start,
        "ard": args.strategy.ard,
        "wall_s": wall_s,
        "truth": names.iter().zip(truths).map(|(n, t)| (n.to_string(), truth_json(t)))
            .collect::<serde_json::Map<_, _>>(),
        "medians": rows,
        "runs": runs,
    })
}

fn paper_row(q: QualityMethod, vars: Vars, prior: PriorChoice) -> Option<[f64; 6]> {
    let qi = match q {
        QualityMethod::Segmentation => 0,
        QualityMethod::Learned => 1,
        QualityMethod::Truth => return None,
    };
    let vi = match vars {
        Vars::XyLow => 0,
        Vars::XyBest => 1,
        Vars::Xyf => 2,
    };
    Some(PAPER[qi][vi][prior as usize])
}

fn ours_row(m: &Metrics) -> [f64; 6] {
    [m.d1, m.d5, m.d10, m.d20, m.top_quality, m.zncc]
}

fn quality_label(q: QualityMethod) -> &'static str {
    match q {
        QualityMethod::Segmentation => "Segmentation (q_S)",
        QualityMethod::Learned => "Learned (q_E)",
        QualityMethod::Truth => "q* (truth)",
    }
}

fn markdown(
    args: &Args,
    done: &[Done],
    names: &[&str],
    truths: &[Truth],
    forces: &[ForceRow],
    wall_s: f64,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Table II on the HIL phantoms\n");
    let _ = writeln!(
        s,
        "`sono-hil table2 --out {} --seeds {} --max-evals {} --renders {}{} \
         --xi {} --exploit-last {} --exploit-xi {} --zero-start {} --ard {}`: \
         {} scans, wall time {:.0} s. Each cell: **median of ours** over phantoms ({}) and \
         seeds, then (the paper's mean over its 3 phantoms x 3 tests). Each evaluation \
         observes the median of {} rendered frames' scores. Returned pose: {}.\n",
        args.out.display(),
        args.seeds,
        args.max_evals,
        args.renders,
        args.returned
            .map_or(String::new(), |r| format!(" --returned {}", r.as_str())),
        args.strategy.xi,
        args.strategy.exploit_last,
        args.strategy.exploit_xi,
        args.strategy.zero_start.as_str(),
        args.strategy.ard,
        done.len(),
        wall_s,
        names.join(", "),
        args.renders,
        args.returned.map_or(
            "learned: plateau-force-peak, segmentation: plateau-centre (each method's default)",
            Recommend::as_str
        )
    );
    for (n, t) in names.iter().zip(truths) {
        let _ = writeln!(
            s,
            "- {n}: optimum x = {:.4} m, y = {:.4} m, f* = {:.2} N, q* = {:.3}",
            t.optimum.x_m, t.optimum.y_m, t.optimum.force_n, t.q
        );
    }
    let _ = writeln!(
        s,
        "\n| Quality | Variables | Prior | D1 | D5 | D10 | D20 | Top quality | ZNCC |\n\
         |---|---|---|---|---|---|---|---|---|"
    );
    let mut finding = Vec::new();
    for &q in &args.qualities {
        for vars in Vars::ALL {
            let mut pair = [None, None];
            for prior in [PriorChoice::Zero, PriorChoice::Expert] {
                let Some(m) = median_metrics(&select(done, q, vars, prior, None)) else {
                    continue;
                };
                let ours = ours_row(&m);
                let paper = paper_row(q, vars, prior);
                let cells: Vec<String> = (0..6)
                    .map(|k| match paper {
                        Some(p) => format!("**{:.3}** ({:.3})", ours[k], p[k]),
                        None => format!("**{:.3}**", ours[k]),
                    })
                    .collect();
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} |",
                    quality_label(q),
                    vars.paper_label(),
                    prior.name(),
                    cells.join(" | ")
                );
                pair[prior as usize] = Some(m);
            }
            if let [Some(z), Some(e)] = pair {
                finding.push((q, vars, z, e));
            }
        }
    }
    let _ = writeln!(
        s,
        "\n## Expert prior vs zero prior (the paper's finding)\n\n\
         | Quality | Variables | Top quality zero -> expert | ZNCC zero -> expert | Expert better on both |\n\
         |---|---|---|---|---|"
    );
    for (q, vars, z, e) in &finding {
        let both = e.top_quality >= z.top_quality && e.zncc > z.zncc;
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} -> {:.3} | {:.3} -> {:.3} | {} |",
            quality_label(*q),
            vars.paper_label(),
            z.top_quality,
            e.top_quality,
            z.zncc,
            e.zncc,
            if both { "yes" } else { "**no**" }
        );
    }
    let _ = writeln!(
        s,
        "\n## Returned pose and speed (medians)\n\n\
         | Quality | Variables | Prior | q* returned | Position acc. % | Force acc. % | Evals to q* >= 0.9 | Evaluations | Wall s/scan |\n\
         |---|---|---|---|---|---|---|---|---|"
    );
    for &q in &args.qualities {
        for vars in Vars::ALL {
            for prior in [PriorChoice::Zero, PriorChoice::Expert] {
                let Some(m) = median_metrics(&select(done, q, vars, prior, None)) else {
                    continue;
                };
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {:.3} | {:.2} | {:.2} | {} | {:.0} | {:.2} |",
                    quality_label(q),
                    vars.paper_label(),
                    prior.name(),
                    m.returned_q_true,
                    m.position_accuracy_pct,
                    m.force_accuracy_pct,
                    m.evals_to_q90
                        .map_or("never (median)".to_string(), |v| format!("{v:.0}")),
                    m.evaluations,
                    m.wall_s
                );
            }
        }
    }
    if args.qualities.contains(&QualityMethod::Learned) {
        let sel = select(
            done,
            QualityMethod::Learned,
            Vars::Xyf,
            PriorChoice::Expert,
            None,
        );
        if let Some(m) = median_metrics(&sel) {
            let check = |ok: bool| if ok { "met" } else { "**missed**" };
            let _ = writeln!(
                s,
                "\n## Targets: expert prior, learned quality, (x, y, f)\n\n\
                 | Metric | Ours (median) | Target | Paper | |\n|---|---|---|---|---|"
            );
            let rows: [(&str, f64, String, String, bool); 10] = [
                (
                    "Top quality",
                    m.top_quality,
                    format!(">= {}", Targets::TOP),
                    "0.910".into(),
                    m.top_quality >= Targets::TOP,
                ),
                (
                    "ZNCC",
                    m.zncc,
                    format!(">= {}", Targets::ZNCC),
                    "0.889".into(),
                    m.zncc >= Targets::ZNCC,
                ),
                (
                    "D1",
                    m.d1,
                    format!("<= {}", Targets::D[0]),
                    "0.04".into(),
                    m.d1 <= Targets::D[0],
                ),
                (
                    "D5",
                    m.d5,
                    format!("<= {}", Targets::D[1]),
                    "0.28".into(),
                    m.d5 <= Targets::D[1],
                ),
                (
                    "D10",
                    m.d10,
                    format!("<= {}", Targets::D[2]),
                    "0.76".into(),
                    m.d10 <= Targets::D[2],
                ),
                (
                    "D20",
                    m.d20,
                    format!("<= {}", Targets::D[3]),
                    "1.60".into(),
                    m.d20 <= Targets::D[3],
                ),
                (
                    "Position accuracy %",
                    m.position_accuracy_pct,
                    format!(">= {}", Targets::POSITION_PCT),
                    "98.73".into(),
                    m.position_accuracy_pct >= Targets::POSITION_PCT,
                ),
                (
                    "Force accuracy %",
                    m.force_accuracy_pct,
                    format!(">= {}", Targets::FORCE_PCT),
                    "97.8".into(),
                    m.force_accuracy_pct >= Targets::FORCE_PCT,
                ),
                (
                    "Evals to q* >= 0.9",
                    m.evals_to_q90.unwrap_or(f64::INFINITY),
                    format!("<= {}", Targets::EVALS_TO_Q90),
                    "-".into(),
                    m.evals_to_q90.is_some_and(|e| e <= Targets::EVALS_TO_Q90),
                ),
                (
                    "q* of the returned pose",
                    m.returned_q_true,
                    "-".into(),
                    "-".into(),
                    true,
                ),
            ];
            for (name, v, target, paper, ok) in rows {
                let _ = writeln!(
                    s,
                    "| {name} | {v:.3} | {target} | {paper} | {} |",
                    if target == "-" { "" } else { check(ok) }
                );
            }
            let _ = writeln!(
                s,
                "\nPer phantom (median over seeds):\n\n\
                 | Phantom | Top | ZNCC | D1 | D5 | D10 | D20 | Pos % | Force % | Evals to 0.9 |\n\
                 |---|---|---|---|---|---|---|---|---|---|"
            );
            for (p, name) in names.iter().enumerate() {
                let sel = select(
                    done,
                    QualityMethod::Learned,
                    Vars::Xyf,
                    PriorChoice::Expert,
                    Some(p),
                );
                if let Some(m) = median_metrics(&sel) {
                    let _ = writeln!(
                        s,
                        "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {} |",
                        m.top_quality,
                        m.zncc,
                        m.d1,
                        m.d5,
                        m.d10,
                        m.d20,
                        m.position_accuracy_pct,
                        m.force_accuracy_pct,
                        m.evals_to_q90
                            .map_or("never".to_string(), |v| format!("{v:.0}"))
                    );
                }
            }
        }
    }
    let _ = writeln!(
        s,
        "\n## Forces of the (x, y, f) scans (Fig. 5)\n\n\
         `forces.png`: one box per phantom x quality x prior, left to right in the order of \
         this table (whiskers min-max, box quartiles, black median, red line f*, grey dots the \
         forces; axis 8 N at the bottom to 20 N at the top, grey line every 2 N). Acquired \
         forces of all seeds pooled; \"mean accuracy\" = 100 (1 - |mean - f*| / f*), the \
         paper's \"mean value accuracy\".\n\n\
         | Phantom | Quality | Prior | f* | min | q1 | median | q3 | max | mean +- sd | mean accuracy % | returned f (mean) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in forces {
        let a = r.acquired;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} +- {:.1} | {:.1} | {:.2} |",
            r.phantom,
            r.quality.name(),
            r.prior.name(),
            r.best_n,
            a[0],
            a[1],
            a[2],
            a[3],
            a[4],
            r.mean,
            r.sd,
            r.accuracy_pct,
            r.returned_mean
        );
    }
    let _ = writeln!(
        s,
        "\n## Quality maps (Fig. 4)\n\n`maps/<phantom>_<quality>_<vars>_<prior>.png` (first \
         seed): left the GT map q*(x, y, f*), right the estimated map (posterior mean at the \
         returned force), same colour scale (jet, q 0 blue to 1 red), plan view (x to the \
         right, y up); black dots the acquired poses, white disc with black centre the returned \
         pose, white cross the true optimum."
    );
    s
}
