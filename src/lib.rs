//! Helpers for the end-to-end tests in `tests/`: where the real binaries are, and a
//! scratch directory per test.

use std::path::PathBuf;
use std::process::{Command, Output};

/// The directory holding the workspace's binaries (`target/<profile>`), found from the
/// running test executable (`target/<profile>/deps/<test>`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent().and_then(|d| d.parent()).expect("target/<profile>").to_path_buf()
}

/// A command for one of the workspace's binaries (`supervisor`, `plant`, `controller`).
pub fn command(name: &str) -> Command {
    let path = bin_dir().join(name);
    assert!(path.exists(), "{} is not built: run `cargo build --release --workspace` first", path.display());
    Command::new(path)
}

/// Runs `supervisor` with `args` to completion.
pub fn supervisor(args: &[&str]) -> Output {
    command("supervisor").args(args).output().expect("supervisor runs")
}

/// A fresh, empty scratch directory for one test.
pub fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join("cmm-loop-tests").join(test);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Holds the machine-wide lock for end-to-end tests that run processes: on a 2-core
/// machine two live loops at once would disturb each other's timing, so every such test
/// (in any test binary) takes this first. Released on drop.
pub struct Serial {
    _lock: std::fs::File,
}

/// Takes the end-to-end lock (blocks until it is free).
pub fn serial() -> Serial {
    use std::os::fd::AsRawFd;
    let dir = std::env::temp_dir().join("cmm-loop-tests");
    std::fs::create_dir_all(&dir).expect("lock dir");
    let f = std::fs::File::create(dir.join(".e2e.lock")).expect("lock file");
    // SAFETY: flock on a file descriptor we own.
    let rc = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) };
    assert_eq!(rc, 0, "flock failed");
    Serial { _lock: f }
}

/// Pids of the live children of `parent` (from /proc).
pub fn children_of(parent: u32) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else { return out };
    for e in rd.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // Field 4 (ppid) follows the parenthesised command name.
        if let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) {
            let fields: Vec<&str> = rest.split_whitespace().collect();
            if fields.get(1).and_then(|p| p.parse::<u32>().ok()) == Some(parent) && fields.first() != Some(&"Z") {
                out.push(pid);
            }
        }
    }
    out
}

/// Whether process `pid` still exists (and is not a zombie).
pub fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| s.rsplit_once(')').map(|(_, r)| !r.trim_start().starts_with('Z')).unwrap_or(false))
        .unwrap_or(false)
}

/// Files of run `run_id` left in `/dev/shm`.
pub fn shm_files(run_id: &str) -> Vec<String> {
    common::bus::leftover_shm(run_id)
}

/// Waits (up to 5 s) until `parent` has `n` live children and `ready()` holds; returns
/// the children found.
pub fn wait_for_children(parent: u32, n: usize, ready: impl Fn() -> bool) -> Vec<u32> {
    let mut kids = Vec::new();
    for _ in 0..200 {
        std::thread::sleep(std::time::Duration::from_millis(25));
        kids = children_of(parent);
        if kids.len() == n && ready() {
            break;
        }
    }
    kids
}
