//! What a run tells its user at the end, in one place: the printed summary and the
//! machine-readable `--summary FILE.json` of `sim` and of live runs, and the fault line.

use std::io::Write;
use std::path::Path;

use common::config::Experiment;
use common::divergence::Divergence;
use common::error::Error;
use common::exit::Exit;
use common::metrics::Metrics;
use common::options::LiveOptions;
use common::os::rt;
use common::summary::{self, Summary};

use crate::spelling::{exp_line, kebab};

use super::args::{LiveArgs, RunArgs};
use super::injector::InjectorReport;
use super::ledger::Ledger;
use super::supervision::Fault;
use crate::histograms::Kind;
use crate::review::recording::{Level, Recorder};

/// The derived geometry and parameters, for the summary (Table I leaves l1, l2, I_CM out).
pub fn plant_report(exp: &Experiment) -> summary::PlantReport {
    summary::PlantReport { geometry: exp.plant.geometry(), a: exp.params().a.to_vec() }
}

/// The summary's form of a divergence at tick `k`.
pub fn diverged_report(exp: &Experiment, k: u64, d: &Divergence) -> summary::Diverged {
    summary::Diverged { tick: k, t: exp.time_of(k), what: d.what.to_owned(), value: d.value.to_string() }
}

/// One line of what the plant's policy did, `None` when it did nothing.
pub fn policy_line(p: &summary::Policy) -> Option<String> {
    let quiet = p.control == 0 && p.disturbance == 0 && p.safe_state_entries == 0 && p.rejected_disturbances == 0;
    let at = |k: Option<u64>| k.map(|k| format!(" (first at tick {k})")).unwrap_or_default();
    (!quiet).then(|| {
        format!(
            "plant policy         {} control misses{} (longest run {}), {} disturbance misses, {} rejected controls{}, {} rejected disturbances, {} safe-state entries{}",
            p.control,
            at(p.first_miss_tick),
            p.longest_run,
            p.disturbance,
            p.rejected_controls,
            at(p.first_rejected_tick),
            p.rejected_disturbances,
            p.safe_state_entries,
            at(p.first_safe_state_tick)
        )
    })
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

/// Writes `summary` to `path`.
pub fn write_summary(path: &Path, summary: &Summary) -> Result<(), Error> {
    std::fs::write(path, summary.to_json() + "\n").map_err(|e| Error::io(format!("--summary {}", path.display()), e))
}

/// Before a run: what its adaptation can be expected to learn (IV.A and IV.B), one line.
pub fn before(metrics: &Metrics) {
    if let Some(a) = metrics.expected_identifiability() {
        println!("{}", a.line);
    }
}

/// The end of `supervisor sim`: closes the recording, prints, writes the summary.
pub fn sim(
    args: &RunArgs,
    exp: &Experiment,
    metrics: &Metrics,
    recorder: Option<Recorder>,
    ticks_per_s: f64,
    outcome: common::sim::Outcome,
    tuning: &[common::tuning::Applied],
) -> Result<Exit, Error> {
    let common::sim::Outcome { policy, diverged, .. } = outcome;
    let tracking = metrics.summary();
    let last = tracking.ticks.saturating_sub(1);
    let diverged_line = diverged.map(|(k, d)| format!("diverged at tick {k}, t = {:.6} s: {d}", exp.time_of(k)));
    let recording = recorder.map(|mut r| {
        match &diverged_line {
            Some(line) => r.event(last, exp.time_of(last), Level::Error, line.clone()),
            None => r.event(last, exp.time_of(last), Level::Info, "sim end"),
        }
        r.changes(tuning);
        r.finish()
    });
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "sim: {} ({ticks_per_s:.0} ticks/s in this process)", exp_line(exp));
    if let Some(line) = policy_line(&policy) {
        let _ = writeln!(out, "{line}");
    }
    print_changes(tuning, exp, &mut out);
    let _ = writeln!(out, "{}", plant_line(exp));
    let _ = tracking.print(&mut out);
    if let Some(r) = &recording {
        let _ = writeln!(out, "{}", crate::review::recording::describe(r));
    }
    if let Some(p) = &args.summary {
        let summary = Summary {
            schema: summary::SCHEMA,
            mode: summary::Mode::Sim,
            run_id: None,
            experiment: exp.clone(),
            plant: plant_report(exp),
            live: None,
            stopped_by_signal: false,
            fault: diverged_line
                .as_ref()
                .map(|line| summary::FaultReport { code: Exit::Diverged.code(), message: line.clone() }),
            diverged: diverged.map(|(k, d)| diverged_report(exp, k, &d)),
            misses: policy,
            lost: summary::Lost::default(),
            behind_schedule: None,
            rt_granted: None,
            disturbances_sent: None,
            cpu_seconds: None,
            histograms: Vec::new(),
            max_applied_disturbance_norm: None,
            tracking,
            tuning: tuning.to_vec(),
            recording,
            delivery_order: None,
            refused_peers: None,
        };
        write_summary(p, &summary)?;
    }
    if let Some(line) = diverged_line {
        eprintln!("error: {line}");
        return Ok(Exit::Diverged);
    }
    Ok(Exit::Success)
}

