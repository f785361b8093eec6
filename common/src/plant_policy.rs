//! The plant's safety policy as a pure state machine: what the plant applies over tick
//! `k` given what arrived for it and when, the deadline-miss / hold / safe-state /
//! recovery rules, overrun accounting, and the lockstep watchdog (docs/DESIGN.md,
//! "Deadlines, misses and the safe state").
//!
//! No I/O and no clock of its own: every event carries its time as a plain `u64` of
//! nanoseconds, so the plant process feeds it `CLOCK_MONOTONIC` and the tests feed it
//! scripted timelines. The plant binary is a thin loop around [`PlantPolicy`] and
//! [`Schedule`]; a miss-free realtime run applies exactly what `sim` applies.

use crate::model::V3;
use crate::msg::{FLAG_DISTURBANCE_MISS, FLAG_MISS, FLAG_OVERRUN, FLAG_SAFE_STATE};

/// Fresh, on-time control samples in a row needed to leave the safe state again.
pub const RECOVERY_TICKS: u32 = 3;

/// `applied_control_tick` when no control is applied (none yet, or the safe state).
pub const NO_CONTROL: u64 = u64::MAX;

/// What the policy is configured with (from the validated live options).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyConfig {
    /// Consecutive control misses that put the plant in its safe state (≥ 1).
    pub miss_limit: u32,
    /// Control components beyond this magnitude (or non-finite) are rejected [N].
    pub max_force: f64,
    /// The disturbance bound D: a `Disturbance_k` is owed every tick when `D > 0`, and
    /// one with `‖d‖₂ > D` (beyond round-off) or a non-finite component is rejected.
    pub disturbance_bound: f64,
    /// Lockstep clock: a missing input at the deadline is a watchdog fault, not a miss.
    pub lockstep: bool,
}

/// The counters the plant reports with every state (cumulative over the run).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Control deadline misses (a rejected control is one too).
    pub misses: u64,
    /// Disturbance deadline misses.
    pub disturbance_misses: u64,
    /// Longest run of consecutive control misses.
    pub longest_miss_run: u64,
    /// Ticks that started more than a period late.
    pub overruns: u64,
    /// Control samples rejected (non-finite or beyond `max_force`).
    pub rejected: u64,
    /// Disturbance samples rejected (non-finite or beyond the bound D); each is a
    /// disturbance miss too.
    pub rejected_disturbances: u64,
}

/// Relative slack on the bound D: the profiles reach `‖d‖₂ = D` exactly up to round-off.
pub const DISTURBANCE_BOUND_SLACK: f64 = 1e-9;

impl PolicyConfig {
    /// Whether a `Disturbance_k` is owed every tick.
    pub fn needs_disturbance(&self) -> bool {
        self.disturbance_bound > 0.0
    }

    /// Whether `d` is a disturbance the plant may apply.
    pub fn disturbance_ok(&self, d: [f64; 3]) -> bool {
        within(self.disturbance_bound, d)
    }
}

/// Whether `d` is finite with `‖d‖₂ ≤ bound` (up to round-off).
fn within(bound: f64, d: [f64; 3]) -> bool {
    // ball_norm: the profiles' own measure, finite for every finite d (a bound
    // above sqrt(f64::MAX) is accepted, and its answers' naive norm overflows).
    let norm = crate::disturbance::ball_norm(&V3::from(d));
    norm.is_finite() && norm <= bound * (1.0 + DISTURBANCE_BOUND_SLACK)
}

/// How the policy classified an arriving sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// For the open tick, in time and valid: it will be used.
    Fresh,
    /// For the open tick and in time, but non-finite or beyond its bound (`max_force`,
    /// D): never applied, counted, and it ends the wait (nothing better will come).
    Rejected,
    /// For another tick (a late answer to a tick already closed): dropped.
    Stale,
    /// For the open tick, but after its deadline: dropped, the tick is a miss.
    Late,
    /// For the next tick, before it opens: kept for it.
    Ahead,
    /// A second sample for the open tick: the first one stands.
    Duplicate,
}

/// What the plant loop should do next while a tick is open.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Keep waiting for inputs, at most until this time [ns].
    Until(u64),
    /// Everything owed is in, or the deadline has passed: close the tick.
    Close,
}

/// A change of the safe state at the close of a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    /// `miss_limit` consecutive misses: actuator force zero from now on.
    EnteredSafeState,
    /// `RECOVERY_TICKS` fresh samples in a row: the controller's force is applied again.
    LeftSafeState,
}

/// The lockstep watchdog: an input never came within the watchdog time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Missing {
    /// No `Control_k`.
    #[error("no Control sample for tick {0}")]
    Control(u64),
    /// No `Disturbance_k`.
    #[error("no Disturbance sample for tick {0}")]
    Disturbance(u64),
}

