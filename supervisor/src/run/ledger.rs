//! The ledger of a live run: everything the supervisor learns from the samples. Each
//! tick is closed when the next state says what the plant applied over it; closing it
//! writes the trace row, feeds the metrics, the timing histograms and the recording, and
//! keeps the miss / overrun / safe-state accounting the summary reports.

use std::collections::VecDeque;

use common::config::Experiment;
use common::control::{ControlLaw, ControlOutput, Law, Measurement, MAX_ESTIMATES};
use common::divergence::{self, Divergence, EstimateBound};
use common::metrics::Metrics;
use common::model::{Params, V3};
use common::msg::{self, Control, State};
use common::options::{ClockMode, LiveOptions};
use common::os::rt::describe as describe_rt;
use common::trace::{Provenance, TraceWriter};
use common::tuning::{self, Applied, Change, Tuned};

use crate::histograms::{Kind, Timing};
use crate::review::recording::{Level, Recorder, TickTiming};

/// Recent control samples by tick (the plant may apply an older one on a miss). It
/// keeps at least what the bus holds: after a stall the supervisor drains a whole
/// buffer of controls before the states they answer.
struct ControlLog {
    recent: VecDeque<Control>,
    keep: usize,
}

impl ControlLog {
    fn push(&mut self, c: Control) {
        if self.recent.len() == self.keep {
            self.recent.pop_front();
        }
        self.recent.push_back(c);
    }

    fn find(&self, tick: u64) -> Option<&Control> {
        self.recent.iter().rev().find(|c| c.tick == tick)
    }

    /// Whether the control of `tick` is here or will never come: a later one came (one
    /// controller's samples arrive in order), or the plant applied none (`u64::MAX`).
    fn settled(&self, tick: u64) -> bool {
        tick == u64::MAX || self.recent.back().is_some_and(|c| c.tick >= tick)
    }
}

/// Ticks a closing may wait for its control before it closes without it (a control lost
/// on the network; over shared memory a control always arrives before the next state).
const MAX_WAITING: usize = 1024;

/// Safe-state and miss accounting for the summary.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Faults {
    /// Ticks at which the plant entered its safe state.
    pub safe_state_entries: u64,
    /// First tick with a control or disturbance miss.
    pub first_miss_tick: Option<u64>,
    /// First state published in the safe state.
    pub first_safe_state_tick: Option<u64>,
    /// Tick of the last control applied before the first safe state.
    pub last_control_before_safe_state: Option<u64>,
    /// First tick whose control the plant rejected.
    pub first_rejected_tick: Option<u64>,
    /// States whose tick did not follow the newest one (a duplicate or one from the
    /// past): dropped, never closed into the trace.
    pub out_of_order_states: u64,
    /// Ticks whose row could not be closed because the supervisor never saw a state it
    /// needed (it fell more than the bus holds behind), as half-open ranges.
    pub lost: Vec<common::summary::TickRange>,
    /// Rows closed without the control sample the plant applied (it never reached the
    /// supervisor): their sliding variable and estimates are NaN, not another tick's.
    pub rows_without_their_control: u64,
}

impl Faults {
    /// Ticks in [`Faults::lost`].
    pub fn lost_ticks(&self) -> u64 {
        self.lost.iter().map(|r| r.end - r.start).sum()
    }
}

