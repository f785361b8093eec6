//! `plant`: the simulated CMM as a process, a thin loop around `common::plant_policy`.
//! It keeps time itself (absolute deadlines on the `k·T` grid, not iceoryx2 timers),
//! publishes `State_k`, feeds what arrives for tick `k` to the policy until the policy
//! says the tick is closed, and integrates `x_{k+1}` with what the policy decided to
//! apply, with the same `common::machine` arithmetic as `supervisor sim`.
//!
//! Started by the supervisor: `plant --spec JSON`. Exits with `common::exit::Exit`:
//! success (done or stopped), bad input (the spec), internal (bus), watchdog (a lockstep
//! input never came), orphaned (the supervisor is gone), rate not kept (further behind
//! its schedule than `--max-lag-ms`).

use std::process::ExitCode;
use std::time::Duration;

use common::error::Error;
use common::exit::Exit;
use common::machine::Machine;
use common::msg::{self, Control, Disturbance, State, Tune};
use common::options::ClockMode;
use common::os::bus::net::Peer;
use common::os::bus::{self, Endpoint, Inlet, Outlet};
use common::os::clock::{now_ns, sleep_until_ns};
use common::os::rt::{self, Role};
use common::os::signals;
use common::plant_policy::{PlantPolicy, PolicyConfig, Schedule, Wait};
use common::spec::Spec;

/// Longest single block in an inbox wait: a stop request is seen at least this often.
const WAIT_SLICE_NS: u64 = 10_000_000;

/// The plant of a run: started by `supervisor`, which hands it the run's spec.
#[derive(clap::Parser)]
#[command(name = "plant", version = common::version::build())]
struct Args {
    /// The run's spec as JSON (what the supervisor passes), validated like its flags
    #[arg(long, value_name = "JSON")]
    spec: String,
}

fn main() -> ExitCode {
    common::os::bus::net::tune_runtime();
    let args: Args = common::command_line::parse("plant");
    signals::install_child_handlers();
    let result = Spec::from_json(&args.spec).map_err(Error::from).and_then(|spec| {
        spec.check_build("plant")?;
        run(&spec)
    });
    match result {
        Ok(exit) => exit.into(),
        Err(e) => {
            eprintln!("plant: {e}");
            e.exit().into()
        }
    }
}

/// What the plant reads in one tick.
struct Inputs {
    control: Inlet<Control>,
    disturbance: Option<Inlet<Disturbance>>,
}

impl Inputs {
    /// Hands every waiting sample to the policy (stale ones are dropped by it).
    fn drain(&self, policy: &mut PlantPolicy) -> Result<(), Error> {
        while let Some(c) = self.control.receive()? {
            policy.control(c.tick, c.tau, now_ns());
        }
        if let Some(sub) = &self.disturbance {
            while let Some(d) = sub.receive()? {
                policy.disturbance(d.tick, d.d, now_ns());
            }
        }
        Ok(())
    }
}

/// The changes of a running loop (`common::tuning`), as the plant sees them: it picks
/// the tick each takes effect (the next it starts, or the one asked if later), announces
/// it to every reader before the state that first carries its epoch, and checks the
/// disturbances against the new D from that tick. It reads nothing else of a change:
/// the supervisor validated it, the controller and the injector apply it.
struct Tuning {
    requests: Inlet<Tune>,
    announce: Outlet<Tune>,
    epoch: u64,
    tick: u64,
}

impl Tuning {
    /// Takes a waiting request before `State_k` goes out; returns the epoch and tick
    /// the state carries.
    fn before_publishing(&mut self, k: u64, policy: &mut PlantPolicy) -> Result<(u64, u64), Error> {
        while let Some(req) = self.requests.receive()? {
            let change = common::tuning::Change::from_wire(&req)?;
            if req.epoch != self.epoch + 1 {
                return Err(Error::Internal(format!("change {} after change {}", req.epoch, self.epoch)));
            }
            let tick = if req.tick == msg::TUNE_NEXT { k + 1 } else { req.tick.max(k + 1) };
            if let Some(d) = change.disturbance {
                if !(d.is_finite() && d >= 0.0) {
                    return Err(Error::Internal(format!("change {}: disturbance bound {d}", req.epoch)));
                }
                policy.retune_disturbance_bound(tick, d);
            }
            self.announce.send_notifying(change.to_wire(req.epoch, tick)?, 0)?;
            (self.epoch, self.tick) = (req.epoch, tick);
        }
        Ok((self.epoch, self.tick))
    }
}

