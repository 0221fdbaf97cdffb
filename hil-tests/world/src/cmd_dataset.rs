//! `sono-hil dataset`: a label-balanced training set for the image-quality network, rendered
//! over random phantom variants.
//!
//! Each variant ([`Phantom::random_variant`]: bladder position, size, depth and yaw, gel layers,
//! distractors, contact and gain) contributes `frames_per_variant` frames, equally many for each
//! label 1..=5 ([`balanced_dataset`] over the force range 8-20 N), or with `--poses near-optimum`
//! frames around its optimum with q* >= `--min-q` ([`near_optimum_dataset`]: the top of the map,
//! where the scorer must rank small differences). A variant whose labels cannot be balanced (e.g.
//! a bladder too deep to ever reach label 5), or that is too rarely good, is skipped and counted. Every
//! phantom, pose set and frame draws from its own seed mixed from `--seed` and its index, so the
//! output is the same for a seed whatever the thread count.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use serde_json::json;
use sono_phantom::{
    DatasetError, FORCE_RANGE_N, LabelledPose, Phantom, Pose, RenderConfig, Renderer,
    balanced_dataset, near_optimum_dataset,
};

use crate::util::{default_threads, mix_seed, parallel_map};

/// The labels' file and its header.
pub const LABELS_FILE: &str = "labels.csv";
/// The header of [`LABELS_FILE`].
pub const LABELS_HEADER: &str = "file,x_m,y_m,force_n,q_true,label";
/// Provenance of the set: arguments, variants used and skipped, label counts.
pub const MANIFEST_FILE: &str = "dataset.json";

/// Seed streams, so that phantoms, poses and frames never share a seed.
const STREAM_VARIANT: u64 = 1;
const STREAM_POSES: u64 = 2;
const STREAM_FRAME: u64 = 3;

/// How each variant's poses are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Poses {
    /// Equally many frames for each label 1..=5 (half uniform over the box, half around the
    /// optimum).
    Balanced,
    /// Around the variant's optimum (sd 10 mm, 10 mm, 3 N) with q* >= --min-q: labels mostly 4
    /// and 5.
    NearOptimum,
}

/// Arguments of `sono-hil dataset`.
#[derive(Debug, clap::Args)]
#[command(after_help = "\
Writes DIR/<index>_v<variant>.png (8-bit grey) and DIR/labels.csv with the columns
file,x_m,y_m,force_n,q_true,label (label = 1 + round(4 q*)), N/5 frames per label (balanced
poses; N and --frames-per-variant multiples of 5), plus DIR/dataset.json (arguments, variant
seeds, skipped variants, label counts).")]
pub struct Args {
    /// Number of frames (balanced poses: a multiple of 5, N/5 per label).
    #[arg(long)]
    pub n: usize,
    /// Output directory (created if missing; must be empty unless --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the whole set.
    #[arg(long)]
    pub seed: u64,
    /// Frames per phantom variant (balanced poses: a multiple of 5); N / this variants are drawn.
    #[arg(long, default_value_t = 10)]
    pub frames_per_variant: usize,
    /// How each variant's poses are drawn.
    #[arg(long, value_enum, default_value_t = Poses::Balanced)]
    pub poses: Poses,
    /// With `--poses near-optimum`: the lowest q* kept, in [0, 1].
    #[arg(long, default_value_t = 0.6)]
    pub min_q: f64,
    /// Frame width, pixels.
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(2..=1024))]
    pub width: u32,
    /// Frame height, pixels.
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(2..=1024))]
    pub height: u32,
    /// Worker threads (default: all cores); the output does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Replace the PNG frames, labels.csv and dataset.json already in DIR.
    #[arg(long)]
    pub overwrite: bool,
}

