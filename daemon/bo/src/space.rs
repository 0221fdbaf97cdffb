//! The search space A: poses in physical units (region frame, metres and newtons), the box they
//! live in, and the normalisation to the unit cube that the GP works in.
//!
//! A [`SearchSpace`] is a [`Region`] (the 3-D box x, y, force) plus a [`ForceMode`]: either the
//! force is held fixed and the optimiser searches (x, y), or the force is searched too. The expert
//! prior always lives in the region's 3-D unit cube; the residual GP lives in the search space's
//! `d`-dimensional unit cube (d = 2 or 3), whose x and y axes coincide with the region's.

use serde::{Deserialize, Serialize};

use crate::BoError;

/// A closed interval `[lo, hi]` with `lo < hi`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bounds {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl Bounds {
    /// Checked constructor: both ends finite and `lo < hi`.
    pub fn new(name: &'static str, lo: f64, hi: f64) -> Result<Self, BoError> {
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(BoError::InvalidBounds { name, lo, hi });
        }
        Ok(Self { lo, hi })
    }

    /// `hi - lo`.
    pub fn width(&self) -> f64 {
        self.hi - self.lo
    }

    /// Whether `v` is finite and inside, or outside by at most 1 % of the width (what a settled
    /// probe may overshoot, and what [`SearchSpace::clamp_pose`] clamps).
    pub fn admits(&self, v: f64) -> bool {
        let tol = 0.01 * self.width();
        v.is_finite() && v >= self.lo - tol && v <= self.hi + tol
    }

    /// Maps `v` to `[0, 1]` (linearly; values outside stay outside).
    pub fn normalise(&self, v: f64) -> f64 {
        (v - self.lo) / self.width()
    }

    /// Maps `u` in `[0, 1]` back to physical units.
    pub fn denormalise(&self, u: f64) -> f64 {
        self.lo + u * self.width()
    }
}

/// A probe pose in region coordinates: position on the surface and contact force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    /// x in metres (region frame).
    pub x_m: f64,
    /// y in metres (region frame).
    pub y_m: f64,
    /// Contact force along the tool z axis in newtons, positive when pressing.
    pub force_n: f64,
}

impl Pose {
    /// A pose from its three coordinates.
    pub fn new(x_m: f64, y_m: f64, force_n: f64) -> Self {
        Self { x_m, y_m, force_n }
    }
}

/// The 3-D box A: x and y on the surface and the contact force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// x range in metres.
    pub x_m: Bounds,
    /// y range in metres.
    pub y_m: Bounds,
    /// Force range in newtons.
    pub force_n: Bounds,
}

impl Region {
    /// Checked constructor.
    pub fn new(x_m: Bounds, y_m: Bounds, force_n: Bounds) -> Result<Self, BoError> {
        for (name, b) in [("x_m", x_m), ("y_m", y_m), ("force_n", force_n)] {
            Bounds::new(name, b.lo, b.hi)?;
        }
        Ok(Self { x_m, y_m, force_n })
    }

    /// The pose in the region's unit cube `[0, 1]^3`.
    pub fn normalise(&self, p: &Pose) -> [f64; 3] {
        [
            self.x_m.normalise(p.x_m),
            self.y_m.normalise(p.y_m),
            self.force_n.normalise(p.force_n),
        ]
    }

    /// The pose at a point of the region's unit cube.
    pub fn denormalise(&self, v: [f64; 3]) -> Pose {
        Pose::new(
            self.x_m.denormalise(v[0]),
            self.y_m.denormalise(v[1]),
            self.force_n.denormalise(v[2]),
        )
    }

    /// The widths (x, y, force) used to convert physical offsets to normalised ones.
    pub fn widths(&self) -> [f64; 3] {
        [self.x_m.width(), self.y_m.width(), self.force_n.width()]
    }
}

/// Whether the force is searched or held.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum ForceMode {
    /// Search (x, y) at this force in newtons (inside the region's force range).
    Fixed(f64),
    /// Search (x, y, force) over the region's force range.
    Free,
}

/// The box the optimiser searches: a region and a force mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchSpace {
    /// The 3-D box A.
    pub region: Region,
    /// Fixed force (2-D search) or searched force (3-D search).
    pub force: ForceMode,
}

impl SearchSpace {
    /// The paper's region A: x in [0, 0.15] m, y in [0, 0.15] m, force in [8, 20] N.
    pub fn paper_region() -> Region {
        Region {
            x_m: Bounds { lo: 0.0, hi: 0.15 },
            y_m: Bounds { lo: 0.0, hi: 0.15 },
            force_n: Bounds { lo: 8.0, hi: 20.0 },
        }
    }

