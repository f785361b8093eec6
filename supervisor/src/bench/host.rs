//! The machine's own floor, measured in the same invocation as the loop: how often and
//! for how long a spinning thread is not run (host stalls: a virtual machine's vCPU
//! descheduled, interrupts, other load), and `cyclictest` at the loop's rate where it is
//! installed (Debian `rt-tests`).

use hdrhistogram::Histogram;
use serde::Serialize;

use common::os::clock::now_ns;

/// Gaps shorter than this are the spinning loop itself, not a stall [ns].
pub const STALL_THRESHOLD_NS: u64 = 10_000;

/// The host-stall profile of one spinning thread.
#[derive(Debug, Clone, Serialize)]
pub struct StallProfile {
    /// How long the thread spun [s].
    pub seconds: f64,
    /// Gaps ≥ 10 µs.
    pub stalls: u64,
    /// Gaps ≥ 100 µs.
    pub stalls_over_100us: u64,
    /// Gaps ≥ 1 ms.
    pub stalls_over_1ms: u64,
    /// Gaps ≥ 10 ms.
    pub stalls_over_10ms: u64,
    /// Share of the time the thread was not run (sum of gaps ≥ 10 µs / duration).
    pub stalled_fraction: f64,
    /// Longest gap [µs].
    pub max_gap_us: f64,
    /// p50 / p99 of the gaps ≥ 10 µs [µs].
    pub gap_p50_us: f64,
    /// p99 of the gaps.
    pub gap_p99_us: f64,
}

impl StallProfile {
    /// Stalls per second longer than `ns` (estimated from the histogram).
    pub fn rate_over(&self, h: &Histogram<u64>, ns: u64) -> f64 {
        at_or_above(h, ns) as f64 / self.seconds
    }
}

/// Gaps of at least `ns` in `h`.
fn at_or_above(h: &Histogram<u64>, ns: u64) -> u64 {
    h.iter_recorded().filter(|v| v.value_iterated_to() >= ns).map(|v| v.count_at_value()).sum()
}

/// Spins for `seconds` reading the monotonic clock and records every gap ≥ 10 µs.
pub fn stall_profile(seconds: f64) -> (StallProfile, Histogram<u64>) {
    let mut h = super::histogram();
    let start = now_ns();
    let end = start + (seconds * 1e9) as u64;
    let mut last = start;
    let mut stalled = 0u64;
    loop {
        let now = now_ns();
        let gap = now - last;
        if gap >= STALL_THRESHOLD_NS {
            h.saturating_record(gap);
            stalled += gap;
        }
        last = now;
        if now >= end {
            break;
        }
    }
    let count = |ns: u64| at_or_above(&h, ns);
    let r = crate::histograms::row_of("stalls", &h);
    let us = |ns: u64| ns as f64 / 1e3;
    let profile = StallProfile {
        seconds,
        stalls: h.len(),
        stalls_over_100us: count(100_000),
        stalls_over_1ms: count(1_000_000),
        stalls_over_10ms: count(10_000_000),
        stalled_fraction: stalled as f64 / (seconds * 1e9),
        max_gap_us: us(r.max_ns),
        gap_p50_us: us(r.p50_ns),
        gap_p99_us: us(r.p99_ns),
    };
    (profile, h)
}

/// cyclictest's wake-up latency at one rate.
#[derive(Debug, Clone, Serialize)]
pub struct Cyclictest {
    /// Interval [µs].
    pub interval_us: u64,
    /// The command line run.
    pub command: String,
    /// Samples.
    pub count: u64,
    /// p50 / p99 / max [µs] (cyclictest's resolution is 1 µs).
    pub p50_us: f64,
    /// p99.
    pub p99_us: f64,
    /// Max.
    pub max_us: f64,
    /// Wake-ups later than the loop's budget at this rate (0.8 T), overflows of the
    /// 10 ms histogram included, per wake-up: how often the host kept a *sleeping*
    /// thread from running for longer than a control may take. The spinning stall probe
    /// never halts its vCPU, so it cannot see the late exits from halt an event-driven
    /// loop meets every period.
    pub late_over_budget_per_tick: f64,
}

