//! A live run of this executable as a child (`supervisor <flags> --summary F`), read back
//! through its summary JSON: the hard-rate runs of `bench` and the rows of `sweep --live`.
//! Each run gets its own scratch directory, removed on every path.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use common::error::Error;

/// How a child run ended.
pub struct Finished {
    /// Its exit status.
    pub status: std::process::ExitStatus,
    /// What it wrote to stderr.
    pub stderr: String,
    /// Its summary, if it wrote one (a refused run does not).
    pub summary: Option<common::summary::Summary>,
}

/// A scratch directory, removed when dropped.
pub struct Scratch(pub PathBuf);

impl Scratch {
    /// A fresh directory of this process under the temp dir, named `<tag>-<pid>-<n>`.
    pub fn new(tag: &str) -> Result<Scratch, Error> {
        static N: AtomicUsize = AtomicUsize::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("{tag}-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(format!("create {}", dir.display()), e))?;
        Ok(Scratch(dir))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs `supervisor <args> --summary <scratch>/run.json` to its end.
pub fn run(args: &[String]) -> Result<Finished, Error> {
    let scratch = Scratch::new("cmm-run")?;
    let summary = scratch.0.join("run.json");
    let exe = std::env::current_exe().map_err(|e| Error::io("find own executable", e))?;
    let out = std::process::Command::new(exe)
        .args(args)
        .arg("--summary")
        .arg(&summary)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .output()
        .map_err(|e| Error::io("start a live run", e))?;
    let summary = read_summary(&summary)?;
    Ok(Finished { status: out.status, stderr: String::from_utf8_lossy(&out.stderr).trim().to_owned(), summary })
}

/// The summary a run wrote at `path`; `None` if it wrote none (a refused run). One that
/// is there but does not read as this build's summary is an error.
pub fn read_summary(path: &std::path::Path) -> Result<Option<common::summary::Summary>, Error> {
    if path.exists() {
        common::summary::Summary::read(path).map(Some)
    } else {
        Ok(None)
    }
}