/// The ledger.
pub struct Ledger<'a> {
    exp: &'a Experiment,
    live: LiveOptions,
    law: Law,
    truth: Params,
    /// Tracking metrics.
    pub metrics: Metrics,
    /// Timing histograms.
    pub timing: Timing,
    controls: ControlLog,
    trace: Option<TraceWriter<std::fs::File>>,
    trace_error: Option<std::io::Error>,
    /// The recording, if any.
    pub recorder: Option<Recorder>,
    pending: Option<State>,
    /// Ticks to close (each with its successor) once the control they applied is here:
    /// over the network a control and the next state travel on different links, and
    /// the state can come first.
    waiting: VecDeque<(State, State)>,
    /// The newest state seen.
    pub last_state: Option<State>,
    last_estimates: [f64; MAX_ESTIMATES],
    last_s: V3,
    in_miss_run: bool,
    in_overrun_run: bool,
    rejected_seen: u64,
    rt_logged: bool,
    /// Miss and safe-state accounting.
    pub faults: Faults,
    /// Whether the newest state was in the safe state.
    pub safe: bool,
    /// Largest ‖d‖₂ the plant applied.
    pub max_applied_d: f64,
    /// `RT_*` bits the plant reported.
    pub rt_plant: u32,
    /// `RT_*` bits the controller reported.
    pub rt_controller: u32,
    /// When the plant published its first state.
    first_publish_ns: Option<u64>,
    /// The peers refused on secure links (`None`: the run's links authenticate no one:
    /// iceoryx2, plain Zenoh).
    pub refused: Option<common::summary::RefusedPeers>,
    /// The plausible range of the controller's estimates (from its initial ones).
    estimate_bound: EstimateBound,
    /// The first control whose estimates diverged: its tick and what.
    pub diverged: Option<(u64, Divergence)>,
    /// What is in force at each tick closed (`tuning.rs`), and what the plant scheduled.
    pub tuned: Tuned,
    /// Every change the plant scheduled, in order (acknowledged; in force from its tick).
    pub scheduled: Vec<Applied>,
}

impl<'a> Ledger<'a> {
    /// An empty ledger for `exp`, its metrics made before the children start (the
    /// identifiability analysis takes milliseconds).
    pub fn new(
        exp: &'a Experiment,
        live: LiveOptions,
        trace: Option<TraceWriter<std::fs::File>>,
        recorder: Option<Recorder>,
        metrics: Metrics,
    ) -> Self {
        let law = exp.law();
        let estimate_bound = EstimateBound::around(&law.estimates()[..exp.controller.n_estimates()]);
        Ledger {
            estimate_bound,
            diverged: None,
            exp,
            live,
            last_estimates: law.estimates(),
            law,
            truth: exp.params(),
            metrics,
            timing: Timing::new(),
            controls: {
                let keep = common::os::bus::hold_of_run(exp.rate, exp.ticks(), live.clock) + MAX_WAITING;
                ControlLog { recent: VecDeque::with_capacity(keep), keep }
            },
            trace,
            trace_error: None,
            recorder,
            pending: None,
            waiting: VecDeque::new(),
            last_state: None,
            last_s: V3::zeros(),
            in_miss_run: false,
            in_overrun_run: false,
            rejected_seen: 0,
            rt_logged: false,
            faults: Faults::default(),
            safe: false,
            max_applied_d: 0.0,
            rt_plant: 0,
            rt_controller: 0,
            first_publish_ns: None,
            refused: None,
            tuned: Tuned::new(exp),
            scheduled: Vec::new(),
        }
    }

    /// The plant announced a change: in force from its tick, for the rows closed from
    /// then on (V of the law in force), and acknowledged to whoever asked for it.
    pub fn take_change(&mut self, epoch: u64, tick: u64, change: Change) -> Result<(), common::error::Error> {
        if epoch <= self.tuned.epoch() {
            return Ok(());
        }
        self.tuned.schedule(epoch, tick, &change)?;
        self.scheduled.push(Applied { epoch, tick, change: change.at(tick) });
        Ok(())
    }

    /// The experiment the run started with.
    pub fn exp(&self) -> &Experiment {
        self.exp
    }

    /// Whether the run has a disturbance injector (it started with D > 0).
    pub fn injected(&self) -> bool {
        self.exp.disturbance().is_some()
    }

    /// The changes in force by the last row closed.
    pub fn applied(&self) -> &[Applied] {
        let n = self.tuned.epoch_in_force() as usize;
        &self.scheduled[..n.min(self.scheduled.len())]
    }

    /// Ticks per second of the plant's states so far (its first to its newest publish).
    pub fn sustained_rate(&self) -> f64 {
        match (self.first_publish_ns, self.last_state) {
            (Some(first), Some(last)) if last.publish_ns > first => {
                last.tick as f64 / ((last.publish_ns - first) as f64 * 1e-9)
            }
            _ => 0.0,
        }
    }

    /// The newest tick, for messages.
    pub fn tick(&self) -> u64 {
        self.last_state.map(|s| s.tick).unwrap_or(0)
    }

