//! [`Scorer`]: the configured quality measure, learned (q_E) or segmentation (q_S), behind one
//! call.

use std::path::Path;

use sono_ipc_types::{QUALITY_CLASSES, QualityMethod};
use sono_rt_config::ScorerMethod;

use crate::model::{Model, ModelError, Score, ScoreError};
use crate::segmentation::{Segmentation, SegmentationParams};

/// The quality measure a scorer process publishes.
#[derive(Debug)]
pub enum Scorer {
    /// The learned network q_E.
    Learned(Box<Model>),
    /// The segmentation baseline q_S.
    Segmentation(Box<Segmentation>),
}

impl Scorer {
    /// The measure of `method`: for `Learned`, loads and checks the model at `model_path`
    /// (slow, once at start).
    pub fn new(
        method: ScorerMethod,
        model_path: &Path,
        threads: usize,
    ) -> Result<Self, ModelError> {
        Ok(match method {
            ScorerMethod::Learned => Self::Learned(Box::new(Model::load(model_path, threads)?)),
            ScorerMethod::Segmentation => Self::segmentation(),
        })
    }

    /// The segmentation baseline with its default (calibrated) parameters.
    pub fn segmentation() -> Self {
        Self::Segmentation(Box::new(Segmentation::new(SegmentationParams::default())))
    }

    /// The wire code of the measure.
    pub fn method(&self) -> QualityMethod {
        match self {
            Self::Learned(_) => QualityMethod::Learned,
            Self::Segmentation(_) => QualityMethod::Segmentation,
        }
    }

    /// The model id (`QualityScore::model_id`): the model's, or 0 for segmentation.
    pub fn model_id(&self) -> u64 {
        match self {
            Self::Learned(model) => model.id(),
            Self::Segmentation(_) => 0,
        }
    }

    /// One line describing the measure, for start-up logs.
    pub fn describe(&self) -> String {
        match self {
            Self::Learned(m) => {
                let (w, h) = m.input_size();
                format!(
                    "learned q_E: {} ({}), id {:016x}, input {w}x{h}, {} thread(s)",
                    m.path().display(),
                    m.sidecar().name,
                    m.id(),
                    m.threads()
                )
            }
            Self::Segmentation(s) => format!(
                "segmentation q_S (Otsu + morphology, working size {})",
                s.work_size()
            ),
        }
    }

    /// Scores an 8-bit grey image (`width x height`, row-major).
    pub fn score_pixels(
        &mut self,
        pixels: &[u8],
        width: usize,
        height: usize,
    ) -> Result<Score, ScoreError> {
        match self {
            Self::Learned(model) => model.score_pixels(pixels, width, height),
            Self::Segmentation(seg) => Ok(Score {
                q: seg.segment(pixels, width, height)?.q,
                probs: [0.0; QUALITY_CLASSES],
            }),
        }
    }
}
