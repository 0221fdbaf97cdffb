//! The Gaussian process: kernel `sigma_r * RBF(l) + sigma_w * white noise` over the unit cube,
//! posterior mean and variance by Cholesky, the log marginal likelihood with its analytic gradient
//! with respect to the log hyperparameters, and the multi-start L-BFGS hyperparameter fit.
//!
//! The kernel is `k(u, v) = sigma_r * exp(-|u - v|^2 / (2 l^2)) + sigma_w * [u is v]`, with
//! `sigma_r` and `sigma_w` variances and an isotropic length scale `l` in unit-cube units (the
//! paper's), or with one length scale per axis (ARD: `sum_a (u_a - v_a)^2 / l_a^2` in the
//! exponent; [`Hyperparameters::ard`], fitted with [`HyperMode::Fit`]'s `ard`). The
//! white-noise term sits on the training diagonal only: [`Gp::predict`] returns the variance of the
//! latent function, which is what Expected Improvement needs. Duplicate inputs are fine as long as
//! `sigma_w > 0`; if the factorisation still fails, a growing jitter is added to the diagonal.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::BoError;
use crate::optim::{LIKELIHOOD_TOLERANCES, minimise};
use crate::space::Bounds;

/// Kernel hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hyperparameters {
    /// `sigma_r`: the signal variance (quality units squared).
    pub signal_variance: f64,
    /// `l`: the RBF length scale in unit-cube units (1 = the width of the box). With `ard` the
    /// kernel uses the per-axis values instead (an ARD fit stores their geometric mean here).
    pub lengthscale: f64,
    /// `sigma_w`: the observation-noise variance (quality units squared).
    pub noise_variance: f64,
    /// Per-axis length scales (x, y, f; unit-cube units; the axes a 2-D search does not have are
    /// ignored) that replace `lengthscale` (automatic relevance determination). `None`: the
    /// paper's isotropic kernel. Absent in older scan logs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ard: Option<[f64; 3]>,
}

impl Hyperparameters {
    /// The isotropic kernel's hyperparameters.
    pub const fn isotropic(signal_variance: f64, lengthscale: f64, noise_variance: f64) -> Self {
        Self {
            signal_variance,
            lengthscale,
            noise_variance,
            ard: None,
        }
    }

    /// The length scale of axis `a`.
    pub fn lengthscale_of(&self, a: usize) -> f64 {
        self.ard.map_or(self.lengthscale, |l| l[a])
    }

    /// `1 / l_a^2` for the first `d` axes (at most 3).
    fn inv_l2(&self, d: usize) -> [f64; 3] {
        std::array::from_fn(|a| {
            if a < d {
                let l = self.lengthscale_of(a);
                1.0 / (l * l)
            } else {
                0.0
            }
        })
    }

    #[cfg(test)]
    fn to_log(self) -> [f64; 3] {
        [
            self.signal_variance.ln(),
            self.lengthscale.ln(),
            self.noise_variance.ln(),
        ]
    }

    #[cfg(test)]
    fn from_log(z: [f64; 3]) -> Self {
        Self {
            signal_variance: z[0].exp(),
            lengthscale: z[1].exp(),
            noise_variance: z[2].exp(),
            ard: None,
        }
    }

    fn validate(&self) -> Result<(), BoError> {
        let ard = self.ard.unwrap_or([self.lengthscale; 3]);
        for (key, value) in [
            ("signal_variance", self.signal_variance),
            ("lengthscale", self.lengthscale),
            ("noise_variance", self.noise_variance),
            ("ard[0]", ard[0]),
            ("ard[1]", ard[1]),
            ("ard[2]", ard[2]),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(BoError::InvalidConfig {
                    key,
                    value,
                    expected: "finite and > 0",
                });
            }
        }
        Ok(())
    }
}

/// Bounds of the hyperparameter fit (the fit runs in log space inside them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HyperBounds {
    /// Bounds of `sigma_r`.
    pub signal_variance: Bounds,
    /// Bounds of `l` (unit-cube units).
    pub lengthscale: Bounds,
    /// Bounds of `sigma_w`.
    pub noise_variance: Bounds,
}

impl HyperBounds {
    fn log(&self) -> [(f64, f64); 3] {
        [self.signal_variance, self.lengthscale, self.noise_variance]
            .map(|b| (b.lo.ln(), b.hi.ln()))
    }
}

