//! Who owns a run id. A live run holds an exclusive `flock` on
//! `/tmp/cmm-loop-<uid>/runs/<id>.lock` (its pid inside; `user_dir`) for as long as it runs; the kernel
//! drops the lock when the process dies, however it dies (even SIGKILL). So a second run
//! with the same id is refused while the first is alive, and any run can tell which
//! runs' shared-memory files are orphans: those whose lock nobody holds.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use crate::config::ConfigError;
use crate::error::Error;

/// A held claim on a run id. Dropping it removes the run's shared-memory files and the
/// claim file, then releases the lock.
#[derive(Debug)]
pub struct RunClaim {
    file: File,
    path: PathBuf,
    run_id: String,
}

/// Tries a non-blocking exclusive lock; whether it was taken.
fn try_lock(f: &File) -> bool {
    // SAFETY: flock on a descriptor we own.
    unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) == 0 }
}

fn claim_path(dir: &Path, run_id: &str) -> PathBuf {
    dir.join(format!("{run_id}.lock"))
}

impl RunClaim {
    /// Claims `run_id` in this user's claims (`user_dir::runs`), first removing the
    /// files of dead runs.
    ///
    /// # Errors
    /// [`Error::Input`] naming the id and the pid of the live run holding it.
    pub fn acquire(run_id: &str) -> Result<RunClaim, Error> {
        RunClaim::acquire_in(&crate::os::user_dir::runs(), run_id)
    }

    /// [`RunClaim::acquire`] with the claims in `dir`.
    pub fn acquire_in(dir: &Path, run_id: &str) -> Result<RunClaim, Error> {
        create_private(dir)?;
        sweep_dead_runs(dir);
        let path = claim_path(dir, run_id);
        match lock_exclusive(&path).map_err(|e| Error::io(format!("open {}", path.display()), e))? {
            Err(mut held) => {
                let mut pid = String::new();
                let _ = held.read_to_string(&mut pid);
                Err(ConfigError {
                    field: "--run-id".into(),
                    value: run_id.into(),
                    accepted: format!(
                        "an id no live run holds (process {} runs with it; pick another --run-id)",
                        pid.trim()
                    ),
                }
                .into())
            }
            Ok(mut file) => {
                // A dead run with this very id may have left files behind: ours to remove now.
                crate::os::bus::remove_run_files(run_id);
                file.set_len(0)
                    .and_then(|_| file.rewind())
                    .and_then(|_| write!(file, "{}", std::process::id()))
                    .map_err(|e| Error::io(format!("write {}", path.display()), e))?;
                Ok(RunClaim { file, path, run_id: run_id.to_owned() })
            }
        }
    }

    /// The claimed id.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }
}

impl Drop for RunClaim {
    fn drop(&mut self) {
        crate::os::bus::remove_run_files(&self.run_id);
        // Unlink while still holding the lock, so nobody locks a file about to vanish
        // (and `acquire_in` re-checks the inode for the one who opened it just before).
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.flush();
    }
}

/// Creates a claims directory: this user's own (0700) when it is under `user_dir`, as
/// asked otherwise (tests use a temp dir).
pub(crate) fn create_private(dir: &Path) -> Result<(), Error> {
    let made = if dir.starts_with(crate::os::user_dir::base()) {
        crate::os::user_dir::ensure(dir)
    } else {
        std::fs::create_dir_all(dir)
    };
    made.map_err(|e| Error::io(format!("create {}", dir.display()), e))
}

/// Opens `path` (creating it) and takes its exclusive lock without blocking: `Ok` with
/// the file holding it, or `Err` with the file open but held by another process. A
/// holder unlinks its file while it still holds the lock (`Drop` of the claims), so a
/// lock taken on a file that is no longer at `path` is a lock nobody else can find:
/// then it opens again.
pub(crate) fn lock_exclusive(path: &Path) -> std::io::Result<Result<File, File>> {
    loop {
        let file =
            std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).mode(0o600).open(path)?;
        if !try_lock(&file) {
            return Ok(Err(file));
        }
        let same = match (file.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
            _ => false,
        };
        if same {
            return Ok(Ok(file));
        }
    }
}

/// Removes the shared-memory files and claim files of every run in `dir` whose claim
/// no live process holds (its supervisor died without cleaning up).
pub fn sweep_dead_runs(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(run_id) = name.strip_suffix(".lock") else { continue };
        if crate::os::bus::validate_run_id(run_id).is_err() {
            continue;
        }
        let Ok(f) = File::open(e.path()) else { continue };
        if try_lock(&f) {
            crate::os::bus::remove_run_files(run_id);
            let _ = std::fs::remove_file(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cmm-claim-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_held_id_is_refused_naming_the_holder_and_freed_on_drop() {
        let d = dir("held");
        let first = RunClaim::acquire_in(&d, "claimtest1").unwrap();
        // flock locks belong to the open file description: a second open in this same
        // process conflicts just as another process would.
        let err = RunClaim::acquire_in(&d, "claimtest1").unwrap_err();
        assert!(matches!(err, Error::Input(_)), "{err}");
        let text = err.to_string();
        assert!(text.contains("--run-id = claimtest1") && text.contains(&std::process::id().to_string()), "{text}");
        let other = RunClaim::acquire_in(&d, "claimtest2").expect("another id is free");
        drop(first);
        assert!(!claim_path(&d, "claimtest1").exists(), "the claim file is removed");
        let again = RunClaim::acquire_in(&d, "claimtest1").expect("free again after drop");
        drop((again, other));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_dead_runs_files_are_swept_and_a_live_runs_kept() {
        let d = dir("sweep");
        std::fs::create_dir_all(&d).unwrap();
        // A dead run: its claim file exists, nobody holds the lock, its shm file is left.
        std::fs::write(claim_path(&d, "claimdead"), "999999").unwrap();
        let shm_dead = Path::new("/dev/shm").join(format!("{}x", crate::os::bus::prefix("claimdead")));
        std::fs::write(&shm_dead, b"").unwrap();
        let live = RunClaim::acquire_in(&d, "claimlive").unwrap();
        let shm_live = Path::new("/dev/shm").join(format!("{}x", crate::os::bus::prefix("claimlive")));
        std::fs::write(&shm_live, b"").unwrap();
        sweep_dead_runs(&d);
        assert!(!shm_dead.exists() && !claim_path(&d, "claimdead").exists(), "dead run swept");
        assert!(shm_live.exists() && claim_path(&d, "claimlive").exists(), "live run kept");
        drop(live);
        assert!(!shm_live.exists(), "a run's own files go with its claim");
        let _ = std::fs::remove_dir_all(&d);
    }
}
