//! The quality an evaluation observes: render frames at the pose with the phantom renderer and
//! score them with the learned network (q_E), the segmentation baseline (q_S), or read the
//! ground truth q* directly (for sample-efficiency benchmarks against other optimisers).

use std::path::{Path, PathBuf};

use anyhow::Context;
use sono_bo::Recommend;
use sono_phantom::{Phantom, Pose as ImagePose, RenderConfig, Renderer, q_star};
use sono_rt_config::{RecommendRule, ScorerMethod};
use sono_scorer::{Model, Segmentation, SegmentationParams};

use crate::util::mix_seed;

/// Default path of the shipped network (its sidecar `usqnet.json` sits next to it).
pub const DEFAULT_MODEL: &str = "models/usqnet.onnx";

/// Seed stream of the speckle of evaluation frames.
const STREAM_FRAME: u64 = 11;

/// Which quality measure a scan observes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum QualityMethod {
    /// q_E: the shipped ONNX network on rendered frames.
    Learned,
    /// q_S: the classical segmentation baseline on rendered frames.
    Segmentation,
    /// q* itself, noise-free (no frames): the objective of the optimiser benchmarks.
    Truth,
}

impl QualityMethod {
    /// The spelling on the command line and in the JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Learned => "learned",
            Self::Segmentation => "segmentation",
            Self::Truth => "truth",
        }
    }

    /// The pose a scan returns unless told otherwise: the deployment's `recommend = "auto"`
    /// for this scorer ([`ScorerMethod::return_rule`]); q* itself, which the network regresses,
    /// takes the network's rule. (For the segmentation baseline, the plateau-force-peak rule
    /// gave returned q* 0.911 against the plateau centre's 0.937 in Table II's q_S (x, y, f)
    /// expert row.)
    pub fn default_returned(self) -> Recommend {
        sono_planner::setup::recommend(RecommendRule::Auto, self.scorer_method())
    }

    /// The deployment's `[scorer] method` this observation stands for (q* itself for the
    /// network, which regresses it).
    pub fn scorer_method(self) -> ScorerMethod {
        match self {
            Self::Learned | Self::Truth => ScorerMethod::Learned,
            Self::Segmentation => ScorerMethod::Segmentation,
        }
    }
}

/// What scores frames, per worker thread.
enum Measure {
    Learned(Box<Model>),
    Segmentation(Box<Segmentation>),
    Truth,
}

/// Renders and scores: one per worker thread (owns the renderer's buffers and the network).
pub struct Evaluator {
    renderer: Renderer,
    measure: Measure,
    /// Frames rendered (with different speckle seeds) per evaluation; the median is observed.
    renders: usize,
}

impl Evaluator {
    /// An evaluator for `method` with `renders` frames per evaluation; `model` is loaded for
    /// [`QualityMethod::Learned`] only (slow: once per thread).
    pub fn new(method: QualityMethod, model: &Path, renders: usize) -> anyhow::Result<Self> {
        let measure = match method {
            QualityMethod::Learned => Measure::Learned(Box::new(load_model(model)?)),
            QualityMethod::Segmentation => {
                Measure::Segmentation(Box::new(Segmentation::new(SegmentationParams::default())))
            }
            QualityMethod::Truth => Measure::Truth,
        };
        Ok(Self {
            renderer: Renderer::new(RenderConfig::default()),
            measure,
            renders: renders.max(1),
        })
    }

    /// The observed quality at a pose: the median of the scores of `renders` frames, each with
    /// its own speckle seed mixed from (`seed`, `evaluation`, frame index). Deterministic.
    pub fn measure(
        &mut self,
        phantom: &Phantom,
        x_m: f64,
        y_m: f64,
        force_n: f64,
        seed: u64,
        evaluation: usize,
    ) -> anyhow::Result<f64> {
        if matches!(self.measure, Measure::Truth) {
            return Ok(q_star(phantom, x_m, y_m, force_n));
        }
        let mut scores = Vec::with_capacity(self.renders);
        for k in 0..self.renders {
            let s = mix_seed(seed, STREAM_FRAME, (evaluation * 64 + k) as u64);
            let frame = self
                .renderer
                .render(phantom, ImagePose::new(x_m, y_m), force_n, s);
            let q = match &mut self.measure {
                Measure::Learned(m) => {
                    m.score_pixels(&frame.pixels, frame.width, frame.height)
                        .context("scoring a frame with the network")?
                        .q
                }
                Measure::Segmentation(seg) => {
                    seg.segment(&frame.pixels, frame.width, frame.height)
                        .context("segmenting a frame")?
                        .q
                }
                Measure::Truth => unreachable!("handled above"),
            };
            scores.push(q);
        }
        Ok(median(&mut scores).unwrap_or(0.0))
    }
}

/// Loads the network with one inference thread, naming the file in the error.
pub fn load_model(path: &Path) -> anyhow::Result<Model> {
    Model::load(path, 1).with_context(|| {
        format!(
            "cannot load the quality network {} (and its sidecar .json); \
             use --quality segmentation or --model FILE",
            path.display()
        )
    })
}

/// The model path to use: as given.
pub fn model_path(arg: &Option<PathBuf>) -> PathBuf {
    arg.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_MODEL))
}

/// The median (mean of the middle two for an even count); `None` when empty. Sorts `v`.
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}
