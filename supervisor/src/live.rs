//! The live run: spawns `plant` and `controller` (found beside this executable), injects
//! `d_k` for every `State_k`, assembles the trace from what the plant reports it applied,
//! keeps the timing histograms, shows a status line, supervises the children, and ends
//! with the summary. Ctrl-C / SIGTERM stop the run cleanly (exit 0).

use std::io::Write;
use std::process::{Child, Command, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use common::bus::{self, Svc};
use common::clock::{describe_rt, now_ns};
use common::config::Experiment;
use common::live::{ClockMode, Spec};
use common::model::V3;
use common::msg::{self, Control, Disturbance, State};
use iceoryx2::port::subscriber::Subscriber;

use crate::cli::{LiveArgs, Restart, RunArgs};
use crate::histograms::Kind;
use crate::ledger::Ledger;
use crate::recording::Level;
use crate::sim_cmd::kebab;
use crate::summary;

/// Exit codes of the supervisor, one per fault class (see README).
pub mod exit {
    /// The plant process died or failed.
    pub const PLANT_DIED: i32 = 3;
    /// The controller process died or failed.
    pub const CONTROLLER_DIED: i32 = 4;
    /// A child stopped sending samples (hung).
    pub const HUNG: i32 = 5;
    /// Lockstep watchdog: the plant waited too long for an input.
    pub const WATCHDOG: i32 = 6;
}

/// A controller that keeps dying is not restarted for ever.
const MAX_RESTARTS: u32 = 5;

/// Why a run ended early.
#[derive(Debug, Clone)]
struct Fault {
    code: i32,
    message: String,
}

/// One of the two children.
struct Proc {
    child: Child,
    status: Option<ExitStatus>,
}

impl Proc {
    fn spawn(name: &'static str, spec_json: &str) -> Result<Proc, String> {
        let exe = std::env::current_exe().map_err(|e| format!("cannot find own executable: {e}"))?;
        let path = exe.with_file_name(name);
        let child = Command::new(&path)
            .arg("--spec")
            .arg(spec_json)
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", path.display()))?;
        Ok(Proc { child, status: None })
    }

    /// Non-blocking: has it exited?
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    fn signal(&self, sig: libc::c_int) {
        if self.status.is_none() {
            // SAFETY: kill with our own child's pid.
            unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
        }
    }

    /// Waits up to `timeout` for exit, then kills.
    fn reap(&mut self, timeout: Duration) {
        let until = std::time::Instant::now() + timeout;
        while self.poll().is_none() && std::time::Instant::now() < until {
            std::thread::sleep(Duration::from_millis(2));
        }
        if self.poll().is_none() {
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with code {c}"),
        (None, Some(s)) => format!("was killed by signal {s}"),
        _ => "ended".to_owned(),
    }
}

/// Runs the live loop; returns the process exit code.
pub fn run(args: &RunArgs, live_args: &LiveArgs, exp: &Experiment) -> Result<i32, String> {
    let (live, run_id) = live_args.resolve()?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)).map_err(|e| format!("signal handler: {e}"))?;
    }
    let start = format!(
        "live start: {}; {} clock, wait {}, run id {run_id}",
        crate::sim_cmd::exp_line(exp),
        kebab(&live.clock),
        kebab(&live.wait)
    );
    let (trace, recorder) = args.open_outputs(exp, true, start)?;
    // Whatever a crashed earlier run with this id left behind goes first.
    bus::remove_run_files(&run_id);
    let cfg = bus::config(&run_id)?;
    let node = bus::node(&cfg, "supervisor")?;
    let state_sub = bus::subscriber::<State>(&node, bus::STATE)?;
    let control_sub = bus::subscriber::<Control>(&node, bus::CONTROL)?;
    let disturbance = exp.disturbance();
    let dist_pub = match disturbance {
        Some(_) => Some(bus::publisher::<Disturbance>(&node, bus::DISTURBANCE)?),
        None => None,
    };
    let inbox = bus::listener(&node, bus::INBOX_SUPERVISOR)?;
    let to_plant = bus::notifier(&node, bus::INBOX_PLANT)?;

    let mut spec = Spec { run_id: run_id.clone(), experiment: exp.clone(), live, resume_estimates: None };
    let spec_json = spec.to_json();
    let mut plant = Proc::spawn("plant", &spec_json)?;
    let mut controller = match Proc::spawn("controller", &spec_json) {
        Ok(c) => c,
        Err(e) => {
            plant.signal(libc::SIGTERM);
            plant.reap(Duration::from_secs(2));
            bus::remove_run_files(&run_id);
            return Err(e);
        }
    };

    let mut ledger = Ledger::new(exp, live, trace, recorder);
    let mut fault: Option<Fault> = None;
    let mut stopping_since: Option<u64> = None;
    let mut controller_died: Option<(u64, String, String)> = None;
    let hang_ns = live_args.hang_timeout_ms * 1_000_000;
    let started = now_ns();
    let mut last_progress = now_ns();
    let mut last_control = now_ns();
    let mut restarts = 0u32;
    let mut last_status = 0u64;
    let status = indicatif::ProgressBar::new(exp.ticks());
    status.set_style(
        indicatif::ProgressStyle::with_template("{spinner} tick {pos}/{len} [{elapsed}] {msg}")
            .expect("valid template"),
    );

    loop {
        // 1. Drain states: the disturbance first (it is on the plant's critical path),
        //    then every control published before the state, then close its tick.
        let mut finished = false;
        while let Some(st) = bus::receive(&state_sub)? {
            last_progress = now_ns();
            if let (Some(d), Some(publ)) = (&disturbance, &dist_pub) {
                if st.flags & msg::FLAG_FINAL == 0 {
                    let dk = d.eval(&V3::from(st.q), &V3::from(st.dq), exp.time_of(st.tick));
                    bus::send(publ, Disturbance { tick: st.tick, d: dk.into() }, &[&to_plant])?;
                }
            }
            if drain_controls(&control_sub, &mut ledger)? {
                last_control = now_ns();
            }
            let (line, last) = ledger.take_state(st);
            if let Some(line) = line {
                status.println(line);
            }
            finished |= last;
        }
        if drain_controls(&control_sub, &mut ledger)? {
            last_control = now_ns();
        }
        if finished {
            break;
        }

        // 2. Supervision: children alive, samples flowing, stop requests.
        let now = now_ns();
        let at = last_tick(&ledger.last_state);
        if let Some(s) = plant.poll() {
            let code = if s.code() == Some(5) { exit::WATCHDOG } else { exit::PLANT_DIED };
            let why = if s.code() == Some(5) {
                "its lockstep watchdog fired (see its message above)".to_owned()
            } else {
                describe(s)
            };
            fault = Some(Fault { code, message: format!("plant {why} at tick {at}") });
        } else if let (Some(s), Some(Restart::Controller)) = (controller.poll(), live_args.restart) {
            if restarts >= MAX_RESTARTS {
                fault = Some(Fault {
                    code: exit::CONTROLLER_DIED,
                    message: format!("controller {} at tick {at}, after {restarts} restarts", describe(s)),
                });
            } else {
                restarts += 1;
                let text = format!("controller {} at tick {at}: restarting it (restart {restarts})", describe(s));
                status.println(&text);
                ledger.event(Level::Error, text);
                spec.resume_estimates = ledger.last_published_estimates();
                controller = Proc::spawn("controller", &spec.to_json())?;
                last_control = now;
            }
        } else if let Some(s) = controller.poll() {
            // Keep the loop open until the plant reports its safe state (realtime), so the
            // outputs show how the plant took the loss; lockstep has no deadlines.
            let died = controller_died.get_or_insert_with(|| (now, at.clone(), describe(s))).clone();
            let grace = (live.miss_limit as u64 + 5) * (exp.period() * 1e9) as u64 + 200_000_000;
            if live.clock == ClockMode::Lockstep || ledger.safe || now - died.0 > grace {
                let safe = match ledger.faults.first_safe_state_tick {
                    Some(k) if ledger.safe => format!("; plant in its safe state at tick {k}"),
                    _ => String::new(),
                };
                fault = Some(Fault {
                    code: exit::CONTROLLER_DIED,
                    message: format!("controller {} at tick {}{safe}", died.2, died.1),
                });
            }
        } else if now.saturating_sub(last_progress)
            > hang_ns.max(if ledger.last_state.is_none() { 20_000_000_000 } else { 0 })
        {
            fault = Some(Fault {
                code: exit::HUNG,
                message: format!("no state sample for {} ms after tick {at}: plant hung", live_args.hang_timeout_ms),
            });
        } else if ledger.last_state.is_some()
            && now.saturating_sub(last_control) > hang_ns
            && now.saturating_sub(last_progress) < hang_ns
        {
            fault = Some(Fault {
                code: exit::HUNG,
                message: format!(
                    "no control sample for {} ms while the plant runs (tick {at}): controller hung",
                    live_args.hang_timeout_ms
                ),
            });
        }
        if fault.is_some() {
            break;
        }
        if stop.load(Ordering::SeqCst) && stopping_since.is_none() {
            stopping_since = Some(now);
            let text = format!("stop requested at tick {at}: finishing the run");
            status.println(&text);
            ledger.event(Level::Info, text);
            plant.signal(libc::SIGTERM);
        }
        if stopping_since.is_some_and(|since| now - since > 3_000_000_000) {
            fault = Some(Fault {
                code: exit::HUNG,
                message: "the plant did not finish within 3 s of the stop request".into(),
            });
            break;
        }
        if now - last_status > 100_000_000 {
            last_status = now;
            if let Some(st) = &ledger.last_state {
                status.set_position(st.tick);
                let elapsed = (now - started) as f64 * 1e-9;
                let t = &ledger.timing;
                let p99 = if t.count(Kind::SenseToActuate) > 0 {
                    t.percentile(Kind::SenseToActuate, 99.0) as f64 / 1e3
                } else {
                    0.0
                };
                status.set_message(format!(
                    "{:.0} ticks/s  misses {}  p99 sense→actuate {:.1} µs",
                    st.tick as f64 / elapsed,
                    st.misses,
                    p99
                ));
            }
        }
        // Notified per tick only when a disturbance is owed; otherwise this is the pace
        // at which the supervisor drains (1 ms: at 10 kHz ten samples, far from BUFFER).
        bus::wait(&inbox, Duration::from_millis(1))?;
    }
    status.finish_and_clear();

    // Shut down: the plant first (its last sample is out or it is gone), then the
    // controller, which leaves on the final sample or on SIGTERM.
    if fault.is_some() {
        plant.signal(libc::SIGTERM);
    }
    plant.reap(Duration::from_secs(2));
    if fault.is_some() || plant.status.map(|s| !s.success()).unwrap_or(true) {
        controller.signal(libc::SIGTERM);
    }
    // A control that missed the last tick's deadline can still be on its way after the
    // closing state: collect what the controller sends until it has left.
    let until = std::time::Instant::now() + Duration::from_secs(2);
    loop {
        drain_controls(&control_sub, &mut ledger)?;
        if controller.poll().is_some() || std::time::Instant::now() > until {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    drain_controls(&control_sub, &mut ledger)?;
    controller.reap(Duration::from_secs(2));
    drop((state_sub, control_sub, dist_pub, inbox, to_plant));
    drop(node);
    bus::remove_run_files(&run_id);

    let trace_error = ledger.finish_trace();
    let tracking = ledger.metrics.summary();
    let last = ledger.last_state.unwrap_or_default();
    let timing = &ledger.timing;
    let recording = ledger.recorder.take().map(|mut r| {
        let k = tracking.ticks.saturating_sub(1);
        match &fault {
            Some(f) => r.event(k, exp.time_of(k), Level::Error, format!("fault: {}", f.message)),
            None => r.event(k, exp.time_of(k), Level::Info, format!("end after {} ticks", tracking.ticks)),
        }
        r.histograms(timing.bars());
        r.finish()
    });
    let (rt_plant, rt_controller) = (describe_rt(ledger.rt_plant), describe_rt(ledger.rt_controller));
    let mut out = std::io::stdout().lock();
    let _ = writeln!(
        out,
        "live: {} law, D = {}, {} Hz, {} clock, wait {}, run id {}{}",
        kebab(&exp.controller),
        exp.disturbance,
        exp.rate,
        kebab(&live.clock),
        kebab(&live.wait),
        run_id,
        if stopping_since.is_some() { " (stopped early by signal)" } else { "" }
    );
    if live.rt {
        let _ = writeln!(out, "real-time granted: plant {rt_plant}; controller {rt_controller}");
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
    let _ = writeln!(out, "{}", crate::sim_cmd::plant_line(exp));
    let _ = tracking.print(&mut out);
    if let Some(r) = &recording {
        let _ = writeln!(out, "{}", crate::recording::describe(r));
    }
    if let Some(f) = &fault {
        eprintln!("error: {}", f.message);
    }
    if let Some(p) = &args.summary {
        let json = serde_json::json!({
            "mode": "live",
            "run_id": run_id,
            "experiment": exp,
            "plant": crate::sim_cmd::plant_json(exp),
            "live": live,
            "stopped_by_signal": stopping_since.is_some(),
            "fault": fault.as_ref().map(|f| serde_json::json!({"code": f.code, "message": f.message})),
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
                "controller_restarts": restarts,
            },
            "rt_granted": { "plant": rt_plant, "controller": rt_controller },
            "histograms": timing.rows(),
            "max_applied_disturbance_norm": ledger.max_applied_d,
            "tracking": tracking,
            "recording": recording,
        });
        summary::write(p, &json)?;
    }
    if let Some(dir) = &live_args.histograms {
        timing.write_hgrm(dir).map_err(|e| format!("--histograms {}: {e}", dir.display()))?;
    }
    if let Some(e) = trace_error {
        return Err(format!("--trace: writing failed: {e}"));
    }
    Ok(fault.map(|f| f.code).unwrap_or(0))
}

/// Hands every waiting control sample to the ledger; whether any came.
fn drain_controls(sub: &Subscriber<Svc, Control, ()>, ledger: &mut Ledger) -> Result<bool, String> {
    let mut any = false;
    while let Some(c) = bus::receive(sub)? {
        ledger.take_control(c);
        any = true;
    }
    Ok(any)
}

fn last_tick(s: &Option<State>) -> String {
    s.map(|s| s.tick.to_string()).unwrap_or_else(|| "(before the first)".into())
}
