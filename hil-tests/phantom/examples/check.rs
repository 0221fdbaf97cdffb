//! Validates phantom files and prints each one's error or "ok": `cargo run --example check FILE...`.

fn main() {
    let mut bad = false;
    for path in std::env::args().skip(1) {
        match sono_phantom::Phantom::load(&path) {
            Ok(p) => println!("{path}: ok ({})", p.name),
            Err(e) => {
                bad = true;
                println!("{e}");
            }
        }
    }
    if bad {
        std::process::exit(1);
    }
}
