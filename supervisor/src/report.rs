//! What a run tells its user at the end, in one place: the printed summary and the
//! machine-readable `--summary FILE.json` of `sim` and of live runs, the fault line,
//! and the names of experiment values as the command line spells them.

use std::io::Write;
use std::path::Path;

use common::config::Experiment;
use common::divergence::Divergence;
use common::error::Error;
use common::exit::Exit;
use common::live::LiveOptions;
use common::metrics::Metrics;
use common::plant_policy::Counters;
use common::rt;

use crate::cli::{LiveArgs, RunArgs};
use crate::histograms::Kind;
use crate::injector::InjectorReport;
use crate::ledger::Ledger;
use crate::recording::{Level, Recorder};
use crate::supervision::Fault;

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

/// Writes `json` to `path`, pretty-printed.
pub fn write_json(path: &Path, json: &serde_json::Value) -> Result<(), Error> {
    let text = serde_json::to_string_pretty(json).expect("summary serialises");
    std::fs::write(path, text + "\n").map_err(|e| Error::io(format!("--summary {}", path.display()), e))
}

/// The end of `supervisor sim`: closes the recording, prints, writes the summary.
pub fn sim(
    args: &RunArgs,
    exp: &Experiment,
    metrics: &Metrics,
    recorder: Option<Recorder>,
    ticks_per_s: f64,
    scripted: Option<Counters>,
    diverged: Option<(u64, Divergence)>,
) -> Result<Exit, Error> {
    let tracking = metrics.summary();
    let last = tracking.ticks.saturating_sub(1);
    let diverged_line = diverged.map(|(k, d)| format!("diverged at tick {k}, t = {:.6} s: {d}", exp.time_of(k)));
    let recording = recorder.map(|mut r| {
        match &diverged_line {
            Some(line) => r.event(last, exp.time_of(last), Level::Error, line.clone()),
            None => r.event(last, exp.time_of(last), Level::Info, "sim end"),
        }
        r.finish()
    });
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "sim: {} ({ticks_per_s:.0} ticks/s in this process)", exp_line(exp));
    if let Some(c) = &scripted {
        let _ = writeln!(
            out,
            "scripted misses      {} control (longest run {}), {} disturbance",
            c.misses, c.longest_miss_run, c.disturbance_misses
        );
    }
    let _ = writeln!(out, "{}", plant_line(exp));
    let _ = tracking.print(&mut out);
    if let Some(r) = &recording {
        let _ = writeln!(out, "{}", crate::recording::describe(r));
    }
    if let Some(p) = &args.summary {
        let misses = scripted.map(|c| {
            serde_json::json!({ "control": c.misses, "disturbance": c.disturbance_misses, "longest_run": c.longest_miss_run })
        });
        let diverged = diverged.map(|(k, d)| {
            serde_json::json!({ "tick": k, "t": exp.time_of(k), "what": d.what, "value": d.value.to_string() })
        });
        let json = serde_json::json!({ "mode": "sim", "experiment": exp, "plant": plant_json(exp), "scripted_misses": misses, "diverged": diverged, "tracking": tracking, "recording": recording });
        write_json(p, &json)?;
    }
    if let Some(line) = diverged_line {
        eprintln!("error: {line}");
        return Ok(Exit::Diverged);
    }
    Ok(Exit::Success)
}

/// CPU time each part of a live run used [s] (`None`: not measured).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct CpuSeconds {
    /// The plant process.
    pub plant: Option<f64>,
    /// The controller process (the last one, after restarts).
    pub controller: Option<f64>,
    /// The disturbance injector thread.
    pub injector: Option<f64>,
    /// The supervisor's other threads (main, recorder).
    pub supervisor: Option<f64>,
}

/// How a live run ended.
pub struct Ended {
    /// Why it ended early, if it did.
    pub fault: Option<Fault>,
    /// Ctrl-C or SIGTERM ended it.
    pub stopped_by_signal: bool,
    /// Controller restarts.
    pub restarts: u32,
    /// What the disturbance injector did (`D > 0`).
    pub injector: Option<InjectorReport>,
    /// CPU time of each part.
    pub cpu: CpuSeconds,
}

