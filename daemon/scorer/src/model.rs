//! The learned quality model q_E: an ONNX network run with tract, and its JSON sidecar.
//!
//! [`Model::load`] does every check once at start-up and fails with a [`ModelError`] that names
//! the file and what was expected: the file exists and is ONNX, the sidecar (`<model>.json`)
//! describes it (its `sha256` is the file's), the network takes one `[1, 1, H, W]` f32 input
//! named as the sidecar says and returns one `[1, 5]` output. The input shape is then fixed to
//! `[1, 1, H, W]` before optimisation (a symbolic shape ran 2.7x slower). After that, scoring a
//! frame is [`Model::score_pixels`]: area resize and normalisation as the sidecar prescribes,
//! inference, softmax, `q = (sum_k k p_k - 1) / 4`.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use sha2::{Digest, Sha256};
use sono_ipc_types::{QUALITY_CLASSES, QualityScore};
use thiserror::Error;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

use crate::resize::AreaResize;

/// Largest input side the scorer accepts from a sidecar (frames are at most 1024 pixels).
pub const MAX_INPUT_SIDE: usize = 1024;

/// The model's JSON sidecar: how frames are prepared for it and which file it belongs to.
/// Unknown keys (training details, metrics) are allowed and ignored.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct Sidecar {
    /// Human-readable model name.
    pub name: String,
    /// Name of the network's input.
    pub input_name: String,
    /// Name of the network's output (the logits).
    pub output_name: String,
    /// Input width W, pixels.
    pub input_width: usize,
    /// Input height H, pixels.
    pub input_height: usize,
    /// Resampling of the frame to W x H; only `"area"` is supported.
    pub resize: String,
    /// Normalisation: `x = (p / 255 - mean) / std`.
    pub mean: f32,
    /// See `mean`; must be positive.
    pub std: f32,
    /// Number of quality classes; must be 5.
    pub classes: usize,
    /// SHA-256 of the ONNX file, lowercase hex.
    pub sha256: String,
}

/// Why a model cannot be used; every variant names the file concerned.
#[derive(Debug, Error)]
pub enum ModelError {
    /// The model file does not exist.
    #[error("model file {path} does not exist")]
    Missing {
        /// The model file.
        path: PathBuf,
    },
    /// The model or sidecar file exists but cannot be read.
    #[error("cannot read {path}: {reason}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The OS error.
        reason: String,
    },
    /// The sidecar next to the model does not exist.
    #[error("model sidecar {path} does not exist: every model ships with <model>.json")]
    SidecarMissing {
        /// The expected sidecar path.
        path: PathBuf,
    },
    /// The sidecar is not the expected JSON.
    #[error("model sidecar {path} is invalid: {reason}")]
    SidecarInvalid {
        /// The sidecar.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A sidecar field has a value the scorer does not support.
    #[error("model sidecar {path}: {field} = {value}, expected {expected}")]
    SidecarUnsupported {
        /// The sidecar.
        path: PathBuf,
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// What is supported.
        expected: String,
    },
    /// The file is not the one the sidecar describes.
    #[error(
        "model file {path} has sha256 {actual}, but its sidecar {sidecar} says {expected}: the model and its sidecar do not belong together"
    )]
    ChecksumMismatch {
        /// The model file.
        path: PathBuf,
        /// The sidecar.
        sidecar: PathBuf,
        /// The sidecar's `sha256`.
        expected: String,
        /// The file's SHA-256.
        actual: String,
    },
    /// The file does not parse as an ONNX model tract can load.
    #[error("model file {path} is not a loadable ONNX model: {reason}")]
    NotOnnx {
        /// The model file.
        path: PathBuf,
        /// tract's message.
        reason: String,
    },
    /// The network has another number of inputs or outputs.
    #[error("model {path} has {found} {what}, expected exactly 1")]
    PortCount {
        /// The model file.
        path: PathBuf,
        /// `"inputs"` or `"outputs"`.
        what: &'static str,
        /// How many it has.
        found: usize,
    },
    /// The input or output is named otherwise than in the sidecar.
    #[error("model {path}: {what} is named {found:?}, but the sidecar says {expected:?}")]
    PortName {
        /// The model file.
        path: PathBuf,
        /// `"input"` or `"output"`.
        what: &'static str,
        /// The sidecar's name.
        expected: String,
        /// The network's name.
        found: String,
    },
    /// The input is not `[1, 1, H, W]` f32 with the sidecar's H and W.
    #[error("model {path}: input {found}, expected f32 {expected} (one grey frame, sidecar size)")]
    InputShape {
        /// The model file.
        path: PathBuf,
        /// The shape required.
        expected: String,
        /// The shape declared by the network.
        found: String,
    },
    /// The output is not `[1, 5]` f32.
    #[error("model {path}: output {found}, expected f32 {expected} (logits of the 5 classes)")]
    OutputShape {
        /// The model file.
        path: PathBuf,
        /// The shape required.
        expected: String,
        /// The shape the network produces for a `[1, 1, H, W]` input.
        found: String,
    },
    /// tract could not type, optimise or plan the network for the fixed input shape.
    #[error("model {path} cannot be prepared for input [1, 1, {height}, {width}]: {reason}")]
    Prepare {
        /// The model file.
        path: PathBuf,
        /// Input width.
        width: usize,
        /// Input height.
        height: usize,
        /// tract's message.
        reason: String,
    },
    /// `threads` is outside 1..=16.
    #[error("{threads} inference threads (`[scorer] threads` or `--threads`), expected 1..=16")]
    Threads {
        /// The requested count.
        threads: usize,
    },
}

