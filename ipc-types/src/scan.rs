//! `ScanCommand` (clients -> planner) and `ScanStatus` (planner -> clients).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::{code, finite, in_range};
use crate::{FixedStr, Header, Message, ValidationError, wire_enum};

wire_enum! {
    /// Which prior the scan uses.
    pub enum PriorKind {
        /// A GP fitted to expert demonstrations, shifted and scaled per patient.
        Expert = 0,
        /// Zero mean.
        Zero = 1,
    }
}

wire_enum! {
    /// The search space.
    pub enum SearchVars {
        /// x, y at a fixed force (`ScanCommand::fixed_force_n`).
        Xy = 0,
        /// x, y and contact force.
        Xyf = 1,
    }
}

wire_enum! {
    /// What a [`ScanCommand`] asks of the planner.
    pub enum ScanCommandKind {
        /// Start a new scan (or resume the one in the planner's log).
        Start = 0,
        /// Stop the running scan; the controller holds where it is.
        Stop = 1,
        /// Record the current pose, force and quality as a demonstration; answered in
        /// [`ScanStatus::reason`] as [`capture_reply`] says.
        CaptureDemo = 2,
    }
}

/// How every answer to the CaptureDemo command with sequence number `seq` starts in
/// [`ScanStatus::reason`]: `CaptureDemo #SEQ ok: LINE in FILE` (the CSV line appended),
/// `CaptureDemo #SEQ rejected: why` or `CaptureDemo #SEQ failed: why`. The reason stays in every
/// status until the planner's next note, so a client finds its own answer by the number, not by
/// the status's time.
pub fn capture_reply(seq: u64) -> String {
    format!("CaptureDemo #{seq}")
}

wire_enum! {
    /// State of the planner's scan.
    pub enum ScanState {
        /// No scan.
        Idle = 0,
        /// Acquiring observations.
        Running = 1,
        /// Finished; holding the best pose.
        Done = 2,
        /// Stopped by a fault, timeout or user; see `reason`.
        Aborted = 3,
    }
}

/// The most bytes of demonstrations a Start carries ([`ScanCommand::demos_csv`]): the 100
/// demonstrations a file may hold, at about 40 bytes a line, and room for comments.
pub const DEMOS_CSV_BYTES: usize = 8192;

/// A request to the planner.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::ScanCommand")]
pub struct ScanCommand {
    /// Version, sender sequence number, stamp.
    pub header: Header,
    /// [`ScanCommandKind`] code.
    pub kind: u32,
    /// [`PriorKind`] code.
    pub prior: u32,
    /// [`SearchVars`] code.
    pub vars: u32,
    /// Evaluation budget N_max (1..=500).
    pub max_evals: u32,
    /// Force for [`SearchVars::Xy`] scans.
    pub fixed_force_n: f64,
    /// Start: the latest time (`now_ns`, the header's clock) at which the scan may begin; 0 for
    /// none. A client that stops waiting at that time has its request refused, never run later
    /// (a Start can wait behind a long prior fit).
    pub deadline_ns: u64,
    /// Start: the name of the client's demonstrations file, for the scan log and messages only
    /// (the planner never opens it). CaptureDemo: the file to append to, which must lie in the
    /// directory of the planner's `planner.demos_path`; empty for that file itself.
    pub demos_path: FixedStr<256>,
    /// Start with the expert prior: the demonstrations, as the client read them from its file
    /// (the planner opens no file a client names); empty for the planner's configured file.
    pub demos_csv: FixedStr<DEMOS_CSV_BYTES>,
    /// CaptureDemo: subject label to record.
    pub subject: FixedStr<32>,
    /// Reserved, zero (keeps the size a multiple of 8 without implicit padding).
    pub reserved: u32,
}

impl Message for ScanCommand {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl ScanCommand {
    /// Checks version, codes, budget, force and text fields.
    pub fn validate(&self) -> Result<ScanCommandKind, ValidationError> {
        self.header.validate()?;
        let kind = code::<ScanCommandKind>("kind", self.kind)?;
        if kind == ScanCommandKind::Start {
            code::<PriorKind>("prior", self.prior)?;
            if code::<SearchVars>("vars", self.vars)? == SearchVars::Xy {
                in_range("fixed_force_n", self.fixed_force_n, 0.0, 100.0)?;
            }
            in_range("max_evals", self.max_evals as f64, 1.0, 500.0)?;
        }
        self.demos_path.as_str().ok_or(ValidationError::BadText {
            field: "demos_path",
        })?;
        self.demos_csv
            .as_str()
            .ok_or(ValidationError::BadText { field: "demos_csv" })?;
        self.subject
            .as_str()
            .ok_or(ValidationError::BadText { field: "subject" })?;
        Ok(kind)
    }
}

/// Progress of the planner's scan, published on every change and at 2 Hz.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::ScanStatus")]
pub struct ScanStatus {
    /// Version, planner sequence number, stamp.
    pub header: Header,
    /// Identifier of the scan (its log's id), 0 when none.
    pub scan_id: u64,
    /// [`ScanState`] code.
    pub state: u32,
    /// Observations acquired so far.
    pub iteration: u32,
    /// Evaluation budget.
    pub max_evals: u32,
    /// [`SearchVars`] code.
    pub vars: u32,
    /// Best observed quality so far (0 when none).
    pub best_q: f64,
    /// Best observed pose: region x, y (m) and force (N).
    pub best_pose: [f64; 3],
    /// Pose being acquired now: region x, y (m) and force (N); once `Done`, the pose the scan
    /// returned (its recommendation, which the probe holds).
    pub current_target: [f64; 3],
    /// Why the scan ended or what it is waiting for; empty when nothing to say.
    pub reason: FixedStr<128>,
    /// Reserved, zero (keeps the size a multiple of 8 without implicit padding).
    pub reserved: u32,
}

impl Message for ScanStatus {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl ScanStatus {
    /// Checks version, state, numbers and text.
    pub fn validate(&self) -> Result<ScanState, ValidationError> {
        self.header.validate()?;
        let state = code::<ScanState>("state", self.state)?;
        code::<SearchVars>("vars", self.vars)?;
        in_range("best_q", self.best_q, 0.0, 1.0)?;
        for v in self.best_pose.iter().chain(&self.current_target) {
            finite("pose", *v)?;
        }
        self.reason
            .as_str()
            .ok_or(ValidationError::BadText { field: "reason" })?;
        Ok(state)
    }
}