pub use common::summary::CpuSeconds;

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
    /// Who gets each sample first (over shared memory).
    pub delivery_order: Option<summary::DeliveryOrder>,
}

/// The end of a live run: closes trace and recording, prints the timing table, the
/// misses and the tracking, writes the summary and the histograms; the exit code. A run
/// without another fault whose supervisor lost states ends as [`Fault::SamplesLost`].
pub fn live(
    args: &RunArgs,
    live_args: &LiveArgs,
    exp: &Experiment,
    live: &LiveOptions,
    run_id: &str,
    mut ledger: Ledger,
    ended: Ended,
) -> Result<Exit, Error> {
    let Ended { mut fault, stopped_by_signal, restarts, injector, cpu, delivery_order } = ended;
    // The plant's closing state says what diverged; the controller's estimates, a
    // control (one collected after the loop ended too).
    let diverged = ledger.diverged.or_else(|| {
        let st = ledger.last_state.filter(|_| matches!(fault, Some(Fault::Diverged { .. })))?;
        Some((st.tick, common::divergence::check_state(&st.q.into(), &st.dq.into())?))
    });
    if let (None, Some((at, d))) = (&fault, &ledger.diverged) {
        fault = Some(Fault::EstimatesDiverged { at: *at, what: d.to_string() });
    }
    if fault.is_none() && !ledger.faults.lost.is_empty() {
        // A few ranges on the line; a long stall can leave thousands (the summary has each).
        const SHOWN: usize = 5;
        let lost = &ledger.faults.lost;
        let mut ranges = lost.iter().take(SHOWN).map(|r| format!("{}..{}", r.start, r.end)).collect::<Vec<_>>();
        if lost.len() > SHOWN {
            ranges.push(format!("and {} more ranges, each in the summary", lost.len() - SHOWN));
        }
        fault = Some(Fault::SamplesLost { ticks: ledger.faults.lost_ticks(), ranges: ranges.join(", ") });
    }
    let trace_error = ledger.finish_trace();
    let tracking = ledger.metrics.summary();
    let recording = ledger.recorder.take().map(|mut r| {
        let k = tracking.ticks.saturating_sub(1);
        match &fault {
            Some(f) => r.event(k, exp.time_of(k), Level::Error, format!("fault: {f}")),
            None => r.event(k, exp.time_of(k), Level::Info, format!("end after {} ticks", tracking.ticks)),
        }
        r.histograms(ledger.timing.percentiles());
        r.changes(ledger.applied());
        r.finish()
    });
    let rt_granted = summary::RtGranted {
        plant: rt::describe(ledger.rt_plant),
        controller: rt::describe(ledger.rt_controller),
        injector: injector.map(|i| rt::describe(i.rt_granted)),
    };
    let timing = &ledger.timing;
    let last = ledger.last_state.unwrap_or_default();
    let f = &ledger.faults;
    let misses = policy_of(&last, f, restarts);
    let max_ms = if timing.count(Kind::WakeLateness) > 0 { timing.max(Kind::WakeLateness) as f64 / 1e6 } else { 0.0 };
    let summary = Summary {
        schema: summary::SCHEMA,
        mode: summary::Mode::Live,
        run_id: Some(run_id.to_owned()),
        experiment: exp.clone(),
        plant: plant_report(exp),
        live: Some(*live),
        stopped_by_signal,
        fault: fault.as_ref().map(|f| summary::FaultReport { code: f.exit().code(), message: f.to_string() }),
        diverged: diverged.map(|(k, d)| diverged_report(exp, k, &d)),
        misses,
        lost: summary::Lost {
            ticks: f.lost_ticks(),
            ranges: f.lost.clone(),
            rows_without_their_control: f.rows_without_their_control,
        },
        behind_schedule: Some(summary::BehindSchedule {
            ticks_more_than_a_period_late: last.overruns,
            max_ms,
            bound_ms: live.max_lag_ms as f64,
            sustained_hz: ledger.sustained_rate(),
        }),
        rt_granted: Some(rt_granted),
        disturbances_sent: injector.map(|i| i.answered),
        cpu_seconds: Some(cpu),
        histograms: timing.rows(),
        max_applied_disturbance_norm: Some(ledger.max_applied_d),
        tracking,
        tuning: ledger.applied().to_vec(),
        recording,
        delivery_order,
        refused_peers: ledger.refused.take(),
    };
    print_live(&summary, exp, live);
    if let Some(f) = &fault {
        eprintln!("error: {f}");
    }
    if let Some(p) = &args.summary {
        write_summary(p, &summary)?;
    }
    if let Some(dir) = &live_args.histograms {
        timing.write_hgrm(dir).map_err(|e| Error::io(format!("--histograms {}", dir.display()), e))?;
    }
    if let Some(e) = trace_error {
        return Err(Error::io("--trace: writing failed", e));
    }
    Ok(fault.map(|f| f.exit()).unwrap_or(Exit::Success))
}

