//! Expected Improvement (for maximisation) and its maximisation over the unit box.
//!
//! `EI(p) = (mu - f+ - xi) Phi(Z) + sigma phi(Z)`, `Z = (mu - f+ - xi) / sigma`, with `mu` and
//! `sigma` the posterior mean and standard deviation of the quality, `f+` the best observed
//! quality and `xi` the exploration margin (0.1 in the paper). Two deliberate readings of the
//! paper's eq. 5: its `sigma^2` in front of `phi(Z)` and in `Z` is read as the standard deviation
//! (the standard form; with a variance the units do not match), and `xi` is included in `Z`
//! (Lizotte's form, so that `EI >= 0` always). At `sigma = 0` EI is the limit of the closed form,
//! `max(mu - f+ - xi, 0)`, which is the paper's 0 whenever `mu <= f+ + xi` (an observed point).
//!
//! The maximiser evaluates EI on a seeded Latin-hypercube candidate set plus caller-given points,
//! then runs L-BFGS from the best few. Bounds are kept by the smooth periodic map
//! `u = (1 + sin t) / 2`, which covers `[0, 1]` exactly, so a maximum on a face of the box is a
//! stationary point in `t` rather than a point at infinity.

use nalgebra::DVector;
use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::optim::{ACQUISITION_TOLERANCES, minimise};
use crate::special::{norm_cdf, norm_pdf};

/// Expected Improvement over `best` with margin `xi` for a Gaussian with mean `mean` and standard
/// deviation `std` (see the module doc for the exact form).
pub fn expected_improvement(mean: f64, std: f64, best: f64, xi: f64) -> f64 {
    ei_with_partials(mean, std, best, xi).0
}

/// EI and its partial derivatives with respect to the mean and the standard deviation.
pub(crate) fn ei_with_partials(mean: f64, std: f64, best: f64, xi: f64) -> (f64, f64, f64) {
    let imp = mean - best - xi;
    if std <= 1e-12 {
        return if imp > 0.0 {
            (imp, 1.0, 0.0)
        } else {
            (0.0, 0.0, 0.0)
        };
    }
    let z = imp / std;
    let (cdf, pdf) = (norm_cdf(z), norm_pdf(z));
    ((imp * cdf + std * pdf).max(0.0), cdf, pdf)
}

/// Settings of the EI maximiser.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AcquisitionConfig {
    /// Latin-hypercube candidates evaluated before the local searches.
    pub candidates: usize,
    /// Number of best candidates that start an L-BFGS search.
    pub local_starts: usize,
    /// L-BFGS iterations per local search.
    pub max_iters: u64,
}

/// Something to maximise over the unit box, with its gradient.
pub(crate) trait Objective {
    /// The value at `u`.
    fn value(&self, u: &[f64]) -> f64;
    /// The value and gradient at `u`.
    fn value_with_gradient(&self, u: &[f64]) -> (f64, Vec<f64>);
}

/// `n` points of a Latin hypercube in `[0, 1]^d`.
pub(crate) fn latin_hypercube<R: Rng + ?Sized>(d: usize, n: usize, rng: &mut R) -> Vec<Vec<f64>> {
    let mut pts = vec![vec![0.0; d]; n];
    let mut perm: Vec<usize> = (0..n).collect();
    for a in 0..d {
        perm.shuffle(rng);
        for (p, &k) in pts.iter_mut().zip(&perm) {
            p[a] = (k as f64 + rng.random::<f64>()) / n as f64;
        }
    }
    pts
}

