//! Time of the loop processes: a monotonic nanosecond clock comparable across
//! processes, absolute-deadline sleep, and checked conversions of user durations to ns.
//! (`--rt` is in `rt`.)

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

/// The longest duration a user may give in milliseconds (`--watchdog-ms`,
/// `--hang-timeout-ms`): a day. Anything longer is a typo, and the bound keeps every
/// deadline computed from it far from `u64` overflow.
pub const MAX_USER_MS: u64 = 86_400_000;

/// `ms` in nanoseconds, or `None` when it is 0 or beyond [`MAX_USER_MS`] (the caller
/// turns that into an input error naming its flag).
pub fn user_ms_to_ns(ms: u64) -> Option<u64> {
    if ms == 0 || ms > MAX_USER_MS {
        return None;
    }
    ms.checked_mul(1_000_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn user_durations_convert_exactly_or_not_at_all() {
        assert_eq!(user_ms_to_ns(1), Some(1_000_000));
        assert_eq!(user_ms_to_ns(MAX_USER_MS), Some(MAX_USER_MS * 1_000_000));
        assert_eq!(user_ms_to_ns(0), None);
        assert_eq!(user_ms_to_ns(MAX_USER_MS + 1), None);
        assert_eq!(user_ms_to_ns(u64::MAX), None, "would wrap when multiplied");
    }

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
