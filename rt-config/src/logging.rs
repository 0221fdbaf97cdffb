//! Process logging: `tracing` events to stderr (the journal, under systemd), at the level of
//! `[logging] level`, or as the `SONO_LOG` environment variable says.
//!
//! `SONO_LOG` takes `tracing_subscriber`'s target syntax, a default level and per-module ones:
//! `SONO_LOG=warn,sono_planner=debug` (without a default, other modules keep their errors).
//! Under systemd (`JOURNAL_STREAM` set) lines carry no timestamp of their own: the journal
//! stamps them.
//!
//! Never log from the controller's real-time thread: formatting and writing to stderr allocate
//! and block. Its events go through a ring to the supervisor thread, which logs them.

use std::io::IsTerminal;
use std::str::FromStr;

use thiserror::Error;
use tracing_subscriber::filter::{LevelFilter, Targets};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

/// The environment variable that overrides `[logging] level`.
pub const ENV: &str = "SONO_LOG";

/// Why logging could not be set up.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum LoggingError {
    /// `[logging] level` is not one of the five levels (the config check refuses it first).
    #[error("logging.level = {0:?}: expected error, warn, info, debug or trace")]
    BadLevel(String),
    /// `SONO_LOG` does not parse.
    #[error("{ENV}={value:?}: {why} (expected e.g. `info` or `warn,sono_planner=debug`)")]
    BadEnv {
        /// The variable's value.
        value: String,
        /// The parser's message.
        why: String,
    },
    /// A global subscriber was set already (a second call in one process).
    #[error("logging was set up already in this process")]
    AlreadySet,
}

/// A level name of `[logging] level`.
pub fn level(name: &str) -> Result<LevelFilter, LoggingError> {
    match name {
        "error" => Ok(LevelFilter::ERROR),
        "warn" => Ok(LevelFilter::WARN),
        "info" => Ok(LevelFilter::INFO),
        "debug" => Ok(LevelFilter::DEBUG),
        "trace" => Ok(LevelFilter::TRACE),
        other => Err(LoggingError::BadLevel(other.to_owned())),
    }
}

/// The filter: `env` (the value of `SONO_LOG`, when set and not blank) or else every target at
/// `level_name`.
pub fn filter(level_name: &str, env: Option<&str>) -> Result<Targets, LoggingError> {
    match env.map(str::trim).filter(|v| !v.is_empty()) {
        Some(value) => {
            let targets = Targets::from_str(value).map_err(|e| LoggingError::BadEnv {
                value: value.to_owned(),
                why: e.to_string(),
            })?;
            // `sono_planner=debug` alone would silence every other target, the process's own
            // fatal errors among them.
            Ok(match targets.default_level() {
                Some(_) => targets,
                None => targets.with_default(LevelFilter::ERROR),
            })
        }
        None => Ok(Targets::new().with_default(level(level_name)?)),
    }
}

/// Installs the process's logger: `tracing` events at or above the configured level (see the
/// module doc) go to stderr, one line each. Call once, after the config is loaded.
pub fn init(logging: &crate::Logging) -> Result<(), LoggingError> {
    let env = std::env::var(ENV).ok();
    let filter = filter(&logging.level, env.as_deref())?;
    let under_systemd = std::env::var_os("JOURNAL_STREAM").is_some();
    let stderr = std::io::stderr();
    let layer = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(stderr.is_terminal());
    let registry = tracing_subscriber::registry().with(filter);
    let result = if under_systemd {
        registry.with(layer.without_time()).try_init()
    } else {
        registry.with(layer).try_init()
    };
    result.map_err(|_| LoggingError::AlreadySet)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tracing::Level;

    #[test]
    fn the_configured_level_lets_through_what_is_at_least_as_severe() {
        let f = filter("warn", None).unwrap();
        assert!(f.would_enable("sono_planner::run", &Level::ERROR));
        assert!(f.would_enable("sono_planner::run", &Level::WARN));
        assert!(!f.would_enable("sono_planner::run", &Level::INFO));
        let f = filter("trace", Some("  ")).unwrap();
        assert!(f.would_enable("sono_control", &Level::TRACE));
    }

    #[test]
    fn sono_log_overrides_the_level_per_module() {
        let f = filter("error", Some("warn,sono_planner=debug")).unwrap();
        assert!(f.would_enable("sono_planner::run", &Level::DEBUG));
        assert!(!f.would_enable("sono_planner::run", &Level::TRACE));
        assert!(f.would_enable("sono_scorer", &Level::WARN));
        assert!(!f.would_enable("sono_scorer", &Level::INFO));
        // Without a default level, other targets keep their errors.
        let f = filter("info", Some("sono_planner=debug")).unwrap();
        assert!(f.would_enable("sono_control::run", &Level::ERROR));
        assert!(!f.would_enable("sono_control::run", &Level::WARN));
    }

    #[test]
    fn a_bad_level_or_variable_is_named() {
        assert_eq!(
            filter("loud", None).unwrap_err().to_string(),
            "logging.level = \"loud\": expected error, warn, info, debug or trace"
        );
        let e = filter("info", Some("sono_planner=shouty")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("SONO_LOG=\"sono_planner=shouty\": "),
            "{e}"
        );
    }
}