    /// Peers the secure links refused: each named one a warning in the recording, all
    /// of them in the summary.
    pub fn refused(&mut self, seen: common::os::bus::refusals::Seen) {
        let all = self.refused.get_or_insert_with(Default::default);
        all.count += seen.count;
        all.named.extend(seen.named.iter().cloned());
        for line in seen.named {
            self.event(Level::Warn, line);
        }
    }

    /// Logs an event at the newest tick.
    pub fn event(&mut self, level: Level, text: impl Into<String>) {
        let k = self.tick();
        let t = self.exp.time_of(k);
        if let Some(r) = self.recorder.as_mut() {
            r.event(k, t, level, text);
        }
    }

    /// The estimates of the newest control sample (a restarted controller resumes here).
    pub fn last_published_estimates(&self) -> Option<[f64; MAX_ESTIMATES]> {
        self.controls.recent.back().map(|c| c.estimates)
    }

    /// A control sample came in.
    pub fn take_control(&mut self, c: Control) {
        self.timing.record(Kind::ControllerCompute, c.compute_ns);
        // One-way on the critical path, as the controller measured it (the supervisor's
        // own receive time would only say how often it polls).
        self.timing.record(Kind::StateOneWay, c.state_latency_ns);
        self.rt_controller = c.rt_granted;
        if self.diverged.is_none() {
            self.diverged = divergence::check_estimates(&c.estimates, &self.estimate_bound).map(|d| (c.tick, d));
        }
        self.controls.push(c);
        self.close_settled(false);
    }

    /// A state sample came in (after every control published before it: the caller
    /// drains controls first). Closes the previous tick; returns a line for the status
    /// display when the plant entered its safe state, and whether this was the final
    /// sample.
    pub fn take_state(&mut self, st: State) -> (Option<String>, bool) {
        if self.last_state.is_some_and(|last| st.tick <= last.tick) {
            self.faults.out_of_order_states += 1;
            return (None, false);
        }
        self.rt_plant = st.rt_granted;
        self.first_publish_ns.get_or_insert(st.publish_ns);
        if let Some(prev) = self.pending.take() {
            if prev.tick.checked_add(1) == Some(st.tick) {
                self.waiting.push_back((prev, st));
            } else {
                // States prev+1 .. st-1 never came: the rows from prev's to st's are
                // lost (prev's row needs the next state's applied inputs).
                self.close_settled(true);
                self.lose(prev.tick, st.tick);
            }
        } else if self.last_state.is_none() {
            // The run starts at tick 0: a first state after it means the earlier ones
            // were lost before the supervisor read any.
            self.lose(0, st.tick);
        }
        self.close_settled(false);
        if !self.rt_logged && self.live.rt_setup() != common::options::Setup::Off && st.tick >= 1 {
            self.rt_logged = true;
            let text = format!(
                "real-time granted: plant {}; controller {}",
                describe_rt(self.rt_plant),
                describe_rt(self.rt_controller)
            );
            self.event(Level::Info, text);
        }
        if st.flags & (msg::FLAG_MISS | msg::FLAG_DISTURBANCE_MISS) != 0 && st.tick > 0 {
            self.faults.first_miss_tick.get_or_insert(st.tick - 1);
        }
        let safe = st.flags & msg::FLAG_SAFE_STATE != 0;
        let mut line = None;
        if safe != self.safe {
            let (level, text) = if safe {
                (Level::Error, format!("safe state: {} consecutive misses, actuator force zero", self.live.miss_limit))
            } else {
                (Level::Info, "safe state left: fresh control samples flow again".to_owned())
            };
            let t = self.exp.time_of(st.tick);
            if let Some(r) = self.recorder.as_mut() {
                r.event(st.tick, t, level, text);
            }
        }
        if safe && !self.safe {
            self.faults.safe_state_entries += 1;
            if self.faults.first_safe_state_tick.is_none() {
                self.faults.first_safe_state_tick = Some(st.tick);
                self.faults.last_control_before_safe_state =
                    self.last_state.map(|p| p.applied_control_tick).filter(|&t| t != u64::MAX);
            }
            line = Some(format!(
                "plant entered its safe state at tick {} after {} consecutive misses",
                st.tick, self.live.miss_limit
            ));
        }
        self.safe = safe;
        let last = st.flags & msg::FLAG_FINAL != 0;
        if !last {
            self.pending = Some(st);
        }
        self.last_state = Some(st);
        (line, last)
    }

