//! The offline evaluation harness (DESIGN.md "Test levels" 4): the planner's BO loop run
//! in-process on a phantom, faster than real time, scored with the Table II metrics.
//!
//! - [`quality`]: what one evaluation observes (rendered frames scored by the network or the
//!   segmentation baseline, median of K; or q* itself).
//! - [`scan`]: one scan, its returned pose and its metrics.
//! - [`report`]: medians, the JSON and the tables.
//! - [`plot`]: the quality-map and force figures (the paper's Fig. 4 and Fig. 5).

pub mod plot;
pub mod quality;
pub mod report;
pub mod scan;