/// The end of a live run: closes trace and recording, prints the timing table, the
/// misses and the tracking, writes the summary and the histograms; the exit code.
pub fn live(
    args: &RunArgs,
    live_args: &LiveArgs,
    exp: &Experiment,
    live: &LiveOptions,
    run_id: &str,
    mut ledger: Ledger,
    ended: Ended,
) -> Result<Exit, Error> {
    let Ended { fault, stopped_by_signal, restarts, injector, cpu } = ended;
    let rt_injector = injector.map(|i| rt::describe(i.rt_granted));
    let trace_error = ledger.finish_trace();
    let tracking = ledger.metrics.summary();
    let last = ledger.last_state.unwrap_or_default();
    let recording = ledger.recorder.take().map(|mut r| {
        let k = tracking.ticks.saturating_sub(1);
        match &fault {
            Some(f) => r.event(k, exp.time_of(k), Level::Error, format!("fault: {f}")),
            None => r.event(k, exp.time_of(k), Level::Info, format!("end after {} ticks", tracking.ticks)),
        }
        r.histograms(ledger.timing.bars());
        r.finish()
    });
    let timing = &ledger.timing;
    let (rt_plant, rt_controller) = (rt::describe(ledger.rt_plant), rt::describe(ledger.rt_controller));
    let mut out = std::io::stdout().lock();
    let _ = writeln!(
        out,
        "live: {} law, D = {}, {} Hz, {} clock, wait {}, over {}, run id {}{}",
        kebab(&exp.controller),
        exp.disturbance,
        exp.rate,
        kebab(&live.clock),
        kebab(&live.wait),
        kebab(&live.transport),
        run_id,
        if stopped_by_signal { " (stopped early by signal)" } else { "" }
    );
    if live.rt_setup() != rt::Setup::Off {
        let inj = rt_injector.as_ref().map(|r| format!("; injector {r}")).unwrap_or_default();
        let on = live.loop_cpu.map(|c| format!(" (loop on CPU {c})")).unwrap_or_default();
        let _ = writeln!(out, "real-time granted{on}: plant {rt_plant}; controller {rt_controller}{inj}");
    }
    let _ = timing.print(&mut out);
    let f = &ledger.faults;
    let _ = writeln!(
        out,
        "deadline misses      {} control ({:.3} %), {} disturbance, longest run {}, overruns {}, safe-state entries {}, rejected controls {}, controller restarts {}",
        last.misses,
        100.0 * last.misses as f64 / tracking.ticks.max(1) as f64,
        last.disturbance_misses,
        last.longest_miss_run,
        last.overruns,
        f.safe_state_entries,
        last.rejected,
        restarts
    );
    let max_behind_ms =
        if timing.count(Kind::WakeLateness) > 0 { timing.max(Kind::WakeLateness) as f64 / 1e6 } else { 0.0 };
    if last.overruns > 0 {
        let _ = writeln!(
            out,
            "behind schedule      {} ticks started more than a period late; at most {:.3} ms behind (bound --max-lag-ms {})",
            last.overruns, max_behind_ms, live.max_lag_ms
        );
    }
    let s = |v: Option<f64>| v.map(|v| format!("{v:.2} s")).unwrap_or_else(|| "–".into());
    let _ = writeln!(
        out,
        "cpu time             plant {}, controller {}, injector {}, supervisor {} (run of {:.2} s)",
        s(cpu.plant),
        s(cpu.controller),
        s(cpu.injector),
        s(cpu.supervisor),
        tracking.ticks as f64 * exp.period()
    );
    let _ = writeln!(out, "{}", plant_line(exp));
    let _ = tracking.print(&mut out);
    if let Some(r) = &recording {
        let _ = writeln!(out, "{}", crate::recording::describe(r));
    }
    if let Some(f) = &fault {
        eprintln!("error: {f}");
    }
    if let Some(p) = &args.summary {
        let json = serde_json::json!({
            "mode": "live",
            "run_id": run_id,
            "experiment": exp,
            "plant": plant_json(exp),
            "live": live,
            "stopped_by_signal": stopped_by_signal,
            "fault": fault.as_ref().map(|f| serde_json::json!({"code": f.exit().code(), "message": f.to_string()})),
            "misses": {
                "control": last.misses,
                "disturbance": last.disturbance_misses,
                "longest_run": last.longest_miss_run,
                "overruns": last.overruns,
                "safe_state_entries": f.safe_state_entries,
                "first_miss_tick": f.first_miss_tick,
                "first_safe_state_tick": f.first_safe_state_tick,
                "last_control_before_safe_state": f.last_control_before_safe_state,
                "rejected_controls": last.rejected,
                "out_of_order_states": f.out_of_order_states,
                "controller_restarts": restarts,
            },
            "behind_schedule": { "ticks_more_than_a_period_late": last.overruns, "max_ms": max_behind_ms, "bound_ms": live.max_lag_ms, "sustained_hz": ledger.sustained_rate() },
            "rt_granted": { "plant": rt_plant, "controller": rt_controller, "injector": rt_injector },
            "disturbances_sent": injector.map(|i| i.answered),
            "cpu_seconds": cpu,
            "histograms": timing.rows(),
            "max_applied_disturbance_norm": ledger.max_applied_d,
            "tracking": tracking,
            "recording": recording,
        });
        write_json(p, &json)?;
    }
    if let Some(dir) = &live_args.histograms {
        timing.write_hgrm(dir).map_err(|e| Error::io(format!("--histograms {}", dir.display()), e))?;
    }
    if let Some(e) = trace_error {
        return Err(Error::io("--trace: writing failed", e));
    }
    Ok(fault.map(|f| f.exit()).unwrap_or(Exit::Success))
}