/// Why one frame could not be scored (the frame is skipped, the process goes on).
#[derive(Clone, Debug, PartialEq, Error)]
pub enum ScoreError {
    /// The pixel buffer does not match the stated size, or a side is zero.
    #[error("image {width}x{height} needs {expected} bytes, got {got}")]
    BadImage {
        /// Stated width.
        width: usize,
        /// Stated height.
        height: usize,
        /// `width * height`.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// A preprocessed input of the wrong length was given.
    #[error("input has {got} values, expected {expected} (1 x 1 x H x W)")]
    BadInput {
        /// H * W.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// tract failed while running the network.
    #[error("inference failed: {0}")]
    Inference(String),
    /// The network returned NaN or infinite logits.
    #[error("the model returned non-finite logits {0:?}")]
    NonFinite([f32; QUALITY_CLASSES]),
}

/// A quality estimate: q in [0, 1] and the class probabilities p_1..p_5 (all zero for the
/// segmentation baseline).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Score {
    /// Quality in [0, 1].
    pub q: f64,
    /// Class probabilities.
    pub probs: [f64; QUALITY_CLASSES],
}

impl Score {
    /// Softmax of the logits and the paper's expected-class quality.
    pub fn from_logits(logits: &[f32; QUALITY_CLASSES]) -> Self {
        let probs = softmax(logits);
        Self {
            q: QualityScore::q_from_probs(&probs),
            probs,
        }
    }
}

/// Numerically stable softmax, in f64.
pub fn softmax(logits: &[f32; QUALITY_CLASSES]) -> [f64; QUALITY_CLASSES] {
    let max = logits
        .iter()
        .fold(f64::NEG_INFINITY, |m, &l| m.max(f64::from(l)));
    let mut probs = logits.map(|l| (f64::from(l) - max).exp());
    let sum: f64 = probs.iter().sum();
    for p in &mut probs {
        *p /= sum;
    }
    probs
}

/// `<model>.json` next to `<model>.onnx`.
pub fn sidecar_path(model_path: &Path) -> PathBuf {
    model_path.with_extension("json")
}

/// SHA-256 of `bytes`, lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The model id of a file: its SHA-256's first 8 bytes read as a big-endian u64, so that the id
/// printed in hex is the first 16 hex digits of the checksum.
pub fn model_id(bytes: &[u8]) -> u64 {
    let digest = Sha256::digest(bytes);
    u64::from_be_bytes(digest[..8].try_into().expect("SHA-256 has 32 bytes"))
}

type Plan = TypedRunnableModel;

/// The loaded, checked and optimised network with its preprocessing.
pub struct Model {
    path: PathBuf,
    sidecar: Sidecar,
    id: u64,
    state: TypedSimpleState,
    resize: AreaResize,
    /// Grey levels at the input size, reused.
    grey: Vec<f32>,
    threads: usize,
}

impl core::fmt::Debug for Model {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Model")
            .field("path", &self.path)
            .field("name", &self.sidecar.name)
            .field("id", &format_args!("{:016x}", self.id))
            .field(
                "input",
                &(self.sidecar.input_width, self.sidecar.input_height),
            )
            .field("threads", &self.threads)
            .finish()
    }
}

