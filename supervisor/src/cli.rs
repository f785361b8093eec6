//! The supervisor's command line: `supervisor sim [flags]` runs the reference loop in
//! one process; `supervisor [flags]` runs the live loop. Both share the experiment flags.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use common::config::{check_writable, ConfigError, Experiment, ExperimentArgs};

/// cmm-loop supervisor: runs the CMM and its adaptive controller, injects disturbances,
/// measures the loop and writes what happened.
#[derive(Debug, Parser)]
#[command(name = "supervisor", version, args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The whole loop in one process: the reference the live processes reproduce.
    Sim(RunArgs),
}

/// What every run takes: the experiment and where its outputs go.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub experiment: ExperimentArgs,
    /// Experiment file (TOML, same keys as the flags; flags win)
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Write one CSV row per tick
    #[arg(long, value_name = "FILE.csv")]
    pub trace: Option<PathBuf>,
    /// Write a machine-readable summary
    #[arg(long, value_name = "FILE.json")]
    pub summary: Option<PathBuf>,
}

impl RunArgs {
    /// Resolves and validates the experiment and checks every output path, so that bad
    /// input fails before anything starts.
    pub fn resolve(&self) -> Result<Experiment, ConfigError> {
        let exp = self.experiment.clone().resolve_with_file(self.config.as_deref())?;
        if let Some(p) = &self.trace {
            check_writable("--trace", p)?;
        }
        if let Some(p) = &self.summary {
            check_writable("--summary", p)?;
        }
        Ok(exp)
    }
}

/// Parses the command line; a usage error becomes one line on stderr and exit code 2
/// (help and version print as usual).
pub fn parse() -> Cli {
    match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            let text = e.to_string();
            let line = text
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with("Usage:") && !l.starts_with("For more information"))
                .collect::<Vec<_>>()
                .join(" ");
            eprintln!("{line}");
            std::process::exit(2);
        }
    }
}
