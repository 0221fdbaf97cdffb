//! Medians over runs, the JSON object of `sono-hil eval` and its readable table.

use serde_json::{Value, json};

use super::scan::{Metrics, Run, Truth};

/// The median of `v` (mean of the middle two for an even count); `None` when empty.
pub fn median(mut v: Vec<f64>) -> Option<f64> {
    super::quality::median(&mut v)
}

/// The median of each metric over `runs`. `evals_to_q90` counts a scan that never reached
/// q* >= 0.9 as infinitely many evaluations, so its median is `None` when half or more of the
/// scans never got there.
pub fn median_metrics(runs: &[&Metrics]) -> Option<Metrics> {
    if runs.is_empty() {
        return None;
    }
    let m = |f: &dyn Fn(&Metrics) -> f64| median(runs.iter().map(|r| f(r)).collect()).unwrap();
    let e = median(
        runs.iter()
            .map(|r| r.evals_to_q90.unwrap_or(f64::INFINITY))
            .collect(),
    )
    .filter(|v| v.is_finite());
    Some(Metrics {
        evaluations: m(&|r| r.evaluations),
        top_quality: m(&|r| r.top_quality),
        returned_q_true: m(&|r| r.returned_q_true),
        d1: m(&|r| r.d1),
        d5: m(&|r| r.d5),
        d10: m(&|r| r.d10),
        d20: m(&|r| r.d20),
        zncc: m(&|r| r.zncc),
        position_accuracy_pct: m(&|r| r.position_accuracy_pct),
        force_accuracy_pct: m(&|r| r.force_accuracy_pct),
        evals_to_q90: e,
        wall_s: m(&|r| r.wall_s),
    })
}

/// The truth object of the JSON.
pub fn truth_json(truth: &Truth) -> Value {
    json!({
        "x_m": truth.optimum.x_m,
        "y_m": truth.optimum.y_m,
        "force_n": truth.optimum.force_n,
        "q": truth.q,
    })
}

/// The readable table of `sono-hil eval`: one line per run and the median.
pub fn table(runs: &[Run], median: &Metrics) -> String {
    let mut s = String::new();
    s.push_str(
        "  seed  evals   top  ret_q*     d1     d5    d10    d20   zncc   pos%  force%  to0.9  wall_s\n",
    );
    let line = |label: String, m: &Metrics| {
        format!(
            "{label:>6} {:6.0} {:5.3}  {:5.3}  {:5.3}  {:5.3}  {:5.3}  {:5.3}  {:5.3}  {:5.1}  {:6.1}  {:>5}  {:6.2}\n",
            m.evaluations,
            m.top_quality,
            m.returned_q_true,
            m.d1,
            m.d5,
            m.d10,
            m.d20,
            m.zncc,
            m.position_accuracy_pct,
            m.force_accuracy_pct,
            m.evals_to_q90
                .map_or("never".to_string(), |v| format!("{v:.0}")),
            m.wall_s
        )
    };
    for r in runs {
        s.push_str(&line(r.seed.to_string(), &r.metrics));
    }
    s.push_str(&line("median".to_string(), median));
    s
}
