//! How a spinning real-time reader rests between ticks, so the kernel's real-time
//! throttling never lands on a deadline.

/// How a spinning real-time reader (controller, disturbance injector) rests between
/// ticks. A SCHED_FIFO thread that spins without pause is throttled by the kernel for
/// 5 % of every second (sched_rt_runtime_us = 950000), and every tick in those 50 ms is
/// a deadline miss; so after each answer it sleeps until shortly before the next state
/// is due and spins only from there. The plant publishes `State_k` at
/// origin + k·T + its wake lateness; the earliest publish seen, minus k·T, estimates the
/// origin of that grid. The guard is a quarter period, at least 30 µs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Nap {
    period_ns: u64,
    guard_ns: u64,
    origin_ns: u64,
}

impl Nap {
    /// For period `period_ns`.
    pub fn new(period_ns: u64) -> Self {
        Nap { period_ns, guard_ns: (period_ns / 4).max(30_000), origin_ns: u64::MAX }
    }

    /// After answering `State_tick` (published at `publish_ns`): when to wake for the
    /// next one, or `None` when the period is too short to nap.
    pub fn wake_after(&mut self, tick: u64, publish_ns: u64) -> Option<u64> {
        if self.period_ns <= self.guard_ns {
            return None;
        }
        self.origin_ns = self.origin_ns.min(publish_ns.saturating_sub(tick.saturating_mul(self.period_ns)));
        let next = self.origin_ns.saturating_add((tick + 1).saturating_mul(self.period_ns));
        Some(next - self.guard_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nap_wakes_a_guard_before_the_next_state_of_the_earliest_grid_seen() {
        let t = 1_000_000;
        let mut nap = Nap::new(t);
        // States published late by 40 µs, then 10 µs: the grid is the earlier one.
        assert_eq!(nap.wake_after(5, 5 * t + 40_000), Some(6 * t + 40_000 - 250_000));
        assert_eq!(nap.wake_after(6, 6 * t + 10_000), Some(7 * t + 10_000 - 250_000));
        assert_eq!(nap.wake_after(7, 7 * t + 90_000), Some(8 * t + 10_000 - 250_000), "a later state keeps the grid");
        // At 40 kHz the period is not longer than the 30 µs guard: no nap.
        assert_eq!(Nap::new(25_000).wake_after(1, 25_000), None);
    }
}
