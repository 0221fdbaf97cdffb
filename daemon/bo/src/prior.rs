//! The expert's prior: demonstrations, the prior mean `mu_theta(p)` and the MAP estimate of theta.
//!
//! # Demonstrations format
//!
//! CSV text, UTF-8, one demonstrated probe pose per line, with this exact header first:
//!
//! ```text
//! x_m,y_m,force_n,quality,subject
//! 0.071,0.082,14.0,0.92,phantom-p0
//! 0.065,0.090,15.5,0.80,volunteer-3
//! ```
//!
//! - `x_m`, `y_m`: position in the region frame in metres; `force_n`: contact force in newtons;
//!   `quality`: the image quality in `[0, 1]`; `subject`: a non-empty label (no commas, no
//!   quoting) naming whom the demonstration was made on.
//! - Blank lines and lines starting with `#` are ignored; fields are trimmed.
//! - Errors carry the 1-based line number ([`ParseError`]).
//!
//! The subject label is kept with each demonstration; the prior mean pools all subjects (the
//! paper fits one GP to all demonstrations) and [`ThetaPrior::from_subject_spread`] can turn the
//! spread of the per-subject best poses into the standard deviations of `E(theta)`.
//!
//! # Model
//!
//! A zero-mean GP (same kernel as the residual GP) fitted to the demonstrations in the region's
//! 3-D unit cube gives `mu(p)`. `theta = (dx, dy, df, s_q)` shifts and scales it:
//! `mu_theta(p) = s_q * mu(p - (dx, dy, df))`. Given observations `(p_i, q_i)` and the residual
//! kernel matrix `K`, theta is the MAP estimate (paper eq. 4)
//! `argmax log N(q - mu_theta(P); 0, K) + log E(theta)`, with `E` a diagonal Gaussian, found by
//! L-BFGS from several starts. In a 2-D search the prior is evaluated at the search's fixed force
//! (`df` still shifts it).

use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::BoError;
use crate::error::{ParseError, ParseErrorKind};
use crate::gp::{Gp, HyperMode};
use crate::optim::{LIKELIHOOD_TOLERANCES, minimise};
use crate::space::{Pose, Region};

/// The header line of a demonstrations file.
pub const DEMONSTRATIONS_HEADER: &str = "x_m,y_m,force_n,quality,subject";

/// The most demonstrations a file may hold. The paper's expert gave 10; fitting the prior
/// grows with the cube of their number (about 84 s for 1000 on the development VM), and a
/// scan waits for it.
pub const MAX_DEMONSTRATIONS: usize = 100;

/// The most characters of a bad line quoted in an error (a corrupt file's megabyte line is
/// not copied into a log).
const QUOTED_CHARS: usize = 60;

/// `text`, cut to [`QUOTED_CHARS`] characters (marked with `...` where cut).
fn quoted(text: &str) -> String {
    match text.char_indices().nth(QUOTED_CHARS) {
        Some((cut, _)) => format!("{}...", &text[..cut]),
        None => text.to_string(),
    }
}

/// One demonstrated probe pose with its image quality.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Demonstration {
    /// The pose.
    pub pose: Pose,
    /// Image quality in `[0, 1]`.
    pub quality: f64,
    /// Whom it was demonstrated on.
    pub subject: String,
}

/// Why a subject label cannot go into a demonstrations file (it is the last CSV field, not
/// quoted): empty, or holding `,`, `#` or a line break.
pub fn check_subject(subject: &str) -> Result<(), String> {
    if subject.trim().is_empty() {
        return Err("a subject label is needed".to_string());
    }
    if subject.contains([',', '\n', '\r', '#']) {
        return Err(format!(
            "subject {subject:?} must not contain ',', '#' or line breaks"
        ));
    }
    Ok(())
}

/// Parses a demonstrations file (format in the module doc).
pub fn parse_demonstrations(text: &str) -> Result<Vec<Demonstration>, ParseError> {
    Ok(parse_demonstration_lines(text)?
        .into_iter()
        .map(|(_, d)| d)
        .collect())
}