/// One usable variant: its candidate index, seed, phantom and poses.
struct Variant {
    index: usize,
    seed: u64,
    phantom: Phantom,
    poses: Vec<LabelledPose>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let k = args.frames_per_variant;
    let balanced = args.poses == Poses::Balanced;
    if args.n == 0 || (balanced && !args.n.is_multiple_of(5)) {
        bail!(
            "--n {}: a set balanced over the 5 labels needs a positive multiple of 5 frames \
             (N/5 per label); try --n {}",
            args.n,
            (args.n / 5 + 1) * 5
        );
    }
    if k == 0 || (balanced && !k.is_multiple_of(5)) {
        bail!("--frames-per-variant {k}: expected a positive multiple of 5 (k/5 per label)");
    }
    if !(0.0..=1.0).contains(&args.min_q) {
        bail!("--min-q {}: expected a quality in [0, 1]", args.min_q);
    }
    let threads = args.threads.unwrap_or_else(default_threads).max(1);
    prepare_dir(&args.out, args.overwrite)?;

    let wanted = args.n.div_ceil(k);
    let draw = |phantom: &Phantom, seed: u64| match args.poses {
        Poses::Balanced => balanced_dataset(phantom, k / 5, FORCE_RANGE_N, seed),
        Poses::NearOptimum => near_optimum_dataset(phantom, k, FORCE_RANGE_N, args.min_q, seed),
    };
    let (mut variants, skipped) = plan_variants(args.seed, wanted, threads, draw)?;
    // The last variant gives only what is still missing (balanced: equally for every label).
    let rest = args.n - (wanted - 1) * k;
    if let Some(last) = variants.last_mut() {
        last.poses = if balanced {
            take_per_label(&last.poses, rest / 5)
        } else {
            last.poses[..rest].to_vec()
        };
    }
    let jobs: Vec<(usize, LabelledPose)> = variants
        .iter()
        .enumerate()
        .flat_map(|(v, var)| var.poses.iter().map(move |p| (v, *p)))
        .collect();
    debug_assert_eq!(jobs.len(), args.n);

    let config = RenderConfig {
        width: args.width as usize,
        height: args.height as usize,
        ..RenderConfig::default()
    };
    let names: Vec<String> = jobs
        .iter()
        .enumerate()
        .map(|(i, (v, _))| format!("{i:06}_v{:05}.png", variants[*v].index))
        .collect();
    let written = parallel_map(
        jobs.len(),
        threads,
        || Renderer::new(config.clone()),
        |renderer, i| {
            let (v, pose) = &jobs[i];
            let frame = renderer.render(
                &variants[*v].phantom,
                Pose::new(pose.x_m, pose.y_m),
                pose.force_n,
                mix_seed(args.seed, STREAM_FRAME, i as u64),
            );
            frame.save_png(args.out.join(&names[i]))
        },
    );
    for r in written {
        r.context("cannot write a frame")?;
    }

    let mut csv = String::with_capacity(64 * (jobs.len() + 1));
    csv.push_str(LABELS_HEADER);
    csv.push('\n');
    let mut counts = [0usize; 5];
    for (name, (_, p)) in names.iter().zip(&jobs) {
        counts[usize::from(p.label - 1)] += 1;
        writeln!(
            csv,
            "{name},{},{},{},{},{}",
            p.x_m, p.y_m, p.force_n, p.q, p.label
        )
        .expect("writing to a String cannot fail");
    }
    let labels = args.out.join(LABELS_FILE);
    std::fs::write(&labels, csv).with_context(|| format!("cannot write {}", labels.display()))?;