    /// Records ticks `start..end` as lost: counted, an event, a marker row for each in
    /// the trace (tick and time, every other field NaN), nothing in the metrics.
    fn lose(&mut self, start: u64, end: u64) {
        if end <= start {
            return;
        }
        self.faults.lost.push(common::summary::TickRange { start, end });
        self.metrics.gap();
        let text = format!(
            "lost ticks {start}..{end}: the supervisor fell more than the bus holds behind and never saw the states between; no rows for them"
        );
        if let Some(r) = self.recorder.as_mut() {
            r.event(start, self.exp.time_of(start), Level::Error, text);
        }
        if let Some(t) = self.trace.as_mut() {
            for k in start..end {
                if let Err(e) = t.write_lost(k, self.exp.time_of(k)) {
                    self.trace_error.get_or_insert(e);
                    break;
                }
            }
        }
    }

    /// Closes, in order, every waiting tick whose control is settled (all: `force`).
    fn close_settled(&mut self, force: bool) {
        while let Some((prev, st)) = self.waiting.front().copied() {
            if !(force || self.waiting.len() > MAX_WAITING || self.controls.settled(st.applied_control_tick)) {
                break;
            }
            self.waiting.pop_front();
            self.close(&prev, &st);
        }
    }

    /// Whether a tick waits for the control it applied (over the network it can come
    /// after the states that follow it).
    pub fn awaits_controls(&self) -> bool {
        !self.waiting.is_empty()
    }

    /// Closes what is still waiting for its control: the run is over and every control
    /// still on its way was collected.
    pub fn close_all(&mut self) {
        self.close_settled(true);
    }

    /// A change in force from tick `k`: the law of V retuned, an event and the bound
    /// line's step in the recording.
    fn change_at(&mut self, k: u64) {
        let Some(now) = self.tuned.advance(k) else { return };
        self.law = tuning::retuned(&self.law, now);
        let bound = now.disturbance;
        let epoch = self.tuned.epoch_in_force() as usize;
        if let (Some(r), Some(a)) = (self.recorder.as_mut(), self.scheduled.get(epoch - 1)) {
            r.change(a, self.exp.time_of(k), bound);
        }
    }

