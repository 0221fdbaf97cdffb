//! Randomised phantoms and labelled pose sets: training data for the scorer and "expert
//! demonstrations" for the planner's prior.
//!
//! This module owns everything drawn at random from a seed: [`Phantom::random_variant`] (a valid
//! phantom around the paper's), [`balanced_dataset`] (poses whose 5-level labels
//! `1 + round(4 q*)` are balanced), [`near_optimum_dataset`] (poses around the optimum, where a
//! scan ends and the scorer must rank fine differences) and [`expert_demonstrations`] (good
//! poses, as an expert would show them).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::DatasetError;
use crate::phantom::{Acoustics, Bladder, Contact, Distractor, Phantom, Probe};
use crate::truth::{FORCE_RANGE_N, optimum, q_star};

/// The paper's 5-level label of a quality: `1 + round(4 q)`, in 1..=5 (non-finite: 1).
pub fn label(q: f64) -> u8 {
    if q.is_finite() {
        1 + (4.0 * q.clamp(0.0, 1.0)).round() as u8
    } else {
        1
    }
}

/// A probe pose with its true quality and label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelledPose {
    /// x in region coordinates, m.
    pub x_m: f64,
    /// y in region coordinates, m.
    pub y_m: f64,
    /// Contact force, N.
    pub force_n: f64,
    /// q* there.
    pub q: f64,
    /// `label(q)`, 1..=5.
    pub label: u8,
}

impl Phantom {
    /// A random valid phantom on the paper's 0.15 m region: bladder position, size, depth and
    /// yaw, 0..=2 gel layers of 8-12 mm, 0..=2 distractors clear of the bladder (one in three
    /// shadowing), contact stiffnesses and coupling within +-10 % of the defaults, and a scanner
    /// gain of +-4 dB. The same seed gives the same phantom.
    pub fn random_variant(seed: u64) -> Phantom {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let region = [0.15, 0.15];
        let gel_layers = rng.random_range(0..=2u32);
        let gel_layer_thickness_m = if gel_layers > 0 {
            rng.random_range(0.008..=0.012)
        } else {
            0.0
        };
        let a: f64 = rng.random_range(0.025..=0.042);
        let b = rng.random_range(0.018..=(a * 0.95).max(0.019));
        let c = rng.random_range(0.014..=0.026);
        let depth = rng.random_range((c + 0.015)..=(c + 0.035));
        let margin = 0.035;
        let center = [
            rng.random_range(margin..=region[0] - margin),
            rng.random_range(margin..=region[1] - margin),
        ];
        let bladder = Bladder {
            center_m: center,
            depth_m: depth,
            semi_axes_m: [a, b, c],
            yaw_deg: rng.random_range(-60.0..=60.0),
        };
        let mut distractors = Vec::new();
        let wanted = rng.random_range(0..=2usize);
        let mut tries = 0;
        while distractors.len() < wanted && tries < 100 {
            tries += 1;
            let shadowing = rng.random_bool(1.0 / 3.0);
            let radius = if shadowing {
                rng.random_range(0.004..=0.007)
            } else {
                rng.random_range(0.007..=0.014)
            };
            let pos = [
                rng.random_range(0.01..=region[0] - 0.01),
                rng.random_range(0.01..=region[1] - 0.01),
            ];
            let dist = ((pos[0] - center[0]).powi(2) + (pos[1] - center[1]).powi(2)).sqrt();
            // Cysts stay clear of the bladder; a calcification may sit over its edge.
            let clearance = if shadowing {
                a * 0.8
            } else {
                a + radius + 0.015
            };
            if dist < clearance {
                continue;
            }
            let d_depth = if shadowing {
                rng.random_range((radius + 0.008)..=(radius + 0.02))
            } else {
                rng.random_range((radius + 0.01)..=(radius + 0.045))
            };
            distractors.push(Distractor {
                center_m: pos,
                radius_m: radius,
                depth_m: d_depth,
                resemblance: if shadowing {
                    rng.random_range(0.1..=0.2)
                } else {
                    rng.random_range(0.25..=0.5)
                },
                shadowing,
            });
        }
        let d = Contact::default();
        let mut jitter = |v: f64| v * rng.random_range(0.9..=1.1);
        let contact = Contact {
            surface_stiffness_n_per_m: jitter(d.surface_stiffness_n_per_m),
            gel_stiffness_n_per_m: jitter(d.gel_stiffness_n_per_m),
            seal_force_n: jitter(d.seal_force_n),
            seal_shape: d.seal_shape,
            spread_length_m: d.spread_length_m,
            deformation_force_n: jitter(d.deformation_force_n),
            deformation_shape: d.deformation_shape,
            bladder_strain_at_deformation_force: d.bladder_strain_at_deformation_force,
        };
        let acoustics = Acoustics {
            gain_db: rng.random_range(-4.0..=4.0),
            ..Acoustics::default()
        };
        Phantom {
            name: format!("variant-{seed}"),
            region_m: region,
            gel_layers,
            gel_layer_thickness_m,
            bladder,
            distractors,
            contact,
            acoustics,
            probe: Probe::default(),
        }
    }
}

