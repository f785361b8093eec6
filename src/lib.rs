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
