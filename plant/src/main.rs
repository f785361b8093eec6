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
use common::msg::{self, Control, Disturbance, State};
use common::options::ClockMode;
use common::os::bus::net::Peer;
use common::os::bus::{self, Endpoint, Inlet};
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

fn run(spec: &Spec) -> Result<Exit, Error> {
    let exp = &spec.experiment;
    let live = &spec.live;
    // --keep-awake: the spinner inherits the placement just set, so the loop's CPU never
    // halts between ticks (realtime only: a lockstep loop never idles). Lives until the
    // run returns.
    let real_time = || {
        let granted = rt::setup(live, Role::Plant);
        let awake = (live.keep_awake && live.clock == common::options::ClockMode::Realtime)
            .then(rt::KeepAwake::start)
            .flatten();
        (granted | if awake.is_some() { rt::RT_KEEP_AWAKE } else { 0 }, awake)
    };
    let early = rt::setup_before_the_bus(live);
    let (mut rt_granted, mut awake) = if early { real_time() } else { (0, None) };
    let bus = Endpoint::open(&spec.route(Peer::Plant), "plant", bus::INBOX_PLANT, live.wait)?;
    let needs_disturbance = exp.disturbance().is_some();
    // Inbox order matters (`send_notifying`): those on the critical path first, every
    // tick; the supervisor's main thread drains at its own pace and is woken only by
    // the closing sample. The controller before the injector: on a 2-vCPU VM without
    // --rt whoever is notified second pays about one more cross-CPU wake-up (measured
    // both ways: ~36 µs p50 first, ~65 µs second); with --rt all three share a CPU and
    // the order costs nothing (docs/REALTIME.md).
    let inboxes: &[&str] = if needs_disturbance {
        &[bus::INBOX_CONTROLLER, bus::INBOX_INJECTOR, bus::INBOX_SUPERVISOR]
    } else {
        &[bus::INBOX_CONTROLLER, bus::INBOX_SUPERVISOR]
    };
    let state_out = bus.outlet::<State>(bus::STATE, inboxes)?;
    let critical = inboxes.len() - 1;
    let inputs = Inputs {
        control: bus.inlet::<Control>(bus::CONTROL)?,
        disturbance: if needs_disturbance { Some(bus.inlet::<Disturbance>(bus::DISTURBANCE)?) } else { None },
    };
    if !early {
        (rt_granted, awake) = real_time();
    }
    let _awake = awake;
    let parent = signals::parent_pid();

    // Tick 0 only once everyone listens: controller, supervisor (and its injector)
    // subscribed, their publishers up. Otherwise the first samples would go to nobody.
    let readers = inboxes.len();
    let connect_deadline = now_ns() + spec.connect_timeout_ns();
    loop {
        let waiting_for = [
            (
                bus.subscribers::<State>(bus::STATE)? < readers,
                "a reader of the state (controller, supervisor or injector)",
            ),
            (bus.publishers::<Control>(bus::CONTROL)? < 1, "the controller's control publisher"),
            (
                needs_disturbance && bus.publishers::<Disturbance>(bus::DISTURBANCE)? < 1,
                "the injector's disturbance publisher",
            ),
        ];
        let missing: Vec<&str> = waiting_for.iter().filter(|m| m.0).map(|m| m.1).collect();
        if missing.is_empty() {
            break;
        }
        if signals::stop_requested() || signals::parent_gone(parent) {
            return Ok(Exit::Success);
        }
        if now_ns() > connect_deadline {
            return Err(Error::Internal(format!(
                "not connected within {} s: {}",
                spec.connect_timeout_ns() / 1_000_000_000,
                missing.join(", ")
            )));
        }
        std::thread::sleep(Duration::from_millis(1));
    }

    let lockstep = live.clock == ClockMode::Lockstep;
    let mut policy = PlantPolicy::new(PolicyConfig {
        miss_limit: live.miss_limit,
        max_force: live.max_force,
        disturbance_bound: exp.disturbance,
        lockstep,
    });
    let period_ns = exp.period_ns();
    // Only with --rt, and at most a third of the period. At 10 kHz an 80 µs spin kept a
    // SCHED_FIFO plant on its CPU 80 % of the time and the kernel's RT throttle then
    // stopped it for 50 ms (wake p99 43 ms, 8 % overruns). Against a quarter (25 µs,
    // about a halted vCPU's typical timer delay here) a third (33 µs) takes the 10 kHz
    // wake p50 from 4.7-5.2 to 0.1 µs; half did the same but put the loop's CPU at 78 %
    // SCHED_FIFO time (the kernel's rt_time), too near the throttle's 95 %; a third 63 %.
    // Without --rt a spinning plant competes with the controller under the normal
    // scheduler: at 10 kHz, D = 0, 73 % misses against 0.6 % with the plain sleep
    // (measured on the 2-vCPU VM of BENCHMARKS.md: `supervisor --rate 10000 --duration 5
    // --wake-spin-us 80 | 0`).
    let spin_margin_ns = if live.rt { live.wake_spin_us.saturating_mul(1000).min(period_ns / 3) } else { 0 };
    let max_lag_ns = live.max_lag_ms.saturating_mul(1_000_000);
    let window_ns = if lockstep { live.watchdog_ns() } else { live.budget_ns(exp.period()) };
    let schedule = Schedule { start_ns: now_ns() + 2 * period_ns.max(1_000_000), period_ns };
    let mut machine = Machine::new(exp.params(), exp.initial_state(), exp.period(), exp.substeps);
    let n = exp.ticks();
    // Timing of the previous tick, reported with the next state.
    let (mut prev_late, mut prev_wake, mut prev_sa, mut prev_dl) = (0i64, 0u64, 0u64, 0u64);
    let mut stopped = false;
    let mut k = 0u64;
    loop {
        let last = k == n || stopped;
        let (wake, lateness) = if lockstep {
            (now_ns(), 0)
        } else {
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
        };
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
        let x = machine.measurement();
        // A diverged state ends the run with this, its closing sample.
        let diverged = common::divergence::check_state(&x.q, &x.dq);
        let last = last || diverged.is_some();
        let (held_tau, held_d, applied_control_tick) = policy.held();
        let c = policy.counters();
        // A disturbance answered a tick ahead is taken now, before the state goes out:
        // it is this tick's, and the tick then waits for the control alone.
        inputs.drain(&mut policy)?;
        let publish_ns = now_ns();
        let state = State {
            tick: k,
            t: exp.time_of(k),
            q: x.q.into(),
            dq: x.dq.into(),
            ddq: x.ddq.into(),
            applied_tau: held_tau.into(),
            applied_d: held_d.into(),
            applied_control_tick,
            flags: policy.flags() | if last { msg::FLAG_FINAL } else { 0 },
            rt_granted,
            publish_ns,
            prev_wake_lateness_ns: prev_late,
            prev_wake_ns: prev_wake,
            prev_sense_to_actuate_ns: prev_sa,
            prev_disturbance_latency_ns: prev_dl,
            misses: c.misses,
            disturbance_misses: c.disturbance_misses,
            longest_miss_run: c.longest_miss_run,
            overruns: c.overruns,
            rejected: c.rejected,
            rejected_disturbances: c.rejected_disturbances,
        };
        state_out.send_notifying(state, if last { inboxes.len() } else { critical })?;
        if let Some(d) = diverged {
            eprintln!("plant: diverged at tick {k}, t = {:.6} s: {d}", exp.time_of(k));
            return Ok(Exit::Diverged);
        }
        if last {
            return Ok(Exit::Success);
        }
        (prev_late, prev_wake) = (lateness, wake);
        policy.open(k, publish_ns, publish_ns.saturating_add(window_ns), lateness, period_ns);
        loop {
            inputs.drain(&mut policy)?;
            let now = now_ns();
            match policy.wait(now) {
                Wait::Close => break,
                Wait::Until(_) if signals::stop_requested() => break,
                Wait::Until(deadline) => bus.wait(Duration::from_nanos((deadline - now).min(WAIT_SLICE_NS)))?,
            }
        }
        // Finish this tick with what we hold, then publish the closing sample.
        stopped = signals::stop_requested();
        let applied = match policy.close(stopped) {
            Ok(a) => a,
            Err(missing) => {
                eprintln!("plant: watchdog: {missing} within {} ms", live.watchdog_ms);
                return Ok(Exit::Watchdog);
            }
        };
        if applied.rejected && policy.counters().rejected == 1 {
            // Once; the count travels with every state and ends in the summary.
            eprintln!("plant: rejected a non-finite or absurd control sample for tick {k} (counted as a miss)");
        }
        (prev_sa, prev_dl) = (applied.sense_to_actuate_ns, applied.disturbance_latency_ns);
        machine.step(&applied.tau, &applied.d);
        k += 1;
        if signals::parent_gone(parent) {
            // Orphaned: the supervisor is gone; stop actuating and leave.
            return Ok(Exit::Orphaned);
        }
    }
}
