//! The host's state when a configuration runs: how long one cache line takes from one
//! CPU to another and back (two threads, one bound to each, passing a counter). On a
//! VM it moves as the host moves the vCPUs between its cores (BENCHMARKS.md has what
//! this guest showed), and every figure that crosses CPUs moves with it. So the bench
//! takes the host's usual state from probes before the rounds, waits (a while, not for
//! ever) for the host to be in it before each run, probes again after the run, and a
//! ratio leaves out the rounds whose runs found the host elsewhere, saying so.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;

use common::os::clock::now_ns;
use common::os::rt::{allowed_cpus, PinnedThread};

use super::rounds::{Measured, Spread};
use super::Stats;

/// A run found the host in its usual state when its probes' p50 are at most this
/// factor over the usual state's.
pub const CHANGED: f64 = 1.5;

/// Whether a probe's p50 is the host's usual state, `usual_p50_us`.
pub fn usual(p50_us: f64, usual_p50_us: f64) -> bool {
    p50_us <= CHANGED * usual_p50_us
}

/// Round trips per probe, after as many to warm up (1–5 ms at this guest's 0.1–0.5 µs).
pub const ROUND_TRIPS: u64 = 5000;
/// Probes before the rounds, [`BASELINE_GAP`] apart: longer than the other states
/// last here (about a second), so that their median starts as the usual state.
const BASELINE: usize = 21;
const BASELINE_GAP: Duration = Duration::from_millis(100);
/// Before a run, how long the bench waits for the host to come back to its usual state
/// (the run goes ahead after that, and its rounds are left out if it stayed away), and
/// how often it looks.
const PATIENCE: Duration = Duration::from_secs(3);
const LOOK_EVERY: Duration = Duration::from_millis(50);
/// The counter's value that tells the echo to leave.
const STOP: u64 = u64::MAX;
/// How long either thread waits for the other before the probe gives up.
const GIVE_UP: Duration = Duration::from_millis(500);

/// `n` round trips of one cache line between the first two CPUs this process may use
/// (on this 2-vCPU guest the loop's two; with more CPUs, not necessarily the loop's);
/// `None` with fewer than two, when a thread cannot be bound, or when the other thread
/// did not answer within [`GIVE_UP`] (another thread holds its CPU). Each side only
/// ever moves the counter from the value it expects (compare and swap), so neither can
/// overwrite the other's [`STOP`], and each gives up on its own: the join is bounded.
pub fn measure(n: u64) -> Option<Stats> {
    let (a, b) = match allowed_cpus()[..] {
        [a, b, ..] => (a, b),
        _ => return None,
    };
    let line = Arc::new(AtomicU64::new(0));
    let theirs = line.clone();
    let echo = std::thread::spawn(move || echo(&theirs, b));
    let measured = lead(&line, a, n);
    line.store(STOP, Ordering::Release);
    let answered = echo.join().unwrap_or(false);
    measured.filter(|_| answered)
}

/// The echo, bound to `cpu`: turns each odd value into the next even one until [`STOP`];
/// `false` if it could not be bound or heard nothing new for twice [`GIVE_UP`].
fn echo(line: &AtomicU64, cpu: usize) -> bool {
    let Some(_pin) = PinnedThread::to(cpu) else {
        line.store(STOP, Ordering::Release);
        return false;
    };
    let give_up = 2 * GIVE_UP.as_nanos() as u64;
    let (mut heard, mut polls) = (now_ns(), 0u32);
    loop {
        match line.load(Ordering::Acquire) {
            STOP => return true,
            v if v % 2 == 1 => {
                let _ = line.compare_exchange(v, v + 1, Ordering::AcqRel, Ordering::Acquire);
                heard = now_ns();
            }
            _ => std::hint::spin_loop(),
        }
        polls = polls.wrapping_add(1);
        if polls.is_multiple_of(4096) && now_ns() - heard > give_up {
            let _ = line.compare_exchange(line.load(Ordering::Acquire), STOP, Ordering::AcqRel, Ordering::Acquire);
            return false;
        }
    }
}

/// The leader, bound to `cpu`: `n` round trips after as many to warm up.
fn lead(line: &AtomicU64, cpu: usize, n: u64) -> Option<Stats> {
    let _pin = PinnedThread::to(cpu)?;
    let mut h = super::histogram();
    let give_up = GIVE_UP.as_nanos() as u64;
    for i in 0..2 * n {
        let t0 = now_ns();
        if line.compare_exchange(2 * i, 2 * i + 1, Ordering::AcqRel, Ordering::Acquire).is_err() {
            return None;
        }
        // The clock is read once every 4096 polls: a read per poll would be measured too.
        let mut polls = 0u32;
        loop {
            match line.load(Ordering::Acquire) {
                v if v == 2 * i + 2 => break,
                STOP => return None,
                _ => std::hint::spin_loop(),
            }
            polls = polls.wrapping_add(1);
            if polls.is_multiple_of(4096) && now_ns() - t0 > give_up {
                return None;
            }
        }
        if i >= n {
            h.saturating_record((now_ns() - t0).max(1));
        }
    }
    Some(Stats::of(&h))
}

