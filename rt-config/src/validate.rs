//! Semantic checks of a parsed deployment file: ranges, orderings and cross-section rules.
//!
//! Every number has a physical range (what a probe-holding arm pressing on a patient can
//! have), and related limits are checked against each other; one module per section.

mod arm;
mod control;
mod imaging;
mod kinematics;
mod planner;
mod safety;

use crate::error::Problem;
use crate::schema::*;

pub use arm::{CONTROLLER_NODE_ID, MAX_BUSES};
pub use control::MAX_JOINT_SPEED_RAD_S;

/// Joints of the arms sono-control drives (its kinematics are for 6; `sono-control` checks
/// that both agree at compile time).
pub const ARM_JOINTS: usize = 6;

/// The highest force any force key may name, N: the paper's hybrid force control keeps 20 N
/// (its trip 25 N); beyond 50 N a probe bruises and no scan needs it.
pub(crate) const MAX_FORCE_N: f64 = 50.0;

/// The slowest speed a speed limit may be, m/s: below 1 mm/s a move or a retract takes minutes.
pub(crate) const MIN_SPEED_M_S: f64 = 1e-3;

/// The shortest and longest time-out of the planner's waits, s (10 ms to 10 minutes).
pub(crate) const TIMEOUT_S: [f64; 2] = [0.01, 600.0];

/// A number as messages show it: plain, or in exponent form where plain would be unreadable
/// (`1e300` rather than three hundred digits).
pub(crate) struct Num(pub f64);

impl core::fmt::Display for Num {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let v = self.0;
        if v.is_finite() && v != 0.0 && !(1e-4..1e7).contains(&v.abs()) {
            write!(f, "{v:e}")
        } else {
            write!(f, "{v}")
        }
    }
}

/// `": why"`, or nothing for an empty `why`.
fn because(why: &str) -> String {
    if why.is_empty() {
        String::new()
    } else {
        format!(": {why}")
    }
}

/// Collects every problem rather than stopping at the first, so one run of `config check`
/// shows all that needs fixing.
#[derive(Default)]
struct Checker {
    problems: Vec<Problem>,
    /// Whether the bus plan's load is checked (off only to run an overloaded plan in the HIL).
    bus_load: bool,
}

impl Checker {
    /// A time in ms within `min..=1000` and at least two control periods at `rate_hz`.
    fn ms_of_ticks(&mut self, key: &str, ms: u16, min: u16, rate_hz: f64) {
        let two_ticks_ms = 2000.0 / rate_hz;
        if !(f64::from(ms) >= two_ticks_ms && (min..=1000).contains(&ms)) {
            self.fail(
                key,
                ms,
                format!(
                    "must be within {min}..=1000 and at least two control periods \
                     ({} ms at control.rate_hz = {})",
                    Num(two_ticks_ms),
                    Num(rate_hz)
                ),
            );
        }
    }

    /// Records that `key = value` is wrong, `message` saying what it must be.
    fn fail(&mut self, key: &str, value: impl core::fmt::Display, message: impl Into<String>) {
        self.problems.push(Problem {
            key: key.to_owned(),
            value: Some(value.to_string()),
            message: message.into(),
            line: None,
        });
    }

    /// `min <= value <= max`, finite.
    fn range(&mut self, key: &str, value: f64, min: f64, max: f64) {
        self.range_because(key, value, min, max, "");
    }

    /// As [`Checker::range`], the message ending with why the range is what it is (`""`:
    /// nothing).
    fn range_because(&mut self, key: &str, value: f64, min: f64, max: f64, why: &str) {
        if !(value.is_finite() && (min..=max).contains(&value)) {
            self.fail(
                key,
                Num(value),
                format!(
                    "must be within [{}, {}]{}",
                    Num(min),
                    Num(max),
                    because(why)
                ),
            );
        }
    }

    /// `min <= value <= max`, finite, where `max` is the value of `max_key` (a NaN there
    /// fails too).
    fn range_up_to(&mut self, key: &str, value: f64, min: f64, max_key: &str, max: f64) {
        if !(value.is_finite() && (min..=max).contains(&value)) {
            self.fail(
                key,
                Num(value),
                format!("must be within [{}, {max_key} = {}]", Num(min), Num(max)),
            );
        }
    }

