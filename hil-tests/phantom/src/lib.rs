//! Simulated bladder phantoms: TOML format, ground-truth quality q*, B-mode rendering.