/// What the plant applies over `[t_k, t_{k+1})`, decided at the close of tick `k`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    /// The control force held over the step (zero in the safe state).
    pub tau: V3,
    /// The disturbance held over the step.
    pub d: V3,
    /// Tick of the control sample in `tau` ([`NO_CONTROL`] if none).
    pub control_tick: u64,
    /// Tick of the disturbance sample in `d` ([`NO_CONTROL`] if none).
    pub disturbance_tick: u64,
    /// `State_k` published → `Control_k` arrived [ns] (0 on a miss).
    pub sense_to_actuate_ns: u64,
    /// `State_k` published → `Disturbance_k` arrived [ns] (0 if none or missed).
    pub disturbance_latency_ns: u64,
    /// Whether this close entered or left the safe state.
    pub transition: Option<Transition>,
    /// Whether a control for this tick was rejected.
    pub rejected: bool,
}

/// The open tick: when it was sensed, its deadline, what has arrived.
#[derive(Debug, Clone, Copy, Default)]
struct Window {
    tick: u64,
    publish_ns: u64,
    deadline_ns: u64,
    /// `(tau, tick, arrival)` of the accepted control.
    control: Option<(V3, u64, u64)>,
    rejected: bool,
    /// `(d, arrival)`.
    disturbance: Option<(V3, u64)>,
    disturbance_rejected: bool,
}

/// A `Disturbance` that came for the next tick before it opened (state-independent
/// profiles are answered a tick ahead): `(tick, d, arrival, valid)`.
type Ahead = (u64, V3, u64, bool);

/// The plant's policy over a whole run.
#[derive(Debug, Clone)]
pub struct PlantPolicy {
    cfg: PolicyConfig,
    open: Option<Window>,
    /// The tick the next `open` opens (0 before tick 0).
    next_tick: u64,
    ahead: Option<Ahead>,
    held_tau: V3,
    held_d: V3,
    control_tick: u64,
    disturbance_tick: u64,
    /// A tuned bound D from a tick on (`tuning.rs`): an answer for that tick or a
    /// later one is checked against it, even when it comes a tick ahead.
    bound_from: Option<(u64, f64)>,
    /// A `Disturbance_k` is owed every tick (the run started with D > 0).
    owes_disturbance: bool,
    safe: bool,
    fresh_in_row: u32,
    miss_run: u64,
    counters: Counters,
    /// `FLAG_MISS`, `FLAG_DISTURBANCE_MISS`, `FLAG_OVERRUN` of the last opened / closed tick.
    flags: u32,
}

impl PlantPolicy {
    /// Before tick 0: nothing held, not in the safe state.
    pub fn new(cfg: PolicyConfig) -> Self {
        PlantPolicy {
            cfg,
            open: None,
            next_tick: 0,
            ahead: None,
            held_tau: V3::zeros(),
            held_d: V3::zeros(),
            control_tick: NO_CONTROL,
            disturbance_tick: NO_CONTROL,
            bound_from: None,
            owes_disturbance: cfg.needs_disturbance(),
            safe: false,
            fresh_in_row: 0,
            miss_run: 0,
            counters: Counters::default(),
            flags: 0,
        }
    }

    /// Opens tick `k` once `State_k` is out at `publish_ns`; inputs count until
    /// `deadline_ns`. `wake_lateness_ns` is how late the plant woke for this tick
    /// (realtime; 0 in lockstep): more than `period_ns` is an overrun.
    pub fn open(&mut self, k: u64, publish_ns: u64, deadline_ns: u64, wake_lateness_ns: i64, period_ns: u64) {
        self.flags = 0;
        if !self.cfg.lockstep && wake_lateness_ns > 0 && wake_lateness_ns as u64 > period_ns {
            self.counters.overruns += 1;
            self.flags |= FLAG_OVERRUN;
        }
        let mut w = Window { tick: k, publish_ns, deadline_ns, ..Window::default() };
        // What came a tick ahead is this tick's, and in time: it was there before the state.
        if let Some((_, d, at, valid)) = self.ahead.take().filter(|a| a.0 == k) {
            if valid {
                w.disturbance = Some((d, at.min(publish_ns)));
            } else {
                w.disturbance_rejected = true;
            }
        }
        self.open = Some(w);
        self.next_tick = k + 1;
    }

    /// Whether tick `k`'s disturbance came ahead and waits for the tick to open.
    pub fn holds_ahead(&self, k: u64) -> bool {
        self.ahead.is_some_and(|a| a.0 == k)
    }

    /// A `Control` sample for `tick` with force `tau` arrived at `at_ns`.
    pub fn control(&mut self, tick: u64, tau: [f64; 3], at_ns: u64) -> Arrival {
        let max_force = self.cfg.max_force;
        let Some(w) = self.open.as_mut().filter(|w| w.tick == tick) else { return Arrival::Stale };
        if at_ns > w.deadline_ns {
            return Arrival::Late;
        }
        if !tau.iter().all(|t| t.is_finite() && t.abs() <= max_force) {
            w.rejected = true;
            return Arrival::Rejected;
        }
        if w.control.is_some() {
            return Arrival::Duplicate;
        }
        w.control = Some((V3::from(tau), tick, at_ns));
        Arrival::Fresh
    }

