//! `plant`: the simulated CMM as a process. It keeps time itself (absolute deadlines, not
//! iceoryx2 timers), publishes `State_k`, waits for `Control_k` and `Disturbance_k`
//! within its budget, holds the last input on a miss, falls into its safe state (actuator
//! force zero) after `miss_limit` consecutive misses, and integrates `x_{k+1}` with the
//! same `common::machine` arithmetic as `supervisor sim`.
//!
//! Started by the supervisor: `plant --spec JSON`. Exit codes: 0 done or stopped,
//! 2 bad arguments, 3 bus failure, 5 watchdog (lockstep input never came), 6 orphaned.

use std::process::ExitCode;

use common::bus::{self, Svc};
use common::clock::{apply_rt, now_ns, sleep_until_ns};
use common::live::{ClockMode, Spec, WaitMode};
use common::machine::Machine;
use common::model::V3;
use common::msg::{self, Control, Disturbance, State};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;

/// Fresh on-time control samples needed to leave the safe state again.
const RECOVERY_TICKS: u32 = 3;

fn main() -> ExitCode {
    common::signals::install_child_handlers();
    let spec = match Spec::from_args("plant") {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    match run(&spec) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("plant: {e}");
            ExitCode::from(3)
        }
    }
}

/// What the plant waits for in one tick.
struct Inputs<'a> {
    control: &'a Subscriber<Svc, Control, ()>,
    disturbance: Option<&'a Subscriber<Svc, Disturbance, ()>>,
    inbox: &'a Listener<Svc>,
    wait: WaitMode,
    max_force: f64,
}

/// What arrived for tick `k` before the deadline.
#[derive(Default)]
struct Arrived {
    control: Option<(Control, u64)>,
    disturbance: Option<(Disturbance, u64)>,
    /// A control sample for this tick came but was non-finite or beyond `max_force`.
    rejected: bool,
}

impl Inputs<'_> {
    /// Waits until `Control_k` (and `Disturbance_k`) are in or `deadline` passes.
    /// Samples of earlier ticks (late answers to ticks already given up) are dropped.
    fn collect(&self, k: u64, deadline: u64, got: &mut Arrived) -> Result<(), String> {
        loop {
            while let Some(c) = bus::receive(self.control)? {
                if c.tick == k {
                    if c.tau.iter().all(|t| t.is_finite() && t.abs() <= self.max_force) {
                        got.control = Some((c, now_ns()));
                    } else {
                        got.rejected = true;
                    }
                }
            }
            if let Some(sub) = self.disturbance {
                while let Some(d) = bus::receive(sub)? {
                    if d.tick == k {
                        got.disturbance = Some((d, now_ns()));
                    }
                }
            }
            // A rejected sample is the controller's answer for this tick: nothing better
            // will come, so waiting out the budget (or a lockstep watchdog) gains nothing.
            let control_done = got.control.is_some() || got.rejected;
            if control_done && (self.disturbance.is_none() || got.disturbance.is_some()) {
                return Ok(());
            }
            let now = now_ns();
            if now >= deadline || common::signals::stop_requested() {
                return Ok(());
            }
            match self.wait {
                WaitMode::Spin => std::hint::spin_loop(),
                WaitMode::Event => {
                    // Bounded by 10 ms so that a stop request is seen promptly in lockstep.
                    let remaining = std::time::Duration::from_nanos((deadline - now).min(10_000_000));
                    bus::wait(self.inbox, remaining)?;
                }
            }
        }
    }
}

