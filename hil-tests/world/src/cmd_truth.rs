//! `sono-hil truth`: a phantom's optimum and its ground-truth map, the reference the metrics
//! compare a scan against (DESIGN "Metrics": q* on a uniform 31 x 31 grid at the best force).

use std::path::PathBuf;

use serde_json::json;
use sono_phantom::{Grid, optimum, truth_map};

use crate::util::load_phantom;

/// Points per axis of the ground-truth map.
pub const MAP_N: usize = 31;

/// How the map is laid out, shown by `sono-hil truth --help`.
const MAP_HELP: &str = "\
The map is q*(x, y, f*) on a uniform 31 x 31 grid over the phantom's region, corners included:
map[iy][ix] is the value at x = ix * region_x / 30, y = iy * region_y / 30 (region coordinates,
metres). So the JSON `map` is an array of 31 rows, one per y from 0 upward, each of 31 values
for x from 0 upward. The optimum comes from a finer search (grid, then compass search), so it is
off the grid in general: the map's largest value is at most `q`, and close to it.";

/// Arguments of `sono-hil truth`.
#[derive(Debug, clap::Args)]
#[command(after_help = MAP_HELP)]
pub struct Args {
    /// Phantom file (TOML, see the sono-phantom crate; e.g. hil-tests/phantoms/P1.toml).
    #[arg(long)]
    pub phantom: PathBuf,
    /// Print one JSON object {"x_m", "y_m", "force_n", "q", "map"} instead of a summary.
    #[arg(long)]
    pub json: bool,
    /// Also give q* at this pose (region x and y in metres, force in newtons): the JSON gains
    /// `"at": {"x_m", "y_m", "force_n", "q"}`.
    #[arg(long, num_args = 3, value_names = ["X_M", "Y_M", "FORCE_N"], allow_negative_numbers = true)]
    pub at: Option<Vec<f64>>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let phantom = load_phantom(&args.phantom)?;
    let best = optimum(&phantom);
    let grid = truth_map(&phantom, best.force_n, MAP_N);
    let at = args.at.as_ref().map(|p| {
        (
            p[0],
            p[1],
            p[2],
            sono_phantom::q_star(&phantom, p[0], p[1], p[2]),
        )
    });
    if let Some((x, y, f, _)) = at
        && !(x.is_finite() && y.is_finite() && f.is_finite())
    {
        anyhow::bail!("--at {x} {y} {f}: expected finite numbers");
    }
    if args.json {
        let mut out = json!({
            "x_m": best.x_m,
            "y_m": best.y_m,
            "force_n": best.force_n,
            "q": best.q,
            "map": rows(&grid),
        });
        if let Some((x, y, f, q)) = at {
            out["at"] = json!({ "x_m": x, "y_m": y, "force_n": f, "q": q });
        }
        println!("{out}");
    } else {
        if let Some((x, y, f, q)) = at {
            println!("at x = {x:.4} m, y = {y:.4} m, force = {f:.2} N: q* = {q:.4}");
        }
        let (grid_max, ix, iy) = grid.max();
        println!("phantom {} ({})", phantom.name, args.phantom.display());
        println!(
            "optimum: x = {:.4} m, y = {:.4} m, force = {:.2} N, q* = {:.4}",
            best.x_m, best.y_m, best.force_n, best.q
        );
        println!(
            "map {MAP_N} x {MAP_N} at {:.2} N: max {:.4} at x = {:.4} m, y = {:.4} m; \
             q* > 0.8 on {:.1} % of the region",
            grid.force_n,
            grid_max,
            grid.x_m[ix],
            grid.y_m[iy],
            100.0 * grid.fraction_above(0.8)
        );
        println!(
            "map (rows: y from the top = max y down to 0; columns: x from 0; ' .:-=+*#%@' = q* 0..1):"
        );
        print!("{}", ascii_map(&grid));
    }
    Ok(())
}

/// The map as rows by y, each a row of values by x.
fn rows(grid: &Grid) -> Vec<Vec<f64>> {
    (0..grid.n)
        .map(|iy| (0..grid.n).map(|ix| grid.at(ix, iy)).collect())
        .collect()
}

/// A character heat map, largest y on top so that it reads like a plan view.
fn ascii_map(grid: &Grid) -> String {
    const RAMP: &[u8] = b" .:-=+*#%@";
    let mut s = String::new();
    for iy in (0..grid.n).rev() {
        s.push_str("  |");
        for ix in 0..grid.n {
            let q = grid.at(ix, iy).clamp(0.0, 1.0);
            let k = ((q * (RAMP.len() - 1) as f64).round() as usize).min(RAMP.len() - 1);
            s.push(RAMP[k] as char);
        }
        s.push_str("|\n");
    }
    s
}