/// How the hyperparameters are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum HyperMode {
    /// Use these values as they are.
    Fixed(Hyperparameters),
    /// Maximise the log marginal likelihood with L-BFGS from `initial` and `starts - 1` seeded
    /// random starts inside `bounds`; with fewer than `min_points` data, use `initial`.
    Fit {
        /// The first start, and the values used while there are too few data.
        initial: Hyperparameters,
        /// Box of the fit (positive ends).
        bounds: HyperBounds,
        /// Number of starts (at least 1).
        starts: usize,
        /// L-BFGS iterations per start.
        max_iters: u64,
        /// Fewest data points for which a fit is attempted.
        min_points: usize,
        /// Fit one length scale per axis (ARD, each inside `bounds.lengthscale`) instead of one
        /// for all. Absent in older scan logs (then false, the paper's kernel).
        #[serde(default)]
        ard: bool,
    },
}

impl HyperMode {
    /// The values used before any fit.
    pub fn initial(&self) -> Hyperparameters {
        match self {
            Self::Fixed(h) | Self::Fit { initial: h, .. } => *h,
        }
    }

    /// Checks positivity of all values and that the bounds are ordered and positive.
    pub fn validate(&self) -> Result<(), BoError> {
        self.initial().validate()?;
        if let Self::Fit { bounds, starts, .. } = self {
            for (name, b) in [
                ("signal_variance", bounds.signal_variance),
                ("lengthscale", bounds.lengthscale),
                ("noise_variance", bounds.noise_variance),
            ] {
                if !(b.lo > 0.0 && b.lo < b.hi && b.hi.is_finite()) {
                    return Err(BoError::InvalidBounds {
                        name,
                        lo: b.lo,
                        hi: b.hi,
                    });
                }
            }
            if *starts == 0 {
                return Err(BoError::InvalidConfig {
                    key: "starts",
                    value: 0.0,
                    expected: "at least 1",
                });
            }
        }
        Ok(())
    }
}

/// The lower Cholesky factor of a kernel matrix (with the jitter that made it factorise).
#[derive(Debug, Clone)]
pub(crate) struct Factor {
    l: DMatrix<f64>,
}

impl Factor {
    /// Factorises `k`, adding `jitter * I` with a growing jitter if needed.
    pub(crate) fn new(k: &DMatrix<f64>, scale: f64) -> Result<Self, BoError> {
        let n = k.nrows();
        let mut jitter = 0.0;
        for attempt in 0..7 {
            let mut m = k.clone();
            for i in 0..n {
                m[(i, i)] += jitter;
            }
            if let Some(c) = m.cholesky() {
                return Ok(Self { l: c.unpack() });
            }
            jitter = scale * 1e-10 * 100f64.powi(attempt);
        }
        Err(BoError::NotPositiveDefinite { points: n, jitter })
    }

    /// `L^-1 b`.
    pub(crate) fn solve_lower(&self, b: &DVector<f64>) -> DVector<f64> {
        let mut x = b.clone();
        self.l.solve_lower_triangular_mut(&mut x);
        x
    }

    /// `K^-1 b`.
    pub(crate) fn solve(&self, b: &DVector<f64>) -> DVector<f64> {
        let mut x = self.solve_lower(b);
        self.l.tr_solve_lower_triangular_mut(&mut x);
        x
    }

    /// `K^-1`.
    fn inverse(&self) -> DMatrix<f64> {
        // L^-1 is lower triangular: column j of it solves L x = e_j from row j down only, a
        // third of the work of a dense triangular solve against the identity (the product
        // L^-T L^-1 after it is a full one).
        let n = self.l.nrows();
        let l = self.l.as_slice(); // column-major: column k is l[k * n..(k + 1) * n]
        let mut linv = DMatrix::<f64>::zeros(n, n);
        for (j, x) in linv.as_mut_slice().chunks_exact_mut(n).enumerate() {
            // Forward substitution by columns of L (contiguous in memory).
            x[j] = 1.0;
            for k in j..n {
                let col = &l[k * n..(k + 1) * n];
                x[k] /= col[k];
                let xk = x[k];
                for (xi, lik) in x[k + 1..].iter_mut().zip(&col[k + 1..]) {
                    *xi -= lik * xk;
                }
            }
        }
        linv.tr_mul(&linv)
    }

    /// `log det K`.
    fn log_det(&self) -> f64 {
        2.0 * self.l.diagonal().iter().map(|v| v.ln()).sum::<f64>()
    }
}

/// `sum_a (a_a - b_a)^2 / l_a^2` over the axes of `a`.
fn scaled_sq_dist(a: &[f64], b: &[f64], inv_l2: &[f64; 3]) -> f64 {
    a.iter()
        .zip(b)
        .zip(inv_l2)
        .map(|((x, y), w)| w * (x - y) * (x - y))
        .sum()
}

