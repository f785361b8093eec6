//! The supervisor's child processes (`plant`, `controller`): spawned from beside the
//! supervisor's own executable with the run's spec, polled without blocking, signalled,
//! and reaped (killed if they do not leave in time).

use std::process::{Child, Command};
use std::time::{Duration, Instant};

use common::error::Error;

use super::supervision::ChildEnd;

/// Refuses to start a run whose `plant` or `controller` (beside this executable) is of
/// another build: asks each for `--version` and compares it with this build.
pub fn check_builds() -> Result<(), Error> {
    let exe = std::env::current_exe().map_err(|e| Error::io("find own executable", e))?;
    for name in ["plant", "controller"] {
        let path = exe.with_file_name(name);
        let out = Command::new(&path)
            .arg("--version")
            .output()
            .map_err(|source| Error::Spawn { program: path.display().to_string(), source })?;
        let text = String::from_utf8_lossy(&out.stdout);
        let line = text.lines().next().unwrap_or("").trim();
        let theirs = line.strip_prefix(name).map(str::trim).filter(|_| out.status.success()).unwrap_or(line);
        let theirs = if theirs.is_empty() { "(no version)" } else { theirs };
        common::version::check(name, theirs, "supervisor")?;
    }
    Ok(())
}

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

    /// CPU time it has used so far, user + system [s], from `/proc/<pid>/stat` (readable
    /// until it is reaped, so also for a child that has just exited). `None` once reaped.
    pub fn cpu_seconds(&self) -> Option<f64> {
        if self.end.is_some() {
            return None;
        }
        cpu_seconds_of(&format!("/proc/{}/stat", self.child.id()))
    }

    /// Resident set size [KiB]; `None` once reaped.
    pub fn rss_kib(&self) -> Option<u64> {
        if self.end.is_some() {
            return None;
        }
        super::progress::rss_kib_of(&format!("/proc/{}/status", self.child.id()))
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

/// User + system CPU time [s] in a `/proc/.../stat` file (fields 14 and 15, clock ticks).
pub fn cpu_seconds_of(stat_path: &str) -> Option<f64> {
    let stat = std::fs::read_to_string(stat_path).ok()?;
    // Fields after the parenthesised command name start at field 3.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    Some(ticks as f64 / hz)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_of_a_busy_process_grows() {
        let before = cpu_seconds_of("/proc/self/stat").unwrap();
        let t0 = std::time::Instant::now();
        let mut x = 0u64;
        while t0.elapsed() < Duration::from_millis(200) {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        let after = cpu_seconds_of("/proc/self/stat").unwrap();
        assert!(after >= before + 0.05, "{before} -> {after}");
    }
}