    /// From tick `from` on, disturbances are bounded by `bound` (a tuned D). Whether one
    /// is owed every tick stays as the run started: its injector answers D = 0 with 0.
    pub fn retune_disturbance_bound(&mut self, from: u64, bound: f64) {
        // The change before this one is in force from its tick: it becomes the bound
        // of every tick before `from` (changes come in order, one tick apart at least).
        if let Some((_, earlier)) = self.bound_from.filter(|&(k, _)| k < from) {
            self.cfg.disturbance_bound = earlier;
        }
        self.bound_from = Some((from, bound));
    }

    /// Whether `d` may be applied at `tick`.
    fn disturbance_ok(&self, tick: u64, d: [f64; 3]) -> bool {
        match self.bound_from {
            Some((from, bound)) if tick >= from => within(bound, d),
            _ => self.cfg.disturbance_ok(d),
        }
    }

    /// A `Disturbance` sample for `tick` with value `d` arrived at `at_ns`.
    /// One for the tick after the open one (or for tick 0 before it opens) is kept for
    /// that tick: an answer computed ahead, which needs no wait once the tick opens.
    pub fn disturbance(&mut self, tick: u64, d: [f64; 3], at_ns: u64) -> Arrival {
        let valid = self.disturbance_ok(tick, d);
        if tick == self.next_tick {
            if self.ahead.is_some() {
                return Arrival::Duplicate;
            }
            self.ahead = Some((tick, V3::from(d), at_ns, valid));
            return Arrival::Ahead;
        }
        let Some(w) = self.open.as_mut().filter(|w| w.tick == tick) else { return Arrival::Stale };
        if at_ns > w.deadline_ns {
            return Arrival::Late;
        }
        if !valid {
            w.disturbance_rejected = true;
            return Arrival::Rejected;
        }
        if w.disturbance.is_some() {
            return Arrival::Duplicate;
        }
        w.disturbance = Some((V3::from(d), at_ns));
        Arrival::Fresh
    }

    /// Whether to go on waiting at `now_ns`. A rejected control is the controller's
    /// answer for the tick: nothing better will come, so it ends the wait like a fresh one.
    pub fn wait(&self, now_ns: u64) -> Wait {
        let Some(w) = &self.open else { return Wait::Close };
        let control_done = w.control.is_some() || w.rejected;
        let disturbance_done = !self.owes_disturbance || w.disturbance.is_some() || w.disturbance_rejected;
        if (control_done && disturbance_done) || now_ns >= w.deadline_ns {
            Wait::Close
        } else {
            Wait::Until(w.deadline_ns)
        }
    }

    /// Closes the open tick and decides what is applied over it. `stopping`: the run
    /// is being stopped, so a lockstep input that did not come is not a fault.
    ///
    /// # Errors
    /// Lockstep only: an input that never came is a watchdog fault (unless the control
    /// was rejected, which is an answer).
    pub fn close(&mut self, stopping: bool) -> Result<Applied, Missing> {
        let w = self.open.take().expect("close() follows open()");
        if self.cfg.lockstep && !stopping && !w.rejected {
            if w.control.is_none() {
                return Err(Missing::Control(w.tick));
            }
            if self.owes_disturbance && w.disturbance.is_none() && !w.disturbance_rejected {
                return Err(Missing::Disturbance(w.tick));
            }
        }
        if w.rejected {
            self.counters.rejected += 1;
        }
        let was_safe = self.safe;
        let sense_to_actuate_ns = match w.control {
            Some((tau, tick, at)) => {
                self.miss_run = 0;
                if self.safe {
                    self.fresh_in_row += 1;
                    if self.fresh_in_row >= RECOVERY_TICKS {
                        self.safe = false;
                    }
                }
                if !self.safe {
                    self.held_tau = tau;
                    self.control_tick = tick;
                }
                at.saturating_sub(w.publish_ns)
            }
            None => {
                self.counters.misses += 1;
                self.miss_run += 1;
                self.fresh_in_row = 0;
                self.counters.longest_miss_run = self.counters.longest_miss_run.max(self.miss_run);
                self.flags |= FLAG_MISS;
                if self.miss_run >= u64::from(self.cfg.miss_limit) {
                    self.safe = true;
                }
                0
            }
        };
        if self.safe {
            self.held_tau = V3::zeros();
            self.control_tick = NO_CONTROL;
        }
        let disturbance_latency_ns = match w.disturbance {
            Some((d, at)) => {
                self.held_d = d;
                self.disturbance_tick = w.tick;
                at.saturating_sub(w.publish_ns)
            }
            None => {
                if w.disturbance_rejected {
                    self.counters.rejected_disturbances += 1;
                }
                if self.owes_disturbance {
                    self.counters.disturbance_misses += 1;
                    self.flags |= FLAG_DISTURBANCE_MISS;
                }
                0
            }
        };
        let transition = match (was_safe, self.safe) {
            (false, true) => Some(Transition::EnteredSafeState),
            (true, false) => Some(Transition::LeftSafeState),
            _ => None,
        };
        Ok(Applied {
            tau: self.held_tau,
            d: self.held_d,
            control_tick: self.control_tick,
            disturbance_tick: self.disturbance_tick,
            sense_to_actuate_ns,
            disturbance_latency_ns,
            transition,
            rejected: w.rejected,
        })
    }

