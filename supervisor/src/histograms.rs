//! The loop's timing histograms (HdrHistogram, ns, 3 significant digits) and the table
//! the supervisor prints at the end of a live run.

use hdrhistogram::Histogram;

/// Names, in table order.
pub const NAMES: [&str; 6] = [
    "wake_lateness",
    "period_jitter",
    "sense_to_actuate",
    "state_one_way",
    "controller_compute",
    "disturbance_latency",
];

/// What each histogram is, for people (legends), in [`NAMES`] order.
pub const LABELS: [&str; 6] =
    ["wake lateness", "period jitter", "sense → actuate", "state one-way", "controller compute", "disturbance latency"];

/// One histogram per measured quantity.
pub struct Timing {
    hists: Vec<Histogram<u64>>,
}

/// One row of the table (the summary's histogram row).
pub type Row = common::summary::HistogramRow;

/// The figures of `h` (all 0 when it is empty).
pub fn row_of(name: &str, h: &Histogram<u64>) -> Row {
    let p = |q: f64| if h.is_empty() { 0 } else { h.value_at_percentile(q) };
    Row {
        name: name.to_owned(),
        count: h.len(),
        min_ns: if h.is_empty() { 0 } else { h.min() },
        p50_ns: p(50.0),
        p90_ns: p(90.0),
        p99_ns: p(99.0),
        p999_ns: p(99.9),
        p9999_ns: p(99.99),
        max_ns: if h.is_empty() { 0 } else { h.max() },
    }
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
    /// Plant publishes `State_k` → controller takes it off the bus.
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

    /// The largest value of one histogram [ns].
    pub fn max(&self, kind: Kind) -> u64 {
        self.hists[kind as usize].max()
    }

    /// p-th percentile of one histogram [ns].
    pub fn percentile(&self, kind: Kind, p: f64) -> u64 {
        self.hists[kind as usize].value_at_percentile(p)
    }

    /// The table rows.
    pub fn rows(&self) -> Vec<Row> {
        NAMES.iter().zip(&self.hists).map(|(&name, h)| row_of(name, h)).collect()
    }

    /// Each non-empty histogram's percentile curve, for the recording's plot.
    pub fn percentiles(&self) -> Vec<Percentiles> {
        self.hists.iter().enumerate().filter(|(_, h)| !h.is_empty()).map(|(i, h)| percentiles(i, h)).collect()
    }

    /// Writes each histogram to `dir/<name>.hgrm` in HdrHistogram's percentile-distribution
    /// text format (values in µs, i.e. an output scaling ratio of 1000), readable by the
    /// HdrHistogram plotter and `HistogramLogProcessor`-style tools.
    pub fn write_hgrm(&self, dir: &std::path::Path) -> std::io::Result<()> {
        std::fs::create_dir_all(dir)?;
        for (&name, h) in NAMES.iter().zip(&self.hists) {
            std::fs::write(dir.join(format!("{name}.hgrm")), percentile_distribution(h, 1000.0))?;
        }
        Ok(())
    }
}

/// Prints the table of `rows`.
pub fn print_rows(rows: &[Row], out: &mut impl std::io::Write) -> std::io::Result<()> {
    writeln!(
        out,
        "{:<20} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}  [µs]",
        "histogram", "count", "min", "p50", "p90", "p99", "p99.9", "p99.99", "max"
    )?;
    let us = |ns: u64| ns as f64 / 1e3;
    for r in rows {
        writeln!(
            out,
            "{:<20} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            r.name,
            r.count,
            us(r.min_ns),
            us(r.p50_ns),
            us(r.p90_ns),
            us(r.p99_ns),
            us(r.p999_ns),
            us(r.p9999_ns),
            us(r.max_ns)
        )?;
    }
    Ok(())
}

/// HdrHistogram's `outputPercentileDistribution` text: value, percentile, total count
/// and 1/(1−percentile), 5 ticks per half distance, then the mean/max/buckets footer.
pub fn percentile_distribution(h: &Histogram<u64>, scale: f64) -> String {
    use std::fmt::Write as _;
    let mut out = String::from("       Value     Percentile TotalCount 1/(1-Percentile)\n\n");
    let mut total = 0u64;
    if !h.is_empty() {
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let q = v.quantile_iterated_to();
            let value = v.value_iterated_to() as f64 / scale;
            if q < 1.0 {
                let _ = writeln!(out, "{value:12.3} {q:2.12} {total:10} {:14.2}", 1.0 / (1.0 - q));
            } else {
                let _ = writeln!(out, "{value:12.3} {q:2.12} {total:10}");
            }
        }
    }
    let sub_buckets = 2u64.pow((2.0 * 10f64.powi(h.sigfig() as i32)).log2().ceil() as u32);
    let _ = writeln!(out, "#[Mean    = {:12.3}, StdDeviation   = {:12.3}]", h.mean() / scale, h.stdev() / scale);
    let _ = writeln!(out, "#[Max     = {:12.3}, Total count    = {:12}]", h.max() as f64 / scale, h.len());
    let _ = writeln!(out, "#[Buckets = {:12}, SubBuckets     = {:12}]", h.buckets(), sub_buckets);
    out
}