/// The host's state around each run of one comparison.
#[derive(Debug, Clone, Serialize)]
pub struct HostProbe {
    /// The usual state: the median p50 [µs] of every probe of the comparison (before
    /// the rounds, before and after each run).
    pub usual_p50_us: f64,
    /// Each configuration's probe right before each of its runs (after any wait), by name.
    pub before: BTreeMap<&'static str, Measured>,
    /// ... and right after.
    pub after: BTreeMap<&'static str, Measured>,
    /// Each run's state, the slower of its two probes' p50 [µs]: its `rounds` hold the
    /// runs configuration by configuration (in `before`'s order), round by round.
    pub runs_p50_us: Spread,
    /// Runs that found the host elsewhere (either probe over [`CHANGED`] × the usual).
    pub elsewhere: usize,
    /// Runs the bench waited before, for the host to come back.
    pub waited_runs: usize,
    /// The time spent waiting, in all [s].
    pub waited_s: f64,
}

/// The probes of a comparison as its runs go; `None` inside once a probe failed (a
/// partial record would compare rounds that were not all probed).
pub struct Record {
    /// Every probe's p50 so far [µs]: their median is the usual state.
    seen: Vec<f64>,
    before: BTreeMap<&'static str, Vec<Stats>>,
    after: BTreeMap<&'static str, Vec<Stats>>,
    waited_runs: usize,
    waited: Duration,
}

impl Record {
    /// The usual state from [`BASELINE`] probes; `None` if the host cannot be probed.
    pub fn start() -> Option<Record> {
        let mut seen = Vec::with_capacity(BASELINE);
        for _ in 0..BASELINE {
            seen.push(measure(ROUND_TRIPS)?.p50_us);
            std::thread::sleep(BASELINE_GAP);
        }
        let (before, after) = (BTreeMap::new(), BTreeMap::new());
        Some(Record { seen, before, after, waited_runs: 0, waited: Duration::ZERO })
    }

    /// The usual state so far: the median of every probe.
    fn usual_p50_us(&self) -> f64 {
        Spread::of(self.seen.clone()).median
    }

    /// One probe, kept among those seen.
    fn probe(&mut self) -> Option<Stats> {
        let p = measure(ROUND_TRIPS)?;
        self.seen.push(p.p50_us);
        Some(p)
    }

    /// Right before a run of `config`: waits up to [`PATIENCE`] for the usual state,
    /// then keeps the last probe (the ones it waited through are not kept: a long wait
    /// would otherwise make the other state the usual one).
    pub fn before(mut self, config: &'static str) -> Option<Record> {
        let since = Instant::now();
        let usual_p50_us = self.usual_p50_us();
        let mut p = measure(ROUND_TRIPS)?;
        let mut waited = false;
        while !usual(p.p50_us, usual_p50_us) && since.elapsed() < PATIENCE {
            std::thread::sleep(LOOK_EVERY);
            p = measure(ROUND_TRIPS)?;
            waited = true;
        }
        self.seen.push(p.p50_us);
        if waited {
            self.waited_runs += 1;
            self.waited += since.elapsed();
        }
        self.before.entry(config).or_default().push(p);
        Some(self)
    }

    /// Right after that run: the run's state, the slower of its two probes' p50 [µs].
    pub fn after(mut self, config: &'static str) -> Option<(Record, f64)> {
        let p = self.probe()?;
        let ahead = self.before.get(config).and_then(|b| b.last()).map_or(0.0, |b| b.p50_us);
        let run = p.p50_us.max(ahead);
        self.after.entry(config).or_default().push(p);
        Some((self, run))
    }

    /// The record of the comparison.
    pub fn finish(self) -> HostProbe {
        let runs: Vec<f64> = self
            .before
            .iter()
            .flat_map(|(k, b)| b.iter().zip(&self.after[k]).map(|(b, a)| b.p50_us.max(a.p50_us)))
            .collect();
        let usual_p50_us = self.usual_p50_us();
        let elsewhere = runs.iter().filter(|&&p| !usual(p, usual_p50_us)).count();
        let of = |m: BTreeMap<&'static str, Vec<Stats>>| m.into_iter().map(|(k, v)| (k, Measured::of(v))).collect();
        HostProbe {
            usual_p50_us,
            before: of(self.before),
            after: of(self.after),
            runs_p50_us: Spread::of(runs),
            elsewhere,
            waited_runs: self.waited_runs,
            waited_s: self.waited.as_secs_f64(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_probe_counts_its_round_trips_and_each_takes_time() {
        if allowed_cpus().len() < 2 {
            eprintln!("skipped: one CPU, nothing to cross");
            return;
        }
        let s = measure(200).expect("two CPUs answer each other");
        assert_eq!(s.count, 200);
        assert!(0.0 < s.min_us && s.min_us <= s.p50_us && s.p50_us <= s.max_us, "{s:?}");
    }
}
