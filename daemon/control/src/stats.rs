//! Loop timing statistics in fixed histograms (1 µs bins up to 10 ms), so that recording a tick
//! is a few integer operations and percentiles never need a sort or an allocation.

use sono_ipc_types::{LoopStats, Percentiles};

/// Bins of 1 µs; the last bin holds everything at or above 10 ms.
const BINS: usize = 10_000;

/// A histogram of durations with 1 µs resolution.
#[derive(Clone)]
pub struct Histogram {
    bins: Box<[u32; BINS]>,
    count: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (allocates its bins once, here).
    pub fn new() -> Self {
        Self {
            bins: Box::new([0; BINS]),
            count: 0,
            max_ns: 0,
        }
    }

    /// Records one duration. RT-safe.
    pub fn record(&mut self, ns: u64) {
        let bin = ((ns / 1000) as usize).min(BINS - 1);
        self.bins[bin] = self.bins[bin].saturating_add(1);
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q`-quantile (0..=1), to the upper edge of its 1 µs bin; the exact maximum for q = 1.
    /// Scans the bins: call it every few hundred ticks, not every tick.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        if q >= 1.0 {
            return self.max_ns;
        }
        let rank = ((self.count as f64) * q).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, n) in self.bins.iter().enumerate() {
            seen += u64::from(*n);
            if seen >= rank {
                return ((i as u64 + 1) * 1000).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// Median, p99, max.
    pub fn percentiles(&self) -> Percentiles {
        Percentiles {
            p50_ns: self.quantile_ns(0.5),
            p99_ns: self.quantile_ns(0.99),
            max_ns: self.max_ns,
        }
    }
}

/// Everything the loop measures about itself.
#[derive(Clone, Default)]
pub struct LoopTimer {
    /// Actual wake-up minus the absolute deadline (after the spin, with `spin_us`).
    pub wake: Histogram,
    /// The whole of the tick's work: from wake-up through the SYNC and the bus flush, the
    /// drain of the bus and of the clients' queue, the step, the set-points queued, to the
    /// state handed to the bridge and the fault ring (the end of `run::rt_loop`'s tick; only
    /// the statistics' own bookkeeping after it is left out).
    pub compute: Histogram,
    stats: LoopStats,
    late_run: u64,
    last_wake_ns: Option<u64>,
}

impl LoopTimer {
    /// A timer for a loop of `period_ns`.
    pub fn new(period_ns: u64) -> Self {
        Self {
            stats: LoopStats {
                period_ns,
                ..LoopStats::default()
            },
            ..Self::default()
        }
    }

    /// Records one tick: its deadline, when it woke and when its work was done. Returns whether
    /// the tick was late (done after the next deadline). RT-safe.
    pub fn record(&mut self, deadline_ns: u64, woke_ns: u64, done_ns: u64) -> bool {
        let s = &mut self.stats;
        s.ticks += 1;
        self.wake.record(woke_ns.saturating_sub(deadline_ns));
        self.compute.record(done_ns.saturating_sub(woke_ns));
        if let Some(last) = self.last_wake_ns {
            s.last_period_ns = woke_ns.saturating_sub(last);
            s.worst_period_ns = s.worst_period_ns.max(s.last_period_ns);
        }
        self.last_wake_ns = Some(woke_ns);
        let late = done_ns > deadline_ns + s.period_ns;
        if late {
            s.late_ticks += 1;
            self.late_run += 1;
            s.longest_late_run = s.longest_late_run.max(self.late_run);
        } else {
            self.late_run = 0;
        }
        late
    }

    /// Refreshes the percentiles (a scan of the bins; every few hundred ticks).
    pub fn refresh_percentiles(&mut self) {
        self.stats.wake_latency = self.wake.percentiles();
        self.stats.compute = self.compute.percentiles();
    }

    /// The statistics as published.
    pub fn stats(&self) -> LoopStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_come_from_the_bins_and_max_is_exact() {
        let mut h = Histogram::new();
        for us in 1..=100u64 {
            h.record(us * 1000 - 500);
        }
        assert_eq!(h.quantile_ns(0.5), 50_000);
        assert_eq!(h.quantile_ns(0.99), 99_000);
        assert_eq!(h.quantile_ns(1.0), 99_500);
        h.record(50_000_000);
        assert_eq!(h.percentiles().max_ns, 50_000_000);
    }

    #[test]
    fn late_ticks_and_the_longest_late_run_are_counted() {
        let mut t = LoopTimer::new(1_000_000);
        let mut deadline = 0;
        for late in [false, true, true, true, false, true] {
            let done = deadline + if late { 2_500_000 } else { 100_000 };
            assert_eq!(t.record(deadline, deadline + 10_000, done), late);
            deadline += 1_000_000;
        }
        assert_eq!(t.stats().late_ticks, 4);
        assert_eq!(t.stats().longest_late_run, 3);
        assert_eq!(t.stats().ticks, 6);
    }
}
