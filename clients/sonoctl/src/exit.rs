//! Exit codes that scripts can act on.

use std::process::ExitCode;

/// How a command failed.
#[derive(Debug)]
pub enum Exit {
    /// 1: something went wrong (IPC could not be opened, ...).
    Failed(String),
    /// 2: bad command line or input file.
    BadInput(String),
    /// 3: no controller (or planner) is answering in this namespace.
    NoDaemon(String),
    /// 4: refused: the controller's state does not allow the command (faulted, not enabled).
    Refused(String),
    /// 5: the command was sent but its effect did not show in time.
    Timeout(String),
    /// Already reported (e.g. as JSON); just the code.
    Quiet(u8),
}

impl Exit {
    /// The process exit code.
    pub fn code(&self) -> u8 {
        match self {
            Exit::Failed(_) => 1,
            Exit::BadInput(_) => 2,
            Exit::NoDaemon(_) => 3,
            Exit::Refused(_) => 4,
            Exit::Timeout(_) => 5,
            Exit::Quiet(code) => *code,
        }
    }

    /// The message (none for [`Exit::Quiet`]).
    pub fn message(&self) -> Option<&str> {
        match self {
            Exit::Failed(m)
            | Exit::BadInput(m)
            | Exit::NoDaemon(m)
            | Exit::Refused(m)
            | Exit::Timeout(m) => Some(m),
            Exit::Quiet(_) => None,
        }
    }

    /// Prints the message to stderr and returns the exit code.
    pub fn report(self) -> ExitCode {
        let code = self.code();
        match self {
            Exit::Failed(m)
            | Exit::BadInput(m)
            | Exit::NoDaemon(m)
            | Exit::Refused(m)
            | Exit::Timeout(m) => {
                if !m.is_empty() {
                    eprintln!("sonoctl: {m}");
                }
            }
            Exit::Quiet(_) => {}
        }
        ExitCode::from(code)
    }
}

impl From<sono_ipc::IpcError> for Exit {
    fn from(e: sono_ipc::IpcError) -> Self {
        Exit::Failed(e.to_string())
    }
}
