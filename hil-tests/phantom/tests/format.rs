//! The phantom file format: the shipped phantoms load, files round-trip, and every malformed
//! file in `tests/malformed/` is rejected with an error naming the offending key.
//!
//! Each malformed file starts with `# expect: TEXT`; the error message must contain TEXT.

use std::path::{Path, PathBuf};

use sono_phantom::{Phantom, PhantomError};

fn phantom_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../phantoms")
}

fn shipped(name: &str) -> Phantom {
    Phantom::load(phantom_dir().join(format!("{name}.toml"))).expect("shipped phantom loads")
}

#[test]
fn shipped_phantoms_have_zero_one_and_two_gel_layers_of_about_ten_millimetres() {
    for (i, name) in ["P0", "P1", "P2"].into_iter().enumerate() {
        let p = shipped(name);
        assert_eq!(p.name, name);
        assert_eq!(p.gel_layers, i as u32);
        if i > 0 {
            assert!((p.gel_layer_thickness_m - 0.010).abs() < 0.002);
        }
        assert!(!p.distractors.is_empty(), "{name} has a distractor");
    }
}

#[test]
fn phantom_round_trips_through_toml() {
    for name in ["P0", "P1", "P2"] {
        let p = shipped(name);
        let again = Phantom::from_toml_str(&p.to_toml_string()).expect("round trip parses");
        assert_eq!(p, again);
    }
}

#[test]
fn minimal_file_takes_documented_defaults() {
    let p = Phantom::from_toml_str(
        "name = \"min\"\nregion_m = [0.15, 0.15]\ngel_layers = 0\n\
         [bladder]\ncenter_m = [0.08, 0.07]\ndepth_m = 0.05\nsemi_axes_m = [0.03, 0.02, 0.02]\n",
    )
    .expect("minimal phantom parses");
    assert_eq!(p.bladder.yaw_deg, 0.0);
    assert!(p.distractors.is_empty());
    assert_eq!(p.contact, sono_phantom::Contact::default());
    assert_eq!(p.acoustics, sono_phantom::Acoustics::default());
    assert_eq!(p.probe, sono_phantom::Probe::default());
}

#[test]
fn every_malformed_file_is_rejected_with_an_error_naming_the_key() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/malformed");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("malformed corpus exists")
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 20, "corpus has {} files", files.len());
    for file in files {
        let text = std::fs::read_to_string(&file).expect("readable");
        let expect = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{} lacks an `# expect:` line", file.display()))
            .to_string();
        let err = Phantom::load(&file).expect_err(&format!("{} must be rejected", file.display()));
        let msg = err.to_string();
        assert!(
            msg.contains(&expect),
            "{}: error `{msg}` does not name `{expect}`",
            file.display()
        );
        assert!(
            msg.contains(&*file.file_name().unwrap().to_string_lossy()),
            "names the file: {msg}"
        );
    }
}

#[test]
fn invalid_value_error_says_key_value_and_expectation() {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/malformed/negative_semi_axis.toml"),
    )
    .unwrap();
    match Phantom::from_toml_str(&text) {
        Err(PhantomError::Invalid {
            key,
            value,
            expected,
        }) => {
            assert_eq!(key, "bladder.semi_axes_m[1]");
            assert_eq!(value, "-0.025");
            assert!(expected.contains("positive"), "{expected}");
        }
        other => panic!("expected Invalid, got {other:?}"),
    }
}

#[test]
fn missing_file_error_names_the_file() {
    let err = Phantom::load("/nonexistent/P9.toml").unwrap_err();
    assert!(err.to_string().contains("/nonexistent/P9.toml"), "{err}");
}
