//! Pure Gaussian-process Bayesian optimisation with the expert prior (the paper's Algorithm 1).