/// As [`parse_demonstrations`], each with its 1-based line (for checks that name it). A UTF-8
/// byte-order mark (a spreadsheet's "CSV UTF-8" export) is skipped.
pub fn parse_demonstration_lines(text: &str) -> Result<Vec<(usize, Demonstration)>, ParseError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((hline, header)) = lines.next() else {
        return Err(ParseError {
            line: text.lines().count().max(1),
            kind: ParseErrorKind::Empty,
        });
    };
    let normalised: Vec<&str> = header.split(',').map(str::trim).collect();
    if normalised.join(",") != DEMONSTRATIONS_HEADER {
        return Err(ParseError {
            line: hline,
            kind: ParseErrorKind::BadHeader {
                found: quoted(header),
            },
        });
    }
    let mut out = Vec::new();
    for (line, l) in lines {
        let err = |kind| ParseError { line, kind };
        if out.len() == MAX_DEMONSTRATIONS {
            return Err(err(ParseErrorKind::TooMany {
                limit: MAX_DEMONSTRATIONS,
            }));
        }
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != 5 {
            return Err(err(ParseErrorKind::FieldCount {
                found: fields.len(),
            }));
        }
        let num = |i: usize, field: &'static str| -> Result<f64, ParseError> {
            fields[i]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(ParseErrorKind::BadNumber {
                        field,
                        text: quoted(fields[i]),
                    })
                })
        };
        let (x, y, f, q) = (
            num(0, "x_m")?,
            num(1, "y_m")?,
            num(2, "force_n")?,
            num(3, "quality")?,
        );
        if !(0.0..=1.0).contains(&q) {
            return Err(err(ParseErrorKind::QualityOutOfRange { quality: q }));
        }
        if fields[4].is_empty() {
            return Err(err(ParseErrorKind::EmptySubject));
        }
        out.push((
            line,
            Demonstration {
                pose: Pose::new(x, y, f),
                quality: q,
                subject: fields[4].to_string(),
            },
        ));
    }
    Ok(out)
}

/// The latent parameters: offsets of the prior map and a quality scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Theta {
    /// Shift in x, metres.
    pub dx_m: f64,
    /// Shift in y, metres.
    pub dy_m: f64,
    /// Shift in force, newtons.
    pub df_n: f64,
    /// Quality scale `s_q` (dimensionless).
    pub scale: f64,
}

impl Theta {
    /// No shift, unit scale.
    pub const IDENTITY: Theta = Theta {
        dx_m: 0.0,
        dy_m: 0.0,
        df_n: 0.0,
        scale: 1.0,
    };

    fn normalise(&self, w: [f64; 3]) -> [f64; 4] {
        [
            self.dx_m / w[0],
            self.dy_m / w[1],
            self.df_n / w[2],
            self.scale,
        ]
    }

    fn denormalise(t: &[f64], w: [f64; 3]) -> Self {
        Self {
            dx_m: t[0] * w[0],
            dy_m: t[1] * w[1],
            df_n: t[2] * w[2],
            scale: t[3],
        }
    }
}

/// `E(theta)`: independent Gaussians on each component of theta.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThetaPrior {
    /// Prior mean (usually [`Theta::IDENTITY`]).
    pub mean: Theta,
    /// Prior standard deviations (all > 0), in the same units as the components.
    pub std: Theta,
}

impl ThetaPrior {
    /// Centred on [`Theta::IDENTITY`] with the given standard deviations.
    pub fn centred(std: Theta) -> Self {
        Self {
            mean: Theta::IDENTITY,
            std,
        }
    }

