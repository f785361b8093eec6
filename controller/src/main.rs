//! `controller`: runs the experiment's adaptive law as a process. For every `State_k` it
//! computes `u_k` from `(t_k, x_k)` and its estimates, publishes `Control_k` tagged with
//! `k`, then updates its estimates once (forward Euler): the same `common::control` step
//! as `supervisor sim`.
//!
//! Started by the supervisor: `controller --spec JSON`. Waits event-driven by default,
//! or busy-polls with the spec's `wait = spin`. Exits with `common::exit::Exit`: success
//! (done or stopped), bad input (the spec), internal (bus).

use std::process::ExitCode;
use std::time::Duration;

use common::bus::{self, Endpoint};
use common::clock::{now_ns, sleep_until_ns};
use common::control::{ControlLaw, Measurement};
use common::error::Error;
use common::exit::Exit;
use common::live::{Nap, Spec};
use common::model::V3;
use common::msg::{self, Control, State};
use common::rt::{self, Role};
use common::signals;

/// Longest block in an inbox wait: a stop request or a dead parent is seen this often.
const WAIT_SLICE: Duration = Duration::from_millis(50);

fn main() -> ExitCode {
    if common::version::asked_for() {
        println!("{}", common::version::line("controller"));
        return ExitCode::SUCCESS;
    }
    signals::install_child_handlers();
    match Spec::from_args().map_err(Error::from).and_then(|spec| {
        spec.check_build("controller")?;
        run(&spec)
    }) {
        Ok(()) => Exit::Success.into(),
        Err(e) => {
            eprintln!("controller: {e}");
            e.exit().into()
        }
    }
}

fn run(spec: &Spec) -> Result<(), Error> {
    let exp = &spec.experiment;
    let rt_granted = rt::setup(spec.live.rt, Role::Controller, spec.live.wait);
    let bus = Endpoint::open(&spec.run_id, "controller", bus::INBOX_CONTROLLER, spec.live.wait)?;
    let states = bus.inlet::<State>(bus::STATE)?;
    // Only the plant waits for controls; the supervisor collects them when it closes a
    // tick, so its inbox is not notified.
    let control_out = bus.outlet::<Control>(bus::CONTROL, &[bus::INBOX_PLANT])?;
    let parent = signals::parent_pid();
    // Spinning under --rt on a realtime clock, rest between ticks (see `Nap`).
    let mut nap = spec.live.naps().then(|| Nap::new(exp.period_ns()));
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
        while let Some(state) = states.receive()? {
            let receive_ns = now_ns();
            if state.flags & msg::FLAG_FINAL != 0 {
                return Ok(());
            }
            let truth = Measurement { q: V3::from(state.q), dq: V3::from(state.dq), ddq: V3::from(state.ddq) };
            // What the sensor reads of it (the identity unless the experiment models one).
            let x = exp.sensor.read(state.tick, &truth);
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
            control_out.send(control)?;
            if let Some(wake) = nap.as_mut().and_then(|n| n.wake_after(state.tick, state.publish_ns)) {
                if wake > now_ns() {
                    sleep_until_ns(wake);
                }
            }
        }
        if signals::stop_requested() || signals::parent_gone(parent) {
            return Ok(());
        }
        bus.wait(WAIT_SLICE)?;
    }
}
