//! Writes the simulated rig's expert demonstrations, `config/demos.csv`, deterministically:
//!
//! ```text
//! CARGO_TARGET_DIR=/work/target-planner cargo run --release -p sono-planner --example make_demos > config/demos.csv
//! ```
//!
//! The "expert" has scanned five other patients: phantom variants
//! (`sono_phantom::Phantom::random_variant`) with seeds from 7001 up, never the test phantoms
//! P0, P1, P2 (hand-written TOML files). Like a sonographer who places the scan region over the
//! bladder, only variants whose optimum lies in the central 0.04..0.11 m of the region are
//! taken. Two demonstrations per subject (`sono_phantom::expert_demonstrations`: good poses
//! around each optimum, q* >= 0.5), the quality being the true q* of the pose.

use sono_phantom::{Phantom, expert_demonstrations, optimum};

const SUBJECTS: usize = 5;
const PER_SUBJECT: usize = 2;
const FIRST_SEED: u64 = 7001;

fn main() {
    // Optional overrides for experiments: make_demos [SUBJECTS [PER_SUBJECT]].
    let arg = |i: usize, default: usize| {
        std::env::args()
            .nth(i)
            .map(|a| a.parse().expect("a count"))
            .unwrap_or(default)
    };
    let (subjects, per_subject) = (arg(1, SUBJECTS), arg(2, PER_SUBJECT));
    println!(
        "# Expert demonstrations for the simulated rig: {subjects} subjects x {per_subject} poses."
    );
    println!(
        "# Generated, do not edit: CARGO_TARGET_DIR=/work/target-planner cargo run --release \\"
    );
    println!("#   -p sono-planner --example make_demos > config/demos.csv");
    println!("# Subjects are sono-phantom random variants (seed in the label), never P0/P1/P2.");
    println!("{}", sono_bo::prior::DEMONSTRATIONS_HEADER);
    let mut seed = FIRST_SEED;
    let mut taken = 0;
    while taken < subjects {
        let phantom = Phantom::random_variant(seed);
        let best = optimum(&phantom);
        let central = |v: f64| (0.04..=0.11).contains(&v);
        if central(best.x_m) && central(best.y_m) && best.q >= 0.8 {
            for d in expert_demonstrations(&phantom, per_subject, seed) {
                println!(
                    "{:.4},{:.4},{:.2},{:.3},variant-{seed}",
                    d.x_m, d.y_m, d.force_n, d.q
                );
            }
            taken += 1;
        }
        seed += 1;
    }
}