    /// Closes tick `prev.tick` with what `st` (the next state) says was applied over it.
    /// From the tick whose control diverged on, nothing is closed: as in `sim`, the
    /// outputs end with the tick before.
    fn close(&mut self, prev: &State, st: &State) {
        if self.diverged.is_some_and(|(k, _)| prev.tick >= k) {
            return;
        }
        let exp = self.exp;
        let used = self.controls.find(st.applied_control_tick).copied();
        let (s, estimates) = match used {
            Some(c) => {
                self.last_estimates = c.estimates;
                self.last_s = V3::from(c.s);
                (self.last_s, self.last_estimates)
            }
            // The safe state applies no control; the law holds its estimates.
            None if st.applied_control_tick == u64::MAX => (self.last_s, self.last_estimates),
            None => {
                self.faults.rows_without_their_control += 1;
                (V3::repeat(f64::NAN), [f64::NAN; MAX_ESTIMATES])
            }
        };
        self.change_at(prev.tick);
        let out = ControlOutput { tau: V3::from(st.applied_tau), s, estimates };
        let x = Measurement { q: V3::from(prev.q), dq: V3::from(prev.dq), ddq: V3::from(prev.ddq) };
        let from = Provenance {
            control_tick: st.applied_control_tick,
            disturbance_tick: st.applied_disturbance_tick,
            safe: st.flags & msg::FLAG_SAFE_STATE != 0,
            tuning: self.tuned.epoch_in_force(),
        };
        let d = V3::from(st.applied_d);
        let row = common::sim::trace_row(&self.law, &self.truth, exp, prev.tick, &x, &out, d, from);
        self.max_applied_d = self.max_applied_d.max(common::disturbance::ball_norm(&row.d));
        let closed = self.metrics.add(&row);
        if let Some(t) = self.trace.as_mut() {
            if let Err(e) = t.write(&row) {
                self.trace_error.get_or_insert(e);
            }
        }
        if let Some(r) = self.recorder.as_mut() {
            let timing = TickTiming {
                wake_lateness_ns: st.prev_wake_lateness_ns.max(0) as u64,
                sense_to_actuate_ns: st.prev_sense_to_actuate_ns,
                compute_ns: used.map(|c| c.compute_ns).unwrap_or(0),
            };
            r.row(&row, Some(timing), closed);
            let (k, t) = (prev.tick, exp.time_of(prev.tick));
            // The first of a run of misses or overruns is an event; the rest are counts.
            if st.flags & msg::FLAG_MISS != 0 && !self.in_miss_run {
                r.event(
                    k,
                    t,
                    Level::Warn,
                    format!("deadline miss: no control for tick {k} within the budget (input held)"),
                );
            }
            if st.flags & msg::FLAG_DISTURBANCE_MISS != 0 {
                r.event(k, t, Level::Warn, format!("disturbance for tick {k} missed its deadline"));
            }
            if st.flags & msg::FLAG_OVERRUN != 0 && !self.in_overrun_run {
                let late = st.prev_wake_lateness_ns as f64 / 1e6;
                r.event(
                    k,
                    t,
                    Level::Warn,
                    format!(
                        "overrun: the plant woke {late:.1} ms late at tick {k} (host stall); catching up tick by tick"
                    ),
                );
            }
            if st.rejected > self.rejected_seen {
                r.event(k, t, Level::Warn, format!("control for tick {k} rejected (non-finite or beyond --max-force)"));
            }
        }
        self.in_miss_run = st.flags & msg::FLAG_MISS != 0;
        self.in_overrun_run = st.flags & msg::FLAG_OVERRUN != 0;
        if st.rejected > self.rejected_seen {
            self.faults.first_rejected_tick.get_or_insert(prev.tick);
        }
        self.rejected_seen = st.rejected;
        if self.live.clock == ClockMode::Realtime {
            self.timing.record(Kind::WakeLateness, st.prev_wake_lateness_ns.max(0) as u64);
            if prev.prev_wake_ns > 0 && st.prev_wake_ns > prev.prev_wake_ns {
                let period = exp.period_ns() as i64;
                let jitter = (st.prev_wake_ns - prev.prev_wake_ns) as i64 - period;
                self.timing.record(Kind::PeriodJitter, jitter.unsigned_abs());
            }
        }
        if st.prev_sense_to_actuate_ns > 0 {
            self.timing.record(Kind::SenseToActuate, st.prev_sense_to_actuate_ns);
        }
        // Every answered tick, 0 included: an answer held before the state went out (a
        // profile answered ahead) waited for nothing. A miss is flagged, not a 0.
        if exp.disturbance().is_some() && st.tick > 0 && st.flags & msg::FLAG_DISTURBANCE_MISS == 0 {
            self.timing.record(Kind::DisturbanceLatency, st.prev_disturbance_latency_ns);
        }
    }

    /// Flushes the trace; returns the first trace error, if any.
    pub fn finish_trace(&mut self) -> Option<std::io::Error> {
        if let Some(t) = self.trace.as_mut() {
            if let Err(e) = t.flush() {
                self.trace_error.get_or_insert(e);
            }
        }
        self.trace_error.take()
    }
}

#[cfg(test)]
mod tests {
    use common::msg::{Control, State};
    use proptest::prelude::*;

    use super::*;

    /// Any bytes as a sample; the tick is drawn apart so that in-order, repeated and
    /// backward ticks all occur.
    fn sample<T: bytemuck::Pod>(bytes: &[u8], tick: u64) -> T {
        let mut raw = vec![0u8; std::mem::size_of::<T>()];
        for (r, b) in raw.iter_mut().zip(bytes.iter().cycle()) {
            *r = *b;
        }
        raw[..8].copy_from_slice(&tick.to_ne_bytes());
        bytemuck::pod_read_unaligned(&raw)
    }

