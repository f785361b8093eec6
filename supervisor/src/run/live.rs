//! The live run, in four steps: `spawn` (claim the run id, start `plant` and
//! `controller` found beside this executable, and subscribe: over shared memory after
//! them, so they are served first), `supervise` (answer every `State_k` with `d_k`,
//! hand states and controls to the ledger, apply the supervision policy),
//! `shut_down` (the plant first, then collect the controls still on their way until
//! the controller has left) and `report`. A [`RunGuard`] owns children, ports and the
//! claim, so every way out of a run cleans up. Ctrl-C / SIGTERM stop the run cleanly.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use std::net::SocketAddr;

use common::config::Experiment;
use common::error::Error;
use common::exit::Exit;
use common::metrics::Metrics;
use common::msg::{Control, State, Tune};
use common::options::user_ms_to_ns;
use common::options::{ClockMode, WaitMode};
use common::os::bus::net::{self, Peer, Rendezvous, Scheme};
use common::os::bus::{self, Endpoint, Inlet, Outlet, Transport};
use common::os::clock::now_ns;
use common::os::cpu_claim::CpuClaim;
use common::os::run_claim::RunClaim;
use common::spec::Spec;
use common::summary::DeliveryOrder;

use super::args::{LiveArgs, Restart, RunArgs};
use super::children::Proc;
use super::injector::Injector;
use super::ledger::Ledger;
use super::progress::Sizes;
use super::report::{self, CpuSeconds};
use super::run_guard::{RunGuard, REAP_TIMEOUT};
use super::status::StatusLine;
use super::subscribe_last;
use super::supervision::{At, ChildEnd, Decision, Fault, Observation, Watch, WatchConfig};
use super::tune_server::TuneServer;
use crate::review::recording::{Level, Recorder};

/// Test hook: the supervisor fails with an internal error once it has seen this tick
/// (`CMM_TEST_INTERNAL_ERROR_AT_TICK=N`), so a test can check that such an error leaves
/// nothing behind. Read once, at the start of a run.
const INJECT_ERROR_ENV: &str = "CMM_TEST_INTERNAL_ERROR_AT_TICK";
/// Test hook: the supervisor's main thread stalls once, after tick N, for MS
/// milliseconds (`CMM_TEST_STALL_SUPERVISOR=N:MS`), standing for a slow trace or
/// recording, so a test can check that the disturbance injector keeps answering.
const STALL_ENV: &str = "CMM_TEST_STALL_SUPERVISOR";

/// The supervisor's ports, and the disturbance injector's thread (with ports of its own).
pub struct SupervisorBus {
    endpoint: Endpoint,
    states: Inlet<State>,
    controls: Inlet<Control>,
    /// `supervisor tune`'s requests, to the plant; the changes the plant scheduled.
    tune_requests: Outlet<Tune>,
    changes: Inlet<Tune>,
    tune_server: TuneServer,
    injector: Option<Injector>,
    /// Who gets each state and control first, as found once the supervisor subscribed;
    /// `None` over Zenoh.
    delivery_order: Option<DeliveryOrder>,
    /// `--remote-controller`: the spec served to the controller on another host.
    spec_server: Option<net::SpecServer>,
    /// ... and its control publisher's liveliness (a controller that leaves).
    remote_controller: Option<net::PeerWatch>,
}

impl SupervisorBus {
    /// The supervisor's ports on `endpoint`, with `injector` (`D > 0`). Over shared
    /// memory the readers of states and controls are listed in the order they are
    /// served right after the supervisor subscribes: the plant waits for its readers
    /// before tick 0, so none of them can have left yet.
    fn open(endpoint: Endpoint, spec: &Spec, injector: Option<Injector>) -> Result<Self, Error> {
        let (states, controls) = (endpoint.inlet::<State>(bus::STATE)?, endpoint.inlet::<Control>(bus::CONTROL)?);
        let state_readers = endpoint.readers_in_order::<State>(bus::STATE)?;
        let delivery_order = state_readers
            .zip(endpoint.readers_in_order::<Control>(bus::CONTROL)?)
            .map(|(state, control)| DeliveryOrder { state, control });
        Ok(SupervisorBus {
            states,
            controls,
            delivery_order,
            tune_requests: endpoint.outlet::<Tune>(bus::TUNE_REQUEST, &[])?,
            changes: endpoint.inlet::<Tune>(bus::TUNE_APPLIED)?,
            tune_server: TuneServer::open(&spec.run_id)?,
            injector,
            spec_server: None,
            remote_controller: None,
            endpoint,
        })
    }

