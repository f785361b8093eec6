//! Time and the real-time habits of the loop processes: a monotonic nanosecond clock
//! comparable across processes, absolute-deadline sleep, and the `--rt` setup (CPU
//! affinity, `SCHED_FIFO`, `mlockall`, 1 ns timer slack), reporting what was granted.

use crate::msg::{RT_AFFINITY, RT_FIFO, RT_MLOCK, RT_TIMERSLACK};

/// `CLOCK_MONOTONIC` now [ns].
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute `CLOCK_MONOTONIC` time `deadline` [ns]. An absolute
/// deadline does not accumulate drift the way a relative sleep after each tick's work
/// would; interrupted sleeps resume towards the same deadline.
#[inline]
pub fn sleep_until_ns(deadline: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: plain syscall with a valid timespec and no remainder pointer.
        let rc =
            unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// What a process asks for with `--rt`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RtRequest {
    /// Pin to this CPU.
    pub cpu: Option<usize>,
    /// `SCHED_FIFO` priority (1..=99).
    pub fifo_priority: Option<i32>,
    /// Lock all pages (no page faults in the loop).
    pub mlock: bool,
    /// Timer slack 1 ns (the default 50 µs slack would delay every wake-up).
    pub min_timer_slack: bool,
}

/// Applies `req` to the calling thread/process; returns the `RT_*` bits actually granted
/// (an unprivileged process typically gets affinity and timer slack only).
pub fn apply_rt(req: &RtRequest) -> u32 {
    let mut granted = 0;
    // SAFETY: the libc calls below take plain values or pointers to locals.
    unsafe {
        if let Some(cpu) = req.cpu {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
                granted |= RT_AFFINITY;
            }
        }
        if req.min_timer_slack && libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) == 0 {
            granted |= RT_TIMERSLACK;
        }
        if req.mlock && libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 {
            granted |= RT_MLOCK;
        }
        if let Some(prio) = req.fifo_priority {
            let param = libc::sched_param { sched_priority: prio };
            if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
                granted |= RT_FIFO;
            }
        }
    }
    granted
}

/// Human-readable `RT_*` bits.
pub fn describe_rt(bits: u32) -> String {
    let names: Vec<&str> =
        [(RT_AFFINITY, "affinity"), (RT_FIFO, "SCHED_FIFO"), (RT_MLOCK, "mlockall"), (RT_TIMERSLACK, "timerslack=1ns")]
            .iter()
            .filter(|(b, _)| bits & b != 0)
            .map(|(_, n)| *n)
            .collect();
    if names.is_empty() {
        "none".to_owned()
    } else {
        names.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_sleep_never_wakes_early_and_the_clock_is_monotonic() {
        let mut last = now_ns();
        for i in 1..20u64 {
            let deadline = now_ns() + i * 50_000;
            sleep_until_ns(deadline);
            let now = now_ns();
            assert!(now >= deadline, "woke {} ns early", deadline - now);
            assert!(now >= last);
            last = now;
        }
    }
}
