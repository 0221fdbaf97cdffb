//! The phantom file format: what a phantom is made of, parsed from TOML and validated once.
//!
//! This module owns the public phantom format. A phantom is a base block of tissue-mimicking
//! material with a urinary bladder (an ellipsoid of fluid) inside it, zero or more *distractors*
//! (small spheres that partly resemble the bladder), and zero or more gel layers stacked on top.
//! Everything is in SI units, with the unit in each key's name.
//!
//! # Coordinates
//!
//! Region coordinates as in the design: the scan region A is `[0, region_m[0]] x [0, region_m[1]]`
//! in x and y, from one corner of A on the phantom surface. Depths are measured downwards from the
//! **base phantom's** surface (the gel layers lie above it, so a probe on top of the stack sees a
//! structure at `depth_m` plus the gel thickness, less any compression).
//!
//! The probe at (x, y) presses along -z with the contact force; its imaging plane is the x-z plane
//! through (x, y): image columns run along +x (left to right), rows along depth (down), the probe
//! face at the top.
//!
//! # Format
//!
//! ```toml
//! name = "P1"
//! region_m = [0.15, 0.15]            # scan region A in x, y, from its corner
//! gel_layers = 1                     # gel layers on top of the base phantom (0..=4)
//! gel_layer_thickness_m = 0.010      # required (> 0) when gel_layers > 0
//!
//! [bladder]
//! center_m = [0.080, 0.075]          # x, y of the bladder centre in region coordinates
//! depth_m = 0.045                    # centre depth below the base phantom's surface
//! semi_axes_m = [0.035, 0.025, 0.020] # along its own x and y (before yaw) and along z
//! yaw_deg = 15.0                     # rotation about z, counter-clockwise from x (default 0)
//!
//! [[distractor]]                     # zero to eight structures that partly resemble the bladder
//! center_m = [0.030, 0.120]
//! radius_m = 0.012
//! depth_m = 0.040                    # centre depth, must exceed radius_m
//! resemblance = 0.4                  # optional: how bladder-like it looks, in [0, 0.9] (default 0.4)
//! shadowing = false                  # optional: casts an acoustic shadow (calcified) (default false)
//!
//! [contact]                          # optional table; every key has a default (below)
//! surface_stiffness_n_per_m = 2000.0
//! gel_stiffness_n_per_m = 5000.0
//! seal_force_n = 9.0
//! seal_shape = 4.0
//! spread_length_m = 0.07
//! deformation_force_n = 23.0
//! deformation_shape = 8.0
//! bladder_strain_at_deformation_force = 0.2
//!
//! [acoustics]                        # optional table; every key has a default (below)
//! tissue_attenuation_db_per_cm = 1.5
//! gel_attenuation_db_per_cm = 0.8
//! snr_budget_db = 40.0
//! gain_db = 0.0
//!
//! [probe]                            # optional table; the default is a micro-convex probe
//! kind = "convex"                    # "convex" or "linear"
//! radius_m = 0.020                   # convex only: radius of the face
//! fan_deg = 80.0                     # convex only: opening angle of the sector
//! width_m = 0.040                    # linear only: aperture width
//! depth_m = 0.100                    # imaging depth from the probe face
//! ```
//!
//! Unknown keys are errors (`deny_unknown_fields`), and so are impossible values: every
//! [`PhantomError::Invalid`] names the key, the value and what was expected.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::PhantomError;

/// Most gel layers a phantom may have (the contact model keeps one coupling value per interface
/// in a fixed array so that q* never allocates).
pub const MAX_GEL_LAYERS: u32 = 4;
/// Most distractors a phantom may have.
pub const MAX_DISTRACTORS: usize = 8;

/// A validated phantom: region, gel layers, bladder, distractors, contact, acoustics and probe.
///
/// Build one with [`Phantom::from_toml_str`], [`Phantom::load`] or [`Phantom::random_variant`].
/// The fields are public so that tests can move things around; call [`Phantom::validate`] after
/// editing. The quality and rendering functions never panic on an invalid phantom, but their
/// results are only meaningful for a valid one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Phantom {
    /// Name, for reports (e.g. "P1").
    pub name: String,
    /// Size of the scan region A in x and y, metres.
    pub region_m: [f64; 2],
    /// Number of gel layers stacked on the base phantom, `0..=MAX_GEL_LAYERS`.
    pub gel_layers: u32,
    /// Thickness of one unloaded gel layer, metres (may be omitted when `gel_layers = 0`).
    #[serde(default)]
    pub gel_layer_thickness_m: f64,
    /// The urinary bladder.
    pub bladder: Bladder,
    /// Structures that partly resemble the bladder (TOML: `[[distractor]]`).
    #[serde(default, rename = "distractor", skip_serializing_if = "Vec::is_empty")]
    pub distractors: Vec<Distractor>,
    /// Contact mechanics (TOML: `[contact]`, optional).
    #[serde(default)]
    pub contact: Contact,
    /// Acoustic properties (TOML: `[acoustics]`, optional).
    #[serde(default)]
    pub acoustics: Acoustics,
    /// The probe that scans this phantom (TOML: `[probe]`, optional).
    #[serde(default)]
    pub probe: Probe,
}

