//! `controller`: runs the experiment's adaptive law as a process. For every `State_k` it
//! computes `u_k` from `(t_k, x_k)` and its estimates, publishes `Control_k` tagged with
//! `k`, then updates its estimates once (forward Euler): the same `common::control` step
//! as `supervisor sim`.
//!
//! Started by the supervisor: `controller --spec JSON`; or by hand on another host,
//! joining a run over Zenoh: `controller --transport zenoh --connect tcp/HOST:PORT
//! --run-id ID [--plant tcp/HOST:PORT]` (it asks that supervisor for the spec, which
//! refuses another build; `--plant`: the plant's address as this host reaches it, when it
//! is not the one the plant listens on: a relay, a NAT). Waits event-driven by default,
//! or busy-polls with the spec's `wait = spin`. Exits with `common::exit::Exit`: success
//! (done or stopped), bad input (the spec), internal (bus).

use std::process::ExitCode;
use std::time::Duration;

use common::control::{ControlLaw, Measurement};
use common::error::Error;
use common::exit::Exit;
use common::model::V3;
use common::msg::{self, Control, State};
use common::nap::Nap;
use common::options::{Transport, WaitMode};
use common::os::bus::changes::Changes;
use common::os::bus::net::{self, Fetched, Peer, Scheme};
use common::os::bus::secure::LinkArgs;
use common::os::bus::{self, Endpoint};
use common::os::clock::{now_ns, sleep_until_ns};
use common::os::rt::{self, Role};
use common::os::signals;
use common::spec::Spec;
use common::tuning;

/// Longest block in an inbox wait: a stop request or a dead parent is seen this often.
const WAIT_SLICE: Duration = Duration::from_millis(50);

/// The controller of a run: started by `supervisor` with the run's spec, or by hand on
/// another host, joining a run over Zenoh.
#[derive(clap::Parser)]
#[command(name = "controller", version = common::version::build())]
struct Args {
    /// The run's spec as JSON (what the supervisor that started this process passes)
    #[arg(long, value_name = "JSON", required_unless_present = "connect", conflicts_with = "connect")]
    spec: Option<String>,
    /// Joining a run on another host: the transport between the hosts (zenoh)
    #[arg(long, value_enum, requires = "connect")]
    transport: Option<Transport>,
    /// Joining a run on another host: the supervisor's address (tcp/HOST:PORT, as it prints it)
    #[arg(long, value_name = "LOCATOR", requires = "run_id")]
    connect: Option<String>,
    /// Joining a run on another host: the run's id (as the supervisor prints it)
    #[arg(long, value_name = "ID", requires = "connect")]
    run_id: Option<String>,
    /// Joining a run on another host: the plant's address as this host reaches it, when
    /// not the one the plant listens on (a relay, a NAT)
    #[arg(long, value_name = "LOCATOR", requires = "connect")]
    plant: Option<String>,
    /// Joining a run on another host: its secure links (the run's CA, this controller's
    /// certificate, named as the supervisor was told, and key) and Zenoh configuration
    #[command(flatten)]
    links: LinkArgs,
}

fn main() -> ExitCode {
    common::os::bus::net::tune_runtime();
    let args: Args = common::command_line::parse("controller");
    signals::install_child_handlers();
    match spec_of(args).and_then(|(spec, remote)| {
        spec.check_build("controller")?;
        run(&spec, remote)
    }) {
        Ok(()) => Exit::Success.into(),
        Err(e) => {
            eprintln!("controller: {e}");
            e.exit().into()
        }
    }
}

/// A controller on another host (`--connect`) leaves after this long without a state.
const REMOTE_SILENCE_NS: u64 = 30_000_000_000;

/// The spec: given by the supervisor that started us (`--spec JSON`), or asked of a
/// supervisor on another host (`--transport zenoh --connect LOCATOR --run-id ID`);
/// whether it was the latter.
fn spec_of(args: Args) -> Result<(Spec, bool), Error> {
    let bad = |field: &str, value: String, accepted: &str| {
        Error::from(common::config::ConfigError { field: field.into(), value, accepted: accepted.into() })
    };
    let (Some(connect), Some(run_id)) = (args.connect, args.run_id) else {
        if args.links.any() {
            return Err(bad("--tls-ca", "set".into(), "only with --connect (a child takes its links from --spec)"));
        }
        let json = args.spec.expect("clap requires --spec without --connect");
        return Ok((Spec::from_json(&json)?, false));
    };
    if args.transport == Some(Transport::Iceoryx2) {
        return Err(bad("--transport", "iceoryx2".into(), "zenoh (the only transport between hosts)"));
    }
    let files = args.links.resolve()?;
    if let Some(tls) = &files.tls {
        common::os::bus::secure::check_use(&tls.cert, common::os::bus::secure::CertUse::Connects)?;
    }
    let (scheme, _) = net::parse_any_locator("--connect", &connect)?;
    if (scheme == Scheme::Tls) != files.tls.is_some() {
        let accepted =
            "tls/IP:PORT with --tls-ca, --tls-cert and --tls-key, tcp/IP:PORT without (as the supervisor prints it)";
        return Err(bad("--connect", connect, accepted));
    }
    bus::validate_run_id(&run_id)?;
    // The addresses as this host reaches them (a relay, a NAT, a tunnel): the supervisor's
    // is the one we asked; the plant's is the spec's unless `--plant` says otherwise.
    let plant = args.plant;
    if let Some(p) = &plant {
        if net::parse_any_locator("--plant", p)?.0 != scheme {
            return Err(bad("--plant", p.clone(), "a locator of --connect's scheme (tcp/ or tls/)"));
        }
    }
    eprintln!("controller: asking the supervisor at {connect} for run {run_id}");
    match net::fetch_spec(&connect, &files, &run_id, common::version::build(), Duration::from_secs(60))? {
        Fetched::Spec(json) => {
            let mut spec = Spec::from_json(&json)?;
            if let Some(r) = spec.net.as_mut() {
                r.supervisor = connect;
                if let Some(p) = plant {
                    r.plant = p;
                }
                r.files = files;
            }
            Ok((spec, true))
        }
        Fetched::Refused { supervisor_build } => {
            common::version::check("supervisor", &supervisor_build, "controller")?;
            Err(Error::Internal("the supervisor refused a controller of its own build".into()))
        }
    }
}

