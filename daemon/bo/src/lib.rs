//! Pure Gaussian-process Bayesian optimisation with the expert prior (the paper's Algorithm 1).
//!
//! The planner process owns the I/O (targets, settling, quality scores, the scan log); this crate
//! owns the mathematics and nothing else: no files, no clocks, no global random number generator
//! (every random choice comes from a seed in the configuration, so a scan is reproducible and can
//! be resumed from its log with [`Optimizer::restore`]).
//!
//! - [`space`]: the search space A, poses in physical units and their normalisation to the unit cube.
//! - [`special`]: the error function and the standard normal CDF/PDF.
//! - [`gp`]: the Gaussian process (RBF + white-noise kernel), its posterior, its log marginal
//!   likelihood with the analytic gradient, and the hyperparameter fit.
//! - [`acquisition`]: Expected Improvement and its maximisation over the box.
//! - [`prior`]: the expert's demonstrations, the prior mean `mu_theta` and the MAP estimate of theta.
//! - [`optimizer`]: the BO loop as a pure state object ([`Optimizer`]).
//! - [`metrics`]: the paper's Table II metrics, as defined in DESIGN.md "Metrics".
//!
//! A scan, in the planner:
//!
//! ```
//! use sono_bo::{BoConfig, Optimizer, Prior, SearchSpace, Step};
//!
//! let space = SearchSpace::xy_at_force(SearchSpace::paper_region(), 14.0).unwrap();
//! let mut config = BoConfig::paper(space);
//! config.max_evaluations = 5;
//! let mut bo = Optimizer::new(config, Prior::Zero).unwrap();
//! while let Step::Probe(s) = bo.step() {
//!     // Move the probe to s.pose, wait until settled, score the images...
//!     let q = (-((s.pose.x_m - 0.07).powi(2) + (s.pose.y_m - 0.08).powi(2)) / 0.002).exp();
//!     bo.observe(s.pose, q).unwrap();
//! }
//! let result = bo.result(3);
//! assert_eq!(result.top.len(), 3);
//! ```

pub mod acquisition;
pub mod error;
pub mod gp;
pub mod metrics;
mod optim;
pub mod optimizer;
pub mod prior;
pub mod space;
pub mod special;

pub use acquisition::{AcquisitionConfig, expected_improvement};
pub use error::{BoError, ParseError, ParseErrorKind};
pub use gp::{Gp, HyperBounds, HyperMode, Hyperparameters};
pub use metrics::{QualityMap, ScanMetrics};
pub use optimizer::{
    BoConfig, BoResult, Exploit, FirstPose, Observation, Optimizer, Recommend, Recommendation,
    Step, Suggestion, Termination,
};
pub use prior::{
    Demonstration, ExpertPrior, Prior, Theta, ThetaPrior, parse_demonstration_lines,
    parse_demonstrations,
};
pub use space::{Bounds, ForceMode, Pose, Region, SearchSpace};
