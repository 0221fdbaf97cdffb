//! The ground truth's required properties, checked on each shipped phantom (P0, P1, P2).

use std::path::Path;

use sono_phantom::{
    FORCE_RANGE_N, Phantom, breakdown, local_maximum, optimum, optimum_at_force, q_star, truth_map,
};

fn shipped(name: &str) -> Phantom {
    Phantom::load(Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../phantoms/{name}.toml")))
        .expect("shipped phantom loads")
}

const PHANTOMS: [(&str, f64); 3] = [("P0", 14.0), ("P1", 16.0), ("P2", 18.0)];

#[test]
fn best_force_is_the_papers_for_each_phantom() {
    for (name, f_star) in PHANTOMS {
        let best = optimum(&shipped(name));
        assert!(
            (best.force_n - f_star).abs() <= 0.5,
            "{name}: best force {:.2} N, paper {f_star} N",
            best.force_n
        );
        assert!(best.q > 0.9, "{name}: best q* {:.3}", best.q);
    }
}

#[test]
fn high_quality_region_covers_three_to_fifteen_percent_of_the_region_at_best_force() {
    for (name, _) in PHANTOMS {
        let p = shipped(name);
        let map = truth_map(&p, optimum(&p).force_n, 31);
        let area = map.fraction_above(0.8);
        assert!(
            (0.03..=0.15).contains(&area),
            "{name}: q* > 0.8 covers {:.1} % of A",
            100.0 * area
        );
    }
}

#[test]
fn four_newtons_below_best_force_the_best_quality_drops_by_a_fifth_or_more() {
    for (name, _) in PHANTOMS {
        let p = shipped(name);
        let best = optimum(&p);
        let low = optimum_at_force(&p, best.force_n - 4.0);
        let grid_low = truth_map(&p, best.force_n - 4.0, 31).max().0;
        assert!(
            low.q <= 0.8 * best.q,
            "{name}: best q* at f* - 4 N is {:.3}, at f* {:.3}",
            low.q,
            best.q
        );
        assert!(grid_low <= low.q + 1e-9);
    }
}

#[test]
fn cyst_distractor_gives_a_local_maximum_well_below_the_global_one() {
    for (name, _) in PHANTOMS {
        let p = shipped(name);
        let best = optimum(&p);
        let d = p
            .distractors
            .iter()
            .find(|d| !d.shadowing)
            .expect("a cyst distractor");
        let local = local_maximum(&p, d.center_m[0] + 0.01, d.center_m[1] - 0.01, best.force_n);
        let dist =
            ((local.x_m - d.center_m[0]).powi(2) + (local.y_m - d.center_m[1]).powi(2)).sqrt();
        assert!(
            dist < 0.005,
            "{name}: climb ended {dist} m from the distractor"
        );
        assert!(
            local.q > 0.15 && local.q < 0.5 * best.q,
            "{name}: distractor maximum {:.3}, global {:.3}",
            local.q,
            best.q
        );
        // It is a strict local maximum on the metrics grid too.
        let map = truth_map(&p, best.force_n, 31);
        let ix = (d.center_m[0] / p.region_m[0] * 30.0).round() as usize;
        let iy = (d.center_m[1] / p.region_m[1] * 30.0).round() as usize;
        let centre = map.at(ix, iy);
        for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
            let n = map.at((ix as i64 + dx) as usize, (iy as i64 + dy) as usize);
            assert!(n < centre, "{name}: grid neighbour {n:.3} >= {centre:.3}");
        }
    }
}

#[test]
fn optimum_moves_with_the_bladder() {
    for (name, _) in PHANTOMS {
        let p = shipped(name);
        let before = optimum(&p);
        let mut moved = p.clone();
        moved.bladder.center_m[0] -= 0.025;
        moved.bladder.center_m[1] += 0.015;
        moved.validate().expect("moved phantom is valid");
        let after = optimum(&moved);
        let (dx, dy) = (after.x_m - before.x_m, after.y_m - before.y_m);
        assert!(
            (dx + 0.025).abs() < 0.004 && (dy - 0.015).abs() < 0.004,
            "{name}: optimum moved by ({dx:.4}, {dy:.4}) m, bladder by (-0.025, 0.015)"
        );
        assert!((after.force_n - before.force_n).abs() < 1.0);
    }
}

#[test]
fn low_force_loses_contact_and_high_force_deforms() {
    for (name, _) in PHANTOMS {
        let p = shipped(name);
        let best = optimum(&p);
        assert!(truth_map(&p, 3.0, 31).max().0 < 0.05, "{name}: q* at 3 N");
        let b = breakdown(&p, best.x_m, best.y_m, 30.0);
        assert!(
            b.deformation < 0.5,
            "{name}: deformation factor at 30 N {:.3}",
            b.deformation
        );
        assert!(optimum_at_force(&p, 24.0).q < best.q);
    }
}

#[test]
fn quality_is_in_unit_interval_and_zero_for_non_finite_input() {
    let p = shipped("P1");
    for i in 0..2000 {
        let t = i as f64 / 2000.0;
        let q = q_star(
            &p,
            -0.05 + 0.25 * t,
            0.15 * (17.0 * t).fract(),
            30.0 * (7.0 * t).fract(),
        );
        assert!((0.0..=1.0).contains(&q), "q* = {q}");
    }
    assert_eq!(q_star(&p, f64::NAN, 0.07, 16.0), 0.0);
    assert_eq!(q_star(&p, 0.08, 0.07, f64::INFINITY), 0.0);
}

#[test]
fn truth_map_spans_the_region_row_major_by_y() {
    let p = shipped("P0");
    let map = truth_map(&p, 14.0, 31);
    assert_eq!(map.q.len(), 31 * 31);
    assert_eq!(map.x_m[0], 0.0);
    assert!((map.x_m[30] - 0.15).abs() < 1e-12 && (map.y_m[30] - 0.15).abs() < 1e-12);
    assert_eq!(map.at(7, 12), q_star(&p, map.x_m[7], map.y_m[12], 14.0));
}

#[test]
fn optimum_stays_inside_the_search_space() {
    let best = optimum(&shipped("P2"));
    assert!((FORCE_RANGE_N.0..=FORCE_RANGE_N.1).contains(&best.force_n));
    assert!((0.0..=0.15).contains(&best.x_m) && (0.0..=0.15).contains(&best.y_m));
}
