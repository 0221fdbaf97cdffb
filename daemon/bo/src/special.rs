//! Special functions: the complementary error function and the standard normal CDF and PDF.
//!
//! `erfc` is computed from two classical expansions chosen by range, so that the relative error
//! stays below 1e-12 over the whole real line (checked against reference values in the tests):
//! - `|x| < 2.5`: the series `erf(x) = 2/sqrt(pi) * exp(-x^2) * sum_n 2^n x^(2n+1) / (1*3*...*(2n+1))`,
//!   whose terms are all positive (no cancellation);
//! - `x >= 2.5`: the continued fraction
//!   `erfc(x) = exp(-x^2)/sqrt(pi) * 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + ...))))`, evaluated
//!   backwards with a fixed depth;
//! - `x <= -2.5`: `erfc(x) = 2 - erfc(-x)`.

const FRAC_1_SQRT_PI: f64 = 0.564_189_583_547_756_3;
const FRAC_1_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

/// The complementary error function `erfc(x) = 1 - erf(x)`, relative error below 1e-12.
pub fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x < -2.5 {
        return 2.0 - erfc(-x);
    }
    if x < 2.5 {
        return 1.0 - erf_series(x);
    }
    if x > 27.3 {
        return 0.0; // exp(-x^2) underflows
    }
    // Backward evaluation of the continued fraction; 60 levels converge to double precision at
    // x >= 2.5.
    let mut t = x;
    for k in (1..=60).rev() {
        t = x + (k as f64 * 0.5) / t;
    }
    (-x * x).exp() * FRAC_1_SQRT_PI / t
}

/// The error function.
pub fn erf(x: f64) -> f64 {
    if x.abs() < 2.5 {
        erf_series(x)
    } else {
        1.0 - erfc(x)
    }
}

fn erf_series(x: f64) -> f64 {
    let x2 = x * x;
    let mut term = x;
    let mut sum = x;
    let mut k = 0.0;
    while term.abs() > 1e-17 * sum.abs() {
        k += 1.0;
        term *= 2.0 * x2 / (2.0 * k + 1.0);
        sum += term;
        if k > 200.0 {
            break;
        }
    }
    2.0 * FRAC_1_SQRT_PI * (-x2).exp() * sum
}

/// Standard normal cumulative distribution function `Phi(z)`.
pub fn norm_cdf(z: f64) -> f64 {
    0.5 * erfc(-z * std::f64::consts::FRAC_1_SQRT_2)
}

/// Standard normal probability density function `phi(z)`.
pub fn norm_pdf(z: f64) -> f64 {
    FRAC_1_SQRT_2PI * (-0.5 * z * z).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference values of erfc (CPython's `math.erfc`, itself accurate to a few ulp).
    const ERFC_REFERENCE: [(f64, f64); 13] = [
        (0.0, 1.0),
        (0.1, 0.8875370839817152),
        (0.5, 0.4795001221869535),
        (1.0, 0.15729920705028513),
        (1.5, 0.033894853524689274),
        (2.0, 0.004677734981047265),
        (2.5, 0.0004069520174449589),
        (3.0, 2.2090496998585438e-05),
        (4.0, 1.541725790028002e-08),
        (5.0, 1.5374597944280351e-12),
        (6.0, 2.1519736712498916e-17),
        (-1.0, 1.842700792949715),
        (-2.5, 1.999593047982555),
    ];

    #[test]
    fn erfc_matches_reference_values_to_1e_12_relative() {
        for (x, want) in ERFC_REFERENCE {
            let got = erfc(x);
            assert!(
                ((got - want) / want).abs() < 1e-12,
                "erfc({x}) = {got}, want {want}"
            );
        }
    }

    #[test]
    fn erfc_is_continuous_across_the_branch_points() {
        for x in [2.5f64, -2.5] {
            let below = erfc(x - 1e-12);
            let above = erfc(x + 1e-12);
            // The slope over the 2e-12 step contributes about 1e-11 relative.
            assert!(((below - above) / above).abs() < 1e-10);
        }
    }

    #[test]
    fn normal_cdf_is_symmetric_and_has_known_quantiles() {
        assert!((norm_cdf(0.0) - 0.5).abs() < 1e-15);
        assert!((norm_cdf(1.959963984540054) - 0.975).abs() < 1e-13);
        for z in [-3.0, -0.7, 0.2, 1.4, 5.0] {
            assert!((norm_cdf(z) + norm_cdf(-z) - 1.0).abs() < 1e-14);
        }
        assert!((norm_pdf(0.0) - 0.3989422804014327).abs() < 1e-16);
    }
}
