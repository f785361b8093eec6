//! `supervisor tune`: changes a running loop from a chosen tick. It asks the run's
//! supervisor over the run's tune socket (`tune_protocol.rs`), which validates the
//! change like the flags it mirrors and hands it to the plant; the plant fixes the tick
//! and announces it to the controller and the injector, so that all three switch at
//! that tick. Prints when the change was scheduled and when it took effect.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;

use common::config::ConfigError;
use common::error::Error;
use common::exit::Exit;
use common::tuning::Change;

use crate::tune_protocol::{socket_path, Reply, Request};

/// `supervisor tune` flags.
#[derive(Debug, clap::Args)]
pub struct TuneArgs {
    /// The live run to change (the id its supervisor printed, or gave with --run-id)
    #[arg(long, value_name = "ID")]
    pub run_id: String,
    #[command(flatten)]
    pub change: Change,
    #[command(flatten)]
    pub fixed: Fixed,
}

/// What a running loop cannot change: each flag is refused in one line.
#[derive(Debug, clap::Args)]
pub struct Fixed {
    #[arg(long, hide = true, value_name = "HZ")]
    rate: Option<String>,
    #[arg(long, hide = true, value_name = "LAW")]
    controller: Option<String>,
    #[arg(long, hide = true, value_name = "T")]
    transport: Option<String>,
    #[arg(long, hide = true, value_name = "SECONDS")]
    duration: Option<String>,
    #[arg(long, hide = true, value_name = "Q")]
    trajectory: Option<String>,
    #[arg(long, hide = true, value_name = "N")]
    substeps: Option<String>,
    #[arg(long, hide = true, value_name = "SET")]
    gains: Option<String>,
    #[arg(long, hide = true, value_name = "F")]
    initial_estimate: Option<String>,
}

impl Fixed {
    /// The first flag given, with why it cannot change while the loop runs.
    fn refusal(&self) -> Option<ConfigError> {
        let why = [
            (&self.rate, "--rate", "the plant's clock, every deadline and the bus's buffers are set for it"),
            (&self.controller, "--controller", "the law's state (its estimates) has no meaning for another law"),
            (&self.transport, "--transport", "the processes are connected over it"),
            (&self.duration, "--duration", "the run's length is fixed at its start"),
            (&self.trajectory, "--trajectory", "the run's trajectory is fixed at its start"),
            (&self.substeps, "--substeps", "the plant's integration is fixed at its start"),
            (&self.gains, "--gains", "a preset is resolved once; change --kd and --gamma instead"),
            (&self.initial_estimate, "--initial-estimate", "the estimates are the law's own state now"),
        ];
        why.into_iter().find_map(|(v, field, reason)| {
            v.as_ref().map(|value| ConfigError {
                field: field.into(),
                value: value.clone(),
                accepted: format!("no change in a running loop ({reason}): start a new run"),
            })
        })
    }
}

/// Runs `supervisor tune`; the exit code says whether the change took effect as asked.
pub fn run(args: &TuneArgs) -> Result<Exit, Error> {
    common::os::bus::validate_run_id(&args.run_id)?;
    if let Some(e) = args.fixed.refusal() {
        return Err(e.into());
    }
    args.change.check_not_empty()?;
    let path = socket_path(&args.run_id);
    let mut conn = UnixStream::connect(&path).map_err(|e| ConfigError {
        field: "--run-id".into(),
        value: args.run_id.clone(),
        accepted: format!("a live run of this user ({}: {e})", path.display()),
    })?;
    let request = serde_json::to_string(&Request { change: args.change.clone() }).expect("a request serialises");
    writeln!(conn, "{request}").map_err(|e| Error::io("send the change", e))?;
    let mut scheduled = None;
    for line in BufReader::new(conn).lines() {
        let line = line.map_err(|e| Error::io("read the supervisor's reply", e))?;
        let reply: Reply =
            serde_json::from_str(&line).map_err(|e| Error::Internal(format!("not a reply of a supervisor: {e}")))?;
        match reply {
            Reply::Refused { error } => {
                eprintln!("error: {error}");
                return Ok(Exit::BadInput);
            }
            Reply::Scheduled { epoch, tick, requested, seen } => {
                let asked = requested.map_or("the next".to_owned(), |k| format!("tick {k}"));
                println!("run {}: change {epoch} scheduled from tick {tick} (asked: {asked}; the supervisor had seen tick {seen})", args.run_id);
                scheduled = Some((tick, requested));
            }
            Reply::Applied { epoch, tick, t } => {
                println!(
                    "run {}: change {epoch} in force from tick {tick} (t = {t:.6} s): {}",
                    args.run_id,
                    args.change.flags()
                );
                return Ok(match scheduled {
                    Some((_, Some(asked))) if asked != tick => {
                        eprintln!("error: change {epoch} took effect at tick {tick}, not at the tick asked ({asked})");
                        Exit::NotAsRecorded
                    }
                    _ => Exit::Success,
                });
            }
            Reply::Ended { reason } => {
                eprintln!("error: the change never took effect: {reason}");
                return Ok(Exit::NotAsRecorded);
            }
        }
    }
    Err(Error::Internal("the supervisor closed the tune socket before the change took effect".into()))
}