    /// Hands every change the plant scheduled to the ledger (before the states that
    /// announce them).
    fn drain_changes(&self, ledger: &mut Ledger) -> Result<(), Error> {
        while let Some(t) = self.changes.receive()? {
            ledger.take_change(t.epoch, t.tick, common::tuning::Change::from_wire(&t)?)?;
        }
        Ok(())
    }

    /// Takes the changes up to the one `st` announces before `st` closes a row: the
    /// plant sent it first, so it is here at once over shared memory and right behind
    /// over Zenoh; a row is never closed with the law of before a change in force.
    fn changes_announced_by(&self, st: &State, ledger: &mut Ledger) -> Result<(), Error> {
        let give_up = now_ns() + 2_000_000_000;
        while st.tuning_epoch > ledger.tuned.epoch() {
            self.drain_changes(ledger)?;
            if st.tuning_epoch <= ledger.tuned.epoch() {
                break;
            }
            if now_ns() > give_up {
                return Err(Error::Internal(format!(
                    "state {} announced change {}, which never came (the supervisor has {})",
                    st.tick,
                    st.tuning_epoch,
                    ledger.tuned.epoch()
                )));
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        Ok(())
    }

    /// Hands every waiting control sample to the ledger; whether any came.
    fn drain_controls(&self, ledger: &mut Ledger) -> Result<bool, Error> {
        let mut any = false;
        while let Some(c) = self.controls.receive()? {
            ledger.take_control(c);
            any = true;
        }
        Ok(any)
    }
}

/// Runs the live loop; returns the exit code.
pub fn run(args: &RunArgs, live_args: &LiveArgs, exp: &Experiment) -> Result<Exit, Error> {
    refuse_sim_only_faults(exp)?;
    let (mut live, run_id) = live_args.resolve()?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .map_err(|e| Error::Internal(format!("signal handler: {e}")))?;
    }
    super::children::check_builds()?;
    // Refuses an id a live run holds; removes what dead runs left behind.
    let claim = RunClaim::acquire(&run_id)?;
    // A loop placed on one CPU claims it for the run, so runs side by side take
    // different ones (held until this returns, after the children are reaped).
    let cpu_claim = if live.on_one_cpu() { Some(CpuClaim::take(&common::os::rt::allowed_cpus())?) } else { None };
    if let Some(c) = cpu_claim.as_ref().filter(|c| c.shared()) {
        eprintln!(
            "note: every CPU this run may use holds another run's loop; sharing CPU {} (--no-pin, or taskset, gives each run its own)",
            c.cpu()
        );
    }
    live.loop_cpu = cpu_claim.as_ref().map(CpuClaim::cpu);
    // Before anything is spawned: every thread this one starts (recorder, viewer link)
    // inherits it; the children and the injector place themselves on the loop's CPU.
    common::os::rt::keep_calling_thread_off(&live);
    let start = format!(
        "live start: {}; {} clock, wait {}, over {}, run id {run_id}",
        crate::spelling::exp_line(exp),
        crate::spelling::kebab(&live.clock),
        crate::spelling::kebab(&live.wait),
        crate::spelling::kebab(&live.transport)
    );
    let (trace, recorder) = super::outputs::open(args, exp, crate::review::recording::Source::Live(live.clock), start)?;
    let metrics = Metrics::new(exp);
    super::report::before(&metrics);
    let mut spec = Spec::new(&run_id, exp.clone(), live);
    spec.net = rendezvous(live_args, live.clock == ClockMode::Lockstep)?;
    spec.remote_controller = live_args.remote_controller;
    let mut guard = spawn(claim, &spec, &stop)?;
    let mut ledger = Ledger::new(exp, live, trace, recorder, metrics);
    if spec.net.as_ref().is_some_and(|r| r.who.is_some()) {
        ledger.refused = Some(Default::default());
    }
    let mut ended = supervise(&mut guard, &mut ledger, live_args, spec, &stop)?;
    let plant_end = shut_down(&mut guard, &mut ledger, &mut ended)?;
    take_refusals(&guard, &mut ledger);
    ledger.close_all();
    if let Some(bus) = guard.bus.as_mut() {
        bus.tune_server.finish(&ledger);
    }
    drop(guard);
    // A plant that diverged closed the run with its final sample, then said so in its code.
    if ended.fault.is_none() && plant_end.and_then(ChildEnd::exit) == Some(Exit::Diverged) {
        ended.fault = Some(Fault::Diverged { at: At(ledger.last_state.map(|s| s.tick)) });
    }
    ended.cpu.supervisor =
        super::children::cpu_seconds_of("/proc/self/stat").map(|all| all - ended.cpu.injector.unwrap_or(0.0));
    report::live(args, live_args, exp, &live, &run_id, ledger, ended)
}

/// `--delay-ticks` and `--miss-rate` script timing faults into `sim`; a live run's delays
/// and misses are the machine's own.
fn refuse_sim_only_faults(exp: &Experiment) -> Result<(), Error> {
    let accepted = "0 in a live run (a timing fault of sim and sweep; the live loop's are real)";
    let bad = |field: &str, value: String| common::config::ConfigError {
        field: field.into(),
        value,
        accepted: accepted.into(),
    };
    if exp.delay_ticks != 0 {
        return Err(bad("--delay-ticks", exp.delay_ticks.to_string()).into());
    }
    if exp.miss_rate != 0.0 {
        return Err(bad("--miss-rate", exp.miss_rate.to_string()).into());
    }
    // Lockstep runs as fast as the processes go, but no faster than sim: the same bound.
    if exp.duration > common::config::MAX_LIVE_SECONDS {
        return Err(common::config::ConfigError {
            field: "--duration".into(),
            value: exp.duration.to_string(),
            accepted: format!("at most {} s (a day) in a live run", common::config::MAX_LIVE_SECONDS),
        }
        .into());
    }
    Ok(())
}

/// With `--transport zenoh`, the run's two listening addresses: `--listen` (default
/// loopback) for the supervisor and the next port of the same IP for the plant, so a
/// firewall can be opened for both; with port 0, two free ports. A port is checked by
/// binding it here and released just before Zenoh binds it. With TLS both are `tls/`.
fn rendezvous(args: &LiveArgs, lossless: bool) -> Result<Option<Rendezvous>, Error> {
    if args.transport != Transport::Zenoh {
        return Ok(None);
    }
    let (scheme, listen, files, who) = args.security()?;
    if let (Scheme::Tcp, Some(addr)) = (scheme, listen.filter(|a| !a.ip().is_loopback())) {
        eprintln!(
            "warning: --insecure: the run listens on {} without TLS: anyone who reaches it may join and publish controls",
            net::locator(scheme, addr)
        );
    }
    let given = listen.unwrap_or(super::args::DEFAULT_LISTEN);
    let free = |addr: SocketAddr, what: &str| {
        std::net::TcpListener::bind(addr).and_then(|l| l.local_addr()).map_err(|e| common::config::ConfigError {
            field: "--listen".into(),
            value: net::locator(scheme, given),
            accepted: format!("an address of this host whose port and the next are free ({what} {addr}: {e})"),
        })
    };
    let supervisor = free(given, "supervisor")?;
    let plant_port = if given.port() == 0 { 0 } else { given.port().checked_add(1).unwrap_or(0) };
    let plant = free(SocketAddr::new(given.ip(), plant_port), "plant")?;
    Ok(Some(Rendezvous {
        supervisor: net::locator(scheme, supervisor),
        plant: net::locator(scheme, plant),
        lossless,
        who,
        files,
    }))
}

/// The peers refused since the last call, into the ledger.
fn take_refusals(guard: &RunGuard<SupervisorBus>, ledger: &mut Ledger) {
    if let Some(r) = guard.bus.as_ref().and_then(|b| b.endpoint.zenoh()).and_then(net::Port::refusals) {
        let seen = r.take();
        if seen.count > 0 {
            ledger.refused(seen);
        }
    }
}

/// The command line a controller on another host joins this run with.
fn join_command(spec: &Spec, r: &Rendezvous) -> String {
    let tls = if r.files.tls.is_some() {
        let name = r.who.as_ref().and_then(|w| w.controller.as_deref()).unwrap_or_default();
        format!(" --tls-ca CA.pem --tls-cert CERT.pem --tls-key KEY.pem   (a certificate named {name:?}, signed by the run's CA)")
    } else {
        String::new()
    };
    format!("controller --transport zenoh --connect {} --run-id {}{tls}", r.supervisor, spec.run_id)
}

/// Opens the supervisor's ports and starts both children under a guard. Over Zenoh the
/// ports come first (a remote controller is served the spec through them); over shared
/// memory after the children's own subscriptions ([`subscribe_last`]).
fn spawn(claim: RunClaim, spec: &Spec, stop: &AtomicBool) -> Result<RunGuard<SupervisorBus>, Error> {
    let mut guard = RunGuard::new(claim);
    // Declared after the guard, so dropped before it on an error: the ports close before
    // the claim removes the run's files. The main thread always blocks on its inbox: it
    // is not a loop participant.
    let endpoint = Endpoint::open(&spec.route(Peer::Supervisor), "supervisor", bus::INBOX_SUPERVISOR, WaitMode::Event)?;
    if endpoint.zenoh().is_some() {
        guard.bus = Some(SupervisorBus::open(endpoint, spec, start_injector(spec)?)?);
        serve_remote_controller(&mut guard, spec)?;
        spawn_children(&mut guard, spec)?;
        return Ok(guard);
    }
    spawn_children(&mut guard, spec)?;
    let run = subscribe_last::Loop {
        plant: &mut guard.plant,
        controller: &mut guard.controller,
        stop,
        deadline_ns: now_ns() + spec.connect_timeout_ns(),
    };
    let injector = subscribe_last::after_the_loop(&endpoint, run, || start_injector(spec))?;
    guard.bus = Some(SupervisorBus::open(endpoint, spec, injector)?);
    Ok(guard)
}

/// The disturbance injector's thread, when the run has `D > 0`.
fn start_injector(spec: &Spec) -> Result<Option<Injector>, Error> {
    let exp = &spec.experiment;
    exp.disturbance().map(|_| Injector::start(spec.route(Peer::Injector), exp, spec.live)).transpose()
}

/// `--remote-controller`: serves the spec to a controller on another host and watches
/// its control publisher.
fn serve_remote_controller(guard: &mut RunGuard<SupervisorBus>, spec: &Spec) -> Result<(), Error> {
    let (true, Some(r)) = (spec.remote_controller, &spec.net) else {
        return Ok(());
    };
    let bus = guard.bus.as_mut().expect("just opened");
    let port = bus.endpoint.zenoh().expect("a zenoh run");
    // This host's file names stay here: the controller brings its own.
    let served = Spec { net: Some(r.for_another_host()), ..spec.clone() };
    bus.spec_server = Some(port.serve_spec(served.to_json(), spec.build.clone())?);
    bus.remote_controller = Some(port.watch(bus::CONTROL, net::Side::Publisher)?);
    eprintln!(
        "waiting for a controller (at most {} s); on its host run:\n  {}",
        spec.connect_timeout_ns() / 1_000_000_000,
        join_command(spec, r)
    );
    Ok(())
}

/// Starts the plant, and the controller unless it runs on another host.
fn spawn_children(guard: &mut RunGuard<SupervisorBus>, spec: &Spec) -> Result<(), Error> {
    guard.plant = Some(Proc::spawn("plant", &spec.to_json())?);
    if !spec.remote_controller {
        guard.controller = Some(Proc::spawn("controller", &spec.to_json())?);
    }
    Ok(())
}

/// The test hooks of a run (`INJECT_ERROR_ENV`, `STALL_ENV`), read once at its start.
struct Hooks {
    inject_error_at: Option<u64>,
    stall: Option<(u64, u64)>,
}

impl Hooks {
    fn from_env() -> Hooks {
        let stall = std::env::var(STALL_ENV).ok().and_then(|v| {
            let (k, ms) = v.split_once(':')?;
            Some((k.parse().ok()?, ms.parse().ok()?))
        });
        Hooks { inject_error_at: std::env::var(INJECT_ERROR_ENV).ok().and_then(|v| v.parse().ok()), stall }
    }

