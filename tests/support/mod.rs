//! Support of the end-to-end tests (each test file says `mod support;`): where the real
//! binaries are (and that they are not older than the sources), a scratch directory
//! per test, the machine-wide lock that serializes tests running processes, and
//! process inspection through /proc.

#![allow(dead_code)] // each test file uses a different part

pub mod certs;
pub mod hosts;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::SystemTime;

/// The directory holding the workspace's binaries: where cargo put `supervisor`
/// (`plant` and `controller` are built beside it).
pub fn bin_dir() -> PathBuf {
    // This test runs as target/<profile>/deps/<test>-<hash>; the binaries are two up.
    let exe = std::env::current_exe().expect("the test's own path");
    exe.parent().and_then(Path::parent).expect("target/<profile>").to_path_buf()
}

/// The newest modification time of the Rust sources binary `name` is built from
/// (`common` and its own package: cargo relinks it exactly when one of these changed).
fn newest_source(name: &str) -> SystemTime {
    fn walk(dir: &Path, newest: &mut SystemTime) {
        let Ok(rd) = std::fs::read_dir(dir) else { return };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, newest);
            } else if p.extension().is_some_and(|x| x == "rs") {
                if let Ok(t) = e.metadata().and_then(|m| m.modified()) {
                    *newest = (*newest).max(t);
                }
            }
        }
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root");
    let mut newest = SystemTime::UNIX_EPOCH;
    // The tests' own hostile peer lives among them.
    let own = if name == "intruder" { "tests/bin".to_owned() } else { format!("{name}/src") };
    for member in ["common/src", &own] {
        walk(&root.join(member), &mut newest);
    }
    newest
}

/// A command for one of the workspace's binaries (`supervisor`, `plant`, `controller`,
/// and the tests' `intruder`).
/// Panics when the binary is missing or older than a source: `cargo test -p supervisor`
/// alone rebuilds only `supervisor`, and a stale `plant` would test yesterday's code.
pub fn command(name: &str) -> Command {
    let path = bin_dir().join(name);
    let build = "run `cargo build --release --workspace --all-targets` first (scripts/test.sh does)";
    let built = std::fs::metadata(&path).and_then(|m| m.modified());
    let Ok(built) = built else { panic!("{} is not built: {build}", path.display()) };
    assert!(built >= newest_source(name), "{} is older than its sources: {build}", path.display());
    Command::new(path)
}

/// A free TCP port P on `ip` whose next port is free too (both bound, then released for
/// the run to take): a supervisor listening on P puts its plant on P + 1, and refuses
/// the run when that one is busy (seen once in CI: the controller then found nobody).
pub fn free_port(ip: &str) -> u16 {
    loop {
        let first = std::net::TcpListener::bind((ip, 0)).unwrap();
        let port = first.local_addr().unwrap().port();
        if port < u16::MAX && std::net::TcpListener::bind((ip, port + 1)).is_ok() {
            return port;
        }
    }
}

/// Starts `supervisor` (the command `c`, on this host or in a namespace) on a lockstep
/// run over Zenoh listening on `listen`, waiting for a controller started by hand
/// (`--remote-controller`), with `extra` flags, writing its trace and summary to
/// `csv` and `sum`; its stderr piped.
pub fn waiting_for_a_controller<I, S>(
    mut c: Command,
    run_id: &str,
    listen: &str,
    extra: I,
    csv: &Path,
    sum: &Path,
) -> std::process::Child
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    use std::process::Stdio;
    c.args(["--transport", "zenoh", "--clock", "lockstep", "--remote-controller", "--run-id", run_id])
        .args(["--listen", listen])
        .args(extra)
        .args(["--trace", csv.to_str().unwrap(), "--summary", sum.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("supervisor starts")
}

/// Runs `supervisor` with `args` to completion.
pub fn supervisor(args: &[&str]) -> Output {
    command("supervisor").args(args).output().expect("supervisor runs")
}

/// The trace of `supervisor sim ARGS`, written as `DIR/NAME.sim.csv`: the reference a
/// live run must reproduce byte for byte.
pub fn sim_trace(dir: &Path, name: &str, args: &[&str]) -> Vec<u8> {
    let csv = dir.join(format!("{name}.sim.csv"));
    let out = supervisor(&[&["sim"], args, &["--trace", csv.to_str().unwrap()]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::read(csv).unwrap()
}

/// A fresh, empty scratch directory for one test, under this user's own directory (a
/// second user of the machine cannot remove or write another's).
pub fn scratch(test: &str) -> PathBuf {
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    let dir = std::env::temp_dir().join(format!("cmm-loop-tests-{uid}")).join(test);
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
    use std::os::unix::fs::PermissionsExt;
    // One lock for every user of the machine: whoever makes the directory and the file
    // opens them to all (a shared /tmp), and flock needs no write access to the file.
    let dir = std::env::temp_dir().join("cmm-loop-tests");
    std::fs::create_dir_all(&dir).expect("lock dir");
    let open_to_all = |p: &Path, mode: u32| {
        let _ = std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode));
    };
    open_to_all(&dir, 0o1777);
    let path = dir.join(".e2e.lock");
    let f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .or_else(|_| std::fs::File::open(&path))
        .expect("lock file");
    open_to_all(&path, 0o666);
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

/// Files of run `run_id` left in `/dev/shm` or in this user's iceoryx2 root (its nodes'
/// directories included).
pub fn shm_files(run_id: &str) -> Vec<String> {
    common::os::bus::leftover_files(run_id).iter().map(|p| p.display().to_string()).collect()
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

/// Whether the file at `path` exists and is longer than `bytes` (a run's trace has begun).
pub fn longer_than(path: impl AsRef<Path>, bytes: u64) -> bool {
    std::fs::metadata(path).map(|m| m.len() > bytes).unwrap_or(false)
}

/// A JSON file (a summary, a sweep's rows) the run must have written.
pub fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).expect("JSON written");
    let value: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    // A run's summary is read as the one typed definition first: a missing, renamed or
    // unknown field fails here, before any test looks a key up.
    if value.get("schema").is_some() {
        if let Err(e) = common::summary::Summary::from_json(&path.display().to_string(), &text) {
            panic!("{e}");
        }
    }
    value
}

/// A run's summary, as the one typed definition reads it.
pub fn summary(path: &Path) -> common::summary::Summary {
    common::summary::Summary::read(path).unwrap_or_else(|e| panic!("{e}"))
}

/// The `rerun` CLI: `$RERUN_CLI`, else `rerun` on the PATH.
pub fn rerun_cli() -> std::path::PathBuf {
    if let Ok(p) = std::env::var("RERUN_CLI") {
        return p.into();
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .map(|d| d.join("rerun"))
        .find(|p| p.exists())
        .expect("the rerun CLI is needed: pip install rerun-sdk==0.36.3 (see README), or set RERUN_CLI")
}

/// Whether this test runs as root. When it does not, prints one line, `skipped: TEST
/// needs root (WHY)`, straight to stderr (past the test harness's capture, so a
/// passing run shows it; scripts/test.sh counts these lines), and the test returns.
pub fn root_or_skip(test: &str, why: &str) -> bool {
    use std::io::Write;
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        return true;
    }
    let _ = writeln!(std::io::stderr(), "skipped: {test} needs root ({why})");
    false
}
