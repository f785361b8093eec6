//! `supervisor sim`: the in-process reference loop with the same outputs as a live run.

use std::io::Write;

use common::config::Experiment;
use common::metrics::Metrics;

use crate::cli::RunArgs;
use crate::recording::Level;
use crate::summary;

/// Runs the experiment in this process; returns the exit code.
pub fn run(args: &RunArgs, exp: &Experiment) -> Result<(), String> {
    let (mut trace, mut recorder) = args.open_outputs(exp, false, format!("sim start: {}", exp_line(exp)))?;
    let mut metrics = Metrics::new(exp);
    let mut write_error = None;
    let started = std::time::Instant::now();
    common::sim::run(exp, |row| {
        metrics.add(row);
        if let Some(r) = recorder.as_mut() {
            r.row(row, None);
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
        return Err(format!("--trace: writing failed: {e}"));
    }
    let tracking = metrics.summary();
    let recording = recorder.map(|mut r| {
        r.event(
            tracking.ticks.saturating_sub(1),
            exp.time_of(tracking.ticks.saturating_sub(1)),
            Level::Info,
            "sim end",
        );
        r.finish()
    });
    let mut out = std::io::stdout().lock();
    let _ = writeln!(
        out,
        "sim: {} ({:.0} ticks/s in this process)",
        exp_line(exp),
        tracking.ticks as f64 / elapsed.max(1e-9)
    );
    let _ = writeln!(out, "{}", plant_line(exp));
    let _ = tracking.print(&mut out);
    if let Some(r) = &recording {
        let _ = writeln!(out, "{}", crate::recording::describe(r));
    }
    if let Some(p) = &args.summary {
        let json = serde_json::json!({ "mode": "sim", "experiment": exp, "plant": plant_json(exp), "tracking": tracking, "recording": recording });
        summary::write(p, &json)?;
    }
    Ok(())
}

/// The name a value has on the command line and in files (its serde name).
pub fn kebab<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|j| j.as_str().map(str::to_owned)).unwrap_or_default()
}

/// One line naming the experiment.
pub fn exp_line(exp: &Experiment) -> String {
    format!(
        "{} law, D = {}, {} profile, {} Hz for {} s",
        kebab(&exp.controller),
        exp.disturbance,
        kebab(&exp.profile),
        exp.rate,
        exp.duration
    )
}

/// The derived geometry and parameters, for the summary (Table I leaves l1, l2, I_CM out).
pub fn plant_json(exp: &Experiment) -> serde_json::Value {
    serde_json::json!({ "geometry": exp.plant.geometry(), "a": exp.params().a })
}

/// One line with the derived geometry.
pub fn plant_line(exp: &Experiment) -> String {
    let g = exp.plant.geometry();
    format!(
        "plant                l1 = {:.6} m, l2 = {:.6} m, I_CM = {:.6} kg·m² (l_a from {})",
        g.l1,
        g.l2,
        g.i_cm,
        kebab(&exp.plant.l_a_from)
    )
}
