//! The disturbance injector: a real-time participant of the loop on a thread of its own.
//! For every `State_k` it answers `Disturbance_k = d(q_k, q'_k, t_k)` and does nothing
//! else: its own node, subscriber, publisher and inbox; no ledger, trace, recorder,
//! status or supervision work, and no lock shared with them (it owns everything it
//! touches; the only shared value is an atomic stop flag). It waits with the run's
//! `--wait` strategy (spinning: with the controller's nap under `--rt`) and `--rt`
//! places it like a loop process (`rt::Role::Injector`).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use common::config::Experiment;
use common::error::Error;
use common::model::V3;
use common::msg::{self, Disturbance, State};
use common::nap::Nap;
use common::options::{LiveOptions, WaitMode};
use common::os::bus::changes::Changes;
use common::os::bus::{self, Endpoint, Route};
use common::os::clock::{now_ns, sleep_until_ns, thread_cpu_ns};
use common::os::rt::{self, Role};

/// Longest block in an inbox wait: the stop flag is seen at least this often.
const WAIT_SLICE: Duration = Duration::from_millis(10);

/// What the injector did, for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct InjectorReport {
    /// Disturbance samples sent.
    pub answered: u64,
    /// `rt::RT_*` bits granted to its thread.
    pub rt_granted: u32,
    /// CPU time of its thread [s].
    pub cpu_seconds: f64,
}

/// The running injector thread; stopping and joining it is its `Drop`.
pub struct Injector {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<InjectorReport, Error>>>,
    ended: Option<Result<InjectorReport, Error>>,
}

impl Injector {
    /// Starts the injector on `route` for `exp` (which must have `D > 0`).
    pub fn start(route: Route, exp: &Experiment, live: LiveOptions) -> Result<Injector, Error> {
        let stop = Arc::new(AtomicBool::new(false));
        let (exp, flag) = (exp.clone(), stop.clone());
        let handle = std::thread::Builder::new()
            .name("injector".into())
            .spawn(move || serve(&route, &exp, live, &flag))
            .map_err(|e| Error::io("start the injector thread", e))?;
        Ok(Injector { stop, handle: Some(handle), ended: None })
    }

    fn join(&mut self) {
        if let Some(h) = self.handle.take() {
            self.ended = Some(h.join().unwrap_or_else(|_| Err(Error::Internal("the injector thread panicked".into()))));
        }
    }

    /// The injector's internal error, once it has ended with one (taken: asked once).
    pub fn failed(&mut self) -> Option<Error> {
        if self.handle.as_ref().is_some_and(|h| h.is_finished()) {
            self.join();
        }
        match self.ended.take() {
            Some(Err(e)) => Some(e),
            other => {
                self.ended = other;
                None
            }
        }
    }

    /// Stops the thread (if it has not ended on the closing sample) and joins it.
    pub fn finish(mut self) -> Result<InjectorReport, Error> {
        self.stop.store(true, Ordering::Relaxed);
        self.join();
        self.ended.take().unwrap_or(Ok(InjectorReport::default()))
    }
}

impl Drop for Injector {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.join();
    }
}

/// The thread: answers every state until the closing sample or the stop flag.
fn serve(route: &Route, exp: &Experiment, live: LiveOptions, stop: &AtomicBool) -> Result<InjectorReport, Error> {
    let wait = rt::injector_wait(live.wait, rt::allowed_cpus().len());
    let bus = Endpoint::open(route, "injector", bus::INBOX_INJECTOR, wait)?;
    let out = bus.outlet::<Disturbance>(bus::DISTURBANCE, &[bus::INBOX_PLANT])?;
    // Node and publisher first, then real-time: on a CPU shared with a spinning thread
    // it must not wait for CPU time while it connects. The state subscriber last: the
    // plant starts ticking once it counts it, and the real-time setup (mlockall of the
    // whole supervisor, its first pages) must be done by then, or the first answers
    // come late (3 to 17 disturbance misses at ticks 0.. of every `--rt` run, seen
    // before this order).
    let rt_granted = rt::setup(&live, Role::Injector);
    let mut changes = Changes::open(&bus, exp, &[])?;
    let states = bus.inlet::<State>(bus::STATE)?;
    let mut nap = (live.naps() && wait == WaitMode::Spin).then(|| Nap::new(exp.period_ns()));
    let mut report = InjectorReport { answered: 0, rt_granted, cpu_seconds: 0.0 };
    let done = |mut r: InjectorReport| {
        r.cpu_seconds = thread_cpu_ns() as f64 * 1e-9;
        Ok(r)
    };
    // A profile of `t` alone is answered a tick ahead: on `State_k`, `d_{k+1}` (and
    // `d_k` too if it was not sent yet: tick 0, or after falling behind), so the plant
    // holds it before it senses and never waits for it. The values are those of
    // `d(q, q', t)`, which for these profiles does not read the state, so the physics,
    // the traces and `sim` are unchanged. Which profile, and whether ahead, is the one
    // in force at the tick answered (a change announced with `State_k` is in force
    // from `k + 1` at the earliest, and taken before `d_{k+1}` is computed).
    let mut answered_to: Option<u64> = None;
    loop {
        while let Some(st) = states.receive()? {
            if st.flags & msg::FLAG_FINAL != 0 {
                return done(report);
            }
            changes.due(&st, &bus)?;
            changes.tuned.advance(st.tick);
            let (q, dq) = (V3::from(st.q), V3::from(st.dq));
            let answer = |k: u64, d: Option<&common::disturbance::Disturbance>| {
                let d = d.map_or(V3::zeros(), |d| d.eval(&q, &dq, exp.time_of(k)));
                out.send(Disturbance { tick: k, d: d.into() })
            };
            if answered_to.is_none_or(|a| a < st.tick) {
                answer(st.tick, changes.tuned.disturbance_at(st.tick))?;
            }
            changes.announced(&st, &bus)?;
            let next = st.tick + 1;
            let ahead = changes.tuned.disturbance_at(next);
            answered_to = Some(st.tick);
            if ahead.is_none_or(|d| !d.needs_state()) {
                answer(next, ahead)?;
                answered_to = Some(next);
            }
            report.answered += 1;
            if let Some(wake) = nap.as_mut().and_then(|n| n.wake_after(st.tick, st.publish_ns)) {
                if wake > now_ns() {
                    sleep_until_ns(wake);
                }
            }
        }
        if stop.load(Ordering::Relaxed) {
            return done(report);
        }
        bus.wait(WAIT_SLICE)?;
    }
}