/// The bladder: an ellipsoid of fluid (anechoic) in the base phantom.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bladder {
    /// Centre in region coordinates (x, y), metres; must lie inside the region.
    pub center_m: [f64; 2],
    /// Depth of the centre below the base phantom's surface, metres; must exceed `semi_axes_m[2]`.
    pub depth_m: f64,
    /// Semi-axes along the bladder's own x and y (before yaw) and along z, metres.
    pub semi_axes_m: [f64; 3],
    /// Rotation about z, degrees, counter-clockwise from the region's x axis.
    #[serde(default)]
    pub yaw_deg: f64,
}

/// A sphere that partly resembles the bladder (a cyst), or a shadowing one (a calcification).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Distractor {
    /// Centre in region coordinates (x, y), metres; must lie inside the region.
    pub center_m: [f64; 2],
    /// Radius, metres.
    pub radius_m: f64,
    /// Depth of the centre below the base phantom's surface, metres; must exceed `radius_m`.
    pub depth_m: f64,
    /// How much a clear view of it alone is worth on the quality scale, in `[0, 0.9]`
    /// (default 0.4: an expert would score it 2 of 5).
    #[serde(default = "default_resemblance")]
    pub resemblance: f64,
    /// Whether it casts an acoustic shadow (a calcified structure) that hides what lies behind it.
    #[serde(default)]
    pub shadowing: bool,
}

fn default_resemblance() -> f64 {
    0.4
}

/// Contact mechanics: how the stack compresses, couples and deforms under the probe's force.
///
/// Every key is optional; the defaults are the calibration that gives the paper's best forces
/// (14, 16 and 18 N for 0, 1 and 2 gel layers of 10 mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Contact {
    /// Stiffness of the base tissue above a structure, N/m: the probe indents it by
    /// `force / stiffness` (at most half of the tissue above the structure). Default 2000.
    pub surface_stiffness_n_per_m: f64,
    /// Stiffness of one gel layer, N/m: it thins by `force / stiffness` (at most half). Default 5000.
    pub gel_stiffness_n_per_m: f64,
    /// Weibull scale of interface coupling, N: an interface right under the probe is
    /// `1 - exp(-1)` = 63 % acoustically coupled at this force. Default 9.
    pub seal_force_n: f64,
    /// Weibull shape of interface coupling versus force (steepness of sealing). Default 4.
    pub seal_shape: f64,
    /// Load spreading length, m: at depth z under the probe the same force acts on an area
    /// `1 + z / spread_length_m` times larger, so deeper interfaces need more force to seal and
    /// the bladder under a thicker stack deforms less. Default 0.07.
    pub spread_length_m: f64,
    /// Weibull scale of bladder deformation, N (force after load spreading): the deformation
    /// factor is `exp(-(f_eff / deformation_force_n)^deformation_shape)`. Default 23.
    pub deformation_force_n: f64,
    /// Weibull shape of the deformation factor. Default 8.
    pub deformation_shape: f64,
    /// Vertical strain of the bladder when the spread force equals `deformation_force_n`
    /// (linear in force). Default 0.2.
    pub bladder_strain_at_deformation_force: f64,
}

impl Default for Contact {
    fn default() -> Self {
        Self {
            surface_stiffness_n_per_m: 2000.0,
            gel_stiffness_n_per_m: 5000.0,
            seal_force_n: 9.0,
            seal_shape: 4.0,
            spread_length_m: 0.07,
            deformation_force_n: 23.0,
            deformation_shape: 8.0,
            bladder_strain_at_deformation_force: 0.2,
        }
    }
}

/// Acoustic properties of the phantom materials and of the imaging chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Acoustics {
    /// One-way attenuation of the base tissue at the imaging frequency, dB/cm. Default 1.5
    /// (0.3 dB/cm/MHz at 5 MHz). Time-gain compensation assumes this value.
    pub tissue_attenuation_db_per_cm: f64,
    /// One-way attenuation of the gel, dB/cm. Default 0.8.
    pub gel_attenuation_db_per_cm: f64,
    /// Signal-to-noise budget, dB: tissue echoes are at the noise floor after this much two-way
    /// loss. Default 40.
    pub snr_budget_db: f64,
    /// Extra receive gain of the scanner for this phantom, dB (rendering only; q* ignores it).
    /// Default 0.
    pub gain_db: f64,
}

