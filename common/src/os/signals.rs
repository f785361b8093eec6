//! Signal handling of the child processes (`plant`, `controller`): SIGTERM asks for a
//! clean stop, SIGINT is ignored (a terminal's Ctrl-C reaches the whole process group; the
//! supervisor alone decides how the run ends), and the child is told when its parent
//! dies so that it never outlives the supervisor.

use std::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigterm(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

/// Installs the child's handlers: SIGTERM (and the parent's death, delivered as SIGTERM)
/// sets the stop flag; SIGINT is ignored.
pub fn install_child_handlers() {
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        libc::signal(libc::SIGTERM, on_sigterm as *const () as libc::sighandler_t);
        libc::signal(libc::SIGINT, libc::SIG_IGN);
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
        // The parent may have died before prctl: then we were re-parented already.
        if libc::getppid() == 1 {
            STOP.store(true, Ordering::Relaxed);
        }
    }
}

/// Whether a stop was requested (SIGTERM or the parent died).
#[inline]
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// The pid of the process that started us (to tell later whether it is gone).
pub fn parent_pid() -> libc::pid_t {
    // SAFETY: getppid has no preconditions.
    unsafe { libc::getppid() }
}

/// Whether the process that started us is gone (we were re-parented).
pub fn parent_gone(original_parent: libc::pid_t) -> bool {
    // SAFETY: getppid has no preconditions.
    unsafe { libc::getppid() != original_parent }
}

/// Whether the parent is gone, asked of the kernel (a `getppid` syscall) on the first
/// poll and then once every `every` polls. A spinning loop polls between its samples,
/// and a syscall in each poll makes every poll longer and the next sample wait for it
/// (BENCHMARKS.md: "where the loop's time goes"). The parent's death also arrives as
/// SIGTERM (`PR_SET_PDEATHSIG`), which the stop flag sees at once; this is the check
/// for when that signal was lost.
pub struct ParentWatch {
    parent: libc::pid_t,
    every: u32,
    left: u32,
}

impl ParentWatch {
    /// Watches `parent` (as [`parent_pid`] gave it), asking every `every` polls (at least 1).
    pub fn new(parent: libc::pid_t, every: u32) -> ParentWatch {
        ParentWatch { parent, every: every.max(1), left: 0 }
    }

    /// One poll: `true` if this poll asked and the parent is gone.
    #[inline]
    pub fn gone(&mut self) -> bool {
        if self.left > 0 {
            self.left -= 1;
            return false;
        }
        self.left = self.every - 1;
        parent_gone(self.parent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_watch_asks_on_the_first_poll_and_then_once_every_n() {
        // A pid that is not our parent: every poll that asks says "gone".
        let mut w = ParentWatch::new(parent_pid() + 1, 4);
        let told: Vec<bool> = (0..9).map(|_| w.gone()).collect();
        assert_eq!(told, [true, false, false, false, true, false, false, false, true]);
        // Our own parent is never reported gone, and every = 0 asks each poll.
        let mut ours = ParentWatch::new(parent_pid(), 0);
        assert!((0..5).all(|_| !ours.gone()));
        let mut each = ParentWatch::new(parent_pid() + 1, 0);
        assert!((0..5).all(|_| each.gone()));
    }
}
