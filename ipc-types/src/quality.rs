//! `QualityScore`: the image-quality estimate of one frame.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::{all_finite, code, flag, in_range};
use crate::{Header, Message, ValidationError, wire_enum};

/// Number of quality classes of the paper's scale (1 = useless .. 5 = diagnostic).
pub const QUALITY_CLASSES: usize = 5;

wire_enum! {
    /// How the score was computed.
    pub enum QualityMethod {
        /// The learned network q_E (class probabilities meaningful).
        Learned = 0,
        /// The segmentation baseline q_S (probabilities all zero).
        Segmentation = 1,
    }
}

/// The quality of one frame and where the probe was when it was captured.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::QualityScore")]
pub struct QualityScore {
    /// Version, scorer sequence number, stamp when the score was published.
    pub header: Header,
    /// Sequence number of the scored frame.
    pub frame_seq: u64,
    /// Capture stamp of the scored frame.
    pub frame_stamp_ns: u64,
    /// Quality in [0, 1]: `(sum_k k p_k - 1) / 4` for the learned model.
    pub q: f64,
    /// Class probabilities p_1..p_5 (learned) or zeros (segmentation).
    pub probs: [f64; QUALITY_CLASSES],
    /// Frame capture to score publication.
    pub latency_ns: u64,
    /// First 8 bytes of the model file's SHA-256 (0 for the segmentation method).
    pub model_id: u64,
    /// [`QualityMethod`] code.
    pub method: u32,
    /// The frame's `RobotState::settled` at capture.
    pub settled_at_capture: u32,
    /// Probe tip in the region frame at capture.
    pub region_pos_m: [f64; 3],
    /// Contact force at capture.
    pub contact_force_n: f64,
}

impl Message for QualityScore {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl QualityScore {
    /// Checks version, q and probabilities in range (summing to 1 for the learned method), codes
    /// and the capture pose.
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        in_range("q", self.q, 0.0, 1.0)?;
        for p in self.probs {
            in_range("probs", p, 0.0, 1.0)?;
        }
        if self.method()? == QualityMethod::Learned {
            in_range("sum of probs", self.probs.iter().sum(), 0.999, 1.001)?;
        }
        flag("settled_at_capture", self.settled_at_capture)?;
        all_finite("region_pos_m", &self.region_pos_m)?;
        all_finite("contact_force_n", &[self.contact_force_n])
    }

    /// The method, or an error for an unknown code.
    pub fn method(&self) -> Result<QualityMethod, ValidationError> {
        code("method", self.method)
    }

    /// The paper's expected-class quality from class probabilities: `(sum_k k p_k - 1) / 4`.
    pub fn q_from_probs(probs: &[f64; QUALITY_CLASSES]) -> f64 {
        let expected: f64 = probs
            .iter()
            .enumerate()
            .map(|(k, p)| (k + 1) as f64 * p)
            .sum();
        ((expected - 1.0) / 4.0).clamp(0.0, 1.0)
    }
}