/// Runs cyclictest at `rate` Hz for `seconds` (one thread, SCHED_FIFO 80 if allowed,
/// mlockall, histogram up to 10 ms); `None` if it is not installed.
///
/// `on_cpu`: bind cyclictest's thread to that CPU (`-a`), where the bench keeps a
/// `--keep-awake` spinner for the floor of the loop's kept-awake runs.
pub fn cyclictest(
    rate: f64,
    seconds: f64,
    rt: bool,
    budget_us: u64,
    on_cpu: Option<usize>,
) -> Option<Result<Cyclictest, String>> {
    let exe = ["/usr/bin/cyclictest", "/usr/sbin/cyclictest"].into_iter().find(|p| std::path::Path::new(p).exists())?;
    let interval = (1e6 / rate).round().max(1.0) as u64;
    let loops = (seconds * rate).round().max(1.0) as u64;
    let mut args = vec![
        "-q".to_string(),
        "-t1".into(),
        "-m".into(),
        format!("-i{interval}"),
        format!("-l{loops}"),
        "-h10000".into(),
    ];
    if rt {
        args.push("-p80".into());
    }
    if let Some(cpu) = on_cpu {
        args.push(format!("-a{cpu}"));
    }
    let command = format!("cyclictest {}", args.join(" "));
    let out = match std::process::Command::new(exe).args(&args).output() {
        Ok(o) => o,
        Err(e) => return Some(Err(format!("{command}: {e}"))),
    };
    if !out.status.success() {
        return Some(Err(format!("{command}: {}", String::from_utf8_lossy(&out.stderr).trim())));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let h = parse_histogram(&text, budget_us);
    Some(Ok(Cyclictest {
        interval_us: interval,
        command,
        count: h.count,
        p50_us: h.p50_us,
        p99_us: h.p99_us,
        max_us: h.max_us,
        late_over_budget_per_tick: super::ratio(h.over_budget as f64, (h.count + h.overflows) as f64),
    }))
}

/// `cpu` kept from idling as `--keep-awake` keeps the loop's: a spinner at `SCHED_IDLE`
/// bound there (it inherits the binding; this thread gets its own mask back at once).
pub fn keep_awake_on(cpu: usize) -> Option<common::os::rt::KeepAwake> {
    let _bound = common::os::rt::PinnedThread::to(cpu)?;
    common::os::rt::KeepAwake::start()
}

/// What `cyclictest -q -h<N>` printed, read.
#[derive(Debug, Clone, Copy, PartialEq)]
struct CyclictestHistogram {
    /// Samples inside the histogram.
    count: u64,
    /// Samples beyond it (`# Histogram Overflows`).
    overflows: u64,
    /// Samples above `budget_us` (overflows included).
    over_budget: u64,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
}

/// Histogram lines are "<µs> <count>" (one count column per thread; we run one);
/// `# Histogram Overflows: N` counts samples beyond the last bucket, `# Max Latencies: M`
/// is the largest.
fn parse_histogram(text: &str, budget_us: u64) -> CyclictestHistogram {
    let mut buckets: Vec<(u64, u64)> = Vec::new();
    let (mut max_us, mut overflows) = (0.0, 0);
    let first_number = |rest: &str| rest.split_whitespace().next().and_then(|v| v.parse::<u64>().ok());
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() == 2 && !line.starts_with('#') {
            if let (Ok(us), Ok(c)) = (f[0].parse::<u64>(), f[1].parse::<u64>()) {
                if c > 0 {
                    buckets.push((us, c));
                }
            }
        }
        if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max_us = first_number(rest).unwrap_or(0) as f64;
        }
        if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            overflows = first_number(rest).unwrap_or(0);
        }
    }
    let count: u64 = buckets.iter().map(|b| b.1).sum();
    let over_budget = buckets.iter().filter(|b| b.0 > budget_us).map(|b| b.1).sum::<u64>() + overflows;
    let pct = |q: f64| {
        let target = (q * count as f64).ceil() as u64;
        let mut seen = 0;
        for &(us, c) in &buckets {
            seen += c;
            if seen >= target {
                return us as f64;
            }
        }
        max_us
    };
    CyclictestHistogram { count, overflows, over_budget, p50_us: pct(0.5), p99_us: pct(0.99), max_us }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shape of `cyclictest -q -t1 -h10000` output: buckets, then the summary lines.
    #[test]
    fn cyclictest_histogram_counts_what_is_later_than_the_budget() {
        let text = "# /dev/cpu_dma_latency set to 0us\n\
                    000000 000000\n000020 000090\n000021 000005\n000799 000001\n000800 000001\n\
                    000801 000002\n009999 000000\n\
                    # Total: 000000099\n# Min Latencies: 00020\n# Avg Latencies: 00030\n\
                    # Max Latencies: 12000\n# Histogram Overflows: 00003\n# Histogram Overflow at cycle number:\n";
        let h = parse_histogram(text, 800);
        assert_eq!((h.count, h.overflows), (99, 3));
        assert_eq!(h.over_budget, 2 + 3, "801 µs twice and the three beyond 10 ms; 800 is within");
        assert_eq!((h.p50_us, h.p99_us, h.max_us), (20.0, 801.0, 12000.0));
        assert_eq!(parse_histogram("", 800).count, 0);
    }
}
