//! `sono-control --config FILE`: see the library docs.

use clap::Parser;

/// The 1 kHz force/position controller of the sono arm.
#[derive(Parser)]
#[command(name = "sono-control", version)]
struct Cli {
    /// Deployment file (e.g. config/sono.toml).
    #[arg(long)]
    config: std::path::PathBuf,
    /// Run without real-time guarantees when SCHED_FIFO, mlockall or affinity cannot be had
    /// (development only; the loop's timing is then not guaranteed).
    #[arg(long)]
    no_rt: bool,
    /// Override the config's `ipc.namespace`.
    #[arg(long)]
    namespace: Option<String>,
    /// Override the config's `ipc.root_dir`.
    #[arg(long)]
    ipc_root_dir: Option<String>,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let config = match sono_rt_config::Config::load(&cli.config) {
        Ok(config) => config,
        Err(e) => {
            eprintln!("{e}");
            return std::process::ExitCode::from(2);
        }
    };
    let options = sono_control::Options {
        no_rt: cli.no_rt,
        namespace: cli.namespace,
        ipc_root_dir: cli.ipc_root_dir,
    };
    match sono_control::run(&config, &options) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sono-control: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
