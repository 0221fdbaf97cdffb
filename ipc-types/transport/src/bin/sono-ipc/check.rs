//! `sono-ipc check TOPIC`: the Rust verdict (`validate`) on messages given as hex bytes, one a
//! line on stdin: `ok` or the error, one a line on stdout. Peers in other languages hold their
//! own checks to these (`clients/python/sono_rig/checks.py`, in `hil-tests/e2e`).

use std::io::BufRead;

use sono_ipc::types::{
    ControlCommand, PlainData, ProbeTarget, QualityScore, ScanCommand, TargetLimits,
    ValidationError,
};

/// Which messages, and the limits a target is checked against.
#[derive(clap::Args)]
pub struct Args {
    /// `target`, `command` (also `estop`), `scan/command` or `quality`.
    topic: String,
    /// The target envelope: x min, x max, y min, y max, force min, force max, max speed (the
    /// shipped config's `[safety]` by default).
    #[arg(long, value_delimiter = ',', num_args = 7, default_values_t = [0.0, 0.15, 0.0, 0.15, 8.0, 20.0, 0.1])]
    limits: Vec<f64>,
}

fn decode<T: PlainData>(line: &str) -> Result<T, String> {
    let bytes: Result<Vec<u8>, _> = (0..line.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(line.get(i..i + 2).unwrap_or("x"), 16))
        .collect();
    let bytes = bytes.map_err(|e| format!("not hex: {e}"))?;
    if bytes.len() != size_of::<T>() {
        return Err(format!(
            "{} bytes, a message is {}",
            bytes.len(),
            size_of::<T>()
        ));
    }
    // SAFETY: `T: PlainData`: any initialized bytes of its size are a valid `T`; the read is
    // unaligned-safe.
    Ok(unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

/// One line of hex in, the verdict out (`Err`: the line is not a message).
type Check<'a> = Box<dyn Fn(&str) -> Result<String, String> + 'a>;

fn verdict(r: Result<(), ValidationError>) -> String {
    r.map_or_else(|e| e.to_string(), |()| "ok".to_owned())
}

/// Reads stdin to its end.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let l = &args.limits;
    let limits = TargetLimits {
        x_m: [l[0], l[1]],
        y_m: [l[2], l[3]],
        force_n: [l[4], l[5]],
        max_speed_m_s: l[6],
    };
    let check: Check<'_> = match args.topic.as_str() {
        "target" => Box::new(|s| Ok(verdict(decode::<ProbeTarget>(s)?.validate(&limits)))),
        "command" | "estop" => Box::new(|s| {
            Ok(verdict(
                decode::<ControlCommand>(s)?.validate(&limits).map(|_| ()),
            ))
        }),
        "scan/command" => {
            Box::new(|s| Ok(verdict(decode::<ScanCommand>(s)?.validate().map(|_| ()))))
        }
        "quality" => Box::new(|s| Ok(verdict(decode::<QualityScore>(s)?.validate()))),
        other => anyhow::bail!(
            "topic {other:?}: expected target, command, estop, scan/command or quality"
        ),
    };
    for (n, line) in std::io::stdin().lock().lines().enumerate() {
        let line = line?;
        match check(line.trim()) {
            Ok(v) => println!("{v}"),
            Err(e) => anyhow::bail!("stdin line {}: {e}", n + 1),
        }
    }
    Ok(())
}
