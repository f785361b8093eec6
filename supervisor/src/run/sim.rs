//! `supervisor sim`: the in-process reference loop with the same outputs as a live run.

use common::config::Experiment;
use common::error::Error;
use common::metrics::Metrics;
use common::timing_faults::TimingFaults;

use super::args::RunArgs;
use super::report;

/// Runs the experiment in this process.
pub fn run(args: &RunArgs, exp: &Experiment, faults: &TimingFaults) -> Result<common::exit::Exit, Error> {
    let (mut trace, mut recorder) = super::outputs::open(
        args,
        exp,
        crate::review::recording::Source::Sim,
        format!("sim start: {}", crate::spelling::exp_line(exp)),
    )?;
    let mut metrics = Metrics::new(exp);
    report::before(&metrics);
    let mut write_error = None;
    let started = std::time::Instant::now();
    let outcome = common::sim::run_with_faults(exp, faults, |row| {
        let closed = metrics.add(row);
        if let Some(r) = recorder.as_mut() {
            r.row(row, None, closed);
        }
        if let Some(t) = trace.as_mut() {
            if let Err(e) = t.write(row) {
                write_error.get_or_insert(e);
            }
        }
    });
    let elapsed = started.elapsed().as_secs_f64();
    if let Some(t) = trace.as_mut() {
        if let Err(e) = t.flush() {
            write_error.get_or_insert(e);
        }
    }
    if let Some(e) = write_error {
        return Err(Error::io("--trace: writing failed", e));
    }
    let ticks_per_s = metrics.summary().ticks as f64 / elapsed.max(1e-9);
    report::sim(args, exp, &metrics, recorder, ticks_per_s, outcome.policy, outcome.diverged)
}
