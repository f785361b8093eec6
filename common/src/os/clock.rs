//! Time of the loop processes: a monotonic nanosecond clock comparable across
//! processes and absolute-deadline sleep. (`--rt` is in `rt`; user durations are
//! converted in `options`.)

/// `CLOCK_MONOTONIC` now [ns].
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CPU time of the calling thread [ns] (`CLOCK_THREAD_CPUTIME_ID`).
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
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
