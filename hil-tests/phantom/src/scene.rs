//! The loaded scene: what the probe at (x, y) pressing with force f does to the phantom, and what
//! lies in its imaging plane. Both the ground truth ([`crate::truth`]) and the renderer
//! ([`mod@crate::render`]) start from the same `Scene`, so what the image shows is what q* scores.
//!
//! The model (all of it here, in closed form, no allocation):
//! - **Compression.** Each gel layer thins by `f / gel_stiffness` (at most half); the base tissue
//!   above a structure thins by `f / surface_stiffness` (at most half of it).
//! - **Coupling.** The stack has `layers + 1` interfaces: the probe face on the top surface and
//!   one under each gel layer. Interface i lies at unloaded depth `z_i = i * t`; the force there
//!   is spread over `1 + z_i / spread_length` times the area, so its acoustic coupling (fraction
//!   of the interface free of air) is `c_i = 1 - exp(-(f / (seal_force * (1 + z_i / L)))^shape)`.
//!   Echoes pass each interface twice: the transmission is `T = prod c_i^2`. A poorly coupled
//!   probe face also narrows the part of the aperture in contact (the "footprint"), which
//!   shadows the outer beams.
//! - **Deformation.** The bladder under the whole stack feels `f_eff = f / (1 + n t / L)`; its
//!   deformation factor is `exp(-(f_eff / deformation_force)^shape)` and its vertical strain is
//!   `strain_at_deformation_force * f_eff / deformation_force` (it flattens and widens).
//! - **Imaging plane.** The plane is the x-z plane through the probe at y. A yawed ellipsoid cut
//!   at fixed y is an axis-aligned ellipse in (x, z): centre, half-width, half-height and
//!   `rho = sqrt(1 - Q_min)` (1 through the middle, 0 at a grazing cut) follow in closed form.

use crate::phantom::{MAX_DISTRACTORS, MAX_GEL_LAYERS, Phantom, Probe, ProbeKind};

/// Number of interfaces the coupling model tracks at most.
pub(crate) const MAX_INTERFACES: usize = MAX_GEL_LAYERS as usize + 1;

/// A structure's cross-section in the imaging plane: an axis-aligned ellipse in (lateral, depth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Section {
    /// Lateral offset of the centre from the probe axis, m (+x to the image's right).
    pub e: f64,
    /// Depth of the centre below the probe face, m.
    pub z: f64,
    /// Half-width (along x), m.
    pub w: f64,
    /// Half-height (along depth), m.
    pub h: f64,
    /// Relative size of the cut, `sqrt(1 - Q_min)`: 1 through the middle, towards 0 at the edge.
    pub rho: f64,
}

/// A distractor's cross-section with its properties.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct DistractorSection {
    /// Its cross-section.
    pub sec: Section,
    /// Resemblance to the bladder, from the file.
    pub resemblance: f64,
    /// Whether it shadows.
    pub shadowing: bool,
}

/// The probe's beam geometry: maps between the plane (lateral, depth) and beam coordinates
/// (u in [-1, 1] across the aperture, s = range along the beam from the face).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Beams {
    pub convex: bool,
    /// Convex: radius of the face (the virtual apex is this far above the face).
    pub radius: f64,
    /// Convex: half the fan angle, rad.
    pub half_fan: f64,
    /// Linear: half the aperture width, m.
    pub half_width: f64,
    /// Imaging depth, m.
    pub depth: f64,
}

impl Beams {
    pub(crate) fn new(probe: &Probe) -> Self {
        Self {
            convex: probe.kind == ProbeKind::Convex,
            radius: probe.radius_m,
            half_fan: 0.5 * probe.fan_deg.to_radians(),
            half_width: 0.5 * probe.width_m,
            depth: probe.depth_m,
        }
    }

    /// Plane point (lateral xi, depth z below the face centre) to beam coordinates (u, s).
    #[inline]
    pub(crate) fn beam_of(&self, xi: f64, z: f64) -> (f64, f64) {
        if self.convex {
            let zz = z + self.radius;
            (
                xi.atan2(zz) / self.half_fan,
                (xi * xi + zz * zz).sqrt() - self.radius,
            )
        } else {
            (xi / self.half_width, z)
        }
    }

    /// Beam coordinates (u, s) to the plane point (lateral, depth); the renderer walks rays
    /// instead ([`Beams::ray`]), this is the reference they are tested against.
    #[cfg(test)]
    pub(crate) fn point_of(&self, u: f64, s: f64) -> (f64, f64) {
        if self.convex {
            let phi = u * self.half_fan;
            let r = self.radius + s;
            (r * phi.sin(), r * phi.cos() - self.radius)
        } else {
            (u * self.half_width, s)
        }
    }