    /// Standard deviations from the spread of the per-subject best demonstrations (the sample
    /// standard deviation over subjects of the pose of each subject's highest-quality
    /// demonstration, and of that quality relative to the mean), each at least `floor`'s
    /// component. With fewer than two subjects this is `centred(floor)`.
    pub fn from_subject_spread(demos: &[Demonstration], floor: Theta) -> Self {
        let mut best: Vec<&Demonstration> = Vec::new();
        for d in demos {
            match best.iter_mut().find(|b| b.subject == d.subject) {
                Some(b) if b.quality < d.quality => *b = d,
                Some(_) => {}
                None => best.push(d),
            }
        }
        if best.len() < 2 {
            return Self::centred(floor);
        }
        let sd = |f: &dyn Fn(&Demonstration) -> f64| {
            let n = best.len() as f64;
            let m = best.iter().map(|d| f(d)).sum::<f64>() / n;
            (best.iter().map(|d| (f(d) - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        let mq = best.iter().map(|d| d.quality).sum::<f64>() / best.len() as f64;
        Self::centred(Theta {
            dx_m: sd(&|d| d.pose.x_m).max(floor.dx_m),
            dy_m: sd(&|d| d.pose.y_m).max(floor.dy_m),
            df_n: sd(&|d| d.pose.force_n).max(floor.df_n),
            scale: if mq > 0.0 {
                (sd(&|d| d.quality) / mq).max(floor.scale)
            } else {
                floor.scale
            },
        })
    }

    fn validate(&self) -> Result<(), BoError> {
        let s = self.std;
        for (key, value) in [
            ("dx_m", s.dx_m),
            ("dy_m", s.dy_m),
            ("df_n", s.df_n),
            ("scale", s.scale),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(BoError::InvalidConfig {
                    key,
                    value,
                    expected: "a std > 0",
                });
            }
        }
        Ok(())
    }
}

/// The expert prior: a GP over the demonstrations and `E(theta)`.
#[derive(Debug, Clone)]
pub struct ExpertPrior {
    region: Region,
    gp: Gp,
    theta_prior: ThetaPrior,
    /// The best demonstration in the region's unit cube (a MAP start aligns it with the best
    /// observation).
    peak: [f64; 3],
    demonstrations: Vec<Demonstration>,
}

impl ExpertPrior {
    /// Fits the prior GP to the demonstrations (hyperparameters by `hyper`, random starts from
    /// `seed`).
    pub fn fit(
        region: Region,
        demonstrations: &[Demonstration],
        theta_prior: ThetaPrior,
        hyper: &HyperMode,
        seed: u64,
    ) -> Result<Self, BoError> {
        Region::new(region.x_m, region.y_m, region.force_n)?;
        theta_prior.validate()?;
        let best = demonstrations
            .iter()
            .max_by(|a, b| a.quality.total_cmp(&b.quality))
            .ok_or(BoError::NoDemonstrations)?;
        let pts: Vec<Vec<f64>> = demonstrations
            .iter()
            .map(|d| region.normalise(&d.pose).to_vec())
            .collect();
        let q: Vec<f64> = demonstrations.iter().map(|d| d.quality).collect();
        let gp = Gp::fit(3, &pts, &q, hyper, &mut ChaCha8Rng::seed_from_u64(seed))?;
        Ok(Self {
            region,
            gp,
            theta_prior,
            peak: region.normalise(&best.pose),
            demonstrations: demonstrations.to_vec(),
        })
    }

    /// The region the prior is defined over.
    pub fn region(&self) -> &Region {
        &self.region
    }

    /// `E(theta)`.
    pub fn theta_prior(&self) -> &ThetaPrior {
        &self.theta_prior
    }

    /// The demonstrations it was fitted to.
    pub fn demonstrations(&self) -> &[Demonstration] {
        &self.demonstrations
    }

    /// The GP fitted to the demonstrations.
    pub fn gp(&self) -> &Gp {
        &self.gp
    }

    /// `mu_theta(p)` at a physical pose.
    pub fn mean(&self, pose: &Pose, theta: &Theta) -> f64 {
        let t = theta.normalise(self.region.widths());
        self.mean_normalised(self.region.normalise(pose), &t).0
    }

    /// `mu_theta(v)` with `v` in the region's unit cube and normalised theta, with its gradient
    /// with respect to `v`.
    pub(crate) fn mean_normalised(&self, v: [f64; 3], t: &[f64; 4]) -> (f64, [f64; 3]) {
        let shifted = [v[0] - t[0], v[1] - t[1], v[2] - t[2]];
        let (m, g) = self.gp.mean_with_gradient(&shifted);
        (t[3] * m, [t[3] * g[0], t[3] * g[1], t[3] * g[2]])
    }

    /// Normalised theta of a physical one.
    pub(crate) fn normalise_theta(&self, theta: &Theta) -> [f64; 4] {
        theta.normalise(self.region.widths())
    }

    /// MAP estimate of theta from observations at region-cube points `vs` with qualities `q`,
    /// under the residual kernel factorised in `residual` (a GP on the same points; its targets
    /// are not used), starting from the prior mean, from `extra_start` if given, and from the
    /// shift that puts the best demonstration on the best observation.
    pub(crate) fn map_theta(
        &self,
        vs: &[[f64; 3]],
        q: &[f64],
        residual: &Gp,
        extra_start: Option<Theta>,
        max_iters: u64,
    ) -> Theta {
        let w = self.region.widths();
        let mu0 = self.theta_prior.mean.normalise(w);
        let sd = self.theta_prior.std.normalise(w);
        if vs.is_empty() {
            return self.theta_prior.mean;
        }
        let n = vs.len();
        let cost = |t: &DVector<f64>| -> (f64, DVector<f64>) {
            let tt = [t[0], t[1], t[2], t[3]];
            let mut r = DVector::zeros(n);
            // Jacobian of mu_theta(v_i) with respect to theta, row by row.
            let mut jac = vec![[0.0; 4]; n];
            for i in 0..n {
                let shifted = [vs[i][0] - tt[0], vs[i][1] - tt[1], vs[i][2] - tt[2]];
                let (m, g) = self.gp.mean_with_gradient(&shifted);
                r[i] = q[i] - tt[3] * m;
                jac[i] = [-tt[3] * g[0], -tt[3] * g[1], -tt[3] * g[2], m];
            }
            let kr = residual.solve(&r);
            let mut c = 0.5 * r.dot(&kr);
            let mut grad = DVector::zeros(4);
            for a in 0..4 {
                let z = (tt[a] - mu0[a]) / sd[a];
                c += 0.5 * z * z;
                grad[a] = z / sd[a] - (0..n).map(|i| jac[i][a] * kr[i]).sum::<f64>();
            }
            (c, grad)
        };
        let mut starts = vec![DVector::from_column_slice(&mu0)];
        if let Some(t) = extra_start {
            starts.push(DVector::from_column_slice(&t.normalise(w)));
        }
        let ib = (0..n).max_by(|&a, &b| q[a].total_cmp(&q[b])).unwrap_or(0);
        let mut align = mu0;
        for a in 0..3 {
            // Clamped to three prior standard deviations so a bad first probe cannot fling theta.
            align[a] = (vs[ib][a] - self.peak[a]).clamp(mu0[a] - 3.0 * sd[a], mu0[a] + 3.0 * sd[a]);
        }
        starts.push(DVector::from_column_slice(&align));
        let mut best: Option<(f64, DVector<f64>)> = None;
        for s in starts {
            let (t, c) = minimise(cost, s, max_iters, LIKELIHOOD_TOLERANCES);
            if best.as_ref().is_none_or(|(bc, _)| c < *bc) {
                best = Some((c, t));
            }
        }
        best.map_or(self.theta_prior.mean, |(_, t)| {
            Theta::denormalise(t.as_slice(), w)
        })
    }
}

/// The prior mean of the BO: none (`mu = 0`) or the expert's.
#[derive(Debug, Clone)]
pub enum Prior {
    /// `mu = 0`: plain BO.
    Zero,
    /// The expert prior with theta re-estimated at every observation.
    Expert(Box<ExpertPrior>),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_demonstrations_with_comments_and_blank_lines() {
        let text = "# expert sweep\nx_m,y_m,force_n,quality,subject\n\n0.07, 0.08, 14, 0.9, p0\n0.05,0.06,12.5,0.4,p1\n";
        let d = parse_demonstrations(text).unwrap();
        assert_eq!(d.len(), 2);
        assert_eq!(d[0].pose, Pose::new(0.07, 0.08, 14.0));
        assert_eq!(d[1].subject, "p1");
    }

    #[test]
    fn reports_the_line_of_a_bad_number() {
        let text = "x_m,y_m,force_n,quality,subject\n0.07,0.08,14,0.9,p0\n0.07,abc,14,0.9,p0\n";
        let e = parse_demonstrations(text).unwrap_err();
        assert_eq!(e.line, 3);
        assert!(matches!(
            e.kind,
            ParseErrorKind::BadNumber { field: "y_m", .. }
        ));
    }

    #[test]
    fn bounds_the_number_of_demonstrations_and_what_an_error_quotes() {
        let mut text = format!("{DEMONSTRATIONS_HEADER}\n");
        for _ in 0..MAX_DEMONSTRATIONS {
            text.push_str("0.07,0.08,14,0.9,p0\n");
        }
        assert_eq!(
            parse_demonstrations(&text).unwrap().len(),
            MAX_DEMONSTRATIONS
        );
        text.push_str("0.07,0.08,14,0.9,p0\n");
        let e = parse_demonstrations(&text).unwrap_err();
        assert_eq!(
            (e.line, e.kind),
            (
                MAX_DEMONSTRATIONS + 2,
                ParseErrorKind::TooMany {
                    limit: MAX_DEMONSTRATIONS
                }
            )
        );
        // A megabyte line (a corrupt or foreign file) is quoted by its first characters only.
        let long = "y".repeat(1 << 20);
        let e = parse_demonstrations(&long).unwrap_err().to_string();
        assert!(e.len() < 200 && e.contains("yyy..."), "{e}");
    }

    #[test]
    fn rejects_a_wrong_header_missing_fields_and_out_of_range_quality() {
        assert!(matches!(
            parse_demonstrations("x,y,f,q,s\n").unwrap_err().kind,
            ParseErrorKind::BadHeader { .. }
        ));
        let e = parse_demonstrations("x_m,y_m,force_n,quality,subject\n1,2,3\n").unwrap_err();
        assert_eq!(
            (e.line, e.kind),
            (2, ParseErrorKind::FieldCount { found: 3 })
        );
        let e =
            parse_demonstrations("x_m,y_m,force_n,quality,subject\n0,0,10,1.5,a\n").unwrap_err();
        assert_eq!(e.kind, ParseErrorKind::QualityOutOfRange { quality: 1.5 });
        let e = parse_demonstrations("x_m,y_m,force_n,quality,subject\n0,0,10,0.5,\n").unwrap_err();
        assert_eq!(e.kind, ParseErrorKind::EmptySubject);
        assert_eq!(
            parse_demonstrations("\n# only\n").unwrap_err().kind,
            ParseErrorKind::Empty
        );
    }

    #[test]
    fn subject_spread_sets_the_theta_prior_widths() {
        let d = |x: f64, s: &str, q: f64| Demonstration {
            pose: Pose::new(x, 0.07, 14.0),
            quality: q,
            subject: s.to_string(),
        };
        let demos = [d(0.06, "a", 0.9), d(0.01, "a", 0.2), d(0.08, "b", 0.9)];
        let floor = Theta {
            dx_m: 1e-3,
            dy_m: 1e-3,
            df_n: 0.5,
            scale: 0.05,
        };
        let p = ThetaPrior::from_subject_spread(&demos, floor);
        assert!((p.std.dx_m - 0.02f64.hypot(0.0) / 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(p.std.dy_m, 1e-3);
        assert_eq!(p.std.df_n, 0.5);
    }
}
