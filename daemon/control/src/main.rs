//! `sono-control --config FILE`: see the library docs.

use clap::Parser;

/// The loop thread's small blocks (iceoryx2's per-loan one) from a lock-free pool, and its
/// calls into the system heap counted (`loop_stats.heap_allocations`).
#[global_allocator]
static ALLOCATOR: sono_control::rt_alloc::RtAllocator = sono_control::rt_alloc::RtAllocator;

/// The 1 kHz force/position controller of the sono arm.
#[derive(Parser)]
#[command(name = "sono-control", version)]
struct Cli {
    /// Deployment file (e.g. config/sono.toml).
    #[arg(long)]
    config: std::path::PathBuf,
    /// Real-time set-up: `required` refuses to run without SCHED_FIFO, affinity and locked
    /// memory; `best-effort` takes what it can (development, tests as non-root); `off` does
    /// not ask (the loop benchmark's baseline).
    #[arg(long, value_enum, default_value = "required")]
    rt: sono_control::RtMode,
    /// Override the config's `ipc.namespace`.
    #[arg(long)]
    namespace: Option<String>,
    /// Override the config's `ipc.root_dir`.
    #[arg(long)]
    ipc_root_dir: Option<String>,
    /// Run a bus plan that `config check` refuses for its load (warned about, every other
    /// check still applies): only to show on the simulated rig what an overloaded bus does.
    #[arg(long)]
    force_overloaded_bus: bool,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let loaded = if cli.force_overloaded_bus {
        sono_rt_config::Config::load_with_overloaded_buses(&cli.config).map(|(config, refused)| {
            for r in refused {
                eprintln!("sono-control: --force-overloaded-bus: running although {r}");
            }
            config
        })
    } else {
        sono_rt_config::Config::load(&cli.config)
    };
    let config = match loaded {
        Ok(config) => config,
        Err(e) => {
            eprintln!("{e}");
            return std::process::ExitCode::from(2);
        }
    };
    if let Err(e) = sono_rt_config::logging::init(&config.logging) {
        eprintln!("sono-control: {e}");
        return std::process::ExitCode::from(2);
    }
    let options = sono_control::Options {
        rt: cli.rt,
        namespace: cli.namespace,
        ipc_root_dir: cli.ipc_root_dir,
    };
    match sono_control::run(&config, &options) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