/// `per_label` poses for each label 1..=5 (so `5 * per_label` in all, label by label in the
/// order found), drawn from `seed`: half uniform over the region and `force_range_n`, half
/// around the optimum (sd 15 mm, 15 mm, 3 N), each kept only while its label still needs
/// samples. Fails if a label stays short after `2000 * per_label` draws (e.g. a force range
/// where the bladder never shows well).
pub fn balanced_dataset(
    phantom: &Phantom,
    per_label: usize,
    force_range_n: (f64, f64),
    seed: u64,
) -> Result<Vec<LabelledPose>, DatasetError> {
    let (lo, hi) = checked_force_range(force_range_n)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let best = optimum(phantom);
    let mut counts = [0usize; 5];
    let mut out = Vec::with_capacity(5 * per_label);
    let max_tries = 2000 * per_label.max(1);
    let mut tries = 0;
    while counts.iter().any(|&c| c < per_label) && tries < max_tries {
        tries += 1;
        let (x, y, f) = if rng.random_bool(0.5) {
            (
                rng.random_range(0.0..=phantom.region_m[0]),
                rng.random_range(0.0..=phantom.region_m[1]),
                rng.random_range(lo..=hi),
            )
        } else {
            (
                (best.x_m + 0.015 * normal(&mut rng)).clamp(0.0, phantom.region_m[0]),
                (best.y_m + 0.015 * normal(&mut rng)).clamp(0.0, phantom.region_m[1]),
                (best.force_n + 3.0 * normal(&mut rng)).clamp(lo, hi),
            )
        };
        let q = q_star(phantom, x, y, f);
        let l = label(q);
        let slot = &mut counts[usize::from(l - 1)];
        if *slot < per_label {
            *slot += 1;
            out.push(LabelledPose {
                x_m: x,
                y_m: y,
                force_n: f,
                q,
                label: l,
            });
        }
    }
    if let Some((i, &got)) = counts.iter().enumerate().find(|(_, c)| **c < per_label) {
        return Err(DatasetError::Unbalanced {
            label: i as u8 + 1,
            got,
            wanted: per_label,
            tries,
        });
    }
    Ok(out)
}

/// `n` poses around the optimum (sd 10 mm, 10 mm, 3 N, within `force_range_n`) with
/// q* >= `min_q`, in the order drawn from `seed`: the top of the quality map, where a scan ends and
/// where a scorer must rank differences of a few hundredths to put its peak on the true one.
/// Labels are not balanced (mostly 4 and 5). Fails if fewer than `n` reach `min_q` in
/// `2000 * n` draws.
pub fn near_optimum_dataset(
    phantom: &Phantom,
    n: usize,
    force_range_n: (f64, f64),
    min_q: f64,
    seed: u64,
) -> Result<Vec<LabelledPose>, DatasetError> {
    let (lo, hi) = checked_force_range(force_range_n)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let best = optimum(phantom);
    let mut out = Vec::with_capacity(n);
    let max_tries = 2000 * n.max(1);
    let mut tries = 0;
    while out.len() < n && tries < max_tries {
        tries += 1;
        let x = (best.x_m + 0.010 * normal(&mut rng)).clamp(0.0, phantom.region_m[0]);
        let y = (best.y_m + 0.010 * normal(&mut rng)).clamp(0.0, phantom.region_m[1]);
        let f = (best.force_n + 3.0 * normal(&mut rng)).clamp(lo, hi);
        let q = q_star(phantom, x, y, f);
        if q >= min_q {
            out.push(LabelledPose {
                x_m: x,
                y_m: y,
                force_n: f,
                q,
                label: label(q),
            });
        }
    }
    if out.len() < n {
        return Err(DatasetError::TooFewGood {
            got: out.len(),
            wanted: n,
            min_q,
            tries,
        });
    }
    Ok(out)
}

/// `n` poses an expert would demonstrate: drawn around the optimum (sd 12 mm, 12 mm, 1.5 N,
/// force within [`FORCE_RANGE_N`]) and kept when q* >= 0.5, so they are good but not all
/// perfect. Deterministic for a seed; at most `1000 * n` draws (fewer poses if the phantom has
/// almost no good region).
pub fn expert_demonstrations(phantom: &Phantom, n: usize, seed: u64) -> Vec<LabelledPose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let best = optimum(phantom);
    let mut out = Vec::with_capacity(n);
    let mut tries = 0;
    while out.len() < n && tries < 1000 * n.max(1) {
        tries += 1;
        let x = (best.x_m + 0.012 * normal(&mut rng)).clamp(0.0, phantom.region_m[0]);
        let y = (best.y_m + 0.012 * normal(&mut rng)).clamp(0.0, phantom.region_m[1]);
        let f = (best.force_n + 1.5 * normal(&mut rng)).clamp(FORCE_RANGE_N.0, FORCE_RANGE_N.1);
        let q = q_star(phantom, x, y, f);
        if q >= 0.5 {
            out.push(LabelledPose {
                x_m: x,
                y_m: y,
                force_n: f,
                q,
                label: label(q),
            });
        }
    }
    out
}

/// The force range `(lo, hi)` if it is finite with `0 <= lo < hi`.
fn checked_force_range((lo, hi): (f64, f64)) -> Result<(f64, f64), DatasetError> {
    if lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo < hi {
        Ok((lo, hi))
    } else {
        Err(DatasetError::BadForceRange { lo, hi })
    }
}

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_follow_the_five_level_scale() {
        assert_eq!(label(0.0), 1);
        assert_eq!(label(0.12), 1);
        assert_eq!(label(0.13), 2);
        assert_eq!(label(0.5), 3);
        assert_eq!(label(0.9), 5);
        assert_eq!(label(1.0), 5);
        assert_eq!(label(f64::NAN), 1);
    }
}