    let manifest = json!({
        "n": args.n,
        "seed": args.seed,
        "frames_per_variant": k,
        "poses": clap::ValueEnum::to_possible_value(&args.poses).map(|v| v.get_name().to_owned()),
        "min_q": if balanced { None } else { Some(args.min_q) },
        "width": args.width,
        "height": args.height,
        "force_range_n": [FORCE_RANGE_N.0, FORCE_RANGE_N.1],
        "label_counts": counts,
        "variants": variants.iter().map(|v| json!({
            "index": v.index,
            "seed": v.seed,
            "gel_layers": v.phantom.gel_layers,
            "distractors": v.phantom.distractors.len(),
            "frames": v.poses.len(),
        })).collect::<Vec<_>>(),
        "skipped_variants": skipped,
    });
    let manifest_path = args.out.join(MANIFEST_FILE);
    std::fs::write(
        &manifest_path,
        serde_json::to_string_pretty(&manifest).expect("JSON values serialise"),
    )
    .with_context(|| format!("cannot write {}", manifest_path.display()))?;

    println!(
        "{} frames (per label: {:?}) from {} phantom variants ({} skipped: {}) -> {} in {:.1} s \
         on {threads} threads",
        args.n,
        counts,
        variants.len(),
        skipped.len(),
        if balanced {
            "labels could not be balanced"
        } else {
            "too rarely good"
        },
        args.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Creates `dir`, or checks that it holds no data set (or clears the old one with `overwrite`).
fn prepare_dir(dir: &Path, overwrite: bool) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let ours = |name: &str| name.ends_with(".png") || name == LABELS_FILE || name == MANIFEST_FILE;
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    let mut old = Vec::new();
    for e in entries {
        let e = e.with_context(|| format!("cannot read {}", dir.display()))?;
        old.push(e.path());
    }
    if old.is_empty() {
        return Ok(());
    }
    if !overwrite {
        bail!(
            "{} is not empty ({} entries): pass --overwrite to replace its data set, or choose \
             another directory",
            dir.display(),
            old.len()
        );
    }
    for path in old {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if path.is_file() && ours(name) {
            std::fs::remove_file(&path)
                .with_context(|| format!("cannot remove {}", path.display()))?;
        }
    }
    Ok(())
}

/// Draws candidate variants until `wanted` of them have their poses (`draw` succeeds); returns
/// them in candidate order and the indices of the skipped candidates.
fn plan_variants(
    seed: u64,
    wanted: usize,
    threads: usize,
    draw: impl Fn(&Phantom, u64) -> Result<Vec<LabelledPose>, DatasetError> + Sync,
) -> anyhow::Result<(Vec<Variant>, Vec<usize>)> {
    let max_candidates = 4 * wanted + 100;
    let mut found = Vec::with_capacity(wanted);
    let mut skipped = Vec::new();
    let mut next = 0;
    while found.len() < wanted {
        if next >= max_candidates {
            bail!(
                "only {} of {wanted} phantom variants gave their poses after {next} \
                 candidates; cannot build the set",
                found.len()
            );
        }
        // A little more than missing, so one round usually suffices.
        let batch = (wanted - found.len()) + (wanted - found.len()) / 10 + 2;
        let batch = batch.min(max_candidates - next);
        let start = next;
        let round = parallel_map(
            batch,
            threads,
            || (),
            |_, j| {
                let index = start + j;
                let vseed = mix_seed(seed, STREAM_VARIANT, index as u64);
                let phantom = Phantom::random_variant(vseed);
                let poses = draw(&phantom, mix_seed(seed, STREAM_POSES, index as u64));
                (index, vseed, phantom, poses)
            },
        );
        next += batch;
        for (index, vseed, phantom, poses) in round {
            if found.len() == wanted {
                break;
            }
            match poses {
                Ok(poses) => found.push(Variant {
                    index,
                    seed: vseed,
                    phantom,
                    poses,
                }),
                Err(_) => skipped.push(index),
            }
        }
    }
    Ok((found, skipped))
}

/// The first `n` poses of each label, in their original order.
fn take_per_label(poses: &[LabelledPose], n: usize) -> Vec<LabelledPose> {
    let mut counts = [0usize; 5];
    poses
        .iter()
        .filter(|p| {
            let c = &mut counts[usize::from(p.label - 1)];
            *c += 1;
            *c <= n
        })
        .copied()
        .collect()
}
