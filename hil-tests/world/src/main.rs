//! `sono-hil`: the HIL world's command-line tool. One subcommand per module (`cmd_*.rs`), each
//! with its own clap `Args` and `run`; this file only lists them and dispatches.
//!
//! To add a subcommand: write `src/cmd_<name>.rs` with `pub struct Args` (clap) and
//! `pub fn run(args: Args) -> anyhow::Result<()>`, then add one variant and one match arm below.

mod cmd_bench_bo;
mod cmd_bench_control;
mod cmd_dataset;
mod cmd_eval;
mod cmd_render;
mod cmd_table2;
mod cmd_truth;
mod cmd_world;
mod eval;
mod util;

use clap::{Parser, Subcommand};

/// The HIL world's tool: ground truth, frames and training data from phantom files.
#[derive(Debug, Parser)]
#[command(name = "sono-hil", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The optimum pose and the 31 x 31 ground-truth map q*(x, y, f*) of a phantom.
    Truth(cmd_truth::Args),
    /// Render one B-mode frame of a phantom at a pose and force to a PNG.
    Render(cmd_render::Args),
    /// Render a label-balanced training set over random phantom variants (PNG + labels.csv).
    Dataset(cmd_dataset::Args),
    /// Run the simulated rig: fake arm and F/T sensor on the shared-memory CAN bus, the phantom
    /// as their contact, and ~30 Hz ultrasound frames of what the probe sees.
    World(cmd_world::Args),
    /// Measure the controller on the fake arm: loop timing, 16 N contact error, 12 -> 16 N step.
    BenchControl(cmd_bench_control::Args),
    /// Evaluate the BO on a phantom in-process (Table II metrics over seeds, faster than real time).
    Eval(cmd_eval::Args),
    /// Reproduce the paper's Table II on P0-P2 (markdown, JSON, Fig. 4 maps, Fig. 5 forces).
    Table2(cmd_table2::Args),
    /// Optimiser benchmark helpers: timed BO iteration, q* server for the Python baselines.
    BenchBo(cmd_bench_bo::Args),
}

fn main() -> std::process::ExitCode {
    let command = Cli::parse().command;
    // The report commands end quietly when their reader goes (`sono-hil truth ... | head`);
    // the rig and the q* server run until stopped and handle a closed pipe themselves.
    if !matches!(command, Command::World(_) | Command::BenchBo(_)) {
        sono_rt_config::rt::exit_quietly_on_closed_pipe();
    }
    util::exit(match command {
        Command::Truth(args) => cmd_truth::run(args),
        Command::Render(args) => cmd_render::run(args),
        Command::Dataset(args) => cmd_dataset::run(args),
        Command::World(args) => cmd_world::run(args),
        Command::BenchControl(args) => cmd_bench_control::run(args),
        Command::Eval(args) => cmd_eval::run(args),
        Command::Table2(args) => cmd_table2::run(args),
        Command::BenchBo(args) => cmd_bench_bo::run(args),
    })
}
