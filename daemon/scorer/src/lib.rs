//! `sono-scorer`: the image-quality estimate of each ultrasound frame.
//!
//! - [`model`]: the learned measure q_E, an ONNX network (the paper's USQNet family) run with
//!   tract; loaded and checked once ([`Model::load`], [`ModelError`]), then
//!   [`Model::score_pixels`] per frame.
//! - [`resize`]: the area (box) resampling the network's preprocessing uses.
//! - [`segmentation`]: the baseline q_S of Goel et al., a classical segmentation of the bladder.
//! - [`scorer`]: [`Scorer`], either measure behind one call.
//! - [`serve`]: the process loop (`frames` -> `quality`), with drop, reject and latency
//!   statistics.
//! - [`offline`]: scoring PNG/JPEG files.
//!
//! Frames are 8-bit grey, row-major, probe face at the top. Time comes from `sono_ipc::now_ns`
//! in the process loop only; everything else is a function of its inputs.

pub mod model;
pub mod offline;
pub mod resize;
pub mod scorer;
pub mod segmentation;
pub mod serve;

pub use model::{Model, ModelError, Score, ScoreError, Sidecar};
pub use resize::{AreaResize, area_resize};
pub use scorer::Scorer;
pub use segmentation::{Segmentation, SegmentationParams, Segmented};
pub use serve::{ServeOptions, Totals, serve};
