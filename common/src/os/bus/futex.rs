//! The loop's inboxes on one host: a futex word in shared memory
//! (`/dev/shm/cmm_<uid>_<run>_futex_<inbox>`). `notify` bumps the word and wakes its sleeper,
//! `wait` sleeps while the word is what it last saw. At most two system calls per
//! wake-up (`FUTEX_WAKE`, `FUTEX_WAIT`, the deadline as its timeout, nanosecond
//! resolution), and none for a notification to a receiver that is not asleep (it is
//! spinning, or busy, and will see the word). iceoryx2 0.10's datagram event costs a
//! `sendto`, a `ppoll` and the `recvfrom` calls that consume it: on one CPU its
//! ping-pong takes 11 µs where this one takes 3 (`supervisor bench`, BENCHMARKS.md §1).
//! The samples themselves stay in iceoryx2's zero-copy pub-sub.

use std::fs::OpenOptions;
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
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
        let file_name = format!("{}futex_{}", super::prefix(run_id), name.replace('/', "_"));
        let path = std::path::Path::new("/dev/shm").join(file_name);
        // Mode 0600: another user can neither map nor wake this run's inboxes.
        let file = OpenOptions::new().read(true).write(true).create(true).truncate(false).mode(0o600).open(&path)?;
        // Not a file another user made first: its words would let them wake or stall
        // this run.
        crate::os::user_dir::check_private(&path, &file.metadata()?)?;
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
    /// `timeout` passes (a signal ends it too: the caller checks its stop flag). `false`
    /// when the sleep ended by its timeout or a signal rather than a notification (the
    /// caller drains its inlets either way). A wake-up the kernel gives without a
    /// notification (FUTEX_WAIT may return 0 spuriously) sleeps again for what is left,
    /// so `true` always means a notification came.
    #[inline]
    pub fn wait(&self, timeout: Duration) -> bool {
        let now = self.word().load(Ordering::SeqCst);
        if now != self.seen.get() {
            self.seen.set(now);
            return true;
        }
        let deadline = std::time::Instant::now() + timeout;
        self.sleepers().fetch_add(1, Ordering::SeqCst);
        let mut ran_out = false;
        while self.word().load(Ordering::SeqCst) == now {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                ran_out = true;
                break;
            }
            let ts =
                libc::timespec { tv_sec: left.as_secs() as libc::time_t, tv_nsec: left.subsec_nanos() as libc::c_long };
            // SAFETY: FUTEX_WAIT (relative timeout, CLOCK_MONOTONIC) on a mapped word,
            // sleeping only while it still holds `now`.
            let r = unsafe {
                libc::syscall(libc::SYS_futex, self.word, libc::FUTEX_WAIT, now, &ts as *const libc::timespec, 0, 0)
            };
            let errno = std::io::Error::last_os_error().raw_os_error();
            if r != 0 && matches!(errno, Some(libc::ETIMEDOUT | libc::EINTR)) {
                ran_out = true;
                break;
            }
        }
        self.sleepers().fetch_sub(1, Ordering::SeqCst);
        self.seen.set(self.word().load(Ordering::SeqCst));
        !ran_out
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
        assert!(!rx.wait(Duration::from_millis(30)), "nothing pending: its timeout passes");
        let notifier = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            tx.notify();
        });
        let t0 = std::time::Instant::now();
        rx.wait(Duration::from_secs(10));
        assert!(t0.elapsed() < Duration::from_secs(9), "woken by the notification, not the timeout");
        notifier.join().unwrap();
        assert_eq!(super::super::shm::leftover_shm(&run).len(), 1);
        drop(rx);
        super::super::shm::remove_run_files(&run);
        assert!(super::super::shm::leftover_shm(&run).is_empty());
    }

    /// Two threads ping-pong 100 000 times, each blocking with a long timeout: a
    /// notification lost between a waiter's check and its sleep would end a wait by
    /// its timeout, and none may (the SeqCst handshake of `notify` and `wait`). The
    /// first such wait ends the test (a lost one would otherwise cost its timeout each).
    #[test]
    fn no_notification_is_lost_in_a_long_ping_pong() {
        use std::sync::atomic::AtomicBool;
        use std::sync::Arc;
        const ROUNDS: u32 = 100_000;
        const LONG: Duration = Duration::from_secs(2);
        let run = format!("futexpp{}", std::process::id());
        let stop = Arc::new(AtomicBool::new(false));
        // Both inboxes exist before anyone notifies (as in the loop: receivers open their
        // inbox before they subscribe, and the plant sends nothing before that).
        let (echo_own, echo_peer) = (FutexInbox::open(&run, "b").unwrap(), FutexInbox::open(&run, "a").unwrap());
        let (own, peer) = (FutexInbox::open(&run, "a").unwrap(), FutexInbox::open(&run, "b").unwrap());
        let echo = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let (own, peer) = (echo_own, echo_peer);
                for i in 0..ROUNDS {
                    if !own.wait(LONG) {
                        stop.store(true, Ordering::SeqCst);
                        return Some(i);
                    }
                    if stop.load(Ordering::SeqCst) {
                        return None;
                    }
                    peer.notify();
                }
                None
            })
        };
        let mut lost = None;
        for i in 0..ROUNDS {
            peer.notify();
            if stop.load(Ordering::SeqCst) {
                break;
            }
            if !own.wait(LONG) {
                lost = Some(i);
                stop.store(true, Ordering::SeqCst);
                peer.notify();
                break;
            }
        }
        let echo_lost = echo.join().unwrap();
        super::super::shm::remove_run_files(&run);
        assert_eq!((lost, echo_lost), (None, None), "a wait ended by its timeout at that round");
    }
}