impl Default for Acoustics {
    fn default() -> Self {
        Self {
            tissue_attenuation_db_per_cm: 1.5,
            gel_attenuation_db_per_cm: 0.8,
            snr_budget_db: 40.0,
            gain_db: 0.0,
        }
    }
}

/// Transducer geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProbeKind {
    /// Curved array: a sector of beams fanning out from a virtual apex `radius_m` above the face.
    Convex,
    /// Linear array: parallel beams across `width_m`.
    Linear,
}

/// The probe. Its imaging plane is the region's x-z plane through the probe position: image
/// columns run along +x (left to right), rows along depth (down). The probe presses along -z.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Probe {
    /// Convex (default) or linear.
    pub kind: ProbeKind,
    /// Convex only: radius of curvature of the face, m. Default 0.020.
    pub radius_m: f64,
    /// Convex only: opening angle of the sector, degrees, in (0, 150]. Default 80.
    pub fan_deg: f64,
    /// Linear only: aperture width, m. Default 0.040.
    pub width_m: f64,
    /// Imaging depth from the face, m. Default 0.100.
    pub depth_m: f64,
}

impl Default for Probe {
    fn default() -> Self {
        Self {
            kind: ProbeKind::Convex,
            radius_m: 0.020,
            fan_deg: 80.0,
            width_m: 0.040,
            depth_m: 0.100,
        }
    }
}