/// Per-axis squared differences between all pairs of the `n` points stored row by row in `x`:
/// one `n x n` matrix per axis.
fn pairwise_axis_sq_dist(d: usize, x: &[f64]) -> Vec<DMatrix<f64>> {
    let n = x.len() / d;
    (0..d)
        .map(|a| {
            DMatrix::from_fn(n, n, |i, j| {
                let t = x[i * d + a] - x[j * d + a];
                t * t
            })
        })
        .collect()
}

/// The training kernel matrix `sigma_r * exp(-sum_a d2_a / 2 l_a^2) + sigma_w I` from the
/// per-axis squared differences.
pub(crate) fn kernel_matrix(d2: &[DMatrix<f64>], h: &Hyperparameters) -> DMatrix<f64> {
    let inv_l2 = h.inv_l2(d2.len());
    let n = d2.first().map_or(0, |m| m.nrows());
    // Symmetric: one exp per pair (the squared differences are exactly symmetric).
    let mut k = DMatrix::zeros(n, n);
    for j in 0..n {
        for i in 0..=j {
            let r2: f64 = d2.iter().zip(&inv_l2).map(|(m, w)| w * m[(i, j)]).sum();
            let v = h.signal_variance * (-0.5 * r2).exp();
            k[(i, j)] = v;
            k[(j, i)] = v;
        }
    }
    for i in 0..n {
        k[(i, i)] += h.noise_variance;
    }
    k
}

/// Column `j` of a square matrix above its diagonal, straight from the column-major storage.
fn column_above(m: &DMatrix<f64>, j: usize) -> &[f64] {
    let n = m.nrows();
    &m.as_slice()[j * n..j * n + j]
}

/// The log marginal likelihood of `y` and its gradient with respect to
/// `(ln sigma_r, ln l_0, .., ln l_(d-1), ln sigma_w)` (one length scale per axis; for the
/// isotropic kernel the gradient with respect to `ln l` is the sum of the axes' entries), from
/// precomputed per-axis squared differences.
fn lml_with_gradient(
    d2: &[DMatrix<f64>],
    y: &DVector<f64>,
    h: &Hyperparameters,
) -> Result<(f64, Vec<f64>), BoError> {
    let n = y.len();
    let d = d2.len();
    let k = kernel_matrix(d2, h);
    let factor = Factor::new(&k, h.signal_variance)?;
    let alpha = factor.solve(y);
    let lml = -0.5 * y.dot(&alpha)
        - 0.5 * factor.log_det()
        - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
    // d lml / d theta_j = 1/2 tr((alpha alpha^T - K^-1) dK/dtheta_j), with dK/d ln sigma_r the
    // RBF part of K itself and dK/d ln l_a = RBF * d2_a / l_a^2: reuse K's entries (no second
    // exp), and sum the symmetric off-diagonal terms once.
    let kinv = factor.inverse();
    let inv_l2 = h.inv_l2(d);
    let mut g = vec![0.0; d + 2];
    let mut ga = [0.0; 3];
    for j in 0..n {
        // Column j above the diagonal, straight from the column-major storage.
        let (col_k, col_inv) = (column_above(&k, j), column_above(&kinv, j));
        let cols: [&[f64]; 3] =
            std::array::from_fn(|a| d2.get(a).map_or(&[][..], |m| column_above(m, j)));
        let mut g0 = 0.0;
        ga.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..j {
            let we = (alpha[i] * alpha[j] - col_inv[i]) * col_k[i];
            g0 += we;
            for (g, c) in ga.iter_mut().zip(&cols).take(d) {
                *g += we * c[i];
            }
        }
        let wd = alpha[j] * alpha[j] - kinv[(j, j)];
        g[0] += 2.0 * g0 + wd * h.signal_variance;
        for a in 0..d {
            g[1 + a] += 2.0 * ga[a] * inv_l2[a];
        }
        g[d + 1] += wd * h.noise_variance;
    }
    g.iter_mut().for_each(|v| *v *= 0.5);
    Ok((lml, g))
}

/// How the fitted log hyperparameters are laid out: `(ln sigma_r, ln l, ln sigma_w)`, or with
/// ARD `(ln sigma_r, ln l_0, .., ln l_(d-1), ln sigma_w)`.
#[derive(Debug, Clone, Copy)]
struct LogLayout {
    d: usize,
    ard: bool,
}

impl LogLayout {
    fn lengthscales(&self) -> usize {
        if self.ard { self.d } else { 1 }
    }

    fn bounds(&self, b: HyperBounds) -> Vec<(f64, f64)> {
        let [s, l, w] = b.log();
        let mut v = vec![s];
        v.extend(std::iter::repeat_n(l, self.lengthscales()));
        v.push(w);
        v
    }