impl Model {
    /// Loads `path` and its sidecar `<path>.json`, checks both, fixes the input shape and
    /// prepares the network for `threads` inference threads (1..=16). Slow (parsing and
    /// optimisation): call once at start.
    pub fn load(path: impl AsRef<Path>, threads: usize) -> Result<Self, ModelError> {
        let path = path.as_ref().to_path_buf();
        if !(1..=16).contains(&threads) {
            return Err(ModelError::Threads { threads });
        }
        let bytes = read(&path, || ModelError::Missing { path: path.clone() })?;
        let sidecar_path = sidecar_path(&path);
        let sidecar = load_sidecar(&sidecar_path)?;
        let actual = sha256_hex(&bytes);
        if !actual.eq_ignore_ascii_case(sidecar.sha256.trim()) {
            return Err(ModelError::ChecksumMismatch {
                path,
                sidecar: sidecar_path,
                expected: sidecar.sha256.clone(),
                actual,
            });
        }
        let plan = prepare(&path, &bytes, &sidecar, threads)?;
        let state = plan.spawn().map_err(|e| ModelError::Prepare {
            path: path.clone(),
            width: sidecar.input_width,
            height: sidecar.input_height,
            reason: format!("{e:#}"),
        })?;
        let (w, h) = (sidecar.input_width, sidecar.input_height);
        Ok(Self {
            id: model_id(&bytes),
            path,
            state,
            resize: AreaResize::new(w, h),
            grey: vec![0.0; w * h],
            sidecar,
            threads,
        })
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The sidecar it was loaded with.
    pub fn sidecar(&self) -> &Sidecar {
        &self.sidecar
    }

    /// First 8 bytes of the file's SHA-256 as a big-endian u64 (`QualityScore::model_id`).
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Input width and height, pixels.
    pub fn input_size(&self) -> (usize, usize) {
        (self.sidecar.input_width, self.sidecar.input_height)
    }

    /// Inference threads it was prepared for.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The network input for an 8-bit grey image (`width x height`, row-major): area resize
    /// to the sidecar's W x H, then `x = (p / 255 - mean) / std`, as a `[1, 1, H, W]` tensor.
    pub fn preprocess(
        &mut self,
        pixels: &[u8],
        width: usize,
        height: usize,
    ) -> Result<Tensor, ScoreError> {
        check_image(pixels, width, height)?;
        let (w, h) = self.input_size();
        self.resize.run(pixels, width, height, &mut self.grey);
        let (mean, std) = (self.sidecar.mean, self.sidecar.std);
        let mut tensor = Tensor::zero::<f32>(&[1, 1, h, w]).map_err(inference)?;
        let mut data = tensor.to_plain_array_view_mut::<f32>().map_err(inference)?;
        for (x, &g) in data.iter_mut().zip(&self.grey) {
            *x = (g / 255.0 - mean) / std;
        }
        Ok(tensor)
    }

    /// Runs the network on a prepared `[1, 1, H, W]` input and returns the 5 logits.
    pub fn logits(&mut self, input: Tensor) -> Result<[f32; QUALITY_CLASSES], ScoreError> {
        let (w, h) = self.input_size();
        if input.shape() != [1, 1, h, w] {
            return Err(ScoreError::BadInput {
                expected: w * h,
                got: input.len(),
            });
        }
        let out = self
            .state
            .run(tvec!(input.into_tvalue()))
            .map_err(inference)?;
        let view = out[0].to_plain_array_view::<f32>().map_err(inference)?;
        let mut logits = [0.0f32; QUALITY_CLASSES];
        if view.len() != QUALITY_CLASSES {
            return Err(ScoreError::Inference(format!(
                "output has {} values, expected {QUALITY_CLASSES}",
                view.len()
            )));
        }
        for (l, &v) in logits.iter_mut().zip(view.iter()) {
            *l = v;
        }
        if logits.iter().all(|l| l.is_finite()) {
            Ok(logits)
        } else {
            Err(ScoreError::NonFinite(logits))
        }
    }

    /// The logits for an already normalised input of `H * W` values (row-major), e.g. the
    /// reference inputs of a parity check.
    pub fn logits_of_input(&mut self, input: &[f32]) -> Result<[f32; QUALITY_CLASSES], ScoreError> {
        let (w, h) = self.input_size();
        if input.len() != w * h {
            return Err(ScoreError::BadInput {
                expected: w * h,
                got: input.len(),
            });
        }
        let tensor = Tensor::from_shape(&[1, 1, h, w], input).map_err(inference)?;
        self.logits(tensor)
    }

    /// q and the class probabilities of an 8-bit grey image (`width x height`, row-major).
    pub fn score_pixels(
        &mut self,
        pixels: &[u8],
        width: usize,
        height: usize,
    ) -> Result<Score, ScoreError> {
        let input = self.preprocess(pixels, width, height)?;
        Ok(Score::from_logits(&self.logits(input)?))
    }
}

fn inference(e: impl core::fmt::Display) -> ScoreError {
    ScoreError::Inference(format!("{e:#}"))
}

/// Checks that `pixels` is a `width x height` image with both sides non-zero.
pub(crate) fn check_image(pixels: &[u8], width: usize, height: usize) -> Result<(), ScoreError> {
    let expected = width.saturating_mul(height);
    if width == 0 || height == 0 || pixels.len() != expected {
        return Err(ScoreError::BadImage {
            width,
            height,
            expected,
            got: pixels.len(),
        });
    }
    Ok(())
}

fn read(path: &Path, missing: impl FnOnce() -> ModelError) -> Result<Vec<u8>, ModelError> {
    std::fs::read(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            missing()
        } else {
            ModelError::Unreadable {
                path: path.to_path_buf(),
                reason: e.to_string(),
            }
        }
    })
}

