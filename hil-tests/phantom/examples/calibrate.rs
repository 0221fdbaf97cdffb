//! Prints the ground-truth properties of the shipped phantoms (best force, area above 0.8,
//! ratio at f* - 4 N, distractor local maxima): the numbers the truth tests check.
//!
//! `cargo run -p sono-phantom --release --example calibrate [PHANTOM.toml ...]`;
//! `... --example calibrate variants N` summarises the first N random variants instead.

use sono_phantom::{Phantom, local_maximum, optimum, optimum_at_force, truth_map};

fn main() {
    let mut paths: Vec<String> = std::env::args().skip(1).collect();
    if paths.first().map(String::as_str) == Some("variants") {
        let n: u64 = paths.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
        for seed in 0..n {
            let p = Phantom::random_variant(seed);
            let best = optimum(&p);
            let map = truth_map(&p, best.force_n, 31);
            println!(
                "{}: layers {}, depth {:.3} m, f* = {:.2} N, q* = {:.3}, area q*>0.8 = {:.1} %, \
                 {} distractor(s)",
                p.name,
                p.gel_layers,
                p.bladder.depth_m,
                best.force_n,
                best.q,
                100.0 * map.fraction_above(0.8),
                p.distractors.len()
            );
        }
        return;
    }
    if paths.is_empty() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../phantoms");
        paths = ["P0", "P1", "P2"]
            .iter()
            .map(|n| format!("{dir}/{n}.toml"))
            .collect();
    }
    for path in paths {
        let p = match Phantom::load(&path) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        };
        let best = optimum(&p);
        let map = truth_map(&p, best.force_n, 31);
        let low = optimum_at_force(&p, best.force_n - 4.0);
        let high = optimum_at_force(&p, (best.force_n + 4.0).min(25.0));
        println!(
            "{}: f* = {:.2} N at ({:.4}, {:.4}) m, q* = {:.3}; area q*>0.8 = {:.1} %; \
             best at f*-4 = {:.3} (ratio {:.3}); best at f*+4 = {:.3}",
            p.name,
            best.force_n,
            best.x_m,
            best.y_m,
            best.q,
            100.0 * map.fraction_above(0.8),
            low.q,
            low.q / best.q,
            high.q
        );
        for (i, d) in p.distractors.iter().enumerate() {
            let m = local_maximum(&p, d.center_m[0], d.center_m[1], best.force_n);
            println!(
                "  distractor {i}: local max q* = {:.3} at ({:.4}, {:.4}) (ratio {:.2})",
                m.q,
                m.x_m,
                m.y_m,
                m.q / best.q
            );
        }
        if std::env::var_os("MAP").is_some() {
            // The 31 x 31 map at f*, y up: ' ' < 0.1 <= '.' < 0.3 <= ':' < 0.5 <= 'o' < 0.8 <= '#'.
            for iy in (0..map.n).rev() {
                let row: String = (0..map.n)
                    .map(|ix| match map.at(ix, iy) {
                        q if q >= 0.8 => '#',
                        q if q >= 0.5 => 'o',
                        q if q >= 0.3 => ':',
                        q if q >= 0.1 => '.',
                        _ => ' ',
                    })
                    .collect();
                println!("  |{row}|");
            }
        }
        for f in [4.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0] {
            let o = optimum_at_force(&p, f);
            print!("  {f}N:{:.3}", o.q);
        }
        println!();
    }
}