    fn log(&self, h: &Hyperparameters) -> Vec<f64> {
        let mut v = vec![h.signal_variance.ln()];
        if self.ard {
            v.extend((0..self.d).map(|a| h.lengthscale_of(a).ln()));
        } else {
            v.push(h.lengthscale.ln());
        }
        v.push(h.noise_variance.ln());
        v
    }

    fn hyper(&self, z: &[f64]) -> Hyperparameters {
        let k = self.lengthscales();
        let mut h = Hyperparameters::isotropic(z[0].exp(), z[1].exp(), z[k + 1].exp());
        if self.ard {
            let ls: Vec<f64> = z[1..=k].iter().map(|v| v.exp()).collect();
            // `lengthscale` holds the geometric mean; an axis the search does not have gets it
            // too (unused by the kernel).
            h.lengthscale = (z[1..=k].iter().sum::<f64>() / k as f64).exp();
            h.ard = Some(std::array::from_fn(|a| {
                ls.get(a).copied().unwrap_or(h.lengthscale)
            }));
        }
        h
    }

    /// The per-axis gradient of [`lml_with_gradient`] in this layout.
    fn gradient(&self, g: &[f64]) -> Vec<f64> {
        if self.ard {
            g.to_vec()
        } else {
            vec![g[0], g[1..=self.d].iter().sum(), g[self.d + 1]]
        }
    }
}

/// A GP conditioned on data: inputs in the unit cube, zero prior mean.
#[derive(Debug, Clone)]
pub struct Gp {
    d: usize,
    x: Vec<f64>,
    y: DVector<f64>,
    hyper: Hyperparameters,
    factor: Option<Factor>,
    alpha: DVector<f64>,
}

/// Posterior mean and latent variance at a point, with their gradients.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictionWithGradient {
    /// Posterior mean.
    pub mean: f64,
    /// Posterior variance of the latent function (no observation noise).
    pub variance: f64,
    /// Gradient of the mean with respect to the unit-cube input.
    pub mean_gradient: Vec<f64>,
    /// Gradient of the variance with respect to the unit-cube input.
    pub variance_gradient: Vec<f64>,
}

impl Gp {
    /// Conditions a zero-mean GP with fixed hyperparameters on `points` (each of length `d`, in
    /// the unit cube) and targets `y`.
    pub fn new(
        d: usize,
        points: &[Vec<f64>],
        y: &[f64],
        hyper: Hyperparameters,
    ) -> Result<Self, BoError> {
        hyper.validate()?;
        let x: Vec<f64> = points.iter().flat_map(|p| p[..d].iter().copied()).collect();
        Self::from_flat(d, x, y, hyper)
    }

    fn from_flat(
        d: usize,
        x: Vec<f64>,
        y: &[f64],
        hyper: Hyperparameters,
    ) -> Result<Self, BoError> {
        if !(1..=3).contains(&d) {
            return Err(BoError::InvalidConfig {
                key: "dimensions",
                value: d as f64,
                expected: "1 to 3 (x, y, f)",
            });
        }
        let y = DVector::from_column_slice(y);
        if y.is_empty() {
            return Ok(Self {
                d,
                x,
                y,
                hyper,
                factor: None,
                alpha: DVector::zeros(0),
            });
        }
        let k = kernel_matrix(&pairwise_axis_sq_dist(d, &x), &hyper);
        let factor = Factor::new(&k, hyper.signal_variance)?;
        let alpha = factor.solve(&y);
        Ok(Self {
            d,
            x,
            y,
            hyper,
            factor: Some(factor),
            alpha,
        })
    }

