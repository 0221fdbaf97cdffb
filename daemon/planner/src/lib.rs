//! The Bayesian-optimisation planner (`sono-planner`): the paper's Algorithm 1 around the robot.
//!
//! The mathematics lives in `sono-bo`; this crate owns what surrounds it:
//!
//! - [`machine`]: the scan state machine, pure (time passed in): target -> settled -> K scores
//!   captured after settling -> median -> optimiser -> next, with timeouts (retried once), faults
//!   (abort and Hold) and the final move to the returned pose.
//! - [`log`]: the scan log, one fsync'ed JSON line per observation, written before the optimiser
//!   uses it; read back (a truncated last line is ignored) to resume a killed scan exactly.
//! - [`setup`]: the optimiser's configuration and prior from the `[planner]` section and a Start
//!   request; demonstrations files with errors that name the file and line.
//! - [`demos`]: captured demonstrations and the `fit-prior` summary.
//! - [`run()`]: the process (IPC, status at 2 Hz and on change, clean exit on SIGTERM/SIGINT).
//!
//! The planner never moves the probe on an error: it sends Hold and reports why in
//! `ScanStatus::reason`; when it dies, the controller keeps holding its last target.

pub mod demos;
pub mod log;
pub mod machine;
mod run;
pub mod setup;

pub use machine::{Action, Evaluation, ScanMachine, ScoreSample, ScorerId, StateSample, Timing};
pub use run::{Options, fit_prior, run};