/// What the plant's policy did in a live run: its counters in the newest state, the
/// ledger's first ticks.
fn policy_of(last: &common::msg::State, f: &super::ledger::Faults, restarts: u32) -> summary::Policy {
    summary::Policy {
        control: last.misses,
        disturbance: last.disturbance_misses,
        longest_run: last.longest_miss_run,
        overruns: last.overruns,
        safe_state_entries: f.safe_state_entries,
        first_miss_tick: f.first_miss_tick,
        first_safe_state_tick: f.first_safe_state_tick,
        last_control_before_safe_state: f.last_control_before_safe_state,
        rejected_controls: last.rejected,
        first_rejected_tick: f.first_rejected_tick,
        rejected_disturbances: last.rejected_disturbances,
        out_of_order_states: f.out_of_order_states,
        controller_restarts: restarts,
    }
}

/// One line per change in force during the run (`supervisor tune`, `sim --schedule`).
fn print_changes(tuning: &[common::tuning::Applied], exp: &Experiment, out: &mut impl Write) {
    for a in tuning {
        let _ = writeln!(
            out,
            "change {:<13} from tick {} (t = {:.3} s): {}",
            a.epoch,
            a.tick,
            exp.time_of(a.tick),
            a.change.flags()
        );
    }
}

/// Prints a live run's summary: the experiment, the real-time setup, the timing table,
/// the misses, what was lost, the CPU times, the tracking.
fn print_live(s: &Summary, exp: &Experiment, live: &LiveOptions) {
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
        s.run_id.as_deref().unwrap_or(""),
        if s.stopped_by_signal { " (stopped early by signal)" } else { "" }
    );
    if let (true, Some(rt)) = (live.rt_setup() != common::options::Setup::Off, &s.rt_granted) {
        let inj = rt.injector.as_ref().map(|r| format!("; injector {r}")).unwrap_or_default();
        let on = live.loop_cpu.map(|c| format!(" (loop on CPU {c})")).unwrap_or_default();
        let _ = writeln!(out, "real-time granted{on}: plant {}; controller {}{inj}", rt.plant, rt.controller);
    }
    if let Some(d) = &s.delivery_order {
        let _ = writeln!(
            out,
            "handed out in order  states to {}; controls to {}",
            d.state.join(", then "),
            d.control.join(", then ")
        );
    }
    let _ = crate::histograms::print_rows(&s.histograms, &mut out);
    let m = &s.misses;
    let _ = writeln!(
        out,
        "deadline misses      {} control ({:.3} %), {} disturbance, longest run {}, overruns {}, safe-state entries {}, rejected controls {}, controller restarts {}",
        m.control,
        100.0 * m.control as f64 / s.tracking.ticks.max(1) as f64,
        m.disturbance,
        m.longest_run,
        m.overruns,
        m.safe_state_entries,
        m.rejected_controls,
        m.controller_restarts
    );
    if s.lost.ticks > 0 || s.lost.rows_without_their_control > 0 {
        let _ = writeln!(
            out,
            "lost                 {} ticks the supervisor never saw ({} ranges, first {}), {} rows without their control",
            s.lost.ticks,
            s.lost.ranges.len(),
            s.lost.ranges.first().map(|r| format!("{}..{}", r.start, r.end)).unwrap_or_else(|| "–".into()),
            s.lost.rows_without_their_control
        );
    }
    if let Some(b) = s.behind_schedule.as_ref().filter(|b| b.ticks_more_than_a_period_late > 0) {
        let _ = writeln!(
            out,
            "behind schedule      {} ticks started more than a period late; at most {:.3} ms behind (bound --max-lag-ms {})",
            b.ticks_more_than_a_period_late, b.max_ms, b.bound_ms
        );
    }
    print_changes(&s.tuning, exp, &mut out);
    let cpu = s.cpu_seconds.unwrap_or_default();
    let secs = |v: Option<f64>| v.map(|v| format!("{v:.2} s")).unwrap_or_else(|| "–".into());
    let _ = writeln!(
        out,
        "cpu time             plant {}, controller {}, injector {}, supervisor {} (run of {:.2} s)",
        secs(cpu.plant),
        secs(cpu.controller),
        secs(cpu.injector),
        secs(cpu.supervisor),
        s.tracking.ticks as f64 * exp.period()
    );
    let _ = writeln!(out, "{}", plant_line(exp));
    let _ = s.tracking.print(&mut out);
    if let Some(r) = &s.recording {
        let _ = writeln!(out, "{}", crate::review::recording::describe(r));
    }
}
