//! The deployment file (`config/sono.toml`) and the real-time set-up of the controller.
//!
//! - [`Config`] is the one TOML file of a deployment, with a section per process. Every field is
//!   required (no silent defaults for gains or limits), unknown keys are errors, and the file is
//!   validated once into a [`Config`]; errors name the file, the key, the bad value and what was
//!   expected.
//! - [`rt`] holds the real-time helpers (SCHED_FIFO, CPU affinity, mlockall, stack prefault,
//!   timer slack); each reports what it obtained.
//! - [`logging`] sets up a daemon's log lines (`[logging] level`, `SONO_LOG`).

mod error;
mod explain;
mod schema;
mod validate;

pub mod logging;
pub mod rt;

pub use error::{ConfigError, Problem};
pub use explain::{KeyExplanation, explain, section_docs};
pub use schema::*;
pub use validate::{ARM_JOINTS, CONTROLLER_NODE_ID, MAX_BUSES, MAX_JOINT_SPEED_RAD_S};

use std::path::Path;

impl Config {
    /// Reads and validates a deployment file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::single(&file, Problem::unreadable(e.to_string())))?;
        Self::from_toml(&file, &text)
    }

    /// As [`Config::load`], but a bus plan above the load limit is taken (every other check
    /// still applies), with the loads `config check` would refuse returned as warnings. Only
    /// to show in the HIL what an overloaded bus does (`--force-overloaded-bus`); never for an
    /// arm.
    pub fn load_with_overloaded_buses(
        path: impl AsRef<Path>,
    ) -> Result<(Self, Vec<String>), ConfigError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::single(&file, Problem::unreadable(e.to_string())))?;
        let config = Self::parse(&file, &text, false)?;
        let refused = match validate::check(&config) {
            Ok(()) => Vec::new(),
            Err(problems) => problems
                .iter()
                .map(|p| {
                    let value = p.value.as_deref().unwrap_or("");
                    format!("{} = {value} {}", p.key, p.message)
                })
                .collect(),
        };
        Ok((config, refused))
    }

    /// Parses and validates deployment-file text; `file` names it in errors.
    pub fn from_toml(file: &str, text: &str) -> Result<Self, ConfigError> {
        Self::parse(file, text, true)
    }

    fn parse(file: &str, text: &str, bus_load: bool) -> Result<Self, ConfigError> {
        let deserializer = toml::Deserializer::parse(text)
            .map_err(|e| ConfigError::single(file, Problem::syntax(&e, text)))?;
        let config: Config = serde_path_to_error::deserialize(deserializer)
            .map_err(|e| ConfigError::single(file, Problem::schema(&e, text)))?;
        validate::check_with(&config, bus_load).map_err(|mut problems| {
            for problem in &mut problems {
                problem.line = error::line_of_key(text, &problem.key);
            }
            ConfigError {
                file: file.to_owned(),
                problems,
            }
        })?;
        Ok(config)
    }

    /// The envelope targets and Goto commands must lie in (region frame and force range).
    pub fn target_limits(&self) -> sono_ipc_types::TargetLimits {
        sono_ipc_types::TargetLimits {
            x_m: self.safety.workspace_x_m,
            y_m: self.safety.workspace_y_m,
            force_n: [self.safety.force_min_n, self.safety.force_max_n],
            max_speed_m_s: self.safety.max_speed_m_s,
        }
    }

    /// The cyclic traffic of each bus of `arm.interfaces` (bus plan indices as validated).
    pub fn bus_traffic(&self) -> Vec<sono_canopen::bus_load::BusTraffic> {
        let arm = &self.arm;
        (0..arm.interfaces.len())
            .map(|bus| sono_canopen::bus_load::BusTraffic {
                bitrate_bps: arm.bitrate_bps,
                cycle_s: 1.0 / self.control.rate_hz,
                drives: arm
                    .drive_buses
                    .iter()
                    .filter(|b| usize::from(**b) == bus)
                    .count() as u32,
                ft_sensor: usize::from(arm.ft_sensor_bus) == bus,
                velocity_every_syncs: u32::from(arm.velocity_every_syncs),
                heartbeat_s: f64::from(arm.heartbeat_producer_ms) * 1e-3,
                controller_heartbeat_s: f64::from(arm.heartbeat_producer_ms) * 1e-3,
            })
            .collect()
    }

    /// Each bus's worst-case load per cycle, as a fraction of its bit rate.
    pub fn bus_loads(&self) -> Vec<f64> {
        self.bus_traffic().iter().map(|t| t.load()).collect()
    }

    /// The bus (index into `arm.interfaces`) each node is on: the drives, then the sensor.
    pub fn node_buses(&self) -> Vec<(u8, usize)> {
        let arm = &self.arm;
        arm.drive_node_ids
            .iter()
            .zip(&arm.drive_buses)
            .map(|(node, bus)| (*node, usize::from(*bus)))
            .chain([(arm.ft_sensor_node_id, usize::from(arm.ft_sensor_bus))])
            .collect()
    }

    /// The validated IPC namespace.
    pub fn namespace(&self) -> sono_ipc_types::Namespace {
        // Checked by `validate::check`.
        sono_ipc_types::Namespace::new(&self.ipc.namespace).expect("namespace validated at load")
    }
}

#[cfg(test)]
mod tests;
