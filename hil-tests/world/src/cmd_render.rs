//! `sono-hil render`: one B-mode frame of a phantom at a probe pose and contact force.

use std::path::PathBuf;

use anyhow::Context;
use sono_phantom::{Pose, RenderConfig, q_star, render};

use crate::util::{finite_f64, force_n, load_phantom};

/// Arguments of `sono-hil render`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Phantom file (TOML).
    #[arg(long)]
    pub phantom: PathBuf,
    /// Probe x in region coordinates, m.
    #[arg(long, value_parser = finite_f64, allow_negative_numbers = true)]
    pub x: f64,
    /// Probe y in region coordinates, m.
    #[arg(long, value_parser = finite_f64, allow_negative_numbers = true)]
    pub y: f64,
    /// Contact force along the probe axis, N (>= 0; the search space is 8-20 N).
    #[arg(long, value_parser = force_n, allow_negative_numbers = true)]
    pub force: f64,
    /// Output PNG (8-bit grey).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the speckle, noise and gain jitter.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Frame width, pixels.
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(2..=1024))]
    pub width: u32,
    /// Frame height, pixels.
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(2..=1024))]
    pub height: u32,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let phantom = load_phantom(&args.phantom)?;
    let config = RenderConfig {
        width: args.width as usize,
        height: args.height as usize,
        ..RenderConfig::default()
    };
    let frame = render(
        &phantom,
        Pose::new(args.x, args.y),
        args.force,
        &config,
        args.seed,
    );
    frame
        .save_png(&args.out)
        .with_context(|| format!("cannot write the frame to {}", args.out.display()))?;
    let q = q_star(&phantom, args.x, args.y, args.force);
    println!(
        "{}: {} x {} frame at x = {:.4} m, y = {:.4} m, {:.2} N (q* = {q:.4}, label {}) -> {}",
        phantom.name,
        frame.width,
        frame.height,
        args.x,
        args.y,
        args.force,
        sono_phantom::label(q),
        args.out.display()
    );
    Ok(())
}
