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
