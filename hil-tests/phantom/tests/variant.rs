//! Random phantom variants and labelled pose sets.

use std::path::Path;

use sono_phantom::{
    FORCE_RANGE_N, Phantom, balanced_dataset, expert_demonstrations, label, near_optimum_dataset,
    optimum, q_star,
};

#[test]
fn random_variants_are_valid_deterministic_and_varied() {
    let mut layers = [0usize; 3];
    let mut with_distractors = 0;
    for seed in 0..300 {
        let p = Phantom::random_variant(seed);
        p.validate().unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert_eq!(p, Phantom::random_variant(seed));
        layers[p.gel_layers as usize] += 1;
        with_distractors += usize::from(!p.distractors.is_empty());
        let again = Phantom::from_toml_str(&p.to_toml_string()).expect("variant round-trips");
        assert_eq!(p, again);
    }
    assert!(layers.iter().all(|&n| n > 50), "layer counts {layers:?}");
    assert!(with_distractors > 100);
    assert_ne!(Phantom::random_variant(1), Phantom::random_variant(2));
}

#[test]
fn random_variants_have_a_visible_bladder_and_a_best_force_in_range() {
    for seed in 0..20 {
        let p = Phantom::random_variant(seed);
        let best = optimum(&p);
        assert!(best.q > 0.6, "seed {seed}: best q* {:.3}", best.q);
        assert!((FORCE_RANGE_N.0..=FORCE_RANGE_N.1).contains(&best.force_n));
    }
}

#[test]
fn balanced_dataset_has_equal_label_counts_with_true_labels() {
    let p =
        Phantom::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../phantoms/P1.toml")).unwrap();
    let set = balanced_dataset(&p, 40, (4.0, 22.0), 11).expect("balanced");
    assert_eq!(set.len(), 200);
    for l in 1..=5u8 {
        assert_eq!(set.iter().filter(|s| s.label == l).count(), 40, "label {l}");
    }
    for s in &set {
        assert_eq!(s.q, q_star(&p, s.x_m, s.y_m, s.force_n));
        assert_eq!(s.label, label(s.q));
        assert!((4.0..=22.0).contains(&s.force_n));
    }
    assert_eq!(set, balanced_dataset(&p, 40, (4.0, 22.0), 11).unwrap());
}

#[test]
fn balanced_dataset_works_on_variants_or_says_which_label_is_short() {
    let mut ok = 0;
    for seed in 0..10 {
        let p = Phantom::random_variant(seed);
        match balanced_dataset(&p, 10, FORCE_RANGE_N, seed) {
            Ok(set) => {
                assert_eq!(set.len(), 50);
                ok += 1;
            }
            Err(e) => assert!(e.to_string().contains("label"), "{e}"),
        }
    }
    assert!(ok >= 5, "{ok} of 10 variants balanced");
}

#[test]
fn balanced_dataset_rejects_a_bad_force_range() {
    let p = Phantom::random_variant(0);
    assert!(balanced_dataset(&p, 5, (20.0, 8.0), 0).is_err());
    assert!(balanced_dataset(&p, 5, (f64::NAN, 8.0), 0).is_err());
}

#[test]
fn near_optimum_dataset_keeps_true_poses_above_the_floor_around_the_optimum() {
    let p =
        Phantom::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../phantoms/P1.toml")).unwrap();
    let best = optimum(&p);
    let set = near_optimum_dataset(&p, 100, FORCE_RANGE_N, 0.7, 5).expect("P1 shows well");
    assert_eq!(set.len(), 100);
    for s in &set {
        assert_eq!(s.q, q_star(&p, s.x_m, s.y_m, s.force_n));
        assert!(s.q >= 0.7, "q* {} below the floor", s.q);
        assert_eq!(s.label, label(s.q));
        assert!((FORCE_RANGE_N.0..=FORCE_RANGE_N.1).contains(&s.force_n));
        assert!((s.x_m - best.x_m).abs() < 0.06 && (s.y_m - best.y_m).abs() < 0.06);
    }
    // Not a single point: the set spreads over the top region, on both sides of f*.
    assert!(set.iter().any(|s| s.force_n < best.force_n - 1.0));
    assert!(set.iter().any(|s| s.force_n > best.force_n + 1.0));
    assert_eq!(
        set,
        near_optimum_dataset(&p, 100, FORCE_RANGE_N, 0.7, 5).unwrap()
    );
    // A floor no pose reaches is an error that says so, not a short set.
    let e = near_optimum_dataset(&p, 5, FORCE_RANGE_N, 1.01, 5).unwrap_err();
    assert!(e.to_string().contains("q* >= 1.01"), "{e}");
    assert!(near_optimum_dataset(&p, 5, (20.0, 8.0), 0.7, 5).is_err());
}

#[test]
fn expert_demonstrations_are_good_poses() {
    let p =
        Phantom::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../phantoms/P2.toml")).unwrap();
    let demos = expert_demonstrations(&p, 10, 3);
    assert_eq!(demos.len(), 10);
    assert!(demos.iter().all(|d| d.q >= 0.5 && d.label >= 3));
    assert!(
        demos
            .iter()
            .all(|d| (FORCE_RANGE_N.0..=FORCE_RANGE_N.1).contains(&d.force_n))
    );
}