fn run(spec: &Spec, remote: bool) -> Result<(), Error> {
    let exp = &spec.experiment;
    let early = rt::setup_before_the_bus(&spec.live);
    let mut rt_granted = if early { rt::setup(&spec.live, Role::Controller) } else { 0 };
    let bus = Endpoint::open(&spec.route(Peer::Controller), "controller", bus::INBOX_CONTROLLER, spec.live.wait)?;
    let states = bus.inlet::<State>(bus::STATE)?;
    // A restarted controller takes the changes the run made before it.
    let mut changes = Changes::open(&bus, exp, &spec.tuning)?;
    if !early {
        rt_granted = rt::setup(&spec.live, Role::Controller);
    }
    // The plant starts ticking once this publisher exists: only after the real-time
    // setup (mlockall can take tens of ms), so tick 0 finds the controller ready.
    // Only the plant waits for controls; the supervisor collects them when it closes a
    // tick, so its inbox is not notified.
    let control_out = bus.outlet::<Control>(bus::CONTROL, &[bus::INBOX_PLANT])?;
    let parent = signals::parent_pid();
    // Spinning under --rt on a realtime clock, rest between ticks (see `Nap`).
    let mut nap = spec.live.naps().then(|| Nap::new(exp.period_ns()));
    let mut law = exp.law();
    let mut reader = exp.reader();
    if let Some(est) = &spec.resume_estimates {
        law.set_estimates(est);
    }
    let dt = exp.period();
    // Warm up: one throw-away step pages in the law's code and data, so that tick 0 is
    // not answered late by a cold process; the estimates are put back untouched.
    {
        let x0 = exp.initial_state();
        let before = law.estimates();
        let _ = law.step(0.0, &Measurement { q: x0.q, dq: x0.dq, ddq: V3::zeros() }, dt);
        law.set_estimates(&before);
    }
    let mut last_state_ns = now_ns();
    // Spinning, every poll between two samples would otherwise make a syscall.
    let mut parent_watch = signals::ParentWatch::new(parent, if spec.live.wait == WaitMode::Spin { 1024 } else { 1 });
    loop {
        while let Some(state) = states.receive()? {
            let receive_ns = now_ns();
            last_state_ns = receive_ns;
            if state.flags & msg::FLAG_FINAL != 0 {
                return Ok(());
            }
            let truth = Measurement { q: V3::from(state.q), dq: V3::from(state.dq), ddq: V3::from(state.ddq) };
            // What the sensor reads of it (the identity unless the experiment models one),
            // through the observer when only q is measured.
            let x = reader.read(state.tick, &truth);
            // In its safe state the plant does not apply our force: adapting on data our
            // input did not shape would drive the estimates away (a free-running plant
            // gives large s), so the law's output is computed but its update undone.
            changes.due(&state, &bus)?;
            if let Some(now) = changes.tuned.advance(state.tick) {
                law = tuning::retuned(&law, now);
            }
            let adapting = changes.tuned.current().adapts();
            let frozen = (state.flags & msg::FLAG_SAFE_STATE != 0 || !adapting).then(|| law.estimates());
            let out = law.step(exp.time_of(state.tick), &x, dt);
            if let Some(before) = frozen {
                law.set_estimates(&before);
            }
            let compute_ns = now_ns() - receive_ns;
            let control = Control {
                tick: state.tick,
                tau: out.tau.into(),
                s: out.s.into(),
                estimates: out.estimates,
                compute_ns,
                receive_ns,
                state_latency_ns: receive_ns.saturating_sub(state.publish_ns),
                publish_ns: now_ns(),
                rt_granted,
                reserved: 0,
            };
            control_out.send(control)?;
            // A change announced now is in force from a later tick: taken after the
            // answer, off its deadline.
            changes.announced(&state, &bus)?;
            if let Some(wake) = nap.as_mut().and_then(|n| n.wake_after(state.tick, state.publish_ns)) {
                if wake > now_ns() {
                    sleep_until_ns(wake);
                }
            }
        }
        if signals::stop_requested() || (!remote && parent_watch.gone()) {
            return Ok(());
        }
        if remote && now_ns().saturating_sub(last_state_ns) > REMOTE_SILENCE_NS {
            return Err(Error::Internal(format!(
                "no state sample of run {} for {} s: the plant is gone or unreachable",
                spec.run_id,
                REMOTE_SILENCE_NS / 1_000_000_000
            )));
        }
        bus.wait(WAIT_SLICE)?;
    }
}
