//! `sonoctl`: the thin operator client. It talks to the daemons only over IPC (and reads config
//! files); it never drives the arm itself, so it cannot bypass the controller's limits, and it
//! refuses moving commands, with a reason, when the controller is faulted or not enabled.

mod control;
mod exit;
mod link;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use sono_rt_config::Config;

use crate::exit::Exit;

#[derive(Parser)]
#[command(
    name = "sonoctl",
    version,
    about = "Operate the sono autonomous robotic ultrasound system"
)]
struct Cli {
    /// Deployment file (default: $SONO_CONFIG, else config/sono.toml).
    #[arg(long, global = true)]
    config: Option<std::path::PathBuf>,
    /// Override the config's ipc.namespace.
    #[arg(long, global = true)]
    namespace: Option<String>,
    /// Override the config's ipc.root_dir.
    #[arg(long, global = true)]
    ipc_root_dir: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The controller's state: mode, pose, force, settled, faults, loop statistics.
    Status {
        /// One JSON object (with --watch: one per line).
        #[arg(long)]
        json: bool,
        /// Keep printing, 5 times a second, until Ctrl-C.
        #[arg(long)]
        watch: bool,
    },
    /// Enable the drives (the controller must be Disabled and fault-free).
    Enable,
    /// Retract, then disable the drives.
    Disable,
    /// Emergency stop: quick stop now, latched until clear-fault.
    Estop,
    /// Clear latched faults and an EStop (the arm stays disabled until enable).
    ClearFault,
    /// Retract along the probe axis to the safe height.
    Retract,
    /// Hold the current position and force.
    Hold,
    /// Move the probe to region x, y (m) and press with FORCE (N).
    Goto {
        /// Region x, m.
        x_m: f64,
        /// Region y, m.
        y_m: f64,
        /// Contact force, N.
        force_n: f64,
        /// Wait until the controller reports settled.
        #[arg(long)]
        wait: bool,
        /// Give up waiting after this many seconds.
        #[arg(long, default_value_t = 30.0)]
        timeout_s: f64,
    },
    /// Deployment files.
    #[command(subcommand)]
    Config(ConfigCommand),
}

#[derive(Subcommand)]
enum ConfigCommand {
    /// Check a deployment file: parse and validate it, printing every problem with its line.
    Check {
        /// The file, e.g. config/sono.toml.
        file: std::path::PathBuf,
        /// Print the result as JSON: {"file", "ok", "problems": [{"key", "value", "message", "line"}]}.
        #[arg(long)]
        json: bool,
    },
}

fn config_path(cli: &Cli) -> std::path::PathBuf {
    cli.config
        .clone()
        .or_else(|| std::env::var_os("SONO_CONFIG").map(Into::into))
        .unwrap_or_else(|| "config/sono.toml".into())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Config(ConfigCommand::Check { file, json }) => config_check(file, *json),
        command => link::Link::open(
            &config_path(&cli),
            cli.namespace.as_deref(),
            cli.ipc_root_dir.as_deref(),
        )
        .and_then(|link| control::run(&link, command)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(exit) => exit.report(),
    }
}

fn config_check(file: &std::path::Path, json: bool) -> Result<(), Exit> {
    let result = Config::load(file);
    if json {
        let problems: Vec<_> = match &result {
            Ok(_) => Vec::new(),
            Err(e) => e
                .problems
                .iter()
                .map(|p| serde_json::json!({ "key": p.key, "value": p.value, "message": p.message, "line": p.line }))
                .collect(),
        };
        println!(
            "{}",
            serde_json::json!({ "file": file.display().to_string(), "ok": result.is_ok(), "problems": problems })
        );
    }
    match result {
        Ok(_) if !json => {
            println!("{}: ok", file.display());
            Ok(())
        }
        Ok(_) => Ok(()),
        Err(_) if json => Err(Exit::Quiet(2)),
        Err(e) => Err(Exit::BadInput(e.to_string())),
    }
}