    /// An integer `min <= value <= max`.
    fn count(&mut self, key: &str, value: u64, min: u64, max: u64, why: &str) {
        if !(min..=max).contains(&value) {
            self.fail(
                key,
                value,
                format!("must be within {min}..={max}{}", because(why)),
            );
        }
    }

    /// `value > 0`, finite.
    fn positive(&mut self, key: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.fail(key, Num(value), "must be a positive number");
        }
    }

    /// `[min, max]` with `min < max`, both finite and within `bounds`.
    fn interval(&mut self, key: &str, value: [f64; 2], bounds: [f64; 2], why: &str) {
        if !(value.iter().all(|v| v.is_finite())
            && value[0] < value[1]
            && value[0] >= bounds[0]
            && value[1] <= bounds[1])
        {
            self.fail(
                key,
                format!("{value:?}"),
                format!(
                    "must be [min, max] with min < max, both within [{}, {}]{}",
                    Num(bounds[0]),
                    Num(bounds[1]),
                    because(why)
                ),
            );
        }
    }

    /// `inner` lies within `outer` (a NaN anywhere fails).
    fn within(&mut self, key: &str, inner: [f64; 2], outer_key: &str, outer: [f64; 2]) {
        if !(inner[0] >= outer[0] && inner[1] <= outer[1]) {
            self.fail(
                key,
                format!("{inner:?}"),
                format!("must lie within {outer_key} = {outer:?}"),
            );
        }
    }

    /// One finite entry per joint, each within `[-most, most]` (`why` says why).
    fn joints(&mut self, key: &str, values: &[f64], joints: usize, most: f64, why: &str) {
        if values.len() != joints {
            self.fail(
                key,
                format!("{values:?}"),
                format!("must have one entry per joint ({joints}, as arm.drive_node_ids)"),
            );
        } else if values.iter().any(|v| !v.is_finite()) {
            self.fail(key, format!("{values:?}"), "must be finite numbers");
        } else if values.iter().any(|v| v.abs() > most) {
            self.fail(
                key,
                format!("{values:?}"),
                format!(
                    "must be within [{}, {}] for every joint{}",
                    Num(-most),
                    Num(most),
                    because(why)
                ),
            );
        }
    }
}

/// Runs every check.
pub(crate) fn check(c: &Config) -> Result<(), Vec<Problem>> {
    check_with(c, true)
}

/// Every check; the bus plan's load check only with `bus_load`.
pub(crate) fn check_with(c: &Config, bus_load: bool) -> Result<(), Vec<Problem>> {
    let mut k = Checker {
        bus_load,
        ..Checker::default()
    };
    if let Err(e) = sono_ipc_types::Namespace::new(&c.ipc.namespace) {
        k.fail(
            "ipc.namespace",
            format!("{:?}", c.ipc.namespace),
            e.to_string()
                .replace(&format!("namespace {:?} ", c.ipc.namespace), ""),
        );
    }
    if crate::logging::level(&c.logging.level).is_err() {
        k.fail(
            "logging.level",
            format!("{:?}", c.logging.level),
            "must be one of error, warn, info, debug, trace",
        );
    }
    if c.logging.fault_report_dir.is_empty() {
        k.fail("logging.fault_report_dir", "\"\"", "must name a directory");
    }
    control::check_control(&mut k, c);
    arm::check_arm(&mut k, c);
    kinematics::check_kinematics(&mut k, c);
    safety::check_safety(&mut k, &c.safety, c.control.rate_hz);
    imaging::check_imaging(&mut k, &c.imaging);
    if c.scorer.method == ScorerMethod::Learned && c.scorer.model_path.is_empty() {
        k.fail(
            "scorer.model_path",
            "\"\"",
            "must name the ONNX model file when scorer.method = \"learned\"",
        );
    }
    k.count("scorer.threads", c.scorer.threads as u64, 1, 16, "");
    planner::check_planner(&mut k, c);
    if k.problems.is_empty() {
        Ok(())
    } else {
        Err(k.problems)
    }
}
