//! The expert prior fitted from the shipped demonstrations does not depend on the planner's
//! seed: its hyperparameter fit has several local optima on ten demonstrations from five
//! subjects, and with too few starts the seed picked one (an interpolating fit whose mean
//! overshot to 1.03 between the subjects, which made scans of P1 miss the bladder).

use sono_planner::fit_prior;
use sono_rt_config::Config;

fn shipped() -> Config {
    Config::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/sono.toml"
    ))
    .unwrap()
}

#[test]
fn the_shipped_prior_is_the_same_whatever_the_seed() {
    let demos = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/demos.csv");
    let mut fits = Vec::new();
    for seed in 0..5 {
        let mut config = shipped();
        config.planner.seed = seed;
        fits.push(fit_prior(&config, demos).unwrap());
    }
    let first = &fits[0];
    for (seed, f) in fits.iter().enumerate() {
        let h = f.hyperparameters;
        let h0 = first.hyperparameters;
        assert!(
            (h.noise_variance - h0.noise_variance).abs() <= 1e-4
                && (h.lengthscale - h0.lengthscale).abs() <= 1e-3
                && (h.signal_variance - h0.signal_variance).abs() <= 1e-3,
            "seed {seed}: {h:?} vs seed 0: {h0:?}"
        );
        assert!(
            f.maximum_value <= 1.0 + 1e-3,
            "seed {seed}: the prior mean overshoots to {}",
            f.maximum_value
        );
    }
}

#[test]
fn the_scans_kernel_follows_planner_kernel_ard_and_the_priors_stays_isotropic() {
    use sono_bo::HyperMode;
    use sono_planner::setup::{hyper_mode, prior_fit_mode};
    let mut config = shipped();
    assert!(
        config.planner.kernel.ard,
        "the shipped planner fits per-axis length scales"
    );
    let scan = hyper_mode(&config.planner);
    assert!(matches!(scan, HyperMode::Fit { ard: true, .. }), "{scan:?}");
    let prior = prior_fit_mode(&scan);
    assert!(
        matches!(prior, HyperMode::Fit { ard: false, .. }),
        "{prior:?}"
    );
    config.planner.kernel.ard = false;
    let iso = hyper_mode(&config.planner);
    assert!(matches!(iso, HyperMode::Fit { ard: false, .. }), "{iso:?}");
}

#[test]
fn demonstrations_outside_the_search_region_are_refused_naming_the_line() {
    let dir = std::env::temp_dir().join(format!("sono-prior-units-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Written in millimetres: every pose would sit hundreds of box widths away, and the prior
    // would be zero over the whole box.
    let mm = dir.join("demos-mm.csv");
    std::fs::write(
        &mm,
        "# in mm\nx_m,y_m,force_n,quality,subject\n0.071,0.082,14,0.92,a\n71,82,14,0.92,b\n",
    )
    .unwrap();
    let err = format!(
        "{:#}",
        fit_prior(&shipped(), mm.to_str().unwrap()).unwrap_err()
    );
    assert!(
        err.contains("line 4") && err.contains("outside the search region"),
        "{err}"
    );
    // A spreadsheet's byte-order mark before the header is no error.
    let bom = dir.join("demos-bom.csv");
    let shipped_demos = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/demos.csv"
    ))
    .unwrap();
    std::fs::write(&bom, format!("\u{feff}{shipped_demos}")).unwrap();
    fit_prior(&shipped(), bom.to_str().unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fit_prior_bounds_its_input_and_a_bad_file_exits_2() {
    let dir = std::env::temp_dir().join(format!("sono-prior-bounds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // More demonstrations than a prior is fitted to: refused at once, naming the first extra.
    let many = dir.join("many.csv");
    let mut text = String::from("x_m,y_m,force_n,quality,subject\n");
    for i in 0..=sono_bo::prior::MAX_DEMONSTRATIONS {
        text.push_str(&format!("0.07,0.08,14,0.9,s{i}\n"));
    }
    std::fs::write(&many, text).unwrap();
    let err = format!(
        "{:#}",
        fit_prior(&shipped(), many.to_str().unwrap()).unwrap_err()
    );
    assert!(err.contains("more than 100 demonstrations"), "{err}");
    // Not a regular file (it would never end).
    let err = format!("{:#}", fit_prior(&shipped(), "/dev/zero").unwrap_err());
    assert!(err.contains("not a regular file"), "{err}");
    // As a command: bad input is exit 2, the reason on stderr.
    for bad in [many.to_str().unwrap(), "/dev/zero", "/no/such/demos.csv"] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_sono-planner"))
            .args(["fit-prior", "--demos", bad, "--config"])
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../config/sono.toml"
            ))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {stderr}");
        assert!(stderr.contains(bad), "{stderr}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
