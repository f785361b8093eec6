//! The loop's timing histograms (HdrHistogram, ns, 3 significant digits) and the table
//! the supervisor prints at the end of a live run.

use hdrhistogram::Histogram;
use serde::Serialize;

/// Names, in table order.
pub const NAMES: [&str; 6] = [
    "wake_lateness",
    "period_jitter",
    "sense_to_actuate",
    "state_one_way",
    "controller_compute",
    "disturbance_latency",
];


/// One histogram per measured quantity.
pub struct Timing {
    hists: Vec<Histogram<u64>>,
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Histogram name.
    pub name: &'static str,
    /// Samples.
    pub count: u64,
    /// Min [ns].
    pub min_ns: u64,
    /// p50, p90, p99, p99.9, p99.99, max [ns].
    pub p50_ns: u64,
    /// p90.
    pub p90_ns: u64,
    /// p99.
    pub p99_ns: u64,
    /// p99.9.
    pub p999_ns: u64,
    /// p99.99.
    pub p9999_ns: u64,
    /// Max.
    pub max_ns: u64,
}

/// Index of a histogram.
#[derive(Debug, Clone, Copy)]
pub enum Kind {
    /// Actual wake − deadline.
    WakeLateness = 0,
    /// |wake_k − wake_{k−1} − T|.
    PeriodJitter = 1,
    /// Plant publishes `State_k` → plant holds `Control_k`.
    SenseToActuate = 2,
    /// Plant publishes `State_k` → supervisor receives it.
    StateOneWay = 3,
    /// Controller's compute time.
    ControllerCompute = 4,
    /// Plant publishes `State_k` → plant holds `Disturbance_k`.
    DisturbanceLatency = 5,
}

impl Timing {
    /// Empty histograms covering 1 ns .. 100 s.
    pub fn new() -> Self {
        let h = || Histogram::<u64>::new_with_bounds(1, 100_000_000_000, 3).expect("valid bounds");
        Timing { hists: (0..NAMES.len()).map(|_| h()).collect() }
    }

    /// Records `ns` (clamped into range; 0 is recorded as 1 ns, the resolution).
    #[inline]
    pub fn record(&mut self, kind: Kind, ns: u64) {
        let h = &mut self.hists[kind as usize];
        h.saturating_record(ns.max(1));
    }

    /// Count of one histogram.
    pub fn count(&self, kind: Kind) -> u64 {
        self.hists[kind as usize].len()
    }

    /// p-th percentile of one histogram [ns].
    pub fn percentile(&self, kind: Kind, p: f64) -> u64 {
        self.hists[kind as usize].value_at_percentile(p)
    }

    /// The table rows.
    pub fn rows(&self) -> Vec<Row> {
        NAMES
            .iter()
            .zip(&self.hists)
            .map(|(&name, h)| {
                let p = |q: f64| if h.is_empty() { 0 } else { h.value_at_percentile(q) };
                Row {
                    name,
                    count: h.len(),
                    min_ns: if h.is_empty() { 0 } else { h.min() },
                    p50_ns: p(50.0),
                    p90_ns: p(90.0),
                    p99_ns: p(99.0),
                    p999_ns: p(99.9),
                    p9999_ns: p(99.99),
                    max_ns: if h.is_empty() { 0 } else { h.max() },
                }
            })
            .collect()
    }

    /// Each histogram as bars over log-spaced buckets (1 µs, ×2 each), for the recording.
    pub fn bars(&self) -> Vec<crate::recording::Bars> {
        NAMES
            .iter()
            .zip(&self.hists)
            .map(|(&name, h)| {
                let (mut upper_us, mut counts) = (Vec::new(), Vec::new());
                if !h.is_empty() {
                    for v in h.iter_log(1000, 2.0) {
                        upper_us.push(v.value_iterated_to() as f64 / 1e3);
                        counts.push(v.count_since_last_iteration());
                    }
                }
                crate::recording::Bars { name, upper_us, counts }
            })
            .collect()
    }

    /// Prints the table (µs).
    pub fn print(&self, out: &mut impl std::io::Write) -> std::io::Result<()> {
        writeln!(out, "{:<20} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}  [µs]", "histogram", "count", "min", "p50", "p90", "p99", "p99.9", "p99.99", "max")?;
        let us = |ns: u64| ns as f64 / 1e3;
        for r in self.rows() {
            writeln!(
                out,
                "{:<20} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                r.name, r.count, us(r.min_ns), us(r.p50_ns), us(r.p90_ns), us(r.p99_ns), us(r.p999_ns), us(r.p9999_ns), us(r.max_ns)
            )?;
        }
        Ok(())
    }
}