/// Maximises `f` over `[0, 1]^d`: candidates (Latin hypercube plus `extra`), then L-BFGS from the
/// best `local_starts`. Returns the best point and its value.
pub(crate) fn maximise<O: Objective, R: Rng + ?Sized>(
    d: usize,
    f: &O,
    config: &AcquisitionConfig,
    extra: &[Vec<f64>],
    rng: &mut R,
) -> (Vec<f64>, f64) {
    let mut cands = latin_hypercube(d, config.candidates, rng);
    cands.extend(
        extra
            .iter()
            .map(|p| p.iter().map(|v| v.clamp(0.0, 1.0)).collect()),
    );
    cands.push(vec![0.5; d]);
    let mut scored: Vec<(f64, Vec<f64>)> = cands.into_iter().map(|u| (f.value(&u), u)).collect();
    // Descending by value; ties keep the candidate order, so the result is deterministic.
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut best_v, mut best_u) = scored[0].clone();
    let to_u = |t: &DVector<f64>| -> Vec<f64> { t.iter().map(|t| 0.5 * (1.0 + t.sin())).collect() };
    let cost = |t: &DVector<f64>| -> (f64, DVector<f64>) {
        let u = to_u(t);
        let (v, g) = f.value_with_gradient(&u);
        (-v, DVector::from_fn(d, |a, _| -g[a] * 0.5 * t[a].cos()))
    };
    for (_, u0) in scored.iter().take(config.local_starts) {
        let t0 = DVector::from_fn(d, |a, _| (2.0 * u0[a] - 1.0).clamp(-1.0, 1.0).asin());
        let (t, c) = minimise(cost, t0, config.max_iters, ACQUISITION_TOLERANCES);
        if -c > best_v {
            best_v = -c;
            best_u = to_u(&t);
        }
    }
    (best_u, best_v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn ei_matches_its_closed_form_at_hand_picked_points() {
        // mean 0.8, std 0.2, best 0.5, xi 0.1: imp 0.2, Z = 1,
        // EI = 0.2 * Phi(1) + 0.2 * phi(1) = 0.2 * 0.8413447460685429 + 0.2 * 0.24197072451914337.
        let want = 0.2 * 0.841_344_746_068_542_9 + 0.2 * 0.241_970_724_519_143_37;
        assert!((expected_improvement(0.8, 0.2, 0.5, 0.1) - want).abs() < 1e-12);
        // imp = 0 gives sigma * phi(0).
        let want0 = 0.3 * 0.398_942_280_401_432_7;
        assert!((expected_improvement(0.6, 0.3, 0.5, 0.1) - want0).abs() < 1e-12);
        // mean 0.2, std 0.1, best 0.5, xi 0.1: imp -0.4, Z = -4,
        // EI = -0.4 * Phi(-4) + 0.1 * phi(-4) = -0.4 * 3.1671241833119965e-05 + 0.1 * 1.3383022576488537e-04.
        let want4 = -0.4 * 3.167_124_183_311_996_5e-5 + 0.1 * 1.338_302_257_648_853_7e-4;
        assert!((expected_improvement(0.2, 0.1, 0.5, 0.1) - want4).abs() < 1e-15);
    }

    #[test]
    fn ei_vanishes_when_sigma_vanishes_below_the_best() {
        assert_eq!(expected_improvement(0.1, 0.0, 0.9, 0.1), 0.0);
        assert!(expected_improvement(0.1, 1e-6, 0.9, 0.1) < 1e-300);
        assert!(expected_improvement(0.1, 1e-3, 0.9, 0.1) < 1e-100);
    }

    #[test]
    fn ei_partials_match_finite_differences() {
        let (m, s, b, xi) = (0.55, 0.17, 0.6, 0.1);
        let (_, dm, ds) = ei_with_partials(m, s, b, xi);
        let e = 1e-7;
        let fdm = (expected_improvement(m + e, s, b, xi) - expected_improvement(m - e, s, b, xi))
            / (2.0 * e);
        let fds = (expected_improvement(m, s + e, b, xi) - expected_improvement(m, s - e, b, xi))
            / (2.0 * e);
        assert!((dm - fdm).abs() < 1e-7 && (ds - fds).abs() < 1e-7);
    }

    struct Bump;
    impl Objective for Bump {
        fn value(&self, u: &[f64]) -> f64 {
            -(u[0] - 0.3).powi(2) - (u[1] - 1.2).powi(2)
        }
        fn value_with_gradient(&self, u: &[f64]) -> (f64, Vec<f64>) {
            (
                self.value(u),
                vec![-2.0 * (u[0] - 0.3), -2.0 * (u[1] - 1.2)],
            )
        }
    }

    #[test]
    fn maximiser_finds_an_interior_and_a_boundary_optimum() {
        let cfg = AcquisitionConfig {
            candidates: 64,
            local_starts: 3,
            max_iters: 50,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (u, _) = maximise(2, &Bump, &cfg, &[], &mut rng);
        assert!((u[0] - 0.3).abs() < 1e-4, "{u:?}");
        assert!((u[1] - 1.0).abs() < 1e-4, "{u:?}");
    }

    proptest::proptest! {
        /// E[max(Y - best - xi, 0)] for Y ~ N(mean, std^2): at least the improvement of the mean
        /// (Jensen) and at most that plus std * phi(0) (the gap is largest at zero improvement),
        /// and it grows with the mean and with the uncertainty (its partials are Phi(z) and
        /// phi(z)). The clamp at 0 in the code meets none of these by itself.
        #[test]
        fn ei_lies_between_the_mean_improvement_and_it_plus_std_phi0_and_grows_with_both(
            mean in -2.0f64..2.0,
            std in 0.0f64..2.0,
            best in -2.0f64..2.0,
            d in 1e-3f64..0.5,
        ) {
            let xi = 0.1;
            let ei = expected_improvement(mean, std, best, xi);
            let imp = (mean - best - xi).max(0.0);
            proptest::prop_assert!(ei >= imp - 1e-12, "EI {ei} below the mean's improvement {imp}");
            proptest::prop_assert!(ei <= imp + std * 0.398_942_280_401_432_7 + 1e-12, "EI {ei}");
            proptest::prop_assert!(expected_improvement(mean + d, std, best, xi) >= ei - 1e-12);
            proptest::prop_assert!(expected_improvement(mean, std + d, best, xi) >= ei - 1e-12);
        }
    }
}