    /// The `FLAG_*` bits the next state carries about the last tick (with the safe state).
    pub fn flags(&self) -> u32 {
        self.flags | if self.safe { FLAG_SAFE_STATE } else { 0 }
    }

    /// The cumulative counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Whether the plant is in its safe state.
    pub fn safe(&self) -> bool {
        self.safe
    }

    /// What is held now: control force, disturbance, tick of the control.
    pub fn held(&self) -> (V3, V3, u64) {
        (self.held_tau, self.held_d, self.control_tick)
    }

    /// Tick of the disturbance held now ([`NO_CONTROL`] if none).
    pub fn held_disturbance_tick(&self) -> u64 {
        self.disturbance_tick
    }
}

/// The realtime grid: tick `k` is due at `start_ns + k·period_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    /// When tick 0 is due [ns].
    pub start_ns: u64,
    /// `T` [ns].
    pub period_ns: u64,
}

impl Schedule {
    /// When tick `k` is due.
    pub fn deadline(&self, k: u64) -> u64 {
        self.start_ns.saturating_add(k.saturating_mul(self.period_ns))
    }

    /// How to wait for tick `k` at `now_ns` with a spin margin: sleep until
    /// `deadline − margin_ns` (if that is still ahead), then spin until the deadline (if
    /// that is still ahead). A timer that fires up to `margin_ns` late then still wakes
    /// the plant on its deadline; the price is up to `margin_ns` of CPU per period.
    /// Past the deadline neither: a plant that fell behind runs the late ticks back to
    /// back, no tick skipped, until it is on schedule again.
    pub fn wake_plan(&self, k: u64, now_ns: u64, margin_ns: u64) -> WakePlan {
        let due = self.deadline(k);
        let sleep_to = due.saturating_sub(margin_ns);
        WakePlan { sleep_until: (now_ns < sleep_to).then_some(sleep_to), spin_until: (now_ns < due).then_some(due) }
    }

    /// Whether a wake-up `lateness_ns` late is further behind than `max_lag_ns`: the rate
    /// is not being kept, and catching up tick by tick would never end.
    pub fn too_far_behind(lateness_ns: i64, max_lag_ns: u64) -> bool {
        lateness_ns > 0 && lateness_ns as u64 > max_lag_ns
    }
}

/// How the plant waits for its next deadline ([`Schedule::wake_plan`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WakePlan {
    /// Sleep (absolute) until then, if set.
    pub sleep_until: Option<u64>,
    /// Then spin until then, if set.
    pub spin_until: Option<u64>,
}

