//! `sono-planner --config FILE` and `sono-planner fit-prior`: see the library docs.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// The Bayesian-optimisation planner of the sono robot.
#[derive(Parser)]
#[command(name = "sono-planner", version, args_conflicts_with_subcommands = true)]
struct Cli {
    /// Deployment file (e.g. config/sono.toml).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Override the config's `ipc.namespace`.
    #[arg(long)]
    namespace: Option<String>,
    /// Override the config's `ipc.root_dir`.
    #[arg(long)]
    ipc_root_dir: Option<String>,
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Fit the expert prior to a demonstrations file and print where its mean peaks (no patient
    /// shift) and the GP's hyperparameters.
    FitPrior {
        /// Demonstrations file (CSV `x_m,y_m,force_n,quality,subject`).
        #[arg(long)]
        demos: String,
        /// Deployment file: region, kernel, E(theta) and seed of `[planner]`.
        #[arg(long)]
        config: std::path::PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

fn load(path: &std::path::Path) -> Result<sono_rt_config::Config, ExitCode> {
    sono_rt_config::Config::load(path).map_err(|e| {
        eprintln!("{e}");
        ExitCode::from(2)
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Some(Cmd::FitPrior {
            demos,
            config,
            json,
        }) => {
            let config = match load(&config) {
                Ok(c) => c,
                Err(code) => return code,
            };
            match sono_planner::fit_prior(&config, &demos) {
                Ok(summary) if json => {
                    println!(
                        "{}",
                        serde_json::to_string_pretty(&summary).expect("serialisable")
                    );
                    ExitCode::SUCCESS
                }
                Ok(summary) => {
                    println!("{summary}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("sono-planner fit-prior: {e:#}");
                    // A demonstrations file that cannot be read or does not parse is bad input
                    // (2), as for every command; anything else failed (1).
                    let bad_input = e.chain().any(|c| {
                        matches!(
                            c.downcast_ref::<sono_planner::setup::SetupError>(),
                            Some(
                                sono_planner::setup::SetupError::DemosUnreadable { .. }
                                    | sono_planner::setup::SetupError::DemosInvalid { .. }
                            )
                        )
                    });
                    ExitCode::from(if bad_input { 2 } else { 1 })
                }
            }
        }
        None => {
            let Some(path) = cli.config else {
                eprintln!("sono-planner: --config FILE is required (or a subcommand, see --help)");
                return ExitCode::from(2);
            };
            let config = match load(&path) {
                Ok(c) => c,
                Err(code) => return code,
            };
            if let Err(e) = sono_rt_config::logging::init(&config.logging) {
                eprintln!("sono-planner: {e}");
                return ExitCode::from(2);
            }
            let options = sono_planner::Options {
                namespace: cli.namespace,
                ipc_root_dir: cli.ipc_root_dir,
            };
            match sono_planner::run(&config, &options) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    tracing::error!("{e:#}");
                    // Another planner on the scan-log directory needs a human, as a bad config
                    // does: exit 2, which the unit does not restart.
                    let in_use = matches!(
                        e.downcast_ref::<sono_planner::log::LogError>(),
                        Some(sono_planner::log::LogError::InUse { .. })
                    );
                    if in_use {
                        ExitCode::from(2)
                    } else {
                        ExitCode::FAILURE
                    }
                }
            }
        }
    }
}
