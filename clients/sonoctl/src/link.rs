//! The client's connection to one deployment: its config and its IPC node.

use std::cell::OnceCell;
use std::time::{Duration, Instant};

use sono_ipc::{Ipc, IpcSettings, Publisher, Subscriber};
use sono_ipc_types::{ControlCommand, Namespace, RobotState, ScanCommand, topics};
use sono_rt_config::Config;

use crate::exit::Exit;

/// Config + IPC node of the deployment the client talks to.
///
/// Publishers are opened when the client first sends (a `status --watch` holds none: each
/// topic admits a few publishers only, and a watcher must not take an EStop's place) and live
/// as long as the link: a sample stays readable only while its publisher exists, so a command
/// must not be published from a port that is dropped right away.
pub struct Link {
    /// The deployment file.
    pub config: Config,
    commands: OnceCell<Publisher<ControlCommand>>,
    estops: OnceCell<Publisher<ControlCommand>>,
    scan_commands: OnceCell<Publisher<ScanCommand>>,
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
        Ok(Self {
            config,
            commands: OnceCell::new(),
            estops: OnceCell::new(),
            scan_commands: OnceCell::new(),
            ipc,
        })
    }

    /// This client's publisher of controller commands (opened on first use).
    pub fn commands(&self) -> Result<&Publisher<ControlCommand>, Exit> {
        open_once(&self.commands, || self.ipc.publisher(topics::COMMAND))
    }

    /// This client's publisher on the controller's EStop topic (opened on first use).
    pub fn estops(&self) -> Result<&Publisher<ControlCommand>, Exit> {
        open_once(&self.estops, || self.ipc.publisher(topics::ESTOP))
    }

    /// This client's publisher of planner requests (opened on first use).
    pub fn scan_commands(&self) -> Result<&Publisher<ScanCommand>, Exit> {
        open_once(&self.scan_commands, || {
            self.ipc.publisher(topics::SCAN_COMMAND)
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

fn open_once<T>(
    cell: &OnceCell<T>,
    open: impl FnOnce() -> Result<T, sono_ipc::IpcError>,
) -> Result<&T, Exit> {
    if let Some(port) = cell.get() {
        return Ok(port);
    }
    let port = open()?;
    Ok(cell.get_or_init(|| port))
}