    /// Conditions a GP on the data with hyperparameters chosen by `mode`: fixed, or maximising the
    /// log marginal likelihood (multi-start L-BFGS in log space, bounded by a logistic transform;
    /// random starts drawn from `rng`).
    pub fn fit<R: Rng + ?Sized>(
        d: usize,
        points: &[Vec<f64>],
        y: &[f64],
        mode: &HyperMode,
        rng: &mut R,
    ) -> Result<Self, BoError> {
        mode.validate()?;
        let HyperMode::Fit {
            initial,
            bounds,
            starts,
            max_iters,
            min_points,
            ard,
        } = *mode
        else {
            return Self::new(d, points, y, mode.initial());
        };
        if y.len() < min_points.max(1) || !(1..=3).contains(&d) {
            // (Self::new reports a dimension outside 1..=3.)
            return Self::new(d, points, y, initial);
        }
        let x: Vec<f64> = points.iter().flat_map(|p| p[..d].iter().copied()).collect();
        let d2 = pairwise_axis_sq_dist(d, &x);
        let yv = DVector::from_column_slice(y);
        let layout = LogLayout { d, ard };
        let lb = layout.bounds(bounds);
        let m = lb.len();
        // z = lo + (hi - lo) * sigmoid(t), elementwise, z the log hyperparameter.
        let to_z = |t: &DVector<f64>| -> (Vec<f64>, Vec<f64>) {
            (0..m)
                .map(|i| {
                    let s = 1.0 / (1.0 + (-t[i]).exp());
                    (
                        lb[i].0 + (lb[i].1 - lb[i].0) * s,
                        (lb[i].1 - lb[i].0) * s * (1.0 - s),
                    )
                })
                .unzip()
        };
        let to_t = |z: &[f64]| -> DVector<f64> {
            DVector::from_fn(m, |i, _| {
                let (lo, hi) = lb[i];
                let s = ((z[i] - lo) / (hi - lo)).clamp(1e-4, 1.0 - 1e-4);
                (s / (1.0 - s)).ln()
            })
        };
        let cost = |t: &DVector<f64>| -> (f64, DVector<f64>) {
            let (z, dz) = to_z(t);
            match lml_with_gradient(&d2, &yv, &layout.hyper(&z)) {
                Ok((lml, g)) => {
                    let g = layout.gradient(&g);
                    (-lml, DVector::from_fn(m, |i, _| -g[i] * dz[i]))
                }
                Err(_) => (f64::INFINITY, DVector::zeros(m)),
            }
        };
        let mut best: Option<(f64, Vec<f64>)> = None;
        for start in 0..starts {
            let t0 = if start == 0 {
                to_t(&layout.log(&initial))
            } else {
                let z: Vec<f64> = lb
                    .iter()
                    .map(|&(lo, hi)| lo + (hi - lo) * rng.random_range(0.05..0.95))
                    .collect();
                to_t(&z)
            };
            let (t, c) = minimise(cost, t0, max_iters, LIKELIHOOD_TOLERANCES);
            if c.is_finite() && best.as_ref().is_none_or(|(bc, _)| c < *bc) {
                best = Some((c, to_z(&t).0));
            }
        }
        let hyper = best.map_or(initial, |(_, z)| layout.hyper(&z));
        Self::from_flat(d, x, y, hyper)
    }

    /// Number of inputs dimensions.
    pub fn dim(&self) -> usize {
        self.d
    }

    /// Number of data points.
    pub fn len(&self) -> usize {
        self.y.len()
    }

    /// Whether the GP has no data (then it is its prior: mean 0, variance `sigma_r`).
    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    /// The hyperparameters in use.
    pub fn hyperparameters(&self) -> Hyperparameters {
        self.hyper
    }

    /// The training targets.
    pub fn targets(&self) -> &[f64] {
        self.y.as_slice()
    }

    fn cross_kernel(&self, u: &[f64]) -> DVector<f64> {
        let inv_l2 = self.hyper.inv_l2(self.d);
        DVector::from_fn(self.len(), |i, _| {
            let r2 = scaled_sq_dist(&u[..self.d], &self.x[i * self.d..(i + 1) * self.d], &inv_l2);
            self.hyper.signal_variance * (-0.5 * r2).exp()
        })
    }

    /// Posterior mean and latent variance (clamped at 0) at `u`.
    pub fn predict(&self, u: &[f64]) -> (f64, f64) {
        let Some(factor) = &self.factor else {
            return (0.0, self.hyper.signal_variance);
        };
        let k = self.cross_kernel(u);
        let v = factor.solve_lower(&k);
        (
            k.dot(&self.alpha),
            (self.hyper.signal_variance - v.dot(&v)).max(0.0),
        )
    }

    /// Posterior mean at `u` and its gradient (cheaper than [`Self::predict_with_gradient`]).
    pub fn mean_with_gradient(&self, u: &[f64]) -> (f64, Vec<f64>) {
        let mut grad = vec![0.0; self.d];
        if self.is_empty() {
            return (0.0, grad);
        }
        let k = self.cross_kernel(u);
        let inv_l2 = self.hyper.inv_l2(self.d);
        for i in 0..self.len() {
            let w = self.alpha[i] * k[i];
            for (a, g) in grad.iter_mut().enumerate() {
                *g -= w * inv_l2[a] * (u[a] - self.x[i * self.d + a]);
            }
        }
        (k.dot(&self.alpha), grad)
    }

