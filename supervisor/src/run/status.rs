//! What a live run shows on stderr while it runs: a status line (tick, ticks/s, misses,
//! p99 sense → actuate, redrawn every 100 ms) and, with `--progress`, one line per
//! interval ([`super::progress`]).

use super::ledger::Ledger;
use super::progress::{Counts, Progress, Sizes};
use crate::histograms::Kind;

/// How often the status line is redrawn [ns].
const REDRAW_NS: u64 = 100_000_000;

/// The status line and the `--progress` lines of one run.
pub struct StatusLine {
    bar: indicatif::ProgressBar,
    started_ns: u64,
    drawn_ns: u64,
    progress: Option<Progress>,
}

impl StatusLine {
    /// For a run of `ticks` ticks started at `started_ns`; `progress_s`: `--progress`.
    pub fn new(ticks: u64, progress_s: Option<f64>, started_ns: u64) -> StatusLine {
        let bar = indicatif::ProgressBar::new(ticks);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} tick {pos}/{len} [{elapsed}] {msg}")
                .expect("valid template"),
        );
        let progress = progress_s.map(|secs| Progress::new((secs * 1e9) as u64, started_ns));
        StatusLine { bar, started_ns, drawn_ns: 0, progress }
    }

    /// A line above the status line.
    pub fn println(&self, line: impl AsRef<str>) {
        self.bar.println(line);
    }

    /// Redraws what is due at `now_ns`; `sizes` is asked only when a `--progress` line is.
    pub fn show(&mut self, now_ns: u64, ledger: &Ledger, sizes: impl FnOnce() -> Sizes) {
        let Some(st) = &ledger.last_state else { return };
        if let Some(interval) = self.progress.as_mut().and_then(|p| p.due(now_ns, Counts::of(st))) {
            let line = super::progress::line(&interval, &sizes());
            self.bar.suspend(|| eprintln!("{line}"));
        }
        if now_ns - self.drawn_ns <= REDRAW_NS {
            return;
        }
        self.drawn_ns = now_ns;
        self.bar.set_position(st.tick);
        let elapsed = (now_ns - self.started_ns) as f64 * 1e-9;
        let t = &ledger.timing;
        let p99 =
            if t.count(Kind::SenseToActuate) > 0 { t.percentile(Kind::SenseToActuate, 99.0) as f64 / 1e3 } else { 0.0 };
        self.bar.set_message(format!(
            "{:.0} ticks/s  misses {}  p99 sense→actuate {:.1} µs",
            st.tick as f64 / elapsed,
            st.misses,
            p99
        ));
    }

    /// Removes the status line at the end of the run.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
