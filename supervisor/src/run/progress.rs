//! `--progress SECONDS`: one line per interval of a long live run, so a soak (or any
//! long experiment) shows how misses, memory and the recording evolve, not only totals.
//!
//! The interval arithmetic is pure ([`Progress::due`] takes the time and the plant's
//! cumulative counters and returns the interval's figures); reading RSS and file sizes
//! is left to the caller.

use common::msg::State;

/// The plant's cumulative counters at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Ticks published (the newest tick + 1).
    pub ticks: u64,
    /// Control misses.
    pub misses: u64,
    /// Disturbance misses.
    pub disturbance_misses: u64,
    /// Ticks started more than a period late.
    pub overruns: u64,
}

impl Counts {
    /// The counters a state carries.
    pub fn of(st: &State) -> Counts {
        Counts {
            ticks: st.tick + 1,
            misses: st.misses,
            disturbance_misses: st.disturbance_misses,
            overruns: st.overruns,
        }
    }

    fn minus(self, o: Counts) -> Counts {
        Counts {
            ticks: self.ticks.saturating_sub(o.ticks),
            misses: self.misses.saturating_sub(o.misses),
            disturbance_misses: self.disturbance_misses.saturating_sub(o.disturbance_misses),
            overruns: self.overruns.saturating_sub(o.overruns),
        }
    }
}

/// One interval's figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// Since the run started [s].
    pub elapsed_s: f64,
    /// The counters now.
    pub total: Counts,
    /// What this interval added.
    pub delta: Counts,
}

/// Memory and file sizes at the end of an interval (`None`: not readable).
#[derive(Debug, Clone, Copy, Default)]
pub struct Sizes {
    /// Resident set size of the supervisor [KiB].
    pub supervisor_kib: Option<u64>,
    /// Of the plant.
    pub plant_kib: Option<u64>,
    /// Of the controller.
    pub controller_kib: Option<u64>,
    /// The recording so far [bytes].
    pub recording_bytes: Option<u64>,
}

/// When the next line is due and what the last one counted.
#[derive(Debug, Clone)]
pub struct Progress {
    every_ns: u64,
    started_ns: u64,
    next_ns: u64,
    last: Counts,
}

impl Progress {
    /// A line every `every_ns` from `started_ns` on.
    pub fn new(every_ns: u64, started_ns: u64) -> Progress {
        Progress { every_ns, started_ns, next_ns: started_ns.saturating_add(every_ns), last: Counts::default() }
    }

    /// The interval that ended, if one is due at `now_ns`. Late calls do not drift: the
    /// next line is due one interval after this one was.
    pub fn due(&mut self, now_ns: u64, total: Counts) -> Option<Interval> {
        if now_ns < self.next_ns {
            return None;
        }
        while self.next_ns <= now_ns {
            self.next_ns = self.next_ns.saturating_add(self.every_ns);
        }
        let delta = total.minus(self.last);
        self.last = total;
        Some(Interval { elapsed_s: (now_ns - self.started_ns) as f64 / 1e9, total, delta })
    }
}

/// Percentage of `part` in `whole` (0 for an empty interval).
fn pct(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        100.0 * part as f64 / whole as f64
    }
}

/// The line, `key=value` pairs (counts are of this interval unless named `total_`), so a
/// script can pick fields by name.
pub fn line(i: &Interval, s: &Sizes) -> String {
    let opt = |v: Option<u64>| v.map_or_else(|| "-".to_owned(), |v| v.to_string());
    format!(
        "progress elapsed_s={:.1} total_ticks={} ticks={} misses={} miss_pct={:.3} disturbance_misses={} \
         disturbance_miss_pct={:.3} overruns={} rss_kib_supervisor={} rss_kib_plant={} rss_kib_controller={} \
         recording_bytes={}",
        i.elapsed_s,
        i.total.ticks,
        i.delta.ticks,
        i.delta.misses,
        pct(i.delta.misses, i.delta.ticks),
        i.delta.disturbance_misses,
        pct(i.delta.disturbance_misses, i.delta.ticks),
        i.delta.overruns,
        opt(s.supervisor_kib),
        opt(s.plant_kib),
        opt(s.controller_kib),
        opt(s.recording_bytes),
    )
}

/// `VmRSS` in a `/proc/.../status` file [KiB].
pub fn rss_kib_of(status_path: &str) -> Option<u64> {
    let status = std::fs::read_to_string(status_path).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn counts(ticks: u64, misses: u64) -> Counts {
        Counts { ticks, misses, disturbance_misses: 2 * misses, overruns: misses / 2 }
    }

    #[test]
    fn one_line_per_interval_with_the_interval_s_own_counts() {
        let mut p = Progress::new(60 * S, 5 * S);
        assert_eq!(p.due(5 * S, counts(0, 0)), None);
        assert_eq!(p.due(65 * S - 1, counts(59_999, 3)), None);
        let first = p.due(65 * S, counts(60_000, 4)).expect("due at one interval");
        assert_eq!(first.delta, counts(60_000, 4));
        assert_eq!(first.elapsed_s, 60.0);
        assert_eq!(p.due(100 * S, counts(95_000, 9)), None);
        let second = p.due(125 * S, counts(120_000, 10)).expect("due at two intervals");
        assert_eq!(second.delta, Counts { ticks: 60_000, misses: 6, disturbance_misses: 12, overruns: 3 });
        assert_eq!(second.total, counts(120_000, 10));
    }

    #[test]
    fn a_late_call_does_not_drift_the_schedule_nor_repeat_lines() {
        let mut p = Progress::new(10 * S, 0);
        assert!(p.due(25 * S, counts(25, 0)).is_some(), "one line for the two intervals missed");
        assert_eq!(p.due(29 * S, counts(29, 0)), None, "the next is due at 30 s, not 35 s");
        assert!(p.due(30 * S, counts(30, 0)).is_some());
    }

    #[test]
    fn the_line_names_every_field_and_its_rates() {
        let i = Interval { elapsed_s: 60.0, total: counts(120_000, 10), delta: counts(60_000, 6) };
        let s = Sizes {
            supervisor_kib: Some(18_000),
            plant_kib: None,
            controller_kib: Some(2_000),
            recording_bytes: Some(7),
        };
        let l = line(&i, &s);
        for field in [
            "elapsed_s=60.0 ",
            "total_ticks=120000 ",
            "ticks=60000 ",
            "misses=6 ",
            "miss_pct=0.010 ",
            "disturbance_misses=12 ",
            "disturbance_miss_pct=0.020 ",
            "overruns=3 ",
            "rss_kib_supervisor=18000 ",
            "rss_kib_plant=- ",
            "rss_kib_controller=2000 ",
            "recording_bytes=7",
        ] {
            assert!(l.contains(field), "{field:?} missing from {l}");
        }
        assert_eq!(pct(1, 0), 0.0);
    }

    #[test]
    fn own_rss_is_read() {
        let kib = rss_kib_of("/proc/self/status").expect("VmRSS");
        assert!(kib > 100, "{kib} KiB");
        assert_eq!(rss_kib_of("/proc/self/no-such-file"), None);
    }
}