impl Schedule {
    /// How late a wake-up at `now_ns` is for tick `k` [ns] (negative: early).
    pub fn lateness(&self, k: u64, now_ns: u64) -> i64 {
        now_ns as i64 - self.deadline(k) as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: u64 = 1_000_000;
    const BUDGET: u64 = 800_000;
    const U: [f64; 3] = [1.0, 2.0, 3.0];
    const D: [f64; 3] = [0.1, 0.0, -0.1];

    fn policy(needs_disturbance: bool, lockstep: bool) -> PlantPolicy {
        let disturbance_bound = if needs_disturbance { 1.0 } else { 0.0 };
        PlantPolicy::new(PolicyConfig { miss_limit: 3, max_force: 1e3, disturbance_bound, lockstep })
    }

    /// Opens tick `k` published at `k·T`, deadline after the budget, woken on time.
    fn open(p: &mut PlantPolicy, k: u64) -> u64 {
        let publish = k * T;
        p.open(k, publish, publish + BUDGET, 0, T);
        publish
    }

    /// One tick in which the control for `k` with force `u` arrives `after` ns after the
    /// state (or never).
    fn tick(p: &mut PlantPolicy, k: u64, u: [f64; 3], after: Option<u64>) -> Applied {
        let publish = open(p, k);
        if let Some(a) = after {
            p.control(k, u, publish + a);
        }
        p.close(false).expect("realtime never faults")
    }

    fn u(i: u64) -> [f64; 3] {
        [i as f64, -(i as f64), 0.5]
    }

    /// The plant accepts exactly what the profiles may send: the ball of radius D (with
    /// the round-off slack), for any finite D, also one whose ball holds vectors whose
    /// naive norm overflows (`--disturbance 1e300` once had every answer rejected).
    #[test]
    fn a_disturbance_is_accepted_exactly_inside_its_ball() {
        for bound in [1.0, 10.0, 1e150, 1e300, f64::MAX] {
            let cfg = PolicyConfig { miss_limit: 3, max_force: 1e3, disturbance_bound: bound, lockstep: false };
            let on_the_sphere = crate::disturbance::clamp_to_ball(V3::new(1e308, -1e308, 1e308), bound);
            assert!(cfg.disturbance_ok(on_the_sphere.into()), "D = {bound}: {on_the_sphere:?}");
            assert!(cfg.disturbance_ok([bound, 0.0, 0.0]), "D = {bound}");
            assert!(cfg.disturbance_ok([0.0; 3]));
            if bound < f64::MAX / 2.0 {
                assert!(!cfg.disturbance_ok([0.0, -bound * 1.001, 0.0]), "D = {bound}");
            }
            assert!(!cfg.disturbance_ok([f64::NAN, 0.0, 0.0]));
            assert!(!cfg.disturbance_ok([f64::INFINITY, 0.0, 0.0]));
        }
    }

    #[test]
    fn an_on_time_control_is_applied_and_its_latency_measured() {
        let mut p = policy(false, false);
        let publish = open(&mut p, 0);
        assert_eq!(p.wait(publish + 10), Wait::Until(publish + BUDGET));
        assert_eq!(p.control(0, U, publish + 40_000), Arrival::Fresh);
        assert_eq!(p.wait(publish + 40_001), Wait::Close, "nothing else is owed");
        let a = p.close(false).unwrap();
        assert_eq!(a.tau, V3::from(U));
        assert_eq!(a.control_tick, 0);
        assert_eq!(a.sense_to_actuate_ns, 40_000);
        assert_eq!(p.flags(), 0);
        assert_eq!(p.counters(), Counters::default());
    }

    #[test]
    fn a_miss_holds_the_last_control_and_is_counted() {
        let mut p = policy(false, false);
        tick(&mut p, 0, U, Some(10_000));
        let publish = open(&mut p, 1);
        assert_eq!(p.wait(publish + BUDGET - 1), Wait::Until(publish + BUDGET));
        assert_eq!(p.wait(publish + BUDGET), Wait::Close, "the deadline ends the wait");
        let a = p.close(false).unwrap();
        assert_eq!(a.tau, V3::from(U), "held");
        assert_eq!(a.control_tick, 0, "the applied sample is the old one");
        assert_eq!(a.sense_to_actuate_ns, 0);
        assert_eq!(p.flags(), FLAG_MISS);
        assert_eq!(p.counters().misses, 1);
        assert_eq!(p.counters().longest_miss_run, 1);
    }

    #[test]
    fn a_control_after_its_deadline_is_late_and_the_tick_a_miss() {
        let mut p = policy(false, false);
        let publish = open(&mut p, 0);
        assert_eq!(p.control(0, U, publish + BUDGET + 1), Arrival::Late);
        let a = p.close(false).unwrap();
        assert_eq!(a.tau, V3::zeros());
        assert_eq!(a.control_tick, NO_CONTROL);
        assert_eq!(p.counters().misses, 1);
        // ... and when it turns up during the next tick it is stale, not applied.
        let publish = open(&mut p, 1);
        assert_eq!(p.control(0, U, publish + 5), Arrival::Stale);
        assert_eq!(p.control(1, u(1), publish + 6), Arrival::Fresh);
        assert_eq!(p.close(false).unwrap().tau, V3::from(u(1)));
    }

    #[test]
    fn miss_limit_misses_in_a_row_enter_the_safe_state_and_zero_the_force() {
        let mut p = policy(false, false);
        tick(&mut p, 0, U, Some(1));
        for k in 1..=2 {
            let a = tick(&mut p, k, U, None);
            assert!(!p.safe() && a.transition.is_none(), "tick {k}: below the limit");
            assert_eq!(a.tau, V3::from(U));
        }
        let a = tick(&mut p, 3, U, None);
        assert_eq!(a.transition, Some(Transition::EnteredSafeState));
        assert!(p.safe());
        assert_eq!(a.tau, V3::zeros());
        assert_eq!(a.control_tick, NO_CONTROL);
        assert_eq!(p.flags(), FLAG_MISS | FLAG_SAFE_STATE);
        assert_eq!(p.counters().longest_miss_run, 3);
        // Further misses stay in the safe state without a new transition.
        let a = tick(&mut p, 4, U, None);
        assert_eq!(a.transition, None);
        assert_eq!(p.counters().longest_miss_run, 4);
    }

    #[test]
    fn misses_that_are_not_consecutive_never_reach_the_safe_state() {
        let mut p = policy(false, false);
        for k in 0..100 {
            let on_time = k % 3 == 2; // two misses, one fresh, ...
            tick(&mut p, k, u(k), on_time.then_some(1));
            assert!(!p.safe(), "tick {k}");
        }
        assert_eq!(p.counters().longest_miss_run, 2);
        assert_eq!(p.counters().misses, 67);
    }

    #[test]
    fn recovery_needs_three_fresh_samples_in_a_row() {
        let mut p = policy(false, false);
        for k in 0..3 {
            tick(&mut p, k, U, None);
        }
        assert!(p.safe());
        // Two fresh, one miss: the count starts again.
        for k in 3..5 {
            let a = tick(&mut p, k, u(k), Some(1));
            assert!(p.safe() && a.tau == V3::zeros(), "tick {k}: fresh but still safe");
        }
        tick(&mut p, 5, U, None);
        for k in 6..8 {
            assert_eq!(tick(&mut p, k, u(k), Some(1)).tau, V3::zeros());
        }
        let a = tick(&mut p, 8, u(8), Some(1));
        assert_eq!(a.transition, Some(Transition::LeftSafeState));
        assert!(!p.safe());
        assert_eq!(a.tau, V3::from(u(8)), "the third fresh sample is applied");
        assert_eq!(a.control_tick, 8);
        assert_eq!(p.flags() & FLAG_SAFE_STATE, 0);
    }

    #[test]
    fn a_rejected_control_ends_the_wait_and_counts_as_a_miss() {
        let mut p = policy(false, false);
        tick(&mut p, 0, U, Some(1));
        let publish = open(&mut p, 1);
        assert_eq!(p.control(1, [f64::NAN, 0.0, 0.0], publish + 7), Arrival::Rejected);
        assert_eq!(p.wait(publish + 8), Wait::Close, "an answer, if a bad one");
        let a = p.close(false).unwrap();
        assert!(a.rejected);
        assert_eq!(a.tau, V3::from(U), "the last good force is held");
        assert_eq!(p.counters().rejected, 1);
        assert_eq!(p.counters().misses, 1);
        let publish = open(&mut p, 2);
        assert_eq!(p.control(2, [0.0, 1e3 + 1.0, 0.0], publish + 1), Arrival::Rejected, "beyond max_force");
        assert_eq!(p.control(2, [0.0, 1e3, 0.0], publish + 2), Arrival::Fresh, "at the limit is accepted");
        let a = p.close(false).unwrap();
        assert_eq!(a.tau, V3::new(0.0, 1e3, 0.0));
        assert_eq!(p.counters().rejected, 2);
        assert_eq!(p.counters().misses, 1);
    }

    #[test]
    fn the_first_sample_of_a_tick_stands() {
        let mut p = policy(false, false);
        let publish = open(&mut p, 0);
        assert_eq!(p.control(0, U, publish + 1), Arrival::Fresh);
        assert_eq!(p.control(0, u(9), publish + 2), Arrival::Duplicate);
        assert_eq!(p.close(false).unwrap().tau, V3::from(U));
    }

    #[test]
    fn a_disturbance_answered_ahead_is_the_next_ticks_and_waits_for_nothing() {
        let mut p = policy(true, false);
        assert!(!p.holds_ahead(0), "nothing came yet: the plant wakes the injector with State_0");
        // Before tick 0: d_0 is kept for it.
        assert_eq!(p.disturbance(0, D, 0), Arrival::Ahead);
        assert!(p.holds_ahead(0) && !p.holds_ahead(1), "d_0 is here: the injector can be woken later");
        let publish = open(&mut p, 0);
        assert!(!p.holds_ahead(0), "taken by its tick");
        // While tick 0 is open, d_1 arrives: kept for tick 1, not a sample of tick 0.
        assert_eq!(p.disturbance(1, [0.2; 3], publish + 1), Arrival::Ahead);
        assert!(p.holds_ahead(1));
        assert_eq!(p.disturbance(1, [0.3; 3], publish + 1), Arrival::Duplicate, "the first answer stands");
        assert_eq!(p.disturbance(2, [0.4; 3], publish + 1), Arrival::Stale, "two ticks ahead is nobody's");
        p.control(0, U, publish + 3);
        assert_eq!(p.wait(publish + 4), Wait::Close, "d_0 was in before the state");
        let a = p.close(false).unwrap();
        assert_eq!((a.d, a.disturbance_latency_ns), (V3::from(D), 0));
        let publish = open(&mut p, 1);
        assert_eq!(p.wait(publish + 1), Wait::Until(publish + BUDGET), "the control is still owed");
        p.control(1, U, publish + 2);
        assert_eq!(p.wait(publish + 3), Wait::Close);
        let a = p.close(false).unwrap();
        assert_eq!((a.d, a.disturbance_latency_ns), (V3::new(0.2, 0.2, 0.2), 0));
        assert_eq!(p.counters().disturbance_misses, 0);
        // An invalid answer ahead is a rejection at its tick, and that tick's miss.
        assert_eq!(p.disturbance(2, [f64::NAN; 3], publish + 10), Arrival::Ahead);
        let publish = open(&mut p, 2);
        p.control(2, U, publish + 1);
        let a = p.close(false).unwrap();
        assert_eq!(a.d, V3::new(0.2, 0.2, 0.2), "the last good d is held");
        assert_eq!(p.counters().rejected_disturbances, 1);
        assert_eq!(p.counters().disturbance_misses, 1);
    }

    #[test]
    fn a_tuned_bound_holds_from_its_tick_even_for_an_answer_ahead() {
        // D = 1, tuned to 3 from tick 2 and to 0 from tick 4: an answer is checked
        // against the bound of the tick it is for, when it comes a tick ahead too.
        let mut p = policy(true, false);
        p.retune_disturbance_bound(2, 3.0);
        let big = [2.0, 0.0, 0.0];
        for k in 0..2 {
            let publish = open(&mut p, k);
            assert_eq!(p.disturbance(k, big, publish + 1), Arrival::Rejected, "tick {k}: D is still 1");
            p.control(k, U, publish + 1);
            p.close(false).unwrap();
        }
        let publish = open(&mut p, 2);
        assert_eq!(p.disturbance(2, big, publish + 1), Arrival::Fresh, "tick 2: D = 3");
        p.retune_disturbance_bound(4, 0.0);
        assert_eq!(p.disturbance(3, big, publish + 2), Arrival::Ahead);
        p.control(2, U, publish + 1);
        assert_eq!(p.close(false).unwrap().disturbance_tick, 2);
        let publish = open(&mut p, 3);
        p.control(3, U, publish + 1);
        let a = p.close(false).unwrap();
        assert_eq!((a.d, a.disturbance_tick), (V3::from(big), 3), "the answer ahead, valid at tick 3");
        let publish = open(&mut p, 4);
        assert_eq!(p.disturbance(4, [1e-9, 0.0, 0.0], publish + 1), Arrival::Rejected, "tick 4: D = 0");
        assert_eq!(p.disturbance(4, [0.0; 3], publish + 1), Arrival::Fresh, "zero is owed and valid");
        assert_eq!(p.wait(publish + 1), Wait::Until(publish + BUDGET), "still owed at D = 0: the control");
        p.control(4, U, publish + 1);
        let a = p.close(false).unwrap();
        assert_eq!((a.d, a.disturbance_tick), (V3::zeros(), 4));
        // Ticks 0 and 1 (tick 4 had a valid answer after the rejected one).
        assert_eq!(p.counters().rejected_disturbances, 2);
    }

    #[test]
    fn the_disturbance_is_owed_too_and_held_on_its_own_miss() {
        let mut p = policy(true, false);
        let publish = open(&mut p, 0);
        p.control(0, U, publish + 1);
        assert_eq!(p.wait(publish + 2), Wait::Until(publish + BUDGET), "the disturbance is still owed");
        assert_eq!(p.disturbance(0, D, publish + 3), Arrival::Fresh);
        assert_eq!(p.wait(publish + 4), Wait::Close);
        let a = p.close(false).unwrap();
        assert_eq!((a.d, a.disturbance_latency_ns), (V3::from(D), 3));
        // Next tick: control on time, disturbance missing: d held, counted separately.
        let publish = open(&mut p, 1);
        p.control(1, u(1), publish + 1);
        assert_eq!(p.disturbance(0, [9.0; 3], publish + 2), Arrival::Stale);
        let a = p.close(false).unwrap();
        assert_eq!(a.d, V3::from(D));
        assert_eq!(a.tau, V3::from(u(1)));
        assert_eq!(p.flags(), FLAG_DISTURBANCE_MISS);
        assert_eq!(p.counters().disturbance_misses, 1);
        assert_eq!(p.counters().misses, 0, "a disturbance miss is not a control miss");
    }

    #[test]
    fn a_disturbance_beyond_d_or_not_finite_is_rejected_counted_and_never_applied() {
        // D = 1 in these tests; D itself (up to round-off) is accepted.
        let mut p = policy(true, true);
        let publish = open(&mut p, 0);
        p.control(0, U, publish + 1);
        assert_eq!(p.disturbance(0, [0.6, 0.8, 0.0], publish + 2), Arrival::Fresh, "‖d‖ = D");
        assert_eq!(p.close(false).unwrap().d, V3::new(0.6, 0.8, 0.0));
        for (k, bad) in [(1, [0.0, 0.0, 1.0 + 1e-6]), (2, [f64::NAN, 0.0, 0.0]), (3, [f64::INFINITY, 0.0, 0.0])] {
            let publish = open(&mut p, k);
            p.control(k, U, publish + 1);
            assert_eq!(p.disturbance(k, bad, publish + 2), Arrival::Rejected, "{bad:?}");
            assert_eq!(p.wait(publish + 3), Wait::Close, "an answer, if a bad one");
            let a = p.close(false).expect("in lockstep a rejected sample is an answer, not a watchdog fault");
            assert_eq!(a.d, V3::new(0.6, 0.8, 0.0), "the last good d is held");
            assert_eq!(p.flags(), FLAG_DISTURBANCE_MISS);
        }
        assert_eq!(p.counters().rejected_disturbances, 3);
        assert_eq!(p.counters().disturbance_misses, 3);
        assert_eq!(p.counters().misses, 0);
    }

    #[test]
    fn an_overrun_is_counted_only_beyond_a_period_and_flagged_once() {
        let mut p = policy(false, false);
        p.open(0, 0, BUDGET, T as i64, T);
        assert_eq!(p.flags(), 0, "exactly one period late is not an overrun");
        p.control(0, U, 1);
        p.close(false).unwrap();
        p.open(1, T, T + BUDGET, T as i64 + 1, T);
        assert_eq!(p.flags(), FLAG_OVERRUN);
        p.control(1, U, T + 1);
        p.close(false).unwrap();
        assert_eq!(p.flags(), FLAG_OVERRUN, "reported with the tick it happened in");
        assert_eq!(p.counters().overruns, 1);
        assert_eq!(p.counters().misses, 0);
        p.open(2, 2 * T, 2 * T + BUDGET, 0, T);
        assert_eq!(p.flags(), 0, "the next tick starts clean");
    }

    #[test]
    fn an_overrun_of_k_periods_runs_the_late_ticks_back_to_back() {
        let s = Schedule { start_ns: 10 * T, period_ns: T };
        let mut p = policy(false, false);
        // The host stops the plant: it wakes for tick 0 only 3.5 periods late.
        let mut now = s.start_ns + 3 * T + T / 2;
        let mut slept = Vec::new();
        for k in 0..8 {
            if let Some(until) = s.wake_plan(k, now, 0).sleep_until {
                slept.push(k);
                now = until;
            }
            p.open(k, now, now + BUDGET, s.lateness(k, now), T);
            p.control(k, u(k), now + 1_000);
            let a = p.close(false).unwrap();
            assert_eq!(a.control_tick, k, "no tick is skipped");
            now += 50_000; // each tick's work
        }
        // Ticks 0, 1, 2 started more than a period late, tick 3 half a period late:
        // none of 0..=3 slept; from tick 4 on the plant is on schedule again.
        assert_eq!(p.counters().overruns, 3);
        assert_eq!(slept, vec![4, 5, 6, 7]);
        assert_eq!(p.counters().misses, 0);
    }

    #[test]
    fn the_wake_plan_sleeps_to_the_margin_then_spins_to_the_deadline() {
        let s = Schedule { start_ns: 10 * T, period_ns: T };
        let due = s.deadline(3);
        let p = s.wake_plan(3, due - 500_000, 80_000);
        assert_eq!(p, WakePlan { sleep_until: Some(due - 80_000), spin_until: Some(due) });
        // Inside the margin: spin only; past the deadline: neither (run late, back to back).
        assert_eq!(s.wake_plan(3, due - 10_000, 80_000), WakePlan { sleep_until: None, spin_until: Some(due) });
        assert_eq!(s.wake_plan(3, due + 1, 80_000), WakePlan { sleep_until: None, spin_until: None });
        // No margin: the plain sleep.
        assert_eq!(s.wake_plan(3, due - 500_000, 0), WakePlan { sleep_until: Some(due), spin_until: Some(due) });
        // A margin beyond the period spins the whole way.
        assert_eq!(s.wake_plan(3, due - 500_000, 2 * T).sleep_until, None);
    }

    #[test]
    fn falling_behind_is_measured_against_the_bound() {
        assert!(!Schedule::too_far_behind(-5, 100));
        assert!(!Schedule::too_far_behind(100, 100));
        assert!(Schedule::too_far_behind(101, 100));
    }

    #[test]
    fn lockstep_waits_for_every_input_and_the_watchdog_names_the_missing_one() {
        let mut p = policy(true, true);
        p.open(0, 0, 2_000_000_000, 0, T);
        p.control(0, U, 5);
        assert_eq!(p.wait(1_999_999_999), Wait::Until(2_000_000_000));
        assert_eq!(p.close(false), Err(Missing::Disturbance(0)));
        let mut p = policy(true, true);
        p.open(0, 0, 2_000_000_000, 0, T);
        assert_eq!(p.close(false), Err(Missing::Control(0)));
        // A stop request or a rejected control is not a watchdog fault.
        let mut p = policy(false, true);
        p.open(0, 0, 10, 0, T);
        assert!(p.close(true).is_ok());
        p.open(1, 0, 10, 0, T);
        p.control(1, [f64::INFINITY; 3], 1);
        assert!(p.close(false).is_ok());
        // Lockstep never counts overruns (there is no wall clock).
        let mut p = policy(false, true);
        p.open(0, 0, 10, 5 * T as i64, T);
        assert_eq!(p.counters().overruns, 0);
    }
}
