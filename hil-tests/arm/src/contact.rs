//! The contact between the probe tip and the phantom: a trait the phantom crate can implement,
//! and the default flat spring.
//!
//! Coupling: the arm is position controlled and rigid, so the tip is where the joints put it
//! (forward kinematics of the actual joint positions) and the contact only produces a force; it
//! never pushes the arm back. Positions are in the **region frame**: the base frame shifted by
//! `kinematics.region_origin_m`, axes parallel to the base axes, z up, the phantom surface at
//! z = 0, so pressing into tissue is negative z.

/// A contact model: the normal force the surface exerts on the probe tip.
pub trait Contact: Send {
    /// Normal force, N (>= 0), for the tip at `tip_region_m` moving at `tip_velocity_m_s`
    /// (region frame). RT-safe implementations only: it runs at every SYNC.
    fn force_n(&self, tip_region_m: [f64; 3], tip_velocity_m_s: [f64; 3]) -> f64;

    /// How deep the tip is below the (undeformed) surface, m (0 when out of contact).
    fn penetration_m(&self, tip_region_m: [f64; 3]) -> f64;
}

/// A flat surface at region z = `surface_z_m` backed by a linear spring and damper:
/// `F = stiffness * d + damping * dd/dt` for penetration `d > 0`, never negative (the surface
/// pulls nothing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlatSpring {
    /// Height of the surface in the region frame, m (0: the region is on the surface).
    pub surface_z_m: f64,
    /// Spring stiffness, N/m.
    pub stiffness_n_m: f64,
    /// Damping, N s/m (0: force a pure function of position).
    pub damping_n_s_m: f64,
}

impl Default for FlatSpring {
    /// 4000 N/m at z = 0 without damping: 16 N at 4 mm penetration (a soft-tissue phantom under
    /// a probe face; the paper's forces 8-20 N are 2-5 mm).
    fn default() -> Self {
        Self {
            surface_z_m: 0.0,
            stiffness_n_m: 4000.0,
            damping_n_s_m: 0.0,
        }
    }
}

impl Contact for FlatSpring {
    fn force_n(&self, tip_region_m: [f64; 3], tip_velocity_m_s: [f64; 3]) -> f64 {
        let d = self.penetration_m(tip_region_m);
        if d <= 0.0 {
            return 0.0;
        }
        // Penetration grows when the tip moves down (negative z velocity).
        let f = self.stiffness_n_m * d - self.damping_n_s_m * tip_velocity_m_s[2];
        if f.is_finite() { f.max(0.0) } else { 0.0 }
    }

    fn penetration_m(&self, tip_region_m: [f64; 3]) -> f64 {
        let d = self.surface_z_m - tip_region_m[2];
        if d.is_finite() { d.max(0.0) } else { 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn four_millimetres_into_the_default_spring_is_sixteen_newtons() {
        let s = FlatSpring::default();
        assert!((s.force_n([0.05, 0.05, -0.004], [0.0; 3]) - 16.0).abs() < 1e-9);
        assert_eq!(s.force_n([0.0, 0.0, 0.001], [0.0; 3]), 0.0);
    }

    #[test]
    fn damping_never_makes_the_surface_pull() {
        let s = FlatSpring {
            damping_n_s_m: 1000.0,
            ..FlatSpring::default()
        };
        assert_eq!(s.force_n([0.0, 0.0, -0.001], [0.0, 0.0, 1.0]), 0.0);
        assert!(s.force_n([0.0, 0.0, -0.001], [0.0, 0.0, -0.01]) > 4.0);
    }
}
