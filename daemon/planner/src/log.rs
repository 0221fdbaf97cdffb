//! The scan log: one JSON-lines file per scan, `<scan_log_dir>/scan-<id>.jsonl`.
//!
//! Every line is one JSON object with one key naming its kind:
//!
//! - `{"header": ...}` first: scan id, the request (prior, vars, budget, fixed force, demos
//!   file), the optimiser's whole configuration, `E(theta)`, the demonstrations themselves (text
//!   and FNV-1a hash), K and the seed: everything needed to rebuild the optimiser bit for bit.
//! - `{"observation": ...}` per evaluation ([`Evaluation`]: index, pose, median quality, the K
//!   scores, the measured pose, the target's sequence number), written and fsync'ed before the
//!   optimiser sees it.
//! - At most one final line: `{"done": ...}` (termination and result: top poses, the 31 x 31
//!   estimated quality map, evaluations, theta), `{"stopped": ...}` (the user stopped it) or
//!   `{"abandoned": ...}` (a Start with another request replaced it). A log without a final line is
//!   unfinished and can be resumed.
//!
//! The file and, on creation, its directory are fsync'ed. A last line without its newline (the
//! planner was killed mid-write: a line is written with its newline last) is ignored with a
//! warning and cut off before the next append. A complete line that does not parse, anywhere,
//! is an error, never a panic and never cut off: it may be a finished scan's result. A file
//! without a complete header recorded nothing ([`LogError::NoHeader`]).

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sono_bo::{BoConfig, BoResult, Observation, Termination, ThetaPrior};

use crate::machine::Evaluation;
use crate::setup::ScanRequest;

/// Version of the log format.
pub const LOG_VERSION: u32 = 1;

/// The demonstrations a scan's expert prior was fitted to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemosSnapshot {
    /// The file, as given.
    pub path: String,
    /// FNV-1a 64 of its content, hex.
    pub fnv1a64: String,
    /// Its content.
    pub text: String,
}

/// The first line of a log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// [`LOG_VERSION`].
    pub version: u32,
    /// The scan id (also in the file name).
    pub scan_id: u64,
    /// When the scan started, CLOCK_REALTIME seconds since the Unix epoch (for people).
    pub started_unix_s: u64,
    /// What was asked for.
    pub request: ScanRequest,
    /// The optimiser's configuration (search space, xi, budget, thresholds, kernel, seed).
    pub bo_config: BoConfig,
    /// `E(theta)` of the expert prior.
    pub theta_prior: ThetaPrior,
    /// The demonstrations (expert prior only).
    pub demos: Option<DemosSnapshot>,
    /// K: scores per evaluation.
    pub samples_per_eval: usize,
}

/// The final line of a finished scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Done {
    /// Why the optimiser stopped.
    pub termination: Termination,
    /// Top poses, the quality map, evaluations, theta and hyperparameters.
    pub result: BoResult,
}

/// The final line of a scan that was stopped or replaced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ended {
    /// Why.
    pub reason: String,
    /// Observations it had.
    pub evaluations: usize,
}

/// One line of a log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Line {
    /// The first line.
    Header(Box<Header>),
    /// One evaluation.
    Observation(Evaluation),
    /// Finished.
    Done(Box<Done>),
    /// Stopped by the user.
    Stopped(Ended),
    /// Replaced by a scan with another request.
    Abandoned(Ended),
}

/// Errors of the scan log.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// A file operation failed.
    #[error("scan log {path}: {source}")]
    Io {
        /// The file or directory.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// A complete line does not parse, or the lines are out of order.
    #[error("scan log {path} line {line}: {reason}")]
    Corrupt {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// Another planner holds the directory's lock ([`DirLock`]).
    #[error(
        "scan log directory {dir} is in use by another sono-planner (it holds {lock}): two \
         planners appending to one directory would mix their scans"
    )]
    InUse {
        /// The directory.
        dir: String,
        /// The lock file.
        lock: String,
    },
    /// The file has no complete header line: the planner stopped while creating it, before
    /// anything was recorded.
    #[error("scan log {path}: no header (nothing was recorded in it)")]
    NoHeader {
        /// The file.
        path: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LogError + '_ {
    move |source| LogError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// A log read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Contents {
    /// The header.
    pub header: Header,
    /// The evaluations, in order (indices 0, 1, ...).
    pub evaluations: Vec<Evaluation>,
    /// The final line, when the scan finished.
    pub end: Option<Line>,
    /// Byte length of the valid lines (where the next line goes).
    pub valid_len: u64,
    /// A warning about a truncated last line that was ignored.
    pub warning: Option<String>,
}

impl Contents {
    /// The observations for [`sono_bo::Optimizer::restore`].
    pub fn observations(&self) -> Vec<Observation> {
        self.evaluations
            .iter()
            .map(Evaluation::observation)
            .collect()
    }
}

