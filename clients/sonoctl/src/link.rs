//! The client's connection to one deployment: its config and its IPC node.

use std::time::{Duration, Instant};

use sono_ipc::{Ipc, IpcSettings, Publisher, Subscriber};
use sono_ipc_types::{ControlCommand, Namespace, RobotState, ScanCommand, topics};
use sono_rt_config::Config;

use crate::exit::Exit;

/// Config + IPC node of the deployment the client talks to.
///
/// The publishers live as long as the link: a sample stays readable only while its publisher
/// exists, so a command must not be published from a port that is dropped right away.
pub struct Link {
    /// The deployment file.
    pub config: Config,
    /// Commands to the controller.
    pub commands: Publisher<ControlCommand>,
    /// Requests to the planner.
    pub scan_commands: Publisher<ScanCommand>,
    /// This client's node (declared last: dropped after its ports).
    pub ipc: Ipc,
}

impl Link {
    /// Loads the config and opens a node in its namespace (or the override).
    pub fn open(
        path: &std::path::Path,
        namespace: Option<&str>,
        root_dir: Option<&str>,
    ) -> Result<Self, Exit> {
        let config = Config::load(path).map_err(|e| Exit::BadInput(e.to_string()))?;
        let namespace = match namespace {
            Some(ns) => Namespace::new(ns).map_err(|e| Exit::BadInput(e.to_string()))?,
            None => config.namespace(),
        };
        let settings = IpcSettings {
            namespace,
            root_dir: root_dir
                .map(str::to_owned)
                .or_else(|| config.ipc.root_dir.clone()),
        };
        let ipc = Ipc::open(&settings, &format!("sonoctl-{}", std::process::id()))?;
        let commands = ipc.publisher(topics::COMMAND)?;
        let scan_commands = ipc.publisher(topics::SCAN_COMMAND)?;
        Ok(Self {
            config,
            commands,
            scan_commands,
            ipc,
        })
    }

    /// A subscriber to the controller's state.
    pub fn states(&self) -> Result<Subscriber<RobotState>, Exit> {
        Ok(self.ipc.subscriber(topics::STATE)?)
    }

    /// The controller's newest valid state, waiting up to `timeout` for one.
    pub fn latest_state(
        &self,
        states: &Subscriber<RobotState>,
        timeout: Duration,
    ) -> Result<RobotState, Exit> {
        let start = Instant::now();
        loop {
            if let Some(state) = states.receive_latest()
                && state.validate().is_ok()
            {
                return Ok(*state);
            }
            if start.elapsed() > timeout {
                return Err(Exit::NoDaemon(format!(
                    "no controller state on {} within {:?}: is sono-control running in this namespace?",
                    self.ipc.namespace().service_name(topics::STATE.name),
                    timeout
                )));
            }
            if !self.ipc.sleep(Duration::from_millis(5)) {
                return Err(Exit::Failed("interrupted".into()));
            }
        }
    }
}