    /// Posterior mean and latent variance at `u` with their gradients.
    pub fn predict_with_gradient(&self, u: &[f64]) -> PredictionWithGradient {
        let d = self.d;
        let Some(factor) = &self.factor else {
            return PredictionWithGradient {
                mean: 0.0,
                variance: self.hyper.signal_variance,
                mean_gradient: vec![0.0; d],
                variance_gradient: vec![0.0; d],
            };
        };
        let k = self.cross_kernel(u);
        let v = factor.solve_lower(&k);
        let mut kinv_k = v.clone();
        factor.l.tr_solve_lower_triangular_mut(&mut kinv_k);
        let inv_l2 = self.hyper.inv_l2(d);
        let mut mean_gradient = vec![0.0; d];
        let mut variance_gradient = vec![0.0; d];
        for i in 0..self.len() {
            // dk_i/du_a = -k_i (u_a - x_ia) / l_a^2
            for a in 0..d {
                let dk = -k[i] * inv_l2[a] * (u[a] - self.x[i * d + a]);
                mean_gradient[a] += self.alpha[i] * dk;
                variance_gradient[a] -= 2.0 * kinv_k[i] * dk;
            }
        }
        let raw = self.hyper.signal_variance - v.dot(&v);
        if raw <= 0.0 {
            variance_gradient.iter_mut().for_each(|g| *g = 0.0);
        }
        PredictionWithGradient {
            mean: k.dot(&self.alpha),
            variance: raw.max(0.0),
            mean_gradient,
            variance_gradient,
        }
    }

    /// `K^-1 r` for a vector over the training points (the MAP of theta uses it).
    pub(crate) fn solve(&self, r: &DVector<f64>) -> DVector<f64> {
        match &self.factor {
            Some(f) => f.solve(r),
            None => DVector::zeros(0),
        }
    }

    /// The log marginal likelihood `log p(y | X, hyperparameters)`.
    pub fn log_marginal_likelihood(&self) -> f64 {
        let Some(f) = &self.factor else { return 0.0 };
        -0.5 * self.y.dot(&self.alpha)
            - 0.5 * f.log_det()
            - 0.5 * self.len() as f64 * (2.0 * std::f64::consts::PI).ln()
    }

    /// Gradient of [`Self::log_marginal_likelihood`] with respect to
    /// `(ln sigma_r, ln l, ln sigma_w)` (for an ARD kernel, `ln l` scales every axis's length
    /// scale together).
    pub fn log_marginal_likelihood_gradient(&self) -> [f64; 3] {
        let g = self.log_marginal_likelihood_gradient_per_axis();
        let d = self.d;
        [g[0], g[1..=d].iter().sum(), g[d + 1]]
    }

