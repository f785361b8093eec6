//! A run's per-tick outputs (the trace and the recording), opened before it starts.

use common::config::Experiment;
use common::error::Error;
use common::trace::TraceWriter;

use super::args::RunArgs;
use crate::review::recording::{Level, Recorder, Source, Targets};

/// The per-tick outputs of a run, opened.
pub type Outputs = (Option<TraceWriter<std::fs::File>>, Option<Recorder>);

/// Creates the trace file and starts the recording (with a first event saying `start`),
/// before anything runs.
pub fn open(args: &RunArgs, exp: &Experiment, source: Source, start: String) -> Result<Outputs, Error> {
    let trace = match &args.trace {
        Some(p) => {
            Some(TraceWriter::create(p, exp.controller).map_err(|e| Error::io(format!("--trace {}", p.display()), e))?)
        }
        None => None,
    };
    let targets = Targets { file: args.record.clone(), viewer: args.viewer.clone() };
    let mut recorder = Recorder::start(&targets, exp, source)?;
    if let Some(r) = recorder.as_mut() {
        r.event(0, 0.0, Level::Info, start);
    }
    Ok((trace, recorder))
}