/// The plant's ports: the state it publishes, the inboxes it wakes, what it reads.
struct Ports {
    bus: Endpoint,
    state_out: Outlet<State>,
    tuning: Tuning,
    /// Every reader's inbox, the ones on the critical path first.
    inboxes: &'static [&'static str],
    inputs: Inputs,
    /// The injector answers a tick ahead (its profile does not read the state) and can
    /// be woken after the control is held: off the critical path, where on a machine
    /// with a core per spinner it otherwise takes one from the plant or the controller.
    defer_injector: bool,
}

impl Ports {
    /// Opens the plant's ports. Inbox order matters (`send_notifying`): those on the
    /// critical path first, every tick, the controller before the injector (whoever is
    /// notified second pays for it: docs/REALTIME.md); the supervisor's main thread
    /// drains at its own pace and is woken only by the closing sample.
    fn open(spec: &Spec) -> Result<Ports, Error> {
        let bus = Endpoint::open(&spec.route(Peer::Plant), "plant", bus::INBOX_PLANT, spec.live.wait)?;
        let needs_disturbance = spec.experiment.disturbance().is_some();
        let inboxes: &'static [&'static str] = if needs_disturbance {
            &[bus::INBOX_CONTROLLER, bus::INBOX_INJECTOR, bus::INBOX_SUPERVISOR]
        } else {
            &[bus::INBOX_CONTROLLER, bus::INBOX_SUPERVISOR]
        };
        let state_out = bus.outlet::<State>(bus::STATE, inboxes)?;
        let ahead = spec.experiment.disturbance().is_some_and(|d| !d.needs_state());
        let defer_injector = ahead && state_out.defers();
        let inputs = Inputs {
            control: bus.inlet::<Control>(bus::CONTROL)?,
            disturbance: if needs_disturbance { Some(bus.inlet::<Disturbance>(bus::DISTURBANCE)?) } else { None },
        };
        let tuning = Tuning {
            requests: bus.inlet::<Tune>(bus::TUNE_REQUEST)?,
            announce: bus.outlet::<Tune>(bus::TUNE_APPLIED, &[])?,
            epoch: 0,
            tick: 0,
        };
        Ok(Ports { bus, state_out, tuning, inboxes, inputs, defer_injector })
    }

    /// Publishes `State_k` (the closing sample if `last`, waking everyone). The injector
    /// (second inbox) is woken with it only when this tick's disturbance is not here yet
    /// (`ahead_here` false: tick 0, or after it fell behind); otherwise once the control
    /// is held, to answer the next tick's off the critical path: `true` then, and the
    /// caller wakes it.
    fn publish(&self, state: State, last: bool, ahead_here: bool) -> Result<bool, Error> {
        let defer = self.defer_injector && !last && ahead_here;
        let woken = if last {
            self.inboxes.len()
        } else if defer {
            1
        } else {
            self.inboxes.len() - 1
        };
        self.state_out.send_notifying(state, woken)?;
        Ok(defer)
    }

    /// Waits until everyone listens (controller, supervisor and its injector subscribed,
    /// their publishers up): before that the first samples would go to nobody. `false`:
    /// stopped (or orphaned) while waiting.
    fn wait_for_readers(&self, spec: &Spec, parent: i32) -> Result<bool, Error> {
        let bus = &self.bus;
        let deadline = now_ns() + spec.connect_timeout_ns();
        loop {
            let waiting_for = [
                (
                    bus.subscribers::<State>(bus::STATE)? < self.inboxes.len(),
                    "a reader of the state (controller, supervisor or injector)",
                ),
                (bus.publishers::<Control>(bus::CONTROL)? < 1, "the controller's control publisher"),
                (
                    bus.subscribers::<Tune>(bus::TUNE_APPLIED)? < self.inboxes.len(),
                    "a reader of the changes (controller, supervisor or injector)",
                ),
                (bus.publishers::<Tune>(bus::TUNE_REQUEST)? < 1, "the supervisor's change publisher"),
                (
                    self.inputs.disturbance.is_some() && bus.publishers::<Disturbance>(bus::DISTURBANCE)? < 1,
                    "the injector's disturbance publisher",
                ),
            ];
            let missing: Vec<&str> = waiting_for.iter().filter(|m| m.0).map(|m| m.1).collect();
            if missing.is_empty() {
                return Ok(true);
            }
            if signals::stop_requested() || signals::parent_gone(parent) {
                return Ok(false);
            }
            if now_ns() > deadline {
                let s = spec.connect_timeout_ns() / 1_000_000_000;
                return Err(Error::Internal(format!("not connected within {s} s: {}", missing.join(", "))));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Feeds what arrives for the open tick to the policy until it closes the tick (or
    /// a stop is requested).
    fn await_inputs(&self, policy: &mut PlantPolicy) -> Result<(), Error> {
        loop {
            self.inputs.drain(policy)?;
            let now = now_ns();
            match policy.wait(now) {
                Wait::Close => return Ok(()),
                Wait::Until(_) if signals::stop_requested() => return Ok(()),
                Wait::Until(deadline) => self.bus.wait(Duration::from_nanos((deadline - now).min(WAIT_SLICE_NS)))?,
            }
        }
    }
}

/// The real-time setup of the plant's thread, and with `--keep-awake` (realtime only:
/// a lockstep loop never idles) the spinner that keeps the loop's CPU from halting
/// between ticks; it inherits the placement just set and lives as long as the handle.
fn real_time(spec: &Spec) -> (u32, Option<rt::KeepAwake>) {
    let live = &spec.live;
    let granted = rt::setup(live, Role::Plant);
    let awake = (live.keep_awake && live.clock == ClockMode::Realtime).then(rt::KeepAwake::start).flatten();
    (granted | if awake.is_some() { rt::RT_KEEP_AWAKE } else { 0 }, awake)
}

/// The timing of a tick, reported with the next state.
#[derive(Clone, Copy, Default)]
struct TickTiming {
    wake_lateness_ns: i64,
    wake_ns: u64,
    sense_to_actuate_ns: u64,
    disturbance_latency_ns: u64,
}

/// `State_k`: the measurement, what the policy applied over the last step and its
/// counters, the timing of the previous tick (flags, publish time and real-time
/// grants are the caller's).
fn state_of(k: u64, spec: &Spec, machine: &Machine, policy: &PlantPolicy, prev: TickTiming) -> State {
    let x = machine.measurement();
    let (held_tau, held_d, applied_control_tick) = policy.held();
    let applied_disturbance_tick = policy.held_disturbance_tick();
    let c = policy.counters();
    State {
        tick: k,
        t: spec.experiment.time_of(k),
        q: x.q.into(),
        dq: x.dq.into(),
        ddq: x.ddq.into(),
        applied_tau: held_tau.into(),
        applied_d: held_d.into(),
        applied_control_tick,
        applied_disturbance_tick,
        flags: 0,
        rt_granted: 0,
        publish_ns: 0,
        prev_wake_lateness_ns: prev.wake_lateness_ns,
        prev_wake_ns: prev.wake_ns,
        prev_sense_to_actuate_ns: prev.sense_to_actuate_ns,
        prev_disturbance_latency_ns: prev.disturbance_latency_ns,
        misses: c.misses,
        disturbance_misses: c.disturbance_misses,
        longest_miss_run: c.longest_miss_run,
        overruns: c.overruns,
        rejected: c.rejected,
        rejected_disturbances: c.rejected_disturbances,
        tuning_epoch: 0,
        tuning_tick: 0,
    }
}

/// Wakes for tick `k` on the realtime schedule: sleeps, then spins the last
/// `spin_margin_ns`; returns the wake-up and its lateness.
fn wake_for(schedule: &Schedule, k: u64, spin_margin_ns: u64) -> (u64, i64) {
    let plan = schedule.wake_plan(k, now_ns(), spin_margin_ns);
    if let Some(until) = plan.sleep_until {
        sleep_until_ns(until);
    }
    if let Some(until) = plan.spin_until {
        while now_ns() < until {
            std::hint::spin_loop();
        }
    }
    let now = now_ns();
    (now, schedule.lateness(k, now))
}

fn run(spec: &Spec) -> Result<Exit, Error> {
    let (exp, live) = (&spec.experiment, &spec.live);
    let early = rt::setup_before_the_bus(live);
    let (mut rt_granted, mut awake) = if early { real_time(spec) } else { (0, None) };
    let mut ports = Ports::open(spec)?;
    if !early {
        (rt_granted, awake) = real_time(spec);
    }
    let _awake = awake;
    let parent = signals::parent_pid();
    if !ports.wait_for_readers(spec, parent)? {
        return Ok(Exit::Success);
    }

    let lockstep = live.clock == ClockMode::Lockstep;
    let mut policy = PlantPolicy::new(PolicyConfig {
        miss_limit: live.miss_limit,
        max_force: live.max_force,
        disturbance_bound: exp.disturbance,
        lockstep,
    });
    let period_ns = exp.period_ns();
    // Only with --rt (without it a spinning plant competes with the controller and
    // loses), and at most a third of the period, so the kernel's RT throttle never
    // stops a SCHED_FIFO plant (docs/REALTIME.md).
    let spin_margin_ns = if live.rt { live.wake_spin_us.saturating_mul(1000).min(period_ns / 3) } else { 0 };
    let max_lag_ns = live.max_lag_ms.saturating_mul(1_000_000);
    let window_ns = if lockstep { live.watchdog_ns() } else { live.budget_ns(exp.period()) };
    let schedule = Schedule { start_ns: now_ns() + 2 * period_ns.max(1_000_000), period_ns };
    let mut machine = Machine::new(exp.params(), exp.initial_state(), exp.period(), exp.substeps);
    let mut prev = TickTiming::default();
    let mut stopped = false;
    let n = exp.ticks();
    for k in 0.. {
        let last = k == n || stopped;
        let (wake, lateness) = if lockstep { (now_ns(), 0) } else { wake_for(&schedule, k, spin_margin_ns) };
        if !lockstep && Schedule::too_far_behind(lateness, max_lag_ns) && !last {
            let elapsed = (wake - schedule.start_ns) as f64 * 1e-9;
            eprintln!(
                "plant: {:.1} ms behind schedule at tick {k} (--max-lag-ms {}): asked {} Hz, this machine sustained {:.0} Hz",
                lateness as f64 / 1e6,
                live.max_lag_ms,
                exp.rate,
                k as f64 / elapsed.max(1e-9)
            );
            return Ok(Exit::RateNotKept);
        }
        // A diverged state ends the run with this, its closing sample.
        let x = machine.measurement();
        let diverged = common::divergence::check_state(&x.q, &x.dq);
        let last = last || diverged.is_some();
        let measured = state_of(k, spec, &machine, &policy, prev);
        // A disturbance answered a tick ahead is taken now, before the state goes out:
        // it is this tick's, and the tick then waits for the control alone.
        ports.inputs.drain(&mut policy)?;
        let (tuning_epoch, tuning_tick) = ports.tuning.before_publishing(k, &mut policy)?;
        let publish_ns = now_ns();
        let flags = policy.flags() | if last { msg::FLAG_FINAL } else { 0 };
        let state = State { rt_granted, publish_ns, flags, tuning_epoch, tuning_tick, ..measured };
        let defer = ports.publish(state, last, policy.holds_ahead(k))?;
        if let Some(d) = diverged {
            eprintln!("plant: diverged at tick {k}, t = {:.6} s: {d}", exp.time_of(k));
            return Ok(Exit::Diverged);
        }
        if last {
            return Ok(Exit::Success);
        }
        policy.open(k, publish_ns, publish_ns.saturating_add(window_ns), lateness, period_ns);
        ports.await_inputs(&mut policy)?;
        // Finish this tick with what we hold, then publish the closing sample.
        stopped = signals::stop_requested();
        let applied = match policy.close(stopped) {
            Ok(a) => a,
            Err(missing) => {
                eprintln!("plant: watchdog: {missing} within {} ms", live.watchdog_ms);
                return Ok(Exit::Watchdog);
            }
        };
        if defer {
            ports.state_out.notify(1..2);
        }
        if applied.rejected && policy.counters().rejected == 1 {
            // Once; the count travels with every state and ends in the summary.
            eprintln!("plant: rejected a non-finite or absurd control sample for tick {k} (counted as a miss)");
        }
        prev = TickTiming {
            wake_lateness_ns: lateness,
            wake_ns: wake,
            sense_to_actuate_ns: applied.sense_to_actuate_ns,
            disturbance_latency_ns: applied.disturbance_latency_ns,
        };
        machine.step(&applied.tau, &applied.d);
        if signals::parent_gone(parent) {
            // Orphaned: the supervisor is gone; stop actuating and leave.
            return Ok(Exit::Orphaned);
        }
    }
    unreachable!("the tick loop returns at the last tick")
}
