//! Two users on one host (real users, made by the test; root needed, skipped with one
//! line otherwise): each runs a realtime run with the same run id at the same time,
//! both complete, and the second cannot open, wake or enter anything of the first's.

mod support;

use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use support::{bin_dir, command, json, scratch, serial};

const PEER: &str = "cmm-loop-peer";

/// The peer user: made for the test, removed with its run files when dropped.
struct Peer {
    ids: (u32, u32),
    made: bool,
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(format!("/tmp/cmm-loop-{}", self.ids.0));
        if self.made {
            let _ = Command::new("userdel").arg(PEER).status();
        }
    }
}

/// The peer user's uid and gid, made if missing.
fn peer() -> Peer {
    let id = |flag: &str| Command::new("id").args([flag, PEER]).output().unwrap();
    let made = !id("-u").status.success();
    if made {
        let made = Command::new("useradd")
            .args(["--system", "--no-create-home", "--shell", "/usr/sbin/nologin", PEER])
            .status()
            .expect("useradd runs");
        assert!(made.success(), "useradd {PEER}");
    }
    let num = |flag: &str| String::from_utf8(id(flag).stdout).unwrap().trim().parse().unwrap();
    Peer { ids: (num("-u"), num("-g")), made }
}

/// The three binaries copied where the peer may run them (the build is under root's
/// home), in a directory of mode 0755.
fn binaries_for_everyone(dir: &Path) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    for name in ["supervisor", "plant", "controller"] {
        // Checks the binary is built and current first.
        let _ = command(name);
        std::fs::copy(bin_dir().join(name), bin.join(name)).unwrap();
    }
    for d in [dir, &bin] {
        std::fs::set_permissions(d, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    bin
}

/// Whether `uid` can do `script` (a shell command) — it must not reach the other's run.
fn can((uid, gid): (u32, u32), script: &str) -> bool {
    Command::new("sh").args(["-c", script]).uid(uid).gid(gid).stderr(Stdio::null()).status().unwrap().success()
}

#[test]
fn two_users_run_side_by_side_and_neither_reaches_the_others_run() {
    if !support::root_or_skip("two_users_run_side_by_side_and_neither_reaches_the_others_run", "to make a second user")
    {
        return;
    }
    let _g = serial();
    let dir = scratch("two_users");
    let guard = peer();
    let peer = guard.ids;
    let bin = binaries_for_everyone(&dir);
    let out = dir.join("peer-out");
    std::fs::create_dir_all(&out).unwrap();
    std::os::unix::fs::chown(&out, Some(peer.0), Some(peer.1)).unwrap();
    let run = |exe: &Path, out: &Path, ids: Option<(u32, u32)>| {
        let mut c = Command::new(exe);
        c.args(["--run-id", "t-two-users", "--duration", "3", "--rt"])
            .args(["--summary", out.join("run.json").to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        if let Some((uid, gid)) = ids {
            c.uid(uid).gid(gid).env("HOME", out);
        }
        c.spawn().unwrap()
    };
    let mine = run(&bin.join("supervisor"), &dir, None);
    let theirs = run(&bin.join("supervisor"), &out, Some(peer));
    // While both run: the peer can neither enter root's directory nor open (or map,
    // or wake) root's inboxes and segments, which carry root's uid in their names.
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let inbox = format!("/dev/shm/{}futex_cmm_inbox_plant", common::os::bus::prefix("t-two-users"));
    assert!(Path::new(&inbox).exists(), "root's run has its inbox {inbox}");
    assert!(!can(peer, &format!("exec 3<> {inbox}")), "the peer opened root's inbox {inbox}");
    assert!(!can(peer, &format!("exec 3< {inbox}")), "the peer read root's inbox {inbox}");
    let root_dir = common::os::user_dir::base();
    assert!(!can(peer, &format!("ls {}", root_dir.display())), "the peer listed {}", root_dir.display());
    let segments: Vec<String> = common::os::bus::leftover_shm("t-two-users");
    assert!(!segments.is_empty());
    for f in &segments {
        assert!(!can(peer, &format!("exec 3< /dev/shm/{f}")), "the peer read root's /dev/shm/{f}");
    }
    for (name, child) in [("root", mine), (PEER, theirs)] {
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{name}'s run: {}", String::from_utf8_lossy(&o.stderr));
    }
    for summary in [dir.join("run.json"), out.join("run.json")] {
        assert_eq!(json(&summary)["tracking"]["ticks"], 3000, "{}", summary.display());
    }
    let theirs = PathBuf::from(format!("/tmp/cmm-loop-{}", peer.0));
    let m = std::fs::metadata(&theirs).unwrap();
    assert_eq!(m.permissions().mode() & 0o777, 0o700, "{} is the peer's alone", theirs.display());
}
