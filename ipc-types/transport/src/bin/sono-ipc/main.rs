//! `sono-ipc`: look at the IPC services of a namespace, and measure the transport.
//!
//! - `sono-ipc listen TOPIC --namespace NS [--count N]` prints every message of a topic with its
//!   validation result, one line each (also the peer process of the transport's tests);
//! - `sono-ipc bench` measures one-way latency through iceoryx2 against a Unix domain socket
//!   pair carrying the same bytes (see BENCHMARKS.md);
//! - `sono-ipc layout [--python]` prints the wire layout (type names, sizes, field offsets,
//!   enums, QoS) that peers in other languages check theirs against, or the Python module
//!   generated from it (`clients/python`);
//! - `sono-ipc check TOPIC` gives the Rust verdict on messages given as hex (peers' checks are
//!   held to it).

mod bench;
mod check;
mod layout;
mod listen;

use clap::{Parser, Subcommand};
use sono_ipc::IpcSettings;
use sono_ipc::types::Namespace;

#[derive(Parser)]
#[command(
    name = "sono-ipc",
    about = "Inspect and benchmark the sono IPC services"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct NsArgs {
    /// Deployment namespace (the `ipc.namespace` of the config file).
    #[arg(long, short = 'n')]
    namespace: String,
    /// iceoryx2 root directory for non-shared-memory files (default: iceoryx2's).
    #[arg(long)]
    root_dir: Option<String>,
}

impl NsArgs {
    fn settings(&self) -> anyhow::Result<IpcSettings> {
        Ok(IpcSettings {
            namespace: Namespace::new(&self.namespace)?,
            root_dir: self.root_dir.clone(),
        })
    }
}

#[derive(Subcommand)]
enum Command {
    /// Print the messages of one topic as they arrive.
    Listen(listen::Args),
    /// Measure one-way latency: iceoryx2 vs a Unix domain socket, in two processes.
    Bench(bench::Args),
    /// Print the wire layout of the messages peers in other languages use, as JSON (or the
    /// Python module generated from it).
    Layout(layout::Args),
    /// The Rust verdict on messages given as hex bytes, one a line on stdin.
    Check(check::Args),
    /// The second process of `bench` (started by it).
    #[command(hide = true)]
    BenchPeer(bench::PeerArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Listen(args) => listen::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::BenchPeer(args) => bench::peer(&args),
        Command::Layout(args) => layout::run(&args),
        Command::Check(args) => check::run(&args),
    }
}
