//! Demonstrations: appending a captured pose to the demonstrations file, and the summary of a
//! fitted prior that `sono-planner fit-prior` prints.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::Path;

use serde::Serialize;
use sono_bo::{
    ExpertPrior, Hyperparameters, Pose, Theta, ThetaPrior, prior::DEMONSTRATIONS_HEADER,
};

/// A captured demonstration.
#[derive(Debug, Clone, PartialEq)]
pub struct Capture {
    /// Region x, m.
    pub x_m: f64,
    /// Region y, m.
    pub y_m: f64,
    /// Contact force, N.
    pub force_n: f64,
    /// Median quality of the latest K settled scores.
    pub quality: f64,
    /// Subject label.
    pub subject: String,
}

pub use sono_bo::prior::check_subject;

/// The CSV line of a capture (no newline).
pub fn csv_line(c: &Capture) -> String {
    format!(
        "{:.5},{:.5},{:.3},{:.4},{}",
        c.x_m,
        c.y_m,
        c.force_n,
        c.quality.clamp(0.0, 1.0),
        c.subject.trim()
    )
}

/// Appends a capture to the demonstrations file (creating it with its header if absent, or
/// writing the header first into a file that has none: empty, or comments only) and fsyncs it.
pub fn append(path: &Path, c: &Capture) -> std::io::Result<()> {
    check_subject(&c.subject).map_err(std::io::Error::other)?;
    // One bad number would stop the whole file from parsing.
    if ![c.x_m, c.y_m, c.force_n, c.quality]
        .iter()
        .all(|v| v.is_finite())
    {
        return Err(std::io::Error::other(format!(
            "capture x {} m, y {} m, {} N, quality {} is not finite",
            c.x_m, c.y_m, c.force_n, c.quality
        )));
    }
    let existing = match std::fs::read(path) {
        Ok(b) => Some(b),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(e),
    };
    let mut text = String::new();
    if let Some(b) = &existing
        && !b.is_empty()
        && !b.ends_with(b"\n")
    {
        text.push('\n');
    }
    // The header is the first line that is neither blank nor a comment: as the parser reads it.
    let has_header = existing.as_ref().is_some_and(|b| {
        !matches!(
            sono_bo::parse_demonstrations(&String::from_utf8_lossy(b)),
            Err(e) if e.kind == sono_bo::ParseErrorKind::Empty
        )
    });
    if !has_header {
        text.push_str(DEMONSTRATIONS_HEADER);
        text.push('\n');
    }
    text.push_str(&csv_line(c));
    text.push('\n');
    let mut f = OpenOptions::new().create(true).append(true).open(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()?;
    if existing.is_none() {
        // A new file's directory entry is only durable once its directory is synced. The line
        // is written either way: a failure here is worth a warning, not a failed capture that
        // an operator would repeat (and so append twice).
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        if let Err(e) = std::fs::File::open(dir).and_then(|d| d.sync_all()) {
            tracing::warn!(
                "{}: syncing the directory of a new file: {e}",
                dir.display()
            );
        }
    }
    Ok(())
}

/// The fitted prior without any patient shift (theta = identity): where its mean peaks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PriorSummary {
    /// The demonstrations file.
    pub demos_path: String,
    /// Number of demonstrations.
    pub demonstrations: usize,
    /// Distinct subjects, in order of appearance.
    pub subjects: Vec<String>,
    /// The pose of the prior mean's maximum (over a 31 x 31 x 13 grid of the region).
    pub maximum_pose: Pose,
    /// The prior mean there.
    pub maximum_value: f64,
    /// Hyperparameters of the GP fitted to the demonstrations (unit-cube units).
    pub hyperparameters: Hyperparameters,
    /// Standard deviations of `E(theta)`.
    pub theta_prior: ThetaPrior,
}

/// Summarises a fitted prior.
pub fn summarise(demos_path: &str, prior: &ExpertPrior) -> PriorSummary {
    let r = prior.region();
    let mut best = (f64::NEG_INFINITY, Pose::new(0.0, 0.0, 0.0));
    let (nx, nf) = (31, 13);
    for k in 0..nf {
        for j in 0..nx {
            for i in 0..nx {
                let v = [
                    i as f64 / (nx - 1) as f64,
                    j as f64 / (nx - 1) as f64,
                    k as f64 / (nf - 1) as f64,
                ];
                let p = r.denormalise(v);
                let m = prior.mean(&p, &Theta::IDENTITY);
                if m > best.0 {
                    best = (m, p);
                }
            }
        }
    }
    let mut subjects: Vec<String> = Vec::new();
    for d in prior.demonstrations() {
        if !subjects.contains(&d.subject) {
            subjects.push(d.subject.clone());
        }
    }
    PriorSummary {
        demos_path: demos_path.to_string(),
        demonstrations: prior.demonstrations().len(),
        subjects,
        maximum_pose: best.1,
        maximum_value: best.0,
        hyperparameters: prior.gp().hyperparameters(),
        theta_prior: *prior.theta_prior(),
    }
}

impl std::fmt::Display for PriorSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = &self.maximum_pose;
        let h = &self.hyperparameters;
        let s = &self.theta_prior.std;
        writeln!(
            f,
            "demonstrations: {} from {} subjects ({}) in {}",
            self.demonstrations,
            self.subjects.len(),
            self.subjects.join(", "),
            self.demos_path
        )?;
        writeln!(
            f,
            "prior maximum: x {:.4} m, y {:.4} m, force {:.2} N, mean quality {:.3}",
            p.x_m, p.y_m, p.force_n, self.maximum_value
        )?;
        writeln!(
            f,
            "GP hyperparameters: signal variance {:.4}, length scale {:.4} (unit cube), noise variance {:.2e}",
            h.signal_variance, h.lengthscale, h.noise_variance
        )?;
        write!(
            f,
            "E(theta) std: dx {:.4} m, dy {:.4} m, df {:.2} N, s_q {:.3}",
            s.dx_m, s.dy_m, s.df_n, s.scale
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn capture(x_m: f64) -> Capture {
        Capture {
            x_m,
            y_m: 0.07,
            force_n: 14.0,
            quality: 0.9,
            subject: "s1".to_string(),
        }
    }

    #[test]
    fn a_file_without_a_header_gets_one_and_a_non_finite_capture_is_refused() {
        let dir = std::env::temp_dir().join(format!("sono-demos-append-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Empty (touched, or cut short while created) and comments only: the header first.
        for (name, before) in [("empty.csv", ""), ("comments.csv", "# our rig\n")] {
            let path = dir.join(name);
            std::fs::write(&path, before).unwrap();
            append(&path, &capture(0.05)).unwrap();
            append(&path, &capture(0.06)).unwrap();
            let text = std::fs::read_to_string(&path).unwrap();
            let demos = sono_bo::parse_demonstrations(&text).unwrap();
            assert_eq!(demos.len(), 2, "{name}: {text}");
            assert!(text.starts_with(before), "{name}: {text}");
        }
        let path = dir.join("comments.csv");
        let before = std::fs::read_to_string(&path).unwrap();
        assert!(append(&path, &capture(f64::NAN)).is_err());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), before);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
