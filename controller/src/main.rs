//! `controller`: runs the experiment's adaptive law as a process. For every `State_k` it
//! computes `u_k` from `(t_k, x_k)` and its estimates, publishes `Control_k` tagged with
//! `k`, then updates its estimates once (forward Euler): the same `common::control` step
//! as `supervisor sim`.
//!
//! Started by the supervisor: `controller --spec JSON`. Waits event-driven by default,
//! or busy-polls with the spec's `wait = spin`. Exit codes: 0 done or stopped, 2 bad
//! arguments, 3 bus failure.

use std::process::ExitCode;

use common::bus;
use common::clock::{apply_rt, now_ns};
use common::control::{ControlLaw, Measurement};
use common::live::{ClockMode, Spec, WaitMode};
use common::model::V3;
use common::msg::{self, Control, State};

fn main() -> ExitCode {
    common::signals::install_child_handlers();
    let spec = match Spec::from_args("controller") {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    match run(&spec) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("controller: {e}");
            ExitCode::from(3)
        }
    }
}

fn run(spec: &Spec) -> Result<(), String> {
    let exp = &spec.experiment;
    let rt_granted = if spec.live.rt { apply_rt(&spec.live.rt_request(common::live::Role::Controller, 80)) } else { 0 };
    let cfg = bus::config(&spec.run_id)?;
    let node = bus::node(&cfg, "controller")?;
    let state_sub = bus::subscriber::<State>(&node, bus::STATE)?;
    let control_pub = bus::publisher::<Control>(&node, bus::CONTROL)?;
    let inbox = bus::listener(&node, bus::INBOX_CONTROLLER)?;
    let to_plant = bus::notifier(&node, bus::INBOX_PLANT)?;
    let parent = unsafe { libc::getppid() };
    // A SCHED_FIFO thread that spins without pause is throttled by the kernel for 5 %
    // of every second (sched_rt_runtime_us = 950000), and every tick in those 50 ms is a
    // deadline miss. So a spinning real-time controller on a realtime clock sleeps
    // after each answer until shortly before the next state is due, and spins only from
    // there. The plant publishes State_k at origin + k·T + its wake lateness; the
    // earliest publish seen, minus k·T, estimates the origin of that grid. The guard is a
    // quarter period, at least 30 µs.
    let period_ns = (exp.period() * 1e9) as u64;
    let nap = spec.live.wait == WaitMode::Spin && spec.live.rt && spec.live.clock == ClockMode::Realtime;
    let guard_ns = (period_ns / 4).max(30_000);
    let mut origin = u64::MAX;
    let mut law = exp.law();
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
    loop {
        while let Some(state) = bus::receive(&state_sub)? {
            let receive_ns = now_ns();
            if state.flags & msg::FLAG_FINAL != 0 {
                return Ok(());
            }
            let x = Measurement { q: V3::from(state.q), dq: V3::from(state.dq), ddq: V3::from(state.ddq) };
            // In its safe state the plant does not apply our force: adapting on data our
            // input did not shape would drive the estimates away (a free-running plant
            // gives large s), so the law's output is computed but its update undone.
            let frozen = (state.flags & msg::FLAG_SAFE_STATE != 0).then(|| law.estimates());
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
            // Only the plant waits for this; the supervisor collects controls when it
            // closes a tick.
            bus::send(&control_pub, control, &[&to_plant])?;
            if nap && period_ns > guard_ns {
                origin = origin.min(state.publish_ns - state.tick * period_ns);
                let wake = origin + (state.tick + 1) * period_ns - guard_ns;
                if wake > now_ns() {
                    common::clock::sleep_until_ns(wake);
                }
            }
        }
        if common::signals::stop_requested() || common::signals::parent_gone(parent) {
            return Ok(());
        }
        match spec.live.wait {
            WaitMode::Spin => std::hint::spin_loop(),
            WaitMode::Event => {
                // Bounded so that a stop request or a dead parent is noticed.
                bus::wait(&inbox, std::time::Duration::from_millis(50))?;
            }
        }
    }
}
