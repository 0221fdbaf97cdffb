//! `sonoctl`: the thin operator client. It only talks to the daemons over IPC (and reads
//! config files); it never drives the arm itself, so it cannot bypass the controller's limits.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use sono_rt_config::Config;

/// Exit codes: 0 success, 1 the command failed, 2 bad usage or bad input file.
const EXIT_BAD_INPUT: u8 = 2;

#[derive(Parser)]
#[command(
    name = "sonoctl",
    version,
    about = "Operate the sono autonomous robotic ultrasound system"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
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

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Config(ConfigCommand::Check { file, json }) => config_check(&file, json),
    }
}

fn config_check(file: &std::path::Path, json: bool) -> ExitCode {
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
        Ok(_) => {
            if !json {
                println!("{}: ok", file.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            if !json {
                eprintln!("{e}");
            }
            ExitCode::from(EXIT_BAD_INPUT)
        }
    }
}