    /// The trace a ledger writes for states 0..=n (state k+1 applied control k) and their
    /// controls, each control taken `late` states after the state it answers.
    fn trace_with_controls_late_by(late: u64, n: u64) -> String {
        let exp = common::config::ExperimentArgs { duration: Some(0.1), ..Default::default() }.resolve().unwrap();
        let path = std::env::temp_dir().join(format!("cmm-ledger-late{late}-{}.csv", std::process::id()));
        let trace = TraceWriter::create(&path, exp.controller).unwrap();
        let mut ledger = Ledger::new(&exp, LiveOptions::default(), Some(trace), None, Metrics::new(&exp));
        let control =
            |k: u64| Control { tick: k, s: [k as f64, -(k as f64), 0.5], tau: [1.0, 2.0, 3.0], ..Default::default() };
        for k in 0..=n {
            let applied_control_tick = if k == 0 { u64::MAX } else { k - 1 };
            let flags = if k == n { msg::FLAG_FINAL } else { 0 };
            ledger.take_state(State {
                tick: k,
                applied_control_tick,
                flags,
                q: [0.1 * k as f64, 0.0, 0.0],
                ..Default::default()
            });
            if let Some(j) = k.checked_sub(late) {
                ledger.take_control(control(j));
            }
        }
        for j in (n + 1).saturating_sub(late)..=n {
            ledger.take_control(control(j));
        }
        ledger.close_all();
        assert!(ledger.finish_trace().is_none());
        drop(ledger);
        let text = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        text
    }

    /// Over the network a control can arrive after the next state (two links): the
    /// rows are those of controls arriving first, as over shared memory.
    #[test]
    fn a_state_that_overtakes_its_control_waits_for_it() {
        let in_order = trace_with_controls_late_by(0, 20);
        assert_eq!(in_order.lines().count(), 21, "a header and one row per closed tick");
        for late in [1, 2, 5] {
            assert_eq!(trace_with_controls_late_by(late, 20), in_order, "controls {late} states late");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

        /// Arbitrary states and controls (NaN everywhere, any flags and stamps, ticks in
        /// and out of order, with gaps): the ledger never panics, drops and counts every
        /// state that does not follow the newest one, and accounts for every tick from 0
        /// to the newest state it took exactly once: a row closed by its next state, or
        /// a lost tick (a gap before a state); a diverged control's tick and the later
        /// ones are not closed at all.
        #[test]
        fn arbitrary_samples_never_panic_and_out_of_order_states_are_dropped(
            samples in prop::collection::vec((any::<bool>(), prop::collection::vec(any::<u8>(), 1..64), 0u64..12, any::<bool>()), 1..60),
        ) {
            let exp = common::config::ExperimentArgs { duration: Some(0.1), ..Default::default() }.resolve().unwrap();
            let mut ledger = Ledger::new(&exp, LiveOptions::default(), None, None, Metrics::new(&exp));
            let (mut newest, mut dropped, mut finished) = (None::<u64>, 0u64, false);
            for (is_state, bytes, step, backwards) in samples {
                let base = newest.unwrap_or(0);
                let tick = if backwards { base.saturating_sub(step) } else { base + step };
                if is_state {
                    if finished {
                        break;
                    }
                    let st: State = sample(&bytes, tick);
                    let (_, last) = ledger.take_state(st);
                    if newest.is_some_and(|n| tick <= n) {
                        dropped += 1;
                        prop_assert!(!last, "a dropped state does not finish the run");
                    } else {
                        newest = Some(tick);
                        finished = last;
                    }
                } else {
                    ledger.take_control(sample::<Control>(&bytes, tick));
                }
            }
            ledger.close_all();
            prop_assert_eq!(ledger.faults.out_of_order_states, dropped);
            let accounted = ledger.metrics.summary().ticks + ledger.faults.lost_ticks();
            match ledger.diverged {
                // Arbitrary bytes make non-finite estimates: nothing from that tick on.
                Some((k, _)) => prop_assert!(accounted <= newest.unwrap_or(0).max(k), "{accounted} > newest {newest:?}"),
                None => prop_assert_eq!(accounted, newest.unwrap_or(0)),
            }
        }
    }
}