/// Reads and checks a sidecar (JSON fields, supported values).
pub fn load_sidecar(path: &Path) -> Result<Sidecar, ModelError> {
    let bytes = read(path, || ModelError::SidecarMissing {
        path: path.to_path_buf(),
    })?;
    let sidecar: Sidecar =
        serde_json::from_slice(&bytes).map_err(|e| ModelError::SidecarInvalid {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    let unsupported = |field, value: String, expected: &str| ModelError::SidecarUnsupported {
        path: path.to_path_buf(),
        field,
        value,
        expected: expected.to_owned(),
    };
    if sidecar.resize != "area" {
        return Err(unsupported(
            "resize",
            format!("{:?}", sidecar.resize),
            "\"area\"",
        ));
    }
    if sidecar.classes != QUALITY_CLASSES {
        return Err(unsupported(
            "classes",
            sidecar.classes.to_string(),
            "5 (the paper's 5-level scale)",
        ));
    }
    for (field, side) in [
        ("input_width", sidecar.input_width),
        ("input_height", sidecar.input_height),
    ] {
        if !(1..=MAX_INPUT_SIDE).contains(&side) {
            return Err(unsupported(field, side.to_string(), "1..=1024 pixels"));
        }
    }
    if !sidecar.mean.is_finite() {
        return Err(unsupported(
            "mean",
            sidecar.mean.to_string(),
            "a finite number",
        ));
    }
    if !(sidecar.std.is_finite() && sidecar.std > 0.0) {
        return Err(unsupported(
            "std",
            sidecar.std.to_string(),
            "a finite number > 0",
        ));
    }
    let hex_ok =
        sidecar.sha256.len() == 64 && sidecar.sha256.chars().all(|c| c.is_ascii_hexdigit());
    if !hex_ok {
        return Err(unsupported(
            "sha256",
            format!("{:?}", sidecar.sha256),
            "64 hex digits (the model file's SHA-256)",
        ));
    }
    Ok(sidecar)
}

fn typed_text(fact: &TypedFact) -> String {
    let dims: Vec<String> = fact.shape.iter().map(|d| d.to_string()).collect();
    format!("{:?} [{}]", fact.datum_type, dims.join(", ")).to_lowercase()
}

fn dims_text(fact: &InferenceFact) -> String {
    let dt = fact
        .datum_type
        .concretize()
        .map_or_else(|| "?".to_owned(), |d| format!("{d:?}").to_lowercase());
    let dims: Vec<String> = fact
        .shape
        .dims()
        .map(|d| {
            d.concretize()
                .map_or_else(|| "?".to_owned(), |d| d.to_string())
        })
        .collect();
    let open = if fact.shape.is_open() { ", .." } else { "" };
    format!("{dt} [{}{open}]", dims.join(", "))
}

/// tract's declutter (the first half of `into_optimized`) without the pass that splits a
/// matrix product fed by a concatenation into one product per concatenated part plus a sum.
/// In the multi-scale blocks the 1x1 expansion reads the concatenation of 4 groups of 4-16
/// channels: split, it becomes many products with K = 4..16, and the network ran about 27 %
/// slower than with the concatenation and one product. If a later tract renames the pass,
/// nothing is removed and the result is tract's default plan.
fn declutter(model: &mut TypedModel) -> TractResult<()> {
    let mut optimizer = tract_onnx::tract_core::optim::Optimizer::declutter();
    optimizer
        .passes
        .retain(|pass| !format!("{pass:?}").starts_with("ConcatThenEinsum"));
    optimizer.optimize(model)
}

/// Parses, checks the declared interface against the sidecar, fixes the input shape,
/// optimises and plans.
fn prepare(
    path: &Path,
    bytes: &[u8],
    sidecar: &Sidecar,
    threads: usize,
) -> Result<Arc<Plan>, ModelError> {
    let path_buf = path.to_path_buf();
    let (w, h) = (sidecar.input_width, sidecar.input_height);
    let model = tract_onnx::onnx()
        .model_for_read(&mut Cursor::new(bytes))
        .map_err(|e| ModelError::NotOnnx {
            path: path_buf.clone(),
            reason: format!("{e:#}"),
        })?;
    let not_onnx = |e: TractError| ModelError::NotOnnx {
        path: path_buf.clone(),
        reason: format!("{e:#}"),
    };
    let inputs = model.input_outlets().map_err(not_onnx)?.to_vec();
    let outputs = model.output_outlets().map_err(not_onnx)?.to_vec();
    for (what, n) in [("inputs", inputs.len()), ("outputs", outputs.len())] {
        if n != 1 {
            return Err(ModelError::PortCount {
                path: path_buf,
                what,
                found: n,
            });
        }
    }
    let input_name = model.node(inputs[0].node).name.clone();
    if input_name != sidecar.input_name {
        return Err(ModelError::PortName {
            path: path_buf,
            what: "input",
            expected: sidecar.input_name.clone(),
            found: input_name,
        });
    }
    let output_name = model
        .outlet_label(outputs[0])
        .map_or_else(|| model.node(outputs[0].node).name.clone(), str::to_owned);
    if output_name != sidecar.output_name {
        return Err(ModelError::PortName {
            path: path_buf,
            what: "output",
            expected: sidecar.output_name.clone(),
            found: output_name,
        });
    }
    // The declared input must be compatible with [1, 1, H, W] f32: symbolic dimensions are
    // fine (they are fixed below), other numbers or another rank or type are not.
    let declared = model.input_fact(0).map_err(not_onnx)?.clone();
    let wanted = [1, 1, h, w];
    let expected = format!("[1, 1, {h}, {w}]");
    let type_ok = declared
        .datum_type
        .concretize()
        .is_none_or(|d| d == f32::datum_type());
    let rank_ok = declared.shape.is_open() || declared.shape.dims().count() == 4;
    let dims_ok = declared.shape.dims().zip(wanted).all(|(d, want)| {
        d.concretize()
            .is_none_or(|d| d.to_i64().map_or(true, |v| v == want as i64))
    });
    if !(type_ok && rank_ok && dims_ok) {
        return Err(ModelError::InputShape {
            path: path_buf,
            expected,
            found: dims_text(&declared),
        });
    }
    let prepare_error = |e: TractError| ModelError::Prepare {
        path: path_buf.clone(),
        width: w,
        height: h,
        reason: format!("{e:#}"),
    };
    let mut typed = model
        .with_input_fact(0, f32::fact(wanted).into())
        .and_then(|m| m.into_typed())
        .map_err(prepare_error)?;
    declutter(&mut typed).map_err(prepare_error)?;
    typed.optimize().map_err(prepare_error)?;
    let out = typed.output_fact(0).map_err(prepare_error)?;
    let out_ok = out.datum_type == f32::datum_type()
        && out
            .shape
            .as_concrete()
            .is_some_and(|s| s == [1, QUALITY_CLASSES]);
    if !out_ok {
        return Err(ModelError::OutputShape {
            path: path_buf,
            expected: format!("[1, {QUALITY_CLASSES}]"),
            found: typed_text(out),
        });
    }
    let options = RunOptions {
        executor: (threads > 1).then(|| multithread::Executor::multithread(threads)),
        ..RunOptions::default()
    };
    typed
        .into_runnable_with_options(&options)
        .map_err(prepare_error)
}
