//! Simulated bladder phantoms for the hardware-in-the-loop world: the phantom file format, the
//! ground-truth image quality q*, and B-mode-like ultrasound rendering.
//!
//! - [`phantom`]: the TOML format and its validation ([`Phantom`]).
//! - [`scene`]: the shared physics of one probe pose (compression, coupling, deformation, the
//!   cross-sections in the imaging plane), used by both of the next two; documentation only,
//!   its types are internal.
//! - [`truth`]: q*(x, y, f), ground-truth maps and the optimum.
//! - [`mod@render`]: B-mode frames from the pose, force and a seed, and a PNG helper.
//! - [`variant`]: randomised phantoms and balanced, labelled pose sets for training data.
//!
//! The library is pure: no clocks, no global state; randomness comes from the seeds passed in.

pub mod error;
pub mod phantom;
pub mod render;
pub mod scene;
pub mod truth;
pub mod variant;

pub use error::{DatasetError, PhantomError, SaveError};
pub use phantom::{Acoustics, Bladder, Contact, Distractor, Phantom, Probe, ProbeKind};
pub use render::{Frame, Pose, RenderConfig, Renderer, render};
pub use truth::{
    FORCE_RANGE_N, Grid, Optimum, QualityBreakdown, breakdown, local_maximum, optimum,
    optimum_at_force, q_star, truth_map,
};
pub use variant::{
    LabelledPose, balanced_dataset, expert_demonstrations, label, near_optimum_dataset,
};