    /// After the state of `tick`: stalls once, or fails, when the test asked.
    fn after(&mut self, tick: u64, status: &StatusLine) -> Result<(), Error> {
        if let Some((k, ms)) = self.stall.filter(|&(k, _)| tick >= k) {
            status.println(format!("{STALL_ENV}: stalling the main thread for {ms} ms after tick {k}"));
            std::thread::sleep(Duration::from_millis(ms));
            self.stall = None;
        }
        if self.inject_error_at.is_some_and(|k| tick >= k) {
            return Err(Error::Internal(format!("injected internal error at tick {tick} ({INJECT_ERROR_ENV})")));
        }
        Ok(())
    }
}

/// When the supervisor last heard from the plant and the controller [ns].
struct Heard {
    state_ns: u64,
    control_ns: u64,
    first_state_ns: Option<u64>,
}

/// The supervision policy's configuration for this run.
fn watch_config(live_args: &LiveArgs, spec: &Spec) -> WatchConfig {
    let (exp, live) = (&spec.experiment, &spec.live);
    WatchConfig {
        hang_ns: user_ms_to_ns(live_args.hang_timeout_ms).unwrap_or(u64::MAX),
        hang_ms: live_args.hang_timeout_ms,
        restart_controller: live_args.restart == Some(Restart::Controller),
        lockstep: live.clock == ClockMode::Lockstep,
        safe_state_grace_ns: (u64::from(live.miss_limit) + 5).saturating_mul(exp.period_ns()) + 200_000_000,
        first_state_grace_ns: spec.connect_timeout_ns() + super::supervision::FIRST_STATE_GRACE_NS,
    }
}

/// States the main thread takes in one pass before it looks at supervision and the
/// tune socket again: a lockstep plant publishes as fast as the supervisor reads.
const DRAIN_BATCH: usize = 1024;

/// What one pass of [`drain`] found.
struct Drained {
    /// The final state was among them.
    finished: bool,
    /// The batch was full: more may be waiting (no pause before the next pass).
    more: bool,
}

/// Drains the states waiting (at most [`DRAIN_BATCH`]), each with the controls
/// published before it, and closes its tick in the ledger. (The disturbance was
/// answered by the injector thread long ago.)
fn drain(
    guard: &mut RunGuard<SupervisorBus>,
    ledger: &mut Ledger,
    heard: &mut Heard,
    hooks: &mut Hooks,
    status: &StatusLine,
) -> Result<Drained, Error> {
    if let Some(e) = guard.bus.as_mut().and_then(|b| b.injector.as_mut()).and_then(Injector::failed) {
        return Err(e);
    }
    let bus = guard.bus();
    let mut finished = false;
    let mut taken = 0;
    bus.drain_changes(ledger)?;
    while taken < DRAIN_BATCH {
        let Some(st) = bus.states.receive()? else { break };
        taken += 1;
        bus.changes_announced_by(&st, ledger)?;
        heard.state_ns = now_ns();
        heard.first_state_ns.get_or_insert(heard.state_ns);
        if bus.drain_controls(ledger)? {
            heard.control_ns = now_ns();
        }
        let (line, last) = ledger.take_state(st);
        if let Some(line) = line {
            status.println(line);
        }
        finished |= last;
        hooks.after(st.tick, status)?;
    }
    if bus.drain_controls(ledger)? {
        heard.control_ns = now_ns();
    }
    Ok(Drained { finished, more: taken == DRAIN_BATCH })
}

/// What the supervision policy sees now.
fn observe(
    guard: &mut RunGuard<SupervisorBus>,
    ledger: &Ledger,
    heard: &Heard,
    stop: &AtomicBool,
    rate: f64,
) -> Observation {
    Observation {
        now_ns: now_ns(),
        plant: guard.plant.as_mut().and_then(Proc::poll),
        controller: match guard.bus().remote_controller.as_ref() {
            Some(w) => (w.left() > 0).then_some(ChildEnd::Left),
            None => guard.controller.as_mut().and_then(Proc::poll),
        },
        at: At(ledger.last_state.map(|s| s.tick)),
        last_state_ns: heard.state_ns,
        last_control_ns: heard.control_ns,
        first_state_ns: heard.first_state_ns,
        plant_safe: ledger.safe,
        first_safe_tick: ledger.faults.first_safe_state_tick,
        stop_requested: stop.load(Ordering::SeqCst),
        rate_hz: (rate.round() as u64, ledger.sustained_rate().round() as u64),
    }
}

/// The sizes a `--progress` line reports.
fn sizes(guard: &RunGuard<SupervisorBus>, ledger: &Ledger) -> Sizes {
    Sizes {
        supervisor_kib: super::progress::rss_kib_of("/proc/self/status"),
        plant_kib: guard.plant.as_ref().and_then(Proc::rss_kib),
        controller_kib: guard.controller.as_ref().and_then(Proc::rss_kib),
        recording_bytes: ledger.recorder.as_ref().and_then(Recorder::bytes_on_disk),
    }
}

/// The supervisor's loop: until the final state, a fault, or an internal error. The
/// injector's report and the CPU times are filled in by [`shut_down`].
fn supervise(
    guard: &mut RunGuard<SupervisorBus>,
    ledger: &mut Ledger,
    live_args: &LiveArgs,
    mut spec: Spec,
    stop: &AtomicBool,
) -> Result<report::Ended, Error> {
    let rate = spec.experiment.rate;
    let mut hooks = Hooks::from_env();
    let mut watch = Watch::new(watch_config(live_args, &spec));
    let started = now_ns();
    let mut heard = Heard { state_ns: started, control_ns: started, first_state_ns: None };
    let mut status = StatusLine::new(spec.experiment.ticks(), live_args.progress, started);
    let fault = loop {
        // 1. Every state and control that came.
        let Drained { finished, more } = drain(guard, ledger, &mut heard, &mut hooks, &status)?;
        if let Some(bus) = guard.bus.as_mut() {
            for line in bus.tune_server.poll(ledger, &bus.tune_requests) {
                ledger.event(Level::Info, line.clone());
                status.println(line);
            }
        }
        if let Some((at, d)) = ledger.diverged {
            ledger.event(Level::Error, format!("the controller's estimates diverged at tick {at}: {d}"));
            break Some(Fault::EstimatesDiverged { at, what: d.to_string() });
        }
        if finished {
            break None;
        }
        // Samples still waiting: take them before judging the children (a plant that
        // has ended may have states queued behind this batch, its final one last).
        if more {
            continue;
        }
        // 2. Supervision: children alive, samples flowing, stop requests.
        take_refusals(guard, ledger);
        if let Some(theirs) = guard.bus().spec_server.as_ref().and_then(net::SpecServer::refused) {
            break Some(Fault::ControllerRefused { theirs, ours: spec.build.clone() });
        }
        let observation = observe(guard, ledger, &heard, stop, rate);
        match watch.check(&observation) {
            Decision::Continue => {}
            Decision::Fault(f) => break Some(f),
            Decision::Stopped => break None,
            Decision::StopPlant => {
                let text = format!("stop requested at tick {}: finishing the run", observation.at);
                status.println(&text);
                ledger.event(Level::Info, text);
                if let Some(p) = &guard.plant {
                    p.signal(libc::SIGTERM);
                }
            }
            Decision::RestartController { n, end } => {
                let text = format!("controller {end} at tick {}: restarting it (restart {n})", observation.at);
                status.println(&text);
                ledger.event(Level::Error, text);
                spec.resume_estimates = ledger.last_published_estimates();
                spec.tuning = ledger.scheduled.clone();
                guard.controller = Some(Proc::spawn("controller", &spec.to_json())?);
                heard.control_ns = observation.now_ns;
            }
        }
        status.show(observation.now_ns, ledger, || sizes(guard, ledger));
        // The main thread is not notified per tick (only by the closing sample): this is
        // the pace at which it drains (1 ms: at 10 kHz ten samples, far from the hold).
        guard.bus().endpoint.wait(Duration::from_millis(1))?;
    };
    status.finish();
    Ok(report::Ended {
        fault,
        stopped_by_signal: watch.stopping(),
        restarts: watch.restarts(),
        injector: None,
        cpu: CpuSeconds::default(),
        delivery_order: guard.bus().delivery_order.clone(),
    })
}

/// Ends the run in order: the plant first (its last sample is out or it is gone), then
/// the controller, which leaves on the final sample or on SIGTERM (a control that
/// missed the last tick's deadline can still be on its way after the closing state:
/// what the controller sends is collected until it has left), and the injector last: a
/// spinning real-time controller on its CPU would starve it, and joining a starved
/// thread would never return. Fills in the CPU times and the injector's report; returns
/// how the plant ended.
fn shut_down(
    guard: &mut RunGuard<SupervisorBus>,
    ledger: &mut Ledger,
    ended: &mut report::Ended,
) -> Result<Option<ChildEnd>, Error> {
    let faulted = ended.fault.is_some();
    ended.cpu.plant = guard.plant.as_ref().and_then(Proc::cpu_seconds);
    let plant_end = match guard.plant.as_mut() {
        Some(p) => {
            if faulted {
                p.signal(libc::SIGTERM);
            }
            p.reap(REAP_TIMEOUT)
        }
        None => None,
    };
    if let Some(controller) = guard.controller.as_mut() {
        // Without a closing sample (a fault, a plant that failed, or one stopped before
        // its first tick) the controller is told to leave.
        let closed = ledger.last_state.is_some_and(|s| s.flags & common::msg::FLAG_FINAL != 0);
        if faulted || plant_end.and_then(ChildEnd::exit) != Some(Exit::Success) || !closed {
            controller.signal(libc::SIGTERM);
        }
        let until = std::time::Instant::now() + REAP_TIMEOUT;
        let bus = guard.bus.as_ref().expect("open until the guard drops");
        loop {
            bus.drain_controls(ledger)?;
            ended.cpu.controller = controller.cpu_seconds().or(ended.cpu.controller);
            if controller.poll().is_some() || std::time::Instant::now() > until {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        bus.drain_controls(ledger)?;
        controller.reap(REAP_TIMEOUT);
    } else if guard.bus().remote_controller.is_some() {
        // A controller on another host is no child to wait for, and its last controls
        // travel on another link than the final state: collected until none is awaited.
        let until = std::time::Instant::now() + REAP_TIMEOUT;
        let bus = guard.bus();
        while bus.drain_controls(ledger).map(|_| ledger.awaits_controls())? && std::time::Instant::now() < until {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    if let Some(injector) = guard.bus.as_mut().and_then(|b| b.injector.take()) {
        let report = injector.finish()?;
        ended.cpu.injector = Some(report.cpu_seconds);
        ended.injector = Some(report);
    }
    Ok(plant_end)
}
