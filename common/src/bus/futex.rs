//! The loop's inboxes on one host: a futex word in shared memory
//! (`/dev/shm/cmm_<run>_futex_<inbox>`). `notify` bumps the word and wakes its sleeper,
//! `wait` sleeps while the word is what it last saw. At most two system calls per
//! wake-up (`FUTEX_WAKE`, `FUTEX_WAIT`, the deadline as its timeout, nanosecond
//! resolution), and none for a notification to a receiver that is not asleep (it is
//! spinning, or busy, and will see the word). iceoryx2 0.10's datagram event costs a
//! `sendto`, a `ppoll` and the `recvfrom` calls that consume it: on one CPU its
//! ping-pong takes 11 µs where this one takes 3 (`supervisor bench`, BENCHMARKS.md §1).
//! The samples themselves stay in iceoryx2's zero-copy pub-sub.

use std::fs::OpenOptions;
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// One inbox, mapped shared: the word at offset 0, the count of its sleepers at 4.
pub struct FutexInbox {
    word: *const AtomicU32,
    sleepers: *const AtomicU32,
    /// The value this side last consumed (only `wait` reads it: one waiter per inbox).
    seen: std::cell::Cell<u32>,
}

// SAFETY: the mapping lives as long as the value; the word is only touched atomically.
unsafe impl Send for FutexInbox {}

/// The mapped size (one page; the word is at its start).
const MAP_LEN: usize = 4096;

impl FutexInbox {
    /// Opens (or creates, zeroed) the inbox `name` of run `run_id`. Both ends open the
    /// same file; whoever comes first creates it.
    pub fn open(run_id: &str, name: &str) -> std::io::Result<FutexInbox> {
        let file_name = format!("{}futex_{}", super::shm::prefix(run_id), name.replace('/', "_"));
        let path = std::path::Path::new("/dev/shm").join(file_name);
        let file = OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path)?;
        if file.metadata()?.len() < MAP_LEN as u64 {
            file.set_len(MAP_LEN as u64)?;
        }
        // SAFETY: a shared read-write mapping of a file we hold open, of its length.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                MAP_LEN,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        let word = p as *const AtomicU32;
        // SAFETY: the mapping is page-aligned and a page long: two aligned words fit.
        let (sleepers, seen) = unsafe { (word.add(1), (*word).load(Ordering::Acquire)) };
        Ok(FutexInbox { word, sleepers, seen: std::cell::Cell::new(seen) })
    }

    fn word(&self) -> &AtomicU32 {
        // SAFETY: mapped for the lifetime of self.
        unsafe { &*self.word }
    }

    fn sleepers(&self) -> &AtomicU32 {
        // SAFETY: mapped for the lifetime of self.
        unsafe { &*self.sleepers }
    }

    /// Marks the inbox and wakes whoever sleeps on it. The word is bumped before the
    /// sleepers are read, and a waiter counts itself before it reads the word (all
    /// SeqCst): either the waiter sees the new word and does not sleep, or this sees
    /// the waiter and wakes it. A notification is never lost.
    #[inline]
    pub fn notify(&self) {
        self.word().fetch_add(1, Ordering::SeqCst);
        if self.sleepers().load(Ordering::SeqCst) > 0 {
            // SAFETY: FUTEX_WAKE on a mapped, aligned word (shared: no PRIVATE flag).
            unsafe { libc::syscall(libc::SYS_futex, self.word, libc::FUTEX_WAKE, i32::MAX, 0, 0, 0) };
        }
    }

    /// Returns at once if notified since the last call, else sleeps until notified or
    /// `timeout` passes (a signal ends it too: the caller checks its stop flag).
    #[inline]
    pub fn wait(&self, timeout: Duration) {
        let now = self.word().load(Ordering::SeqCst);
        if now != self.seen.get() {
            self.seen.set(now);
            return;
        }
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        self.sleepers().fetch_add(1, Ordering::SeqCst);
        if self.word().load(Ordering::SeqCst) == now {
            // SAFETY: FUTEX_WAIT (relative timeout, CLOCK_MONOTONIC) on a mapped word,
            // sleeping only while it still holds `now`.
            unsafe {
                libc::syscall(libc::SYS_futex, self.word, libc::FUTEX_WAIT, now, &ts as *const libc::timespec, 0, 0)
            };
        }
        self.sleepers().fetch_sub(1, Ordering::SeqCst);
        self.seen.set(self.word().load(Ordering::SeqCst));
    }
}

impl Drop for FutexInbox {
    fn drop(&mut self) {
        // SAFETY: unmaps what `open` mapped.
        unsafe { libc::munmap(self.word as *mut libc::c_void, MAP_LEN) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A notification before the wait is not lost, and one from another thread ends a
    /// sleep long before its timeout. The file is the run's (its
    /// prefix), so the run's cleanup removes it.
    #[test]
    fn a_notification_is_never_lost_and_ends_a_sleep() {
        let run = format!("futextest{}", std::process::id());
        let rx = FutexInbox::open(&run, "inbox/rx").unwrap();
        let tx = FutexInbox::open(&run, "inbox/rx").unwrap();
        tx.notify();
        let t0 = std::time::Instant::now();
        rx.wait(Duration::from_secs(5));
        assert!(t0.elapsed() < Duration::from_secs(4), "a pending notification returns at once");
        rx.wait(Duration::from_millis(30)); // nothing pending: sleeps (or wakes spuriously)
        let notifier = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            tx.notify();
        });
        let t0 = std::time::Instant::now();
        rx.wait(Duration::from_secs(10));
        assert!(t0.elapsed() < Duration::from_secs(9), "woken by the notification, not the timeout");
        notifier.join().unwrap();
        assert_eq!(super::super::shm::leftover_shm(&run).len(), 1);
        super::super::shm::remove_run_files(&run);
        assert!(super::super::shm::leftover_shm(&run).is_empty());
    }
}
