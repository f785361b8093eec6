//! `supervisor sim`: the in-process reference loop with the same outputs as a live run.

use common::config::Experiment;
use common::error::Error;
use common::metrics::Metrics;
use common::timing_faults::TimingFaults;
use common::tuning::Applied;

use super::args::RunArgs;
use super::report;

/// Runs the experiment in this process.
pub fn run(
    args: &RunArgs,
    exp: &Experiment,
    faults: &TimingFaults,
    schedule: &[Applied],
) -> Result<common::exit::Exit, Error> {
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
    // Each change with the bound D it leaves in force (for the recording's bound line).
    let mut tuned = common::tuning::Tuned::new(exp);
    let bounds: Vec<f64> = schedule
        .iter()
        .map(|a| tuned.schedule(a.epoch, a.tick, &a.change).map(|e| e.disturbance))
        .collect::<Result<_, _>>()?;
    let mut changes = schedule.iter().zip(&bounds).peekable();
    let outcome = common::sim::run_scheduled(exp, faults, schedule, |row| {
        let closed = metrics.add(row);
        if let Some(r) = recorder.as_mut() {
            if let Some((a, d)) = changes.next_if(|(a, _)| a.tick <= row.tick) {
                r.change(a, exp.time_of(a.tick), *d);
            }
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
    // The changes in force by the end (a diverged run stops before the later ones).
    let last = metrics.summary().ticks;
    let in_force: Vec<Applied> = schedule.iter().filter(|a| a.tick < last).cloned().collect();
    report::sim(args, exp, &metrics, recorder, ticks_per_s, outcome, &in_force)
}
