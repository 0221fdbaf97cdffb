//! `sono-scorer`: scores every newest frame on `frames` and publishes `quality`; or, with
//! `score`, scores image files offline.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand, ValueEnum};
use sono_ipc::types::Namespace;
use sono_ipc::{Ipc, IpcSettings};
use sono_rt_config::{Config, ScorerMethod};
use sono_scorer::offline::score_files;
use sono_scorer::{Scorer, ServeOptions, serve};

/// The image-quality scorer of the robotic sonographer.
#[derive(Debug, Parser)]
#[command(name = "sono-scorer", version, args_conflicts_with_subcommands = true)]
struct Cli {
    /// Deployment file (`[scorer]`: method, model_path, threads; `[ipc]`: namespace). A
    /// relative model_path is taken from the working directory.
    #[arg(long)]
    config: Option<PathBuf>,
    /// IPC namespace, instead of the config's `ipc.namespace`.
    #[arg(long)]
    namespace: Option<String>,
    /// iceoryx2 root directory, instead of the config's `ipc.root_dir`.
    #[arg(long)]
    ipc_root_dir: Option<String>,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Scores PNG/JPEG files and prints q and the class probabilities of each.
    Score(ScoreArgs),
}

#[derive(Debug, clap::Args)]
struct ScoreArgs {
    /// Take method, model and threads from this deployment file.
    #[arg(long, conflicts_with = "model")]
    config: Option<PathBuf>,
    /// The ONNX model (its sidecar `<model>.json` next to it).
    #[arg(long)]
    model: Option<PathBuf>,
    /// The measure (default: the config's, or `learned`).
    #[arg(long, value_enum)]
    method: Option<Method>,
    /// Inference threads (default: the config's, or 1).
    #[arg(long)]
    threads: Option<usize>,
    /// Print a JSON array of {"file", "q", "probs"}.
    #[arg(long)]
    json: bool,
    /// Image files.
    #[arg(required = true)]
    files: Vec<PathBuf>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Method {
    /// The trained network q_E.
    Learned,
    /// The segmentation baseline q_S.
    Segmentation,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Some(Command::Score(args)) => {
            // A report: `sono-scorer score *.png | head` ends quietly.
            sono_rt_config::rt::exit_quietly_on_closed_pipe();
            score(args)
        }
        None => run(&cli),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("sono-scorer: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A relative path from the configuration, taken from the working directory (made absolute
/// so that errors show where it was looked for).
fn from_cwd(path: &str) -> PathBuf {
    let p = Path::new(path);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir().map_or_else(|_| p.to_path_buf(), |cwd| cwd.join(p))
    }
}

fn run(cli: &Cli) -> anyhow::Result<ExitCode> {
    let Some(config_path) = &cli.config else {
        bail!("--config FILE is required to run the scorer (or use `sono-scorer score FILE...`)");
    };
    let config = Config::load(config_path)?;
    sono_rt_config::logging::init(&config.logging)?;
    let namespace = match &cli.namespace {
        Some(ns) => Namespace::new(ns)?,
        None => config.namespace(),
    };
    let settings = IpcSettings {
        namespace,
        root_dir: cli.ipc_root_dir.clone().or(config.ipc.root_dir.clone()),
    };
    let s = &config.scorer;
    let mut scorer = Scorer::new(s.method, &from_cwd(&s.model_path), s.threads)?;
    let ipc = Ipc::open(&settings, "sono-scorer").context("opening IPC")?;
    let cleanup = ipc.cleanup_report();
    if cleanup.removed + cleanup.failed > 0 {
        tracing::info!(
            "dead nodes cleaned: {}, not cleaned: {}",
            cleanup.removed,
            cleanup.failed
        );
    }
    serve(&ipc, &mut scorer, &ServeOptions::default())?;
    Ok(ExitCode::SUCCESS)
}

/// Exit code for bad input: a file that cannot be scored, a bad config or model file.
const BAD_INPUT: u8 = 2;

fn score(args: &ScoreArgs) -> anyhow::Result<ExitCode> {
    let config = match args.config.as_ref().map(Config::load).transpose() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("sono-scorer: {e}");
            return Ok(ExitCode::from(BAD_INPUT));
        }
    };
    let method = match (args.method, &config) {
        (Some(Method::Learned), _) => ScorerMethod::Learned,
        (Some(Method::Segmentation), _) => ScorerMethod::Segmentation,
        (None, Some(c)) => c.scorer.method,
        (None, None) => ScorerMethod::Learned,
    };
    let model = match (&args.model, &config) {
        (Some(m), _) => Some(m.clone()),
        (None, Some(c)) if !c.scorer.model_path.is_empty() => Some(from_cwd(&c.scorer.model_path)),
        _ => None,
    };
    let threads = args
        .threads
        .or(config.as_ref().map(|c| c.scorer.threads))
        .unwrap_or(1);
    let mut scorer = match (method, model) {
        (ScorerMethod::Segmentation, _) => Scorer::segmentation(),
        (ScorerMethod::Learned, Some(model)) => match Scorer::new(method, &model, threads) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("sono-scorer: error: {e:#}");
                return Ok(ExitCode::from(BAD_INPUT));
            }
        },
        (ScorerMethod::Learned, None) => {
            bail!("the learned method needs --model FILE or --config FILE")
        }
    };
    let results = score_files(&mut scorer, &args.files);
    let mut failed = 0;
    let mut scores = Vec::new();
    for r in results {
        match r {
            Ok(s) => scores.push(s),
            Err(e) => {
                failed += 1;
                eprintln!("sono-scorer: {e}");
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&scores)?);
    } else {
        for s in &scores {
            let probs: Vec<String> = s.probs.iter().map(|p| format!("{p:.4}")).collect();
            println!("{}\tq {:.4}\tprobs {}", s.file, s.q, probs.join(" "));
        }
    }
    if failed > 0 {
        eprintln!(
            "sono-scorer: {failed} of {} file(s) could not be scored",
            args.files.len()
        );
        return Ok(ExitCode::from(BAD_INPUT));
    }
    Ok(ExitCode::SUCCESS)
}
