//! A live run of this executable as a child, read back through its summary: the runs
//! of `bench` and the rows of `sweep --live`. What it runs is data ([`ChildRun`]: the
//! experiment as a TOML file, the live options as the `--live-options` JSON), never
//! argv rebuilt by hand. Each run gets its own scratch directory, removed on every path.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use common::config::ExperimentArgs;
use common::error::Error;
use re_sdk::external::re_uri::ProxyUri;

use super::args::LiveArgs;

/// What a child run is: its experiment, its live options and its outputs.
#[derive(Debug, Clone)]
pub struct ChildRun {
    /// The experiment (written as its `--config` TOML file).
    pub experiment: ExperimentArgs,
    /// Every live option (written as its `--live-options` file).
    pub live: LiveArgs,
    /// `--record`.
    pub record: Option<PathBuf>,
    /// `--viewer`.
    pub viewer: Option<ProxyUri>,
}

impl ChildRun {
    /// Runs it to its end.
    pub fn run(&self) -> Result<Finished, Error> {
        self.start(None)?.finish()
    }

    /// Starts it, inside the network namespace `netns` if given (`ip netns exec`: the
    /// bench's loop across two namespaces), without waiting for it.
    pub fn start(&self, netns: Option<&str>) -> Result<Started, Error> {
        let scratch = Scratch::new("cmm-child")?;
        let config = write_experiment(&scratch.0, &self.experiment)?;
        let options = scratch.0.join("live.json");
        self.live.write(&options)?;
        let summary = scratch.0.join("run.json");
        let exe = std::env::current_exe().map_err(|e| Error::io("find own executable", e))?;
        let mut command = match netns {
            Some(ns) => {
                let mut c = std::process::Command::new("ip");
                c.args(["netns", "exec", ns]).arg(exe);
                c
            }
            None => std::process::Command::new(exe),
        };
        command.arg("--config").arg(&config).arg("--live-options").arg(&options).arg("--summary").arg(&summary);
        if let Some(p) = &self.record {
            command.arg("--record").arg(p);
        }
        if let Some(u) = &self.viewer {
            command.args(["--viewer", &u.to_string()]);
        }
        let child = command
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| Error::io("start a live run", e))?;
        Ok(Started { child, summary, _scratch: scratch })
    }
}

/// A child run started, not yet waited for; its scratch directory lives as long.
pub struct Started {
    child: std::process::Child,
    summary: PathBuf,
    _scratch: Scratch,
}

impl Started {
    /// Waits for its end and reads its summary.
    pub fn finish(self) -> Result<Finished, Error> {
        let out = self.child.wait_with_output().map_err(|e| Error::io("wait for a live run", e))?;
        let stderr = String::from_utf8_lossy(&out.stderr).trim().to_owned();
        // A summary that does not read is an error that still says how the run ended.
        let summary = read_summary(&self.summary)
            .map_err(|e| Error::Internal(format!("{e} (the run ended with {}: {stderr})", out.status)))?;
        Ok(Finished { status: out.status, stderr, summary })
    }
}

/// How a child run ended.
pub struct Finished {
    /// Its exit status.
    pub status: std::process::ExitStatus,
    /// What it wrote to stderr.
    pub stderr: String,
    /// Its summary, if it wrote one (a refused run does not).
    pub summary: Option<common::summary::Summary>,
}

/// Writes `experiment` as `dir/experiment.toml`, the form a child's `--config` reads
/// (same keys as the flags); returns its path.
pub fn write_experiment(dir: &std::path::Path, experiment: &ExperimentArgs) -> Result<PathBuf, Error> {
    let path = dir.join("experiment.toml");
    let text = toml::to_string(experiment).map_err(|e| Error::Internal(format!("experiment as TOML: {e}")))?;
    std::fs::write(&path, text).map_err(|e| Error::io(path.display().to_string(), e))?;
    Ok(path)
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

/// The summary a run wrote at `path`; `None` if it wrote none (a refused run). One that
/// is there but does not read as this build's summary is an error.
pub fn read_summary(path: &std::path::Path) -> Result<Option<common::summary::Summary>, Error> {
    if path.exists() {
        common::summary::Summary::read(path).map(Some)
    } else {
        Ok(None)
    }
}