    /// Gradient of [`Self::log_marginal_likelihood`] with respect to
    /// `(ln sigma_r, ln l_0, .., ln l_(d-1), ln sigma_w)`: one length scale per axis.
    pub fn log_marginal_likelihood_gradient_per_axis(&self) -> Vec<f64> {
        if self.is_empty() {
            return vec![0.0; self.d + 2];
        }
        let d2 = pairwise_axis_sq_dist(self.d, &self.x);
        lml_with_gradient(&d2, &self.y, &self.hyper)
            .map_or_else(|_| vec![f64::NAN; self.d + 2], |(_, g)| g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const H: Hyperparameters = Hyperparameters::isotropic(1.0, 0.5, 0.01);

    /// Two points in 1-D at 0 and 0.5 with targets 1 and 0; l = 0.5, sigma_r = 1, sigma_w = 0.01.
    /// k(0, 0.5) = exp(-0.25 / 0.5) = exp(-0.5) = 0.6065306597.
    /// K = [[1.01, 0.60653066], [0.60653066, 1.01]], det K = 1.0201 - 0.36787944 = 0.65222056.
    /// K^-1 = [[1.01, -0.60653066], [-0.60653066, 1.01]] / 0.65222056.
    /// alpha = K^-1 [1, 0] = [1.54855591, -0.92994717].
    /// At u* = 0.25: k* = [exp(-0.125), exp(-0.125)] = [0.88249690, 0.88249690].
    /// mean = 0.88249690 * (1.54855591 - 0.92994717) = 0.54592030.
    /// K^-1 k* = 0.88249690 * (1.01 - 0.60653066) / 0.65222056 * [1, 1] = [0.54592030, 0.54592030],
    /// variance = 1 - 2 * 0.88249690 * 0.54592030 = 0.03645405.
    /// At the training point 0: mean = 1.54855591 * 1 - 0.92994717 * 0.60653066 = 0.98451444.
    #[test]
    fn posterior_matches_the_hand_computed_two_point_case() {
        let gp = Gp::new(1, &[vec![0.0], vec![0.5]], &[1.0, 0.0], H).unwrap();
        let (m, v) = gp.predict(&[0.25]);
        assert!((m - 0.54592030).abs() < 1e-7, "mean {m}");
        assert!((v - 0.03645405).abs() < 1e-7, "variance {v}");
        // At a training point the mean shrinks towards the datum because of the noise.
        let (m0, _) = gp.predict(&[0.0]);
        assert!((m0 - 0.98451444).abs() < 1e-7, "mean {m0}");
        // Far away the posterior is the prior.
        let (mf, vf) = gp.predict(&[10.0]);
        assert!(mf.abs() < 1e-12 && (vf - 1.0).abs() < 1e-12);
    }

    fn data() -> (Vec<Vec<f64>>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pts: Vec<Vec<f64>> = (0..12).map(|_| vec![rng.random(), rng.random()]).collect();
        let y = pts
            .iter()
            .map(|p| (3.0 * p[0]).sin() + p[1] * p[1])
            .collect();
        (pts, y)
    }

    #[test]
    fn log_likelihood_gradient_matches_finite_differences() {
        let (pts, y) = data();
        let h = Hyperparameters::isotropic(0.7, 0.3, 0.02);
        let g = Gp::new(2, &pts, &y, h)
            .unwrap()
            .log_marginal_likelihood_gradient();
        let eps = 1e-6;
        for i in 0..3 {
            let mut z = h.to_log();
            z[i] += eps;
            let up = Gp::new(2, &pts, &y, Hyperparameters::from_log(z)).unwrap();
            z[i] -= 2.0 * eps;
            let dn = Gp::new(2, &pts, &y, Hyperparameters::from_log(z)).unwrap();
            let fd = (up.log_marginal_likelihood() - dn.log_marginal_likelihood()) / (2.0 * eps);
            assert!(
                (fd - g[i]).abs() < 1e-5 * (1.0 + fd.abs()),
                "param {i}: fd {fd} vs {}",
                g[i]
            );
        }
    }

    #[test]
    fn predictive_gradients_match_finite_differences() {
        let (pts, y) = data();
        let gp = Gp::new(2, &pts, &y, H).unwrap();
        let u = [0.31, 0.62];
        let p = gp.predict_with_gradient(&u);
        let (m0, v0) = gp.predict(&u);
        assert!((p.mean - m0).abs() < 1e-12 && (p.variance - v0).abs() < 1e-12);
        let eps = 1e-6;
        for a in 0..2 {
            let mut up = u;
            up[a] += eps;
            let mut dn = u;
            dn[a] -= eps;
            let (mu, vu) = gp.predict(&up);
            let (md, vd) = gp.predict(&dn);
            assert!(((mu - md) / (2.0 * eps) - p.mean_gradient[a]).abs() < 1e-6);
            assert!(((vu - vd) / (2.0 * eps) - p.variance_gradient[a]).abs() < 1e-6);
            assert!((gp.mean_with_gradient(&u).1[a] - p.mean_gradient[a]).abs() < 1e-12);
        }
    }

    #[test]
    fn fit_increases_the_likelihood_and_stays_in_bounds() {
        let (pts, y) = data();
        let bounds = HyperBounds {
            signal_variance: Bounds { lo: 1e-3, hi: 10.0 },
            lengthscale: Bounds { lo: 0.05, hi: 2.0 },
            noise_variance: Bounds { lo: 1e-6, hi: 0.1 },
        };
        let mode = HyperMode::Fit {
            initial: H,
            bounds,
            starts: 3,
            max_iters: 100,
            min_points: 3,
            ard: false,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let fitted = Gp::fit(2, &pts, &y, &mode, &mut rng).unwrap();
        let fixed = Gp::new(2, &pts, &y, H).unwrap();
        assert!(fitted.log_marginal_likelihood() > fixed.log_marginal_likelihood());
        let h = fitted.hyperparameters();
        assert!(h.lengthscale >= 0.05 && h.lengthscale <= 2.0);
        assert!(h.noise_variance >= 1e-6 && h.noise_variance <= 0.1);
    }

    #[test]
    fn duplicate_points_factorise() {
        let pts = vec![vec![0.5, 0.5]; 5];
        let h = Hyperparameters::isotropic(1.0, 0.2, 1e-12);
        let gp = Gp::new(2, &pts, &[0.3, 0.31, 0.29, 0.3, 0.3], h).unwrap();
        let (m, _) = gp.predict(&[0.5, 0.5]);
        assert!((m - 0.3).abs() < 1e-3, "mean {m}");
    }

    #[test]
    fn ard_with_equal_length_scales_is_the_isotropic_kernel() {
        let (pts, y) = data();
        let iso = Gp::new(2, &pts, &y, H).unwrap();
        let ard = Gp::new(
            2,
            &pts,
            &y,
            Hyperparameters {
                ard: Some([0.5, 0.5, 123.0]),
                ..H
            },
        )
        .unwrap();
        let u = [0.31, 0.62];
        let (a, b) = (iso.predict_with_gradient(&u), ard.predict_with_gradient(&u));
        assert!((a.mean - b.mean).abs() < 1e-12 && (a.variance - b.variance).abs() < 1e-12);
        assert!((iso.log_marginal_likelihood() - ard.log_marginal_likelihood()).abs() < 1e-10);
        let (ga, gb) = (
            iso.log_marginal_likelihood_gradient(),
            ard.log_marginal_likelihood_gradient(),
        );
        for i in 0..3 {
            assert!((ga[i] - gb[i]).abs() < 1e-9, "{ga:?} vs {gb:?}");
        }
    }

    #[test]
    fn ard_gradients_match_finite_differences() {
        let (pts, y) = data();
        let h = Hyperparameters {
            ard: Some([0.6, 0.2, 1.0]),
            ..Hyperparameters::isotropic(0.7, 0.3, 0.02)
        };
        let gp = Gp::new(2, &pts, &y, h).unwrap();
        let g = gp.log_marginal_likelihood_gradient_per_axis();
        assert_eq!(g.len(), 4);
        let eps: f64 = 1e-6;
        let lml = |h: Hyperparameters| Gp::new(2, &pts, &y, h).unwrap().log_marginal_likelihood();
        for a in 0..2 {
            let with = |f: f64| {
                let mut l = h.ard.unwrap();
                l[a] *= f;
                Hyperparameters { ard: Some(l), ..h }
            };
            let fd = (lml(with(eps.exp())) - lml(with((-eps).exp()))) / (2.0 * eps);
            assert!(
                (fd - g[1 + a]).abs() < 1e-5 * (1.0 + fd.abs()),
                "axis {a}: {fd} vs {g:?}"
            );
        }
        let scaled = |f: f64, noise: bool| {
            let mut s = h;
            if noise {
                s.noise_variance *= f;
            } else {
                s.signal_variance *= f;
            }
            s
        };
        for (i, noise) in [(0, false), (3, true)] {
            let fd =
                (lml(scaled(eps.exp(), noise)) - lml(scaled((-eps).exp(), noise))) / (2.0 * eps);
            assert!(
                (fd - g[i]).abs() < 1e-5 * (1.0 + fd.abs()),
                "entry {i}: {fd} vs {g:?}"
            );
        }
        let u = [0.31, 0.62];
        let p = gp.predict_with_gradient(&u);
        for a in 0..2 {
            let (mut up, mut dn) = (u, u);
            up[a] += eps;
            dn[a] -= eps;
            let ((mu, vu), (md, vd)) = (gp.predict(&up), gp.predict(&dn));
            assert!(((mu - md) / (2.0 * eps) - p.mean_gradient[a]).abs() < 1e-6);
            assert!(((vu - vd) / (2.0 * eps) - p.variance_gradient[a]).abs() < 1e-6);
            assert!((gp.mean_with_gradient(&u).1[a] - p.mean_gradient[a]).abs() < 1e-12);
        }
    }

    /// A function that varies 4x faster along y than along x: the ARD fit finds the longer
    /// length scale on x, and explains the data better than the isotropic fit.
    #[test]
    fn ard_fit_finds_the_anisotropy() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let pts: Vec<Vec<f64>> = (0..40).map(|_| vec![rng.random(), rng.random()]).collect();
        let y: Vec<f64> = pts
            .iter()
            .map(|p| (-((p[0] - 0.5) / 0.4).powi(2) - ((p[1] - 0.5) / 0.1).powi(2)).exp())
            .collect();
        let mode = |ard| HyperMode::Fit {
            initial: Hyperparameters::isotropic(0.3, 0.2, 1e-3),
            bounds: HyperBounds {
                signal_variance: Bounds { lo: 1e-3, hi: 10.0 },
                lengthscale: Bounds { lo: 0.02, hi: 2.0 },
                noise_variance: Bounds { lo: 1e-6, hi: 0.1 },
            },
            starts: 3,
            max_iters: 100,
            min_points: 3,
            ard,
        };
        let fit = |ard| Gp::fit(2, &pts, &y, &mode(ard), &mut ChaCha8Rng::seed_from_u64(1));
        let (iso, ard) = (fit(false).unwrap(), fit(true).unwrap());
        let h = ard.hyperparameters();
        let l = h.ard.expect("per-axis length scales");
        assert!(l[0] > 2.0 * l[1], "{h:?}");
        assert!(l[..2].iter().all(|v| (0.02..=2.0).contains(v)), "{h:?}");
        assert!(iso.hyperparameters().ard.is_none());
        assert!(ard.log_marginal_likelihood() > iso.log_marginal_likelihood());
    }
}
