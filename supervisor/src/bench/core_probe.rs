//! The host's state when a configuration runs: how long one cache line takes from one
//! CPU to another and back (two threads, one bound to each, passing a counter), taken
//! right before every configuration of every round. On a VM it moves as the host moves
//! the vCPUs between its cores (BENCHMARKS.md has what this guest showed), and every
//! figure that crosses CPUs moves with it: a comparison whose runs saw different
//! states says so instead of printing a ratio as if they had not.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use common::os::clock::now_ns;
use common::os::rt::{allowed_cpus, PinnedThread};

use super::Stats;

/// A run found the host in its usual state when its probe's p50 is at most this
/// factor over the median of every probe of its comparison.
pub const CHANGED: f64 = 1.5;

/// Whether a probe's p50 is the host's usual state, `usual_p50_us` being the median.
pub fn usual(p50_us: f64, usual_p50_us: f64) -> bool {
    p50_us <= CHANGED * usual_p50_us
}

/// Round trips per probe (about 1 ms at this guest's 0.1–0.5 µs).
pub const ROUND_TRIPS: u64 = 5000;
/// The counter's value that tells the echo to leave.
const STOP: u64 = u64::MAX;
/// How long either thread waits for the other before the probe gives up.
const GIVE_UP: Duration = Duration::from_millis(500);

/// `n` round trips of one cache line between the first two CPUs this process may use;
/// `None` with fewer than two, when a thread cannot be bound, or when the other thread
/// did not answer within [`GIVE_UP`] (another thread holds its CPU).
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
/// `false` if it could not be bound.
fn echo(line: &AtomicU64, cpu: usize) -> bool {
    let Some(_pin) = PinnedThread::to(cpu) else {
        line.store(STOP, Ordering::Release);
        return false;
    };
    loop {
        match line.load(Ordering::Acquire) {
            STOP => return true,
            v if v % 2 == 1 => line.store(v + 1, Ordering::Release),
            _ => std::hint::spin_loop(),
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
        line.store(2 * i + 1, Ordering::Release);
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