fn run(spec: &Spec) -> Result<u8, String> {
    let exp = &spec.experiment;
    let live = &spec.live;
    let rt_granted = if live.rt { apply_rt(&live.rt_request(common::live::Role::Plant, 80)) } else { 0 };
    let cfg = bus::config(&spec.run_id)?;
    let node = bus::node(&cfg, "plant")?;
    let state_pub = bus::publisher::<State>(&node, bus::STATE)?;
    let control_sub = bus::subscriber::<Control>(&node, bus::CONTROL)?;
    let disturbance_sub = match exp.disturbance() {
        Some(_) => Some(bus::subscriber::<Disturbance>(&node, bus::DISTURBANCE)?),
        None => None,
    };
    let inbox = bus::listener(&node, bus::INBOX_PLANT)?;
    let to_controller = bus::notifier(&node, bus::INBOX_CONTROLLER)?;
    let to_supervisor = bus::notifier(&node, bus::INBOX_SUPERVISOR)?;
    let parent = unsafe { libc::getppid() };

    // Tick 0 only once everyone listens: controller and supervisor subscribed, their
    // publishers up. Otherwise the first samples would go to nobody.
    let need_dist = disturbance_sub.is_some() as usize;
    let connect_deadline = now_ns() + 20_000_000_000;
    loop {
        let ready = bus::subscribers::<State>(&node, bus::STATE)? >= 2
            && bus::publishers::<Control>(&node, bus::CONTROL)? >= 1
            && (need_dist == 0 || bus::publishers::<Disturbance>(&node, bus::DISTURBANCE)? >= 1);
        if ready {
            break;
        }
        if common::signals::stop_requested() || common::signals::parent_gone(parent) {
            return Ok(0);
        }
        if now_ns() > connect_deadline {
            return Err("controller and supervisor did not connect within 20 s".into());
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }

    let inputs = Inputs {
        control: &control_sub,
        disturbance: disturbance_sub.as_ref(),
        inbox: &inbox,
        wait: live.wait,
        max_force: live.max_force,
    };
    let period_ns = (exp.period() * 1e9).round() as u64;
    let budget_ns = live.budget_ns(exp.period());
    let watchdog_ns = live.watchdog_ms * 1_000_000;
    let mut machine = Machine::new(exp.params(), exp.initial_state(), exp.period(), exp.substeps);
    let n = exp.ticks();
    let start_ns = now_ns() + 2 * period_ns.max(1_000_000);

    let mut held_u = V3::zeros();
    let mut held_d = V3::zeros();
    let mut applied_control_tick = u64::MAX;
    let mut flags = 0u32;
    let mut safe = false;
    let mut fresh_in_row = 0u32;
    let mut miss_run = 0u64;
    let (mut misses, mut dist_misses, mut longest, mut overruns) = (0u64, 0u64, 0u64, 0u64);
    let mut rejected = 0u64;
    let (mut prev_late, mut prev_wake, mut prev_sa, mut prev_dl) = (0i64, 0u64, 0u64, 0u64);
    let mut k = 0u64;
    let mut stopped = false;
    loop {
        let last = k == n || stopped;
        let wake = match live.clock {
            ClockMode::Realtime => {
                let deadline = start_ns + k * period_ns;
                if now_ns() < deadline {
                    sleep_until_ns(deadline);
                }
                let now = now_ns();
                (now, now as i64 - deadline as i64)
            }
            ClockMode::Lockstep => (now_ns(), 0),
        };
        let x = machine.measurement();
        let publish_ns = now_ns();
        let state = State {
            tick: k,
            t: exp.time_of(k),
            q: x.q.into(),
            dq: x.dq.into(),
            ddq: x.ddq.into(),
            applied_tau: held_u.into(),
            applied_d: held_d.into(),
            applied_control_tick,
            flags: flags | if safe { msg::FLAG_SAFE_STATE } else { 0 } | if last { msg::FLAG_FINAL } else { 0 },
            rt_granted,
            publish_ns,
            prev_wake_lateness_ns: prev_late,
            prev_wake_ns: prev_wake,
            prev_sense_to_actuate_ns: prev_sa,
            prev_disturbance_latency_ns: prev_dl,
            misses,
            disturbance_misses: dist_misses,
            longest_miss_run: longest,
            overruns,
            rejected,
        };
        // The supervisor is on the critical path only when it owes a disturbance; else it
        // drains at its own pace, and waking it every tick would only take a core away
        // from the loop.
        let inboxes: &[&_] = if need_dist == 1 || last { &[&to_controller, &to_supervisor] } else { &[&to_controller] };
        bus::send(&state_pub, state, inboxes)?;
        if last {
            return Ok(0);
        }
        flags = 0;
        prev_late = wake.1;
        prev_wake = wake.0;
        if live.clock == ClockMode::Realtime && wake.1 > period_ns as i64 {
            // The host did not run us for more than a period: the next ticks find their
            // deadlines passed and run back to back (no sleep) until on schedule, so no
            // tick is ever skipped. Reported with this tick's timing, in State_{k+1}.
            overruns += 1;
            flags |= msg::FLAG_OVERRUN;
        }

        let deadline = publish_ns + if live.clock == ClockMode::Lockstep { watchdog_ns } else { budget_ns };
        let mut got = Arrived::default();
        inputs.collect(k, deadline, &mut got)?;
        if common::signals::stop_requested() {
            // Finish this tick with what we hold, then publish the closing sample.
            stopped = true;
        }
        if got.rejected {
            rejected += 1;
            if rejected == 1 {
                // Once; the count travels with every state and ends in the summary.
                eprintln!("plant: rejected a non-finite or absurd control sample for tick {k} (counted as a miss)");
            }
        }
        if live.clock == ClockMode::Lockstep && !stopped && !got.rejected {
            if got.control.is_none() || (need_dist == 1 && got.disturbance.is_none()) {
                let what = if got.control.is_none() { "Control" } else { "Disturbance" };
                eprintln!("plant: watchdog: no {what} sample for tick {k} within {} ms", live.watchdog_ms);
                return Ok(5);
            }
        }
        match got.control {
            Some((c, at)) => {
                prev_sa = at - publish_ns;
                miss_run = 0;
                if safe {
                    fresh_in_row += 1;
                    if fresh_in_row >= RECOVERY_TICKS {
                        safe = false;
                    }
                }
                if !safe {
                    held_u = V3::from(c.tau);
                    applied_control_tick = c.tick;
                }
            }
            None => {
                prev_sa = 0;
                misses += 1;
                miss_run += 1;
                fresh_in_row = 0;
                longest = longest.max(miss_run);
                flags |= msg::FLAG_MISS;
                if miss_run >= live.miss_limit as u64 && !safe {
                    safe = true;
                }
            }
        }
        if safe {
            held_u = V3::zeros();
            applied_control_tick = u64::MAX;
        }
        match got.disturbance {
            Some((d, at)) => {
                prev_dl = at - publish_ns;
                held_d = V3::from(d.d);
            }
            None if need_dist == 1 => {
                prev_dl = 0;
                dist_misses += 1;
                flags |= msg::FLAG_DISTURBANCE_MISS;
            }
            None => prev_dl = 0,
        }
        machine.step(&held_u, &held_d);
        k += 1;
        if common::signals::parent_gone(parent) {
            // Orphaned: the supervisor is gone; stop actuating and leave.
            return Ok(6);
        }
    }
}