    /// The beam at `u` as a ray: the point at range s is `(x0 + dx s, z0 + dz s)`.
    #[inline]
    pub(crate) fn ray(&self, u: f64) -> (f64, f64, f64, f64) {
        if self.convex {
            let (sn, cs) = (u * self.half_fan).sin_cos();
            (self.radius * sn, self.radius * cs - self.radius, sn, cs)
        } else {
            (u * self.half_width, 0.0, 0.0, 1.0)
        }
    }

    /// Beam-coordinate centre and half-extent of a section (the beams that cross it).
    #[inline]
    pub(crate) fn lateral_extent(&self, sec: &Section) -> (f64, f64) {
        if self.convex {
            let zz = (sec.z + self.radius).max(1e-6);
            (
                sec.e.atan2(zz) / self.half_fan,
                sec.w.atan2(zz) / self.half_fan,
            )
        } else {
            (sec.e / self.half_width, sec.w / self.half_width)
        }
    }

    /// Lateral span of the imaged area (x extent of the sector or rectangle), m, and the
    /// depth range `[z_top, z_bottom]` it covers.
    pub(crate) fn bounds(&self) -> (f64, f64, f64) {
        if self.convex {
            let r = self.radius + self.depth;
            (
                2.0 * r * self.half_fan.sin(),
                self.radius * self.half_fan.cos() - self.radius,
                self.depth,
            )
        } else {
            (2.0 * self.half_width, 0.0, self.depth)
        }
    }
}

/// Everything the force and pose do to the phantom, for one probe pose.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Scene {
    /// Contact force, N (clamped to >= 0).
    pub force: f64,
    /// Number of gel layers.
    pub layers: usize,
    /// Loaded thickness of one gel layer, m.
    pub gel_t: f64,
    /// Acoustic coupling of each interface, 0 = probe face; only `0..=layers` are used.
    pub coupling: [f64; MAX_INTERFACES],
    /// Two-way transmission through all interfaces, `prod c_i^2`.
    pub transmission: f64,
    /// Half of the aperture in contact, in beam coordinates (0.4 ..= 1).
    pub footprint: f64,
    /// Deformation excess `(f_eff / deformation_force)^shape`.
    pub deform_excess: f64,
    /// Deformation factor `exp(-deform_excess)`.
    pub deformation: f64,
    /// Vertical strain of the bladder.
    pub strain: f64,
    /// Bladder cross-section, if the plane cuts it.
    pub bladder: Option<Section>,
    /// Distractor cross-sections; the first `n_distractors` entries are used.
    pub distractors: [Option<DistractorSection>; MAX_DISTRACTORS],
    /// Beam geometry of the probe.
    pub beams: Beams,
}

/// Weibull-type coupling `1 - exp(-(f / scale)^shape)`.
#[inline]
fn weibull_cdf(f: f64, scale: f64, shape: f64) -> f64 {
    1.0 - (-(f / scale).powf(shape)).exp()
}

impl Scene {
    /// The scene for a probe at region (x, y) pressing with `force_n`.
    pub(crate) fn new(p: &Phantom, x: f64, y: f64, force_n: f64) -> Self {
        let c = &p.contact;
        let f = if force_n.is_finite() {
            force_n.max(0.0)
        } else {
            0.0
        };
        let layers = (p.gel_layers as usize).min(MAX_GEL_LAYERS as usize);
        let t = p.gel_layer_thickness_m.max(0.0);
        let gel_t = t * (1.0 - (f / (c.gel_stiffness_n_per_m * t.max(1e-9))).min(0.5));

        let mut coupling = [1.0; MAX_INTERFACES];
        let mut transmission = 1.0;
        for (i, ci) in coupling.iter_mut().enumerate().take(layers + 1) {
            let spread = 1.0 + i as f64 * t / c.spread_length_m;
            *ci = weibull_cdf(f, c.seal_force_n * spread, c.seal_shape);
            transmission *= *ci * *ci;
        }
        let footprint = 0.4 + 0.6 * coupling[0];

        let f_eff = f / (1.0 + layers as f64 * t / c.spread_length_m);
        let ratio = f_eff / c.deformation_force_n;
        let deform_excess = ratio.powf(c.deformation_shape);
        let strain = (c.bladder_strain_at_deformation_force * ratio).min(0.6);

        let gel_total = layers as f64 * gel_t;
        let indent = f / c.surface_stiffness_n_per_m;

        let b = &p.bladder;
        let (a0, b0, c0) = (b.semi_axes_m[0], b.semi_axes_m[1], b.semi_axes_m[2]);
        let widen = 1.0 + 0.5 * strain;
        let (sa, sb, sc) = (a0 * widen, b0 * widen, c0 * (1.0 - strain));
        let bladder_depth = gel_total + b.depth_m - indent.min(0.5 * (b.depth_m - c0));
        let bladder = ellipsoid_section(
            x,
            y,
            b.center_m,
            [sa, sb, sc],
            b.yaw_deg.to_radians(),
            bladder_depth,
        );

        let mut distractors = [None; MAX_DISTRACTORS];
        for (slot, d) in distractors.iter_mut().zip(&p.distractors) {
            let r = d.radius_m;
            let depth = gel_total + d.depth_m - indent.min(0.5 * (d.depth_m - r));
            *slot = ellipsoid_section(x, y, d.center_m, [r, r, r], 0.0, depth).map(|sec| {
                DistractorSection {
                    sec,
                    resemblance: d.resemblance,
                    shadowing: d.shadowing,
                }
            });
        }

        Self {
            force: f,
            layers,
            gel_t,
            coupling,
            transmission,
            footprint,
            deform_excess,
            deformation: (-deform_excess).exp(),
            strain,
            bladder,
            distractors,
            beams: Beams::new(&p.probe),
        }
    }