/// The path of scan `id` in `dir`.
pub fn path_of(dir: &Path, id: u64) -> PathBuf {
    dir.join(format!("scan-{id}.jsonl"))
}

/// The scan ids in `dir`, ascending (an absent directory has none).
pub fn scan_ids(dir: &Path) -> Result<Vec<u64>, LogError> {
    let mut ids = Vec::new();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(ids),
        Err(e) => return Err(io(dir)(e)),
    };
    for entry in entries {
        let name = entry.map_err(io(dir))?.file_name();
        if let Some(id) = name
            .to_str()
            .and_then(|n| n.strip_prefix("scan-"))
            .and_then(|n| n.strip_suffix(".jsonl"))
            // Only the names `path_of` gives (not `scan-007.jsonl`, which would be read as 7).
            .and_then(|n| n.parse::<u64>().ok().filter(|id| id.to_string() == n))
        {
            ids.push(id);
        }
    }
    ids.sort_unstable();
    Ok(ids)
}

/// Parses a log's bytes (`path` names it in errors).
pub fn parse(path: &str, text: impl AsRef<[u8]>) -> Result<Contents, LogError> {
    let text = text.as_ref();
    let corrupt = |line: usize, reason: String| LogError::Corrupt {
        path: path.to_string(),
        line,
        reason,
    };
    let mut header = None;
    let mut evaluations: Vec<Evaluation> = Vec::new();
    let mut end = None;
    let mut valid_len = 0u64;
    let mut warning = None;
    let mut offset = 0usize;
    let mut number = 0usize;
    while offset < text.len() {
        number += 1;
        let rest = &text[offset..];
        let (line, complete) = match rest.iter().position(|&b| b == b'\n') {
            Some(i) => (&rest[..i], true),
            None => (rest, false),
        };
        let next = offset + line.len() + usize::from(complete);
        if !complete {
            // Only the last line can lack its newline: torn by a kill, whatever it holds.
            let why = match serde_json::from_slice::<Line>(line) {
                Ok(_) => "no newline".to_string(),
                Err(e) => e.to_string(),
            };
            warning = Some(format!(
                "scan log {path} line {number}: truncated last line ignored ({why})"
            ));
            break;
        }
        let parsed = serde_json::from_slice::<Line>(line)
            .map_err(|e| corrupt(number, brief(&e.to_string())))?;
        if end.is_some() {
            return Err(corrupt(number, "line after the final line".to_string()));
        }
        match parsed {
            Line::Header(h) if h.version != LOG_VERSION && header.is_none() => {
                return Err(corrupt(
                    number,
                    format!(
                        "log version {}, this planner reads version {LOG_VERSION}",
                        h.version
                    ),
                ));
            }
            Line::Header(h) if header.is_none() => header = Some(*h),
            Line::Header(_) => return Err(corrupt(number, "second header".to_string())),
            _ if header.is_none() => {
                return Err(corrupt(
                    number,
                    "the first line is not a header".to_string(),
                ));
            }
            Line::Observation(e) => {
                if let Some(why) = header.as_ref().and_then(|h| impossible(h, &e)) {
                    return Err(corrupt(number, why));
                }
                if e.index != evaluations.len() {
                    return Err(corrupt(
                        number,
                        format!(
                            "observation index {}, expected {}",
                            e.index,
                            evaluations.len()
                        ),
                    ));
                }
                evaluations.push(e);
            }
            l => end = Some(l),
        }
        offset = next;
        valid_len = next as u64;
    }
    let header = header.ok_or_else(|| LogError::NoHeader {
        path: path.to_string(),
    })?;
    Ok(Contents {
        header,
        evaluations,
        end,
        valid_len,
        warning,
    })
}

/// The most characters of a parser's message kept (serde quotes what it could not read: a
/// corrupt line's megabytes must not reach the planner's log on every Start).
const REASON_CHARS: usize = 200;

fn brief(reason: &str) -> String {
    match reason.char_indices().nth(REASON_CHARS) {
        Some((cut, _)) => format!("{}...", &reason[..cut]),
        None => reason.to_string(),
    }
}

/// What makes an evaluation one no scan of `header` could have recorded: a quality or score
/// outside [0, 1], a pose outside its search region (a resume would restore it into the
/// optimiser and could send the probe to it).
fn impossible(header: &Header, e: &Evaluation) -> Option<String> {
    let unit = |q: f64| (0.0..=1.0).contains(&q);
    if !unit(e.quality) {
        return Some(format!(
            "observation quality {} is outside [0, 1]",
            e.quality
        ));
    }
    if let Some(q) = e.scores.iter().find(|q| !unit(**q)) {
        return Some(format!("observation score {q} is outside [0, 1]"));
    }
    let r = &header.bo_config.space.region;
    let p = e.pose;
    if !(r.x_m.admits(p.x_m) && r.y_m.admits(p.y_m) && r.force_n.admits(p.force_n)) {
        return Some(format!(
            "observation pose x {} m, y {} m, {} N is outside the scan's search region",
            p.x_m, p.y_m, p.force_n
        ));
    }
    if e.measured.iter().any(|v| !v.is_finite()) {
        return Some("observation measured pose is not finite".to_string());
    }
    None
}

