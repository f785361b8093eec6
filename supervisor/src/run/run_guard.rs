//! Everything a live run holds that must not outlive it: the children, the supervisor's
//! own bus ports, and the claim on the run id. Whatever ends the run (success, a fault,
//! an internal error returned with `?`, a signal) drops the guard, and its `Drop` stops
//! and reaps the children, closes the ports, and then the claim removes the run's
//! shared-memory files.

use std::time::Duration;

use common::os::run_claim::RunClaim;

use super::children::Proc;

/// How long a child has to leave after SIGTERM before it is killed.
pub const REAP_TIMEOUT: Duration = Duration::from_secs(2);

/// The guard; `B` is the supervisor's bus (closed before the files are removed).
pub struct RunGuard<B> {
    /// The supervisor's ports, once open.
    pub bus: Option<B>,
    /// `plant`, once spawned.
    pub plant: Option<Proc>,
    /// `controller`, once spawned.
    pub controller: Option<Proc>,
    /// Dropped last (field order): removes the files once nobody uses them.
    _claim: RunClaim,
}

impl<B> RunGuard<B> {
    /// Guards the run claimed by `claim`; its bus and children are added as they open.
    pub fn new(claim: RunClaim) -> Self {
        RunGuard { bus: None, plant: None, controller: None, _claim: claim }
    }

    /// The bus (present until the guard is dropped).
    pub fn bus(&self) -> &B {
        self.bus.as_ref().expect("the bus lives as long as the guard")
    }
}

impl<B> Drop for RunGuard<B> {
    fn drop(&mut self) {
        // The plant first: it must stop actuating before its controller goes.
        for p in [&mut self.plant, &mut self.controller].into_iter().flatten() {
            p.signal(libc::SIGTERM);
        }
        for p in [&mut self.plant, &mut self.controller].into_iter().flatten() {
            p.reap(REAP_TIMEOUT);
        }
        self.bus.take();
    }
}