    /// Depth of the base phantom's surface below the probe face (total loaded gel), m.
    pub(crate) fn gel_total(&self) -> f64 {
        self.layers as f64 * self.gel_t
    }

    /// The distractor sections the plane cuts.
    pub(crate) fn distractor_sections(&self) -> impl Iterator<Item = &DistractorSection> {
        self.distractors.iter().flatten()
    }
}

/// Cross-section of a yawed ellipsoid (semi-axes `s`, yaw about z, centre depth `depth` below the
/// probe face) by the plane y = `y`, relative to a probe at x = `x`.
#[inline]
fn ellipsoid_section(
    x: f64,
    y: f64,
    center: [f64; 2],
    s: [f64; 3],
    yaw: f64,
    depth: f64,
) -> Option<Section> {
    let (sn, cs) = yaw.sin_cos();
    let (ia, ib) = (1.0 / (s[0] * s[0]), 1.0 / (s[1] * s[1]));
    // Horizontal quadratic form M = R diag(1/a^2, 1/b^2) R^T.
    let m11 = cs * cs * ia + sn * sn * ib;
    let m12 = cs * sn * (ia - ib);
    let m22 = sn * sn * ia + cs * cs * ib;
    let dy = y - center[1];
    let dx_star = -m12 * dy / m11;
    let q_min = dy * dy * (m22 - m12 * m12 / m11);
    if q_min.is_nan() || q_min >= 1.0 {
        return None;
    }
    let rho = (1.0 - q_min).sqrt();
    Some(Section {
        e: center[0] + dx_star - x,
        z: depth,
        w: rho / m11.sqrt(),
        h: s[2] * rho,
        rho,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cut_through_the_middle_of_an_unrotated_ellipsoid_has_its_semi_axes() {
        let s = ellipsoid_section(0.05, 0.07, [0.08, 0.07], [0.03, 0.02, 0.01], 0.0, 0.04).unwrap();
        assert!((s.e - 0.03).abs() < 1e-12);
        assert!((s.w - 0.03).abs() < 1e-12 && (s.h - 0.01).abs() < 1e-12);
        assert!((s.rho - 1.0).abs() < 1e-12);
    }

    #[test]
    fn yaw_of_ninety_degrees_swaps_the_horizontal_axes() {
        let s = ellipsoid_section(
            0.08,
            0.07,
            [0.08, 0.07],
            [0.03, 0.02, 0.01],
            std::f64::consts::FRAC_PI_2,
            0.04,
        )
        .unwrap();
        assert!((s.w - 0.02).abs() < 1e-9);
    }

    #[test]
    fn plane_beyond_the_ellipsoid_cuts_nothing() {
        assert!(ellipsoid_section(0.0, 0.2, [0.08, 0.07], [0.03, 0.02, 0.01], 0.3, 0.04).is_none());
    }

    #[test]
    fn beam_mapping_round_trips() {
        let beams = Beams::new(&Probe::default());
        for (u, s) in [(0.0, 0.05), (0.7, 0.02), (-0.9, 0.11)] {
            let (xi, z) = beams.point_of(u, s);
            let (u2, s2) = beams.beam_of(xi, z);
            assert!((u - u2).abs() < 1e-12 && (s - s2).abs() < 1e-12);
            let (x0, z0, dx, dz) = beams.ray(u);
            assert!((x0 + dx * s - xi).abs() < 1e-12 && (z0 + dz * s - z).abs() < 1e-12);
        }
    }
}