/// Reads and parses a log file; its header's scan id must be the one its name gives.
pub fn read(path: &Path) -> Result<Contents, LogError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    let contents = parse(&path.display().to_string(), bytes)?;
    let named = path
        .file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.strip_prefix("scan-"))
        .and_then(|n| n.strip_suffix(".jsonl"))
        .and_then(|n| n.parse::<u64>().ok());
    if let Some(id) = named
        && id != contents.header.scan_id
    {
        return Err(LogError::Corrupt {
            path: path.display().to_string(),
            line: 1,
            reason: format!(
                "header scan_id {} in the log of scan {id}",
                contents.header.scan_id
            ),
        });
    }
    Ok(contents)
}

/// The newest log in `dir` when it is unfinished (older unfinished logs were superseded).
pub fn newest_unfinished(dir: &Path) -> Result<Option<(PathBuf, Contents)>, LogError> {
    let Some(&id) = scan_ids(dir)?.last() else {
        return Ok(None);
    };
    let path = path_of(dir, id);
    let c = read(&path)?;
    Ok(c.end.is_none().then_some((path, c)))
}

/// An open log, appending.
#[derive(Debug)]
pub struct ScanLog {
    path: PathBuf,
    file: File,
}

/// Name of the lock file in a scan-log directory (not a scan log: [`scan_ids`] passes over it).
pub const LOCK_FILE: &str = "planner.lock";

/// One planner's exclusive use of a scan-log directory, for as long as the value lives (an
/// advisory `flock` on [`LOCK_FILE`], released by the OS when the process ends, however it
/// ends).
#[derive(Debug)]
pub struct DirLock {
    _file: File,
}

impl DirLock {
    /// Creates `dir` if needed and takes its lock; [`LogError::InUse`] when another planner
    /// holds it.
    pub fn acquire(dir: &Path) -> Result<Self, LogError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let path = dir.join(LOCK_FILE);
        // Read-only when it exists (a lock file another user left, 0644, still locks), created
        // when it does not.
        let file = match File::open(&path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path),
            other => other,
        }
        .map_err(io(&path))?;
        match file.try_lock() {
            Ok(()) => Ok(Self { _file: file }),
            Err(std::fs::TryLockError::WouldBlock) => Err(LogError::InUse {
                dir: dir.display().to_string(),
                lock: path.display().to_string(),
            }),
            Err(std::fs::TryLockError::Error(source)) => Err(LogError::Io {
                path: format!(
                    "{} (cannot lock it: does this file system support flock?)",
                    path.display()
                ),
                source,
            }),
        }
    }
}

fn fsync_dir(dir: &Path) -> Result<(), LogError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(io(dir))
}

impl ScanLog {
    /// Creates `scan-<header.scan_id>.jsonl` in `dir` (and `dir` itself if needed), writes the
    /// header, fsyncs the file and the directory.
    pub fn create(dir: &Path, header: &Header) -> Result<Self, LogError> {
        if !dir.exists() {
            std::fs::create_dir_all(dir).map_err(io(dir))?;
            if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
                fsync_dir(parent)?;
            }
        }
        let path = path_of(dir, header.scan_id);
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(io(&path))?;
        let mut log = Self { path, file };
        log.append(&Line::Header(Box::new(header.clone())))?;
        fsync_dir(dir)?;
        Ok(log)
    }

    /// Opens an unfinished log to append to it, cutting off an ignored truncated last line.
    pub fn reopen(path: &Path, contents: &Contents) -> Result<Self, LogError> {
        let file = OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io(path))?;
        file.set_len(contents.valid_len).map_err(io(path))?;
        file.sync_all().map_err(io(path))?;
        let mut log = Self {
            path: path.to_path_buf(),
            file,
        };
        use std::io::Seek;
        log.file.seek(std::io::SeekFrom::End(0)).map_err(io(path))?;
        Ok(log)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one line and fsyncs the file: when this returns, the line survives a crash.
    pub fn append(&mut self, line: &Line) -> Result<(), LogError> {
        let mut text = serde_json::to_string(line).map_err(|e| LogError::Io {
            path: self.path.display().to_string(),
            source: std::io::Error::other(e),
        })?;
        text.push('\n');
        self.file
            .write_all(text.as_bytes())
            .and_then(|()| self.file.sync_data())
            .map_err(io(&self.path))
    }
}