    /// Search (x, y) at a fixed force, which must lie in the region's force range.
    pub fn xy_at_force(region: Region, force_n: f64) -> Result<Self, BoError> {
        let s = Self {
            region,
            force: ForceMode::Fixed(force_n),
        };
        s.validate()?;
        Ok(s)
    }

    /// Search (x, y, force) over the whole region.
    pub fn xyf(region: Region) -> Result<Self, BoError> {
        let s = Self {
            region,
            force: ForceMode::Free,
        };
        s.validate()?;
        Ok(s)
    }

    /// Checks the bounds and, for a fixed force, that it lies in the force range.
    pub fn validate(&self) -> Result<(), BoError> {
        Region::new(self.region.x_m, self.region.y_m, self.region.force_n)?;
        if let ForceMode::Fixed(f) = self.force {
            let b = self.region.force_n;
            if !(f.is_finite() && f >= b.lo && f <= b.hi) {
                return Err(BoError::InvalidConfig {
                    key: "force",
                    value: f,
                    expected: "a fixed force inside the region's force range",
                });
            }
        }
        Ok(())
    }

    /// Number of searched dimensions: 2 or 3.
    pub fn dim(&self) -> usize {
        match self.force {
            ForceMode::Fixed(_) => 2,
            ForceMode::Free => 3,
        }
    }

    /// The pose in the search space's unit cube (length [`Self::dim`]); in a 2-D search the
    /// force of `p` is ignored.
    pub fn normalise(&self, p: &Pose) -> Vec<f64> {
        let v = self.region.normalise(p);
        v[..self.dim()].to_vec()
    }

    /// The pose at a point `u` of the search space's unit cube (the fixed force in 2-D).
    pub fn denormalise(&self, u: &[f64]) -> Pose {
        self.region.denormalise(self.to_region(u))
    }

    /// The region's unit-cube coordinates of a search-space point `u` (the prior's coordinates).
    pub fn to_region(&self, u: &[f64]) -> [f64; 3] {
        match self.force {
            ForceMode::Fixed(f) => [u[0], u[1], self.region.force_n.normalise(f)],
            ForceMode::Free => [u[0], u[1], u[2]],
        }
    }

    /// Validates a pose and clamps it into the box: poses outside by at most 1 % of a width are
    /// clamped (a settled probe may overshoot a bound slightly), others are rejected.
    pub fn clamp_pose(&self, p: &Pose) -> Result<Pose, BoError> {
        let outside = BoError::PoseOutsideSpace {
            x_m: p.x_m,
            y_m: p.y_m,
            force_n: p.force_n,
        };
        let fix = |v: f64, b: Bounds| b.admits(v).then(|| v.clamp(b.lo, b.hi));
        let x = fix(p.x_m, self.region.x_m).ok_or(outside.clone())?;
        let y = fix(p.y_m, self.region.y_m).ok_or(outside.clone())?;
        let f = match self.force {
            ForceMode::Fixed(f) => f,
            ForceMode::Free => fix(p.force_n, self.region.force_n).ok_or(outside)?,
        };
        Ok(Pose::new(x, y, f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation_round_trips_in_both_modes() {
        let region = SearchSpace::paper_region();
        let p = Pose::new(0.03, 0.12, 11.0);
        let s3 = SearchSpace::xyf(region).unwrap();
        let u = s3.normalise(&p);
        assert!((u[0] - 0.2).abs() < 1e-12 && (u[1] - 0.8).abs() < 1e-12);
        assert!((u[2] - 0.25).abs() < 1e-12);
        let back = s3.denormalise(&u);
        assert!((back.x_m - p.x_m).abs() < 1e-12 && (back.force_n - p.force_n).abs() < 1e-12);
        let s2 = SearchSpace::xy_at_force(region, 14.0).unwrap();
        assert_eq!(s2.normalise(&p).len(), 2);
        assert!((s2.denormalise(&[0.2, 0.8]).force_n - 14.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_fixed_force_outside_the_range_and_inverted_bounds() {
        assert!(SearchSpace::xy_at_force(SearchSpace::paper_region(), 25.0).is_err());
        assert!(Bounds::new("x_m", 1.0, 0.0).is_err());
    }

    #[test]
    fn clamps_slight_overshoot_and_rejects_far_poses() {
        let s = SearchSpace::xyf(SearchSpace::paper_region()).unwrap();
        let p = s.clamp_pose(&Pose::new(0.1505, 0.0, 8.0)).unwrap();
        assert_eq!(p.x_m, 0.15);
        assert!(s.clamp_pose(&Pose::new(0.2, 0.0, 8.0)).is_err());
        assert!(s.clamp_pose(&Pose::new(f64::NAN, 0.0, 8.0)).is_err());
    }
}
