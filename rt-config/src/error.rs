//! Errors that say what was wrong, where, and what was expected.

use thiserror::Error;

/// One problem in a deployment file.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// Dotted key path (`safety.force_trip_n`), empty for whole-file problems.
    pub key: String,
    /// The offending value as written, when there is one.
    pub value: Option<String>,
    /// What is wrong or what was expected.
    pub message: String,
    /// 1-based line of the value, when known.
    pub line: Option<usize>,
}

impl Problem {
    pub(crate) fn unreadable(reason: String) -> Self {
        Self {
            key: String::new(),
            value: None,
            message: format!("cannot read the file: {reason}"),
            line: None,
        }
    }

    pub(crate) fn syntax(error: &toml::de::Error, text: &str) -> Self {
        Self {
            key: String::new(),
            value: None,
            message: error.message().to_owned(),
            line: line_of(error.span(), text),
        }
    }

    pub(crate) fn schema(error: &serde_path_to_error::Error<toml::de::Error>, text: &str) -> Self {
        let path = error.path().to_string();
        let inner = error.inner();
        Self {
            key: if path == "." { String::new() } else { path },
            value: None,
            message: inner.message().to_owned(),
            line: line_of(inner.span(), text),
        }
    }
}

fn line_of(span: Option<core::ops::Range<usize>>, text: &str) -> Option<usize> {
    span.map(|span| text[..span.start.min(text.len())].matches('\n').count() + 1)
}

/// The line where dotted `key` (`control.realtime.priority`, `imaging.pixel_spacing_m[0]`) is
/// set: the `key =` line after its `[section]` header.
pub(crate) fn line_of_key(text: &str, key: &str) -> Option<usize> {
    let key = key.split('[').next()?;
    let (section, leaf) = key.rsplit_once('.')?;
    let mut in_section = false;
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if let Some(header) = line.strip_prefix('[') {
            // `[kinematics]   # a comment`: the name ends at the first `]`.
            in_section = header.split(']').next().unwrap_or("").trim() == section;
        } else if in_section {
            let name = line.split('=').next().unwrap_or("").trim();
            if name == leaf && line.contains('=') {
                return Some(i + 1);
            }
        }
    }
    None
}

/// Every problem found in one deployment file.
#[derive(Clone, Debug, PartialEq, Error)]
pub struct ConfigError {
    /// The file as given.
    pub file: String,
    /// What is wrong, in file order where known.
    pub problems: Vec<Problem>,
}

impl ConfigError {
    pub(crate) fn single(file: &str, problem: Problem) -> Self {
        Self {
            file: file.to_owned(),
            problems: vec![problem],
        }
    }
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{}", self.file)?;
            if let Some(line) = p.line {
                write!(f, ":{line}")?;
            }
            write!(f, ": ")?;
            match (&p.key.is_empty(), &p.value) {
                (false, Some(value)) => write!(f, "{} = {value} {}", p.key, p.message)?,
                (false, None) => write!(f, "{}: {}", p.key, p.message)?,
                (true, _) => write!(f, "{}", p.message)?,
            }
        }
        Ok(())
    }
}