/// One histogram's percentile curve, as an HdrHistogram percentile plot draws it:
/// latency against 1/(1 − p), from p = 0 (the min) to the max, which is drawn at
/// 1/(1 − p) = the count (the finest percentile the samples resolve).
#[derive(Debug, Clone, PartialEq)]
pub struct Percentiles {
    /// Which histogram ([`NAMES`], [`LABELS`]).
    pub index: usize,
    /// `(1/(1 − p), value [µs])`, both increasing.
    pub points: Vec<(f64, f64)>,
}

/// The curve of a non-empty `h`: HdrHistogram's quantile iteration (5 steps per halving
/// of 1 − p, as its text format), the max last.
pub fn percentiles(index: usize, h: &Histogram<u64>) -> Percentiles {
    let us = |ns: u64| ns as f64 / 1e3;
    let n = h.len().max(1) as f64;
    let mut points: Vec<(f64, f64)> = h
        .iter_quantiles(5)
        .map(|v| (v.quantile_iterated_to(), us(v.value_iterated_to())))
        .filter(|&(q, _)| q < 1.0 && 1.0 / (1.0 - q) < n)
        .map(|(q, v)| (1.0 / (1.0 - q), v))
        .collect();
    points.push((n, us(h.max())));
    // A value never falls as p grows (the iteration can repeat one at a bucket edge).
    for i in 1..points.len() {
        points[i].1 = points[i].1.max(points[i - 1].1);
    }
    Percentiles { index, points }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The text format's columns are consistent: percentiles and counts never decrease,
    /// the last line is the 100th percentile at the max with the total count.
    #[test]
    fn percentile_distribution_is_well_formed() {
        let mut h = Histogram::<u64>::new_with_bounds(1, 100_000_000_000, 3).unwrap();
        for i in 1..=10_000u64 {
            h.record(i * 1000 + (i % 7) * 13).unwrap();
        }
        let text = percentile_distribution(&h, 1000.0);
        let rows: Vec<Vec<f64>> = text
            .lines()
            .skip(2)
            .take_while(|l| !l.starts_with('#'))
            .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
            .collect();
        assert!(rows.len() > 20);
        for w in rows.windows(2) {
            assert!(w[1][0] >= w[0][0] && w[1][1] >= w[0][1] && w[1][2] >= w[0][2]);
        }
        let last = rows.last().unwrap();
        assert_eq!(last[1], 1.0);
        assert_eq!(last[2], 10_000.0);
        assert!((last[0] - h.max() as f64 / 1000.0).abs() < 1e-3 * last[0]);
        assert!(text.contains("Total count    =        10000"));
    }

    /// The percentile curve of a uniform 1..10 000 µs sample: at 1/(1 − p) = 2, 10,
    /// 100, 1000 it reads p50, p90, p99, p99.9 (within the histogram's 3 digits and the
    /// iteration's step), it never falls, and it ends at the max drawn at the count.
    #[test]
    fn the_percentile_curve_reads_the_percentiles() {
        let mut h = Histogram::<u64>::new_with_bounds(1, 100_000_000_000, 3).unwrap();
        for i in 1..=10_000u64 {
            h.record(i * 1000).unwrap();
        }
        let c = percentiles(0, &h);
        for w in c.points.windows(2) {
            assert!(w[1].0 > w[0].0 && w[1].1 >= w[0].1, "{w:?}");
        }
        assert_eq!(*c.points.last().unwrap(), (10_000.0, h.max() as f64 / 1e3));
        assert_eq!(c.points[0].0, 1.0, "starts at p = 0");
        for (x, p) in [(2.0, 50.0), (10.0, 90.0), (100.0, 99.0), (1000.0, 99.9)] {
            // The first point at or past x.
            let &(at, v) = c.points.iter().find(|(px, _)| *px >= x * (1.0 - 1e-9)).unwrap();
            let want = h.value_at_percentile(p) as f64 / 1e3;
            assert!((at / x - 1.0).abs() < 0.15, "a point near 1/(1 − p) = {x}: {at}");
            assert!((v / want - 1.0).abs() < 0.02, "at {x}: {v} µs, p{p} = {want} µs");
        }
    }
}
