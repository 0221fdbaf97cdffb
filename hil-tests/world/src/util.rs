//! Helpers shared by the subcommands: argument parsers, phantom loading, seed mixing and a
//! small deterministic work pool.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use sono_phantom::Phantom;

/// Clap value parser for a finite number (rejects NaN and infinities, which `f64::from_str`
/// accepts).
pub fn finite_f64(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|e| format!("`{s}` is not a number: {e}"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("`{s}` is not a finite number"))
    }
}

/// Clap value parser for a duration in seconds: finite and >= 0 (at most about 30 years).
pub fn seconds(s: &str) -> Result<f64, String> {
    let v = finite_f64(s)?;
    if (0.0..=1e9).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} s: expected a duration of 0 to 1e9 seconds"))
    }
}

/// Clap value parser for a finite, non-negative force in newtons.
pub fn force_n(s: &str) -> Result<f64, String> {
    let v = finite_f64(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("{v} N: expected a contact force >= 0 N"))
    }
}

/// Loads and validates a phantom file; the error names the file and the key. (The phantom
/// error's message already holds its whole chain, so it is flattened into one line.)
pub fn load_phantom(path: &Path) -> anyhow::Result<Phantom> {
    Phantom::load(path).map_err(|e| anyhow::anyhow!("cannot load the phantom: {e}"))
}

/// The process exit: `error: <message: cause: ...>` on stderr and status 1 for an error (clap
/// itself exits 2 for bad arguments).
pub fn exit(result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// A well-mixed 64-bit seed from a base seed, a stream tag and an index (SplitMix64 finaliser),
/// so that every item of a data set gets its own independent seed whatever the thread count.
pub fn mix_seed(seed: u64, stream: u64, index: u64) -> u64 {
    let mut z = seed
        .wrapping_add(stream.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add(index.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        .wrapping_add(0x94D0_49BB_1331_11EB);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `f(i)` for `i in 0..n` on `threads` scoped threads (work taken one item at a time), results
/// in index order: the output does not depend on the thread count or the scheduling. `init`
/// builds one per-thread state (e.g. a renderer with its buffers).
pub fn parallel_map<S, T, I, F>(n: usize, threads: usize, init: I, f: F) -> Vec<T>
where
    T: Send,
    I: Fn() -> S + Sync,
    F: Fn(&mut S, usize) -> T + Sync,
{
    let next = AtomicUsize::new(0);
    let threads = threads.clamp(1, n.max(1));
    let mut parts: Vec<Vec<(usize, T)>> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut state = init();
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= n {
                            break done;
                        }
                        done.push((i, f(&mut state, i)));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().expect("a worker thread panicked"))
            .collect()
    });
    let mut all: Vec<(usize, T)> = parts.drain(..).flatten().collect();
    all.sort_by_key(|(i, _)| *i);
    all.into_iter().map(|(_, t)| t).collect()
}

/// Threads to use when the user did not say: all available cores.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finite_f64_rejects_nan_and_infinity() {
        assert!(finite_f64("NaN").is_err());
        assert!(finite_f64("inf").is_err());
        assert_eq!(finite_f64("1.5"), Ok(1.5));
    }

    #[test]
    fn parallel_map_keeps_index_order_for_any_thread_count() {
        let one = parallel_map(100, 1, || (), |_, i| i * i);
        let four = parallel_map(100, 4, || (), |_, i| i * i);
        assert_eq!(one, four);
        assert_eq!(one[7], 49);
    }

    #[test]
    fn mixed_seeds_differ_by_stream_and_index() {
        assert_ne!(mix_seed(1, 0, 0), mix_seed(1, 0, 1));
        assert_ne!(mix_seed(1, 0, 0), mix_seed(1, 1, 0));
        assert_eq!(mix_seed(3, 2, 1), mix_seed(3, 2, 1));
    }
}
