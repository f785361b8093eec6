//! The error type of every cmm-loop process. Each variant knows its exit code, so no
//! caller classifies an error by its text.

use crate::config::ConfigError;
use crate::exit::Exit;

/// What can go wrong outside the pure code.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad input; the message names the field, the value and what is accepted.
    #[error(transparent)]
    Input(#[from] ConfigError),
    /// The iceoryx2 side failed.
    #[error(transparent)]
    Bus(#[from] crate::os::bus::BusError),
    /// A file or socket operation failed; `what` says which and where.
    #[error("{what}: {source}")]
    Io {
        /// The operation and its path, e.g. `--trace run.csv`.
        what: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A child process could not be started.
    #[error("cannot start {program}: {source}")]
    Spawn {
        /// The executable.
        program: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A process of another build: refused before anything runs.
    #[error("{program} is from another build: {program} {theirs}, {ours_as} {ours} (build all three together: cargo build --release --workspace)")]
    BuildMismatch {
        /// The other process (`plant`, `controller`, `supervisor`).
        program: String,
        /// Its build.
        theirs: String,
        /// This process.
        ours_as: String,
        /// This build.
        ours: String,
    },
    /// Anything else that is internal: a broken protocol, a failed recording.
    #[error("{0}")]
    Internal(String),
}

impl Error {
    /// The exit code this error ends a process with.
    pub fn exit(&self) -> Exit {
        match self {
            Error::Input(_) | Error::BuildMismatch { .. } => Exit::BadInput,
            Error::Bus(_) | Error::Io { .. } | Error::Spawn { .. } | Error::Internal(_) => Exit::Internal,
        }
    }

    /// An I/O error with its context.
    pub fn io(what: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io { what: what.into(), source }
    }
}

/// The result of everything fallible outside the pure code.
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_errors_and_only_they_are_bad_input() {
        let input = Error::from(ConfigError { field: "--rate".into(), value: "0".into(), accepted: "> 0".into() });
        assert_eq!(input.exit(), Exit::BadInput);
        assert_eq!(input.to_string(), "invalid --rate = 0: expected > 0");
        // An internal error whose text happens to start like an input error is still internal.
        assert_eq!(Error::Internal("invalid state".into()).exit(), Exit::Internal);
        assert_eq!(Error::io("--trace x.csv", std::io::Error::other("disk full")).exit(), Exit::Internal);
    }
}
