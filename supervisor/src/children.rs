//! The supervisor's child processes (`plant`, `controller`): spawned from beside the
//! supervisor's own executable with the run's spec, polled without blocking, signalled,
//! and reaped (killed if they do not leave in time).

use std::process::{Child, Command};
use std::time::{Duration, Instant};

use common::error::Error;

use crate::supervision::ChildEnd;

/// One child process.
#[derive(Debug)]
pub struct Proc {
    child: Child,
    end: Option<ChildEnd>,
}

impl Proc {
    /// Starts the binary `name` (beside this executable) with `--spec spec_json`.
    pub fn spawn(name: &'static str, spec_json: &str) -> Result<Proc, Error> {
        let exe = std::env::current_exe().map_err(|e| Error::io("find own executable", e))?;
        let path = exe.with_file_name(name);
        let child = Command::new(&path)
            .arg("--spec")
            .arg(spec_json)
            .spawn()
            .map_err(|source| Error::Spawn { program: path.display().to_string(), source })?;
        Ok(Proc { child, end: None })
    }

    /// Non-blocking: has it exited, and how?
    pub fn poll(&mut self) -> Option<ChildEnd> {
        if self.end.is_none() {
            self.end = self.child.try_wait().ok().flatten().map(ChildEnd::of);
        }
        self.end
    }

    /// Sends `sig` unless it has been reaped already (its pid could be reused).
    pub fn signal(&self, sig: libc::c_int) {
        if self.end.is_none() {
            // SAFETY: kill with our own, not yet reaped, child's pid.
            unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
        }
    }

    /// Waits up to `timeout` for it to exit, then kills it; how it ended.
    pub fn reap(&mut self, timeout: Duration) -> Option<ChildEnd> {
        let until = Instant::now() + timeout;
        while self.poll().is_none() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(2));
        }
        if self.poll().is_none() {
            let _ = self.child.kill();
            self.end = self.child.wait().ok().map(ChildEnd::of);
        }
        self.end
    }
}