impl Phantom {
    /// Parses and validates a phantom from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, PhantomError> {
        let phantom: Phantom = toml::from_str(text).map_err(|e| PhantomError::Parse {
            message: e.to_string(),
        })?;
        phantom.validate()?;
        Ok(phantom)
    }

    /// Reads, parses and validates a phantom file; errors name the file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, PhantomError> {
        let path = path.as_ref();
        let in_file = |source: PhantomError| PhantomError::InFile {
            file: path.to_path_buf(),
            source: Box::new(source),
        };
        let text =
            std::fs::read_to_string(path).map_err(|e| in_file(PhantomError::Io(e.to_string())))?;
        Self::from_toml_str(&text).map_err(in_file)
    }

    /// Writes the phantom as TOML (every key, defaults included), readable by
    /// [`Phantom::from_toml_str`].
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a phantom always serialises")
    }

    /// Total unloaded gel thickness on top of the base phantom, m.
    pub fn gel_thickness_m(&self) -> f64 {
        f64::from(self.gel_layers) * self.gel_layer_thickness_m
    }

    /// Checks every value; the error names the first offending key, its value and what was
    /// expected.
    pub fn validate(&self) -> Result<(), PhantomError> {
        if self.name.trim().is_empty() {
            return Err(invalid("name", "\"\"", "a non-empty name"));
        }
        for (i, &r) in self.region_m.iter().enumerate() {
            check_range(
                &format!("region_m[{i}]"),
                r,
                1e-3,
                1.0,
                "a region size in metres",
            )?;
        }
        if self.gel_layers > MAX_GEL_LAYERS {
            return Err(invalid(
                "gel_layers",
                self.gel_layers,
                &format!("at most {MAX_GEL_LAYERS} layers"),
            ));
        }
        let t = self.gel_layer_thickness_m;
        if self.gel_layers > 0 {
            check_range(
                "gel_layer_thickness_m",
                t,
                1e-4,
                0.05,
                "a positive layer thickness in metres (required when gel_layers > 0)",
            )?;
        } else {
            check_range(
                "gel_layer_thickness_m",
                t,
                0.0,
                0.05,
                "a thickness in metres",
            )?;
        }
        self.validate_bladder()?;
        if self.distractors.len() > MAX_DISTRACTORS {
            return Err(invalid(
                "distractor",
                format!("{} entries", self.distractors.len()),
                &format!("at most {MAX_DISTRACTORS} distractors"),
            ));
        }
        for (i, d) in self.distractors.iter().enumerate() {
            self.validate_distractor(i, d)?;
        }
        self.validate_contact()?;
        self.validate_acoustics()?;
        self.validate_probe()
    }

    fn validate_bladder(&self) -> Result<(), PhantomError> {
        let b = &self.bladder;
        self.check_center("bladder.center_m", b.center_m)?;
        for (i, &s) in b.semi_axes_m.iter().enumerate() {
            check_range(
                &format!("bladder.semi_axes_m[{i}]"),
                s,
                1e-3,
                0.1,
                "a positive semi-axis in metres",
            )?;
        }
        check_range("bladder.depth_m", b.depth_m, 1e-3, 0.3, "a depth in metres")?;
        if b.depth_m <= b.semi_axes_m[2] + 1e-3 {
            return Err(invalid(
                "bladder.depth_m",
                b.depth_m,
                &format!(
                    "more than semi_axes_m[2] + 1 mm = {} (the bladder must lie below the surface)",
                    b.semi_axes_m[2] + 1e-3
                ),
            ));
        }
        check_range(
            "bladder.yaw_deg",
            b.yaw_deg,
            -360.0,
            360.0,
            "an angle in degrees",
        )
    }

    fn validate_distractor(&self, i: usize, d: &Distractor) -> Result<(), PhantomError> {
        let key = |k: &str| format!("distractor[{i}].{k}");
        self.check_center(&key("center_m"), d.center_m)?;
        check_range(
            &key("radius_m"),
            d.radius_m,
            1e-3,
            0.05,
            "a positive radius in metres",
        )?;
        check_range(&key("depth_m"), d.depth_m, 1e-3, 0.3, "a depth in metres")?;
        if d.depth_m <= d.radius_m + 1e-3 {
            return Err(invalid(
                &key("depth_m"),
                d.depth_m,
                &format!(
                    "more than radius_m + 1 mm = {} (the distractor must lie below the surface)",
                    d.radius_m + 1e-3
                ),
            ));
        }
        check_range(
            &key("resemblance"),
            d.resemblance,
            0.0,
            0.9,
            "a resemblance",
        )
    }

    fn validate_contact(&self) -> Result<(), PhantomError> {
        let c = &self.contact;
        let fields = [
            (
                "surface_stiffness_n_per_m",
                c.surface_stiffness_n_per_m,
                10.0,
                1e7,
            ),
            ("gel_stiffness_n_per_m", c.gel_stiffness_n_per_m, 10.0, 1e7),
            ("seal_force_n", c.seal_force_n, 0.1, 100.0),
            ("seal_shape", c.seal_shape, 0.5, 20.0),
            ("spread_length_m", c.spread_length_m, 1e-3, 10.0),
            ("deformation_force_n", c.deformation_force_n, 0.1, 1000.0),
            ("deformation_shape", c.deformation_shape, 0.5, 30.0),
            (
                "bladder_strain_at_deformation_force",
                c.bladder_strain_at_deformation_force,
                0.0,
                0.6,
            ),
        ];
        for (k, v, lo, hi) in fields {
            check_range(&format!("contact.{k}"), v, lo, hi, "a finite value")?;
        }
        Ok(())
    }

    fn validate_acoustics(&self) -> Result<(), PhantomError> {
        let a = &self.acoustics;
        let fields = [
            (
                "tissue_attenuation_db_per_cm",
                a.tissue_attenuation_db_per_cm,
                0.0,
                20.0,
            ),
            (
                "gel_attenuation_db_per_cm",
                a.gel_attenuation_db_per_cm,
                0.0,
                20.0,
            ),
            ("snr_budget_db", a.snr_budget_db, 1.0, 120.0),
            ("gain_db", a.gain_db, -40.0, 40.0),
        ];
        for (k, v, lo, hi) in fields {
            check_range(&format!("acoustics.{k}"), v, lo, hi, "a finite value")?;
        }
        Ok(())
    }

    fn validate_probe(&self) -> Result<(), PhantomError> {
        let p = &self.probe;
        check_range(
            "probe.radius_m",
            p.radius_m,
            1e-3,
            0.2,
            "a radius in metres",
        )?;
        check_range(
            "probe.fan_deg",
            p.fan_deg,
            1.0,
            150.0,
            "an angle in degrees",
        )?;
        check_range("probe.width_m", p.width_m, 1e-3, 0.2, "a width in metres")?;
        check_range("probe.depth_m", p.depth_m, 0.01, 0.3, "a depth in metres")
    }

    fn check_center(&self, key: &str, c: [f64; 2]) -> Result<(), PhantomError> {
        for (axis, &v) in c.iter().enumerate() {
            if !v.is_finite() || v < 0.0 || v > self.region_m[axis] {
                return Err(invalid(
                    &format!("{key}[{axis}]"),
                    v,
                    &format!(
                        "a position inside the region, 0 ..= {} m",
                        self.region_m[axis]
                    ),
                ));
            }
        }
        Ok(())
    }
}

fn invalid(key: &str, value: impl std::fmt::Display, expected: &str) -> PhantomError {
    PhantomError::Invalid {
        key: key.to_string(),
        value: value.to_string(),
        expected: expected.to_string(),
    }
}

/// Checks that `v` is finite and within `[lo, hi]`.
fn check_range(key: &str, v: f64, lo: f64, hi: f64, what: &str) -> Result<(), PhantomError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(invalid(key, v, &format!("{what}, in {lo} ..= {hi}")))
    }
}
