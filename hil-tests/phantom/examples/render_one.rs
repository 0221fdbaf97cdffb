//! Renders one frame to a PNG and prints its q*:
//! `cargo run -p sono-phantom --release --example render_one -- PHANTOM.toml|variant:SEED X Y FORCE SEED OUT.png`
//! (X, Y in metres; `best` for X picks the phantom's optimum pose and force).

use sono_phantom::{Phantom, Pose, RenderConfig, breakdown, optimum, render};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 6 && !(args.len() >= 4 && args[1] == "best") {
        eprintln!(
            "usage: render_one PHANTOM.toml|variant:SEED X Y FORCE SEED OUT.png | PHANTOM best SEED OUT.png"
        );
        std::process::exit(2);
    }
    let p = match args[0].strip_prefix("variant:") {
        Some(seed) => Phantom::random_variant(seed.parse().expect("variant seed")),
        None => Phantom::load(&args[0]).unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(1)
        }),
    };
    let num = |s: &str| -> f64 { s.parse().expect("a number") };
    let (x, y, f, seed, out) = if args[1] == "best" {
        let b = optimum(&p);
        (b.x_m, b.y_m, b.force_n, num(&args[2]) as u64, &args[3])
    } else {
        (
            num(&args[1]),
            num(&args[2]),
            num(&args[3]),
            num(&args[4]) as u64,
            &args[5],
        )
    };
    let frame = render(&p, Pose::new(x, y), f, &RenderConfig::default(), seed);
    frame.save_png(out).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    });
    println!(
        "{}: ({x:.4}, {y:.4}) m, {f:.2} N: {:?}",
        p.name,
        breakdown(&p, x, y, f)
    );
}
