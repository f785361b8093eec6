//! `supervisor replay`: re-runs a recorded run in this process from its trace and its
//! summary (`common::replay`) and says "identical" or the first tick and column that
//! differ (exit 11).

use std::path::PathBuf;

use common::error::Error;
use common::exit::Exit;
use common::replay::{self, Verdict};

/// `supervisor replay` flags.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The run's trace (`--trace` of the run): which samples the plant applied, per tick
    #[arg(long, value_name = "FILE.csv")]
    pub trace: PathBuf,
    /// The run's summary (`--summary` of the run): its experiment and changes
    #[arg(long, value_name = "FILE.json")]
    pub summary: PathBuf,
}

fn read_rows(path: &PathBuf) -> Result<(Vec<String>, Vec<replay::Row>), Error> {
    let bad = |e: String| common::config::ConfigError {
        field: "--trace".into(),
        value: path.display().to_string(),
        accepted: format!("a trace a run wrote ({e})"),
    };
    let mut rd = csv::Reader::from_path(path).map_err(|e| bad(e.to_string()))?;
    let names = rd.headers().map_err(|e| bad(e.to_string()))?.iter().map(str::to_owned).collect();
    let mut rows = Vec::new();
    for rec in rd.records() {
        rows.push(rec.map_err(|e| bad(e.to_string()))?.iter().map(str::to_owned).collect());
    }
    Ok((names, rows))
}

/// Runs `supervisor replay`.
pub fn run(args: &ReplayArgs) -> Result<Exit, Error> {
    let summary = common::summary::Summary::read(&args.summary)?;
    if summary.misses.controller_restarts > 0 {
        return Err(Error::Internal(format!(
            "{}: the controller was restarted {} times; a restart resumes from estimates the trace does not hold",
            args.summary.display(),
            summary.misses.controller_restarts
        )));
    }
    let (names, rows) = read_rows(&args.trace)?;
    let started = std::time::Instant::now();
    let verdict = replay::replay(&summary.experiment, &summary.tuning, &names, &rows)
        .map_err(|e| Error::Internal(format!("{}: cannot replay: {e}", args.trace.display())))?;
    let seconds = started.elapsed().as_secs_f64();
    match verdict {
        Verdict::Identical(c) => {
            println!(
                "identical: {} ticks replayed in {seconds:.2} s, every field as recorded ({} held controls, {} held disturbances, {} ticks in the safe state, {} changes)",
                c.ticks, c.held_controls, c.held_disturbances, c.safe_ticks, c.changes
            );
            Ok(Exit::Success)
        }
        Verdict::Differs(d) => {
            println!("differs: {d}");
            Ok(Exit::NotAsRecorded)
        }
    }
}
