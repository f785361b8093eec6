//! The supervisor's policy over its children, as a pure state machine: from what it
//! observes at one instant (who has exited and how, when the last state and control
//! came, whether the plant is in its safe state, whether a stop was asked for) it
//! decides to go on, restart the controller, ask the plant to finish, or end the run
//! with a typed [`Fault`]. Time comes in as plain ns, so tests script timelines.

use std::fmt;

use common::exit::Exit;

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChildEnd {
    /// It exited with this code.
    Code(i32),
    /// A signal killed it.
    Signal(i32),
    /// A controller on another host: its Zenoh session went away (its liveliness
    /// token ended: the process ended or closed its session).
    Left,
}

impl ChildEnd {
    /// From the OS status.
    pub fn of(status: std::process::ExitStatus) -> ChildEnd {
        use std::os::unix::process::ExitStatusExt;
        match (status.code(), status.signal()) {
            (Some(c), _) => ChildEnd::Code(c),
            (None, Some(s)) => ChildEnd::Signal(s),
            _ => ChildEnd::Code(-1),
        }
    }

    /// The child's own `Exit`, if it exited with one of ours.
    pub fn exit(self) -> Option<Exit> {
        match self {
            ChildEnd::Code(c) => Exit::from_code(c),
            ChildEnd::Signal(_) | ChildEnd::Left => None,
        }
    }
}

impl fmt::Display for ChildEnd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ChildEnd::Code(c) => write!(f, "exited with code {c}"),
            ChildEnd::Signal(s) => write!(f, "was killed by signal {s}"),
            ChildEnd::Left => f.write_str("on the network went away (its Zenoh session ended)"),
        }
    }
}

/// The newest tick seen, for messages (`None`: before the first state).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct At(pub Option<u64>);

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(k) => write!(f, "{k}"),
            None => f.write_str("(before the first)"),
        }
    }
}

/// Why a run ended early; each has its exit code.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Fault {
    /// The plant process ended on its own.
    #[error("plant {end} at tick {at}")]
    PlantDied {
        /// How.
        end: ChildEnd,
        /// The newest tick.
        at: At,
    },
    /// The plant's lockstep watchdog fired (it said which input it missed).
    #[error("plant: its lockstep watchdog fired at tick {at} (see its message above)")]
    Watchdog {
        /// The newest tick.
        at: At,
    },
    /// The controller died (and was not, or no longer, restarted).
    #[error("controller {end} at tick {at}{}", died_suffix(.safe_at, .restarts))]
    ControllerDied {
        /// How.
        end: ChildEnd,
        /// The tick at which it was found dead.
        at: At,
        /// Where the plant entered its safe state, if it did.
        safe_at: Option<u64>,
        /// Restarts before this death.
        restarts: u32,
    },
    /// No state sample for the hang timeout.
    #[error("no state sample for {ms} ms after tick {at}: plant hung")]
    PlantHung {
        /// The hang timeout.
        ms: u64,
        /// The newest tick.
        at: At,
    },
    /// States flow but no control sample for the hang timeout.
    #[error("no control sample for {ms} ms while the plant runs (tick {at}): controller hung")]
    ControllerHung {
        /// The hang timeout.
        ms: u64,
        /// The newest tick.
        at: At,
    },
    /// The plant fell further behind its schedule than `--max-lag-ms`.
    #[error("the rate cannot be kept: plant too far behind its schedule at tick {at}; asked {asked_hz} Hz, sustained {sustained_hz} Hz")]
    RateNotKept {
        /// The newest tick.
        at: At,
        /// The rate asked for [Hz].
        asked_hz: u64,
        /// Ticks per second the plant actually ran [Hz].
        sustained_hz: u64,
    },
    /// The plant's state diverged (non-finite or beyond `divergence::STATE_BOUND`).
    #[error("the run diverged at tick {at} (the plant's line above says what)")]
    Diverged {
        /// The newest tick.
        at: At,
    },
    /// The controller's estimates diverged (non-finite or beyond
    /// `divergence::EstimateBound`): the loop is stopped.
    #[error("the run diverged at tick {at}: the controller's {what}")]
    EstimatesDiverged {
        /// The tick of the control sample.
        at: u64,
        /// What and how far (`divergence::Divergence`'s line).
        what: String,
    },
    /// The supervisor did not see every state: the outputs have gaps.
    #[error("the supervisor lost {ticks} ticks ({ranges}): it fell more than the bus holds behind; the trace marks them with NaN rows, the metrics leave them out")]
    SamplesLost {
        /// Ticks without a row.
        ticks: u64,
        /// The first ranges, as `a..b, c..d` (and how many more).
        ranges: String,
    },
    /// A stop was requested but the plant did not finish.
    #[error("the plant did not finish within {} s of the stop request", STOP_GRACE_NS / 1_000_000_000)]
    StopTimeout,
    /// A controller of another build asked to join (`--remote-controller`): refused.
    #[error("a controller of build {theirs} asked to join; this supervisor is build {ours}: refused (run the same build on both hosts)")]
    ControllerRefused {
        /// The controller's build.
        theirs: String,
        /// Ours.
        ours: String,
    },
}

/// What follows "controller ... at tick k" in its fault line.
fn died_suffix(safe_at: &Option<u64>, restarts: &u32) -> String {
    let safe = safe_at.map(|k| format!("; plant in its safe state at tick {k}")).unwrap_or_default();
    let restarts = if *restarts > 0 { format!(", after {restarts} restarts") } else { String::new() };
    safe + &restarts
}

impl Fault {
    /// The supervisor's exit code for this fault.
    pub fn exit(&self) -> Exit {
        match self {
            Fault::PlantDied { .. } => Exit::PlantDied,
            Fault::Watchdog { .. } => Exit::Watchdog,
            Fault::RateNotKept { .. } => Exit::RateNotKept,
            Fault::Diverged { .. } | Fault::EstimatesDiverged { .. } => Exit::Diverged,
            Fault::SamplesLost { .. } => Exit::SamplesLost,
            Fault::ControllerDied { .. } => Exit::ControllerDied,
            Fault::PlantHung { .. } | Fault::ControllerHung { .. } | Fault::StopTimeout => Exit::Hung,
            Fault::ControllerRefused { .. } => Exit::BadInput,
        }
    }
}

/// How long the plant may take to finish after a stop request.
pub const STOP_GRACE_NS: u64 = 3_000_000_000;
/// Before the first state the plant is still starting and connecting to the bus: this
/// long (on top of its wait for its readers) counts as no hang.
pub const FIRST_STATE_GRACE_NS: u64 = common::options::CONNECT_TIMEOUT_MS * 1_000_000;
/// A controller that keeps dying is not restarted for ever.
pub const MAX_RESTARTS: u32 = 5;

/// What the supervisor sees at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Now [ns].
    pub now_ns: u64,
    /// The plant's end, if it has exited.
    pub plant: Option<ChildEnd>,
    /// The controller's end, if it has exited.
    pub controller: Option<ChildEnd>,
    /// The newest tick.
    pub at: At,
    /// When the last state arrived (or the run started).
    pub last_state_ns: u64,
    /// When the last control arrived (or the run / the last restart started).
    pub last_control_ns: u64,
    /// When the first state arrived: the controller cannot answer before it, so its
    /// silence counts from here at the earliest (a controller started by hand on another
    /// host may join minutes after the supervisor started).
    pub first_state_ns: Option<u64>,
    /// Whether the newest state says the plant is in its safe state.
    pub plant_safe: bool,
    /// Where the plant first entered its safe state.
    pub first_safe_tick: Option<u64>,
    /// Ctrl-C or SIGTERM reached the supervisor.
    pub stop_requested: bool,
    /// The rate asked for and the rate the plant's states came at so far [Hz].
    pub rate_hz: (u64, u64),
}

/// What to do now.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Decision {
    /// Go on.
    Continue,
    /// The stop request was just seen: ask the plant to finish its tick and close.
    StopPlant,
    /// Start the controller again (this is restart number `n`).
    RestartController {
        /// 1-based.
        n: u32,
        /// How the old one ended.
        end: ChildEnd,
    },
    /// End the run.
    Fault(Fault),
    /// The plant left on the stop request before its first tick (it had no closing
    /// sample to send): the run ends as stopped, without a fault.
    Stopped,
}

/// The policy's configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WatchConfig {
    /// A child silent this long is hung [ns].
    pub hang_ns: u64,
    /// The hang timeout as the user gave it [ms], for messages.
    pub hang_ms: u64,
    /// `--restart controller`.
    pub restart_controller: bool,
    /// Lockstep clock (no deadlines, so no safe state to wait for).
    pub lockstep: bool,
    /// After the controller died, how long to keep the loop open for the plant to
    /// reach its safe state [ns].
    pub safe_state_grace_ns: u64,
    /// Before the first state, how long the plant may take to start (it waits for its
    /// readers: longer for a controller started by hand on another host) [ns].
    pub first_state_grace_ns: u64,
}

/// The supervision state machine.
#[derive(Debug, Clone)]
pub struct Watch {
    cfg: WatchConfig,
    restarts: u32,
    controller_died: Option<(u64, At, ChildEnd)>,
    stopping_since: Option<u64>,
    /// The previous check [ns].
    last_check_ns: Option<u64>,
    /// When the supervisor last came back from not running [ns] (0: it never left).
    back_ns: u64,
}

impl Watch {
    /// A run that has just started.
    pub fn new(cfg: WatchConfig) -> Self {
        Watch { cfg, restarts: 0, controller_died: None, stopping_since: None, last_check_ns: None, back_ns: 0 }
    }

    /// Controller restarts so far.
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    /// Whether a stop request was seen.
    pub fn stopping(&self) -> bool {
        self.stopping_since.is_some()
    }

    /// Decides at `o.now_ns`. A child's silence counts only while the supervisor
    /// watches: checks more than half the hang timeout apart mean the supervisor itself
    /// did not run (stopped, descheduled), and what it missed meanwhile may still be on
    /// its way (a Zenoh session delivers it on a thread of its own), so silence is
    /// measured from its return.
    pub fn check(&mut self, o: &Observation) -> Decision {
        let now = o.now_ns;
        if self.last_check_ns.is_some_and(|prev| now.saturating_sub(prev) > self.cfg.hang_ns / 2) {
            self.back_ns = now;
        }
        self.last_check_ns = Some(now);
        let o = &Observation {
            last_state_ns: o.last_state_ns.max(self.back_ns),
            last_control_ns: o.last_control_ns.max(self.back_ns),
            ..*o
        };
        if let Some(end) = o.plant {
            // Our SIGTERM may also reach it before it has installed its handlers.
            let left_on_request = end.exit() == Some(Exit::Success) || end == ChildEnd::Signal(libc::SIGTERM);
            if self.stopping_since.is_some() && o.at.0.is_none() && left_on_request {
                return Decision::Stopped;
            }
            return Decision::Fault(match end.exit() {
                Some(Exit::Watchdog) => Fault::Watchdog { at: o.at },
                Some(Exit::Diverged) => Fault::Diverged { at: o.at },
                Some(Exit::RateNotKept) => {
                    Fault::RateNotKept { at: o.at, asked_hz: o.rate_hz.0, sustained_hz: o.rate_hz.1 }
                }
                _ => Fault::PlantDied { end, at: o.at },
            });
        }
        if let Some(end) = o.controller {
            if self.cfg.restart_controller && self.restarts < MAX_RESTARTS {
                self.restarts += 1;
                return Decision::RestartController { n: self.restarts, end };
            }
            // Keep the loop open until the plant reports its safe state (realtime), so
            // the outputs show how the plant took the loss; lockstep has no deadlines.
            let (since, at, end) = *self.controller_died.get_or_insert((now, o.at, end));
            // A controller on the network that leaves was last heard of through a link
            // of its own: the plant's closing state, on another link, may still be on
            // its way, so it gets the grace in lockstep too.
            let lockstep_now = self.cfg.lockstep && end != ChildEnd::Left;
            if lockstep_now || o.plant_safe || now.saturating_sub(since) > self.cfg.safe_state_grace_ns {
                let safe_at = if o.plant_safe { o.first_safe_tick } else { None };
                return Decision::Fault(Fault::ControllerDied { end, at, safe_at, restarts: self.restarts });
            }
            return Decision::Continue;
        }
        let state_silence = now.saturating_sub(o.last_state_ns);
        let first_grace = if o.at.0.is_none() { self.cfg.first_state_grace_ns } else { 0 };
        if state_silence > self.cfg.hang_ns.max(first_grace) {
            return Decision::Fault(Fault::PlantHung { ms: self.cfg.hang_ms, at: o.at });
        }
        if o.at.0.is_some()
            && now.saturating_sub(o.last_control_ns.max(o.first_state_ns.unwrap_or(0))) > self.cfg.hang_ns
            && state_silence < self.cfg.hang_ns
        {
            return Decision::Fault(Fault::ControllerHung { ms: self.cfg.hang_ms, at: o.at });
        }
        match self.stopping_since {
            None if o.stop_requested => {
                self.stopping_since = Some(now);
                Decision::StopPlant
            }
            Some(since) if now.saturating_sub(since) > STOP_GRACE_NS => Decision::Fault(Fault::StopTimeout),
            _ => Decision::Continue,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn watch(restart: bool, lockstep: bool) -> Watch {
        Watch::new(WatchConfig {
            hang_ns: 500 * MS,
            hang_ms: 500,
            restart_controller: restart,
            lockstep,
            safe_state_grace_ns: 300 * MS,
            first_state_grace_ns: FIRST_STATE_GRACE_NS,
        })
    }

    /// A healthy run at `now`: state and control both just in, tick 100.
    fn healthy(now: u64) -> Observation {
        Observation {
            now_ns: now,
            plant: None,
            controller: None,
            at: At(Some(100)),
            last_state_ns: now,
            last_control_ns: now,
            first_state_ns: Some(0),
            plant_safe: false,
            first_safe_tick: None,
            stop_requested: false,
            rate_hz: (1000, 1000),
        }
    }

    #[test]
    fn a_healthy_run_goes_on() {
        let mut w = watch(false, false);
        for t in 0..100 {
            assert_eq!(w.check(&healthy(t * MS)), Decision::Continue);
        }
    }

    #[test]
    fn the_plants_own_exit_code_says_whether_it_died_or_its_watchdog_fired() {
        let mut w = watch(false, true);
        let o = Observation { plant: Some(ChildEnd::Code(i32::from(Exit::Watchdog.code()))), ..healthy(0) };
        let Decision::Fault(f) = w.check(&o) else { panic!() };
        assert_eq!(f.exit(), Exit::Watchdog);
        let o = Observation {
            plant: Some(ChildEnd::Code(i32::from(Exit::RateNotKept.code()))),
            rate_hz: (10_000, 6_500),
            ..healthy(0)
        };
        let Decision::Fault(f) = w.check(&o) else { panic!() };
        assert_eq!(f.exit(), Exit::RateNotKept);
        assert!(f.to_string().contains("asked 10000 Hz, sustained 6500 Hz"), "{f}");
        let o = Observation { plant: Some(ChildEnd::Signal(9)), ..healthy(0) };
        let Decision::Fault(f) = w.check(&o) else { panic!() };
        assert_eq!(f.exit(), Exit::PlantDied);
        assert_eq!(f.to_string(), "plant was killed by signal 9 at tick 100");
    }

    #[test]
    fn a_dead_controller_keeps_the_loop_open_until_the_safe_state_or_the_grace() {
        let mut w = watch(false, false);
        let dead = |now, safe| Observation {
            controller: Some(ChildEnd::Signal(9)),
            plant_safe: safe,
            first_safe_tick: safe.then_some(110),
            ..healthy(now)
        };
        assert_eq!(w.check(&dead(0, false)), Decision::Continue);
        assert_eq!(w.check(&dead(10 * MS, false)), Decision::Continue);
        let Decision::Fault(f) = w.check(&dead(20 * MS, true)) else { panic!("the safe state ends the wait") };
        assert_eq!(f.exit(), Exit::ControllerDied);
        assert_eq!(f.to_string(), "controller was killed by signal 9 at tick 100; plant in its safe state at tick 110");
        // Without a safe state: the grace runs out.
        let mut w = watch(false, false);
        assert_eq!(w.check(&dead(0, false)), Decision::Continue);
        assert_eq!(w.check(&dead(300 * MS, false)), Decision::Continue);
        assert!(matches!(
            w.check(&dead(301 * MS, false)),
            Decision::Fault(Fault::ControllerDied { safe_at: None, .. })
        ));
        // Lockstep has no safe state to wait for.
        let mut w = watch(false, true);
        assert!(matches!(w.check(&dead(0, false)), Decision::Fault(_)));
    }

    #[test]
    fn restarts_are_bounded() {
        let mut w = watch(true, false);
        let dead = Observation { controller: Some(ChildEnd::Code(1)), ..healthy(0) };
        for n in 1..=MAX_RESTARTS {
            assert_eq!(w.check(&dead), Decision::RestartController { n, end: ChildEnd::Code(1) });
        }
        assert_eq!(w.check(&dead), Decision::Continue, "the sixth death waits for the safe state");
        let Decision::Fault(f) = w.check(&Observation { now_ns: 400 * MS, ..dead }) else { panic!() };
        assert_eq!(f.to_string(), format!("controller exited with code 1 at tick 100, after {MAX_RESTARTS} restarts"));
    }

    #[test]
    fn silence_is_a_hang_of_whoever_is_silent() {
        let mut w = watch(false, false);
        // States stop: the plant hangs.
        let o = Observation { last_state_ns: 0, last_control_ns: 0, ..healthy(500 * MS + 1) };
        assert!(matches!(w.check(&o), Decision::Fault(Fault::PlantHung { .. })));
        // States flow, controls stop: the controller hangs.
        let mut w = watch(false, false);
        let o = Observation { last_control_ns: 0, ..healthy(500 * MS + 1) };
        assert!(matches!(w.check(&o), Decision::Fault(Fault::ControllerHung { .. })));
        assert_eq!(Fault::ControllerHung { ms: 500, at: At(None) }.exit(), Exit::Hung);
        // Exactly at the timeout is not yet a hang.
        let mut w = watch(false, false);
        let o = Observation { last_control_ns: 0, ..healthy(500 * MS) };
        assert_eq!(w.check(&o), Decision::Continue);
        // Before the first state the plant gets its connection time (checked every 100 ms).
        let mut w = watch(false, false);
        let silent = |now| Observation { at: At(None), last_state_ns: 0, last_control_ns: 0, ..healthy(now) };
        for t in 0..=FIRST_STATE_GRACE_NS / (100 * MS) {
            assert_eq!(w.check(&silent(t * 100 * MS)), Decision::Continue);
        }
        assert!(matches!(
            w.check(&silent(FIRST_STATE_GRACE_NS + 1)),
            Decision::Fault(Fault::PlantHung { at: At(None), .. })
        ));
    }

    /// A supervisor that did not run for a second (SIGSTOP) does not call the plant hung
    /// for the silence it slept through: the states it missed may still be on their way.
    /// Silence counts again from its return, and a plant still silent a hang timeout
    /// after it is hung.
    #[test]
    fn the_supervisors_own_absence_is_not_a_childs_silence() {
        let mut w = watch(false, false);
        for t in 0..=100 {
            assert_eq!(w.check(&healthy(t * MS)), Decision::Continue);
        }
        let last = 100 * MS;
        let since_last = |now| Observation { last_state_ns: last, last_control_ns: last, ..healthy(now) };
        let back = 1100 * MS;
        assert_eq!(w.check(&since_last(back)), Decision::Continue, "1 s away, 1 s of silence");
        for t in 1..=500 {
            assert_eq!(w.check(&since_last(back + t * MS)), Decision::Continue, "{t} ms after its return");
        }
        assert!(matches!(w.check(&since_last(back + 500 * MS + 1)), Decision::Fault(Fault::PlantHung { .. })));
        // Watching all along, the same silence is a hang.
        let mut w = watch(false, false);
        for t in (0..=600).step_by(10) {
            let d = w.check(&since_last(last + t * MS));
            assert_eq!(matches!(d, Decision::Fault(Fault::PlantHung { .. })), t > 500, "{t} ms of silence");
        }
    }

    /// A controller that joins late (by hand, on another host): the plant waits for it,
    /// its first state comes 10 s after the start, and the controller's silence counts
    /// from there, not from the start.
    #[test]
    fn a_controller_is_silent_only_since_the_first_state() {
        let mut w = watch(false, false);
        let first = 10_000 * MS;
        let late_join =
            Observation { at: At(Some(0)), last_control_ns: 0, first_state_ns: Some(first), ..healthy(first) };
        assert_eq!(w.check(&late_join), Decision::Continue);
        // States flow (checked every 10 ms); no control since the first state.
        for t in (10..=500).step_by(10) {
            let o = Observation { now_ns: first + t * MS, last_state_ns: first + t * MS, ..late_join };
            assert_eq!(w.check(&o), Decision::Continue, "{t} ms");
        }
        let o = Observation { now_ns: first + 500 * MS + 1, last_state_ns: first + 500 * MS, ..late_join };
        assert!(matches!(w.check(&o), Decision::Fault(Fault::ControllerHung { at: At(Some(0)), .. })));
    }

    /// Ctrl-C while the plant still starts or waits for its readers: it leaves with
    /// success (or our SIGTERM ends it before its handlers are in) and no closing
    /// sample; that is the stop, not a dead plant. Once it has ticked, the
    /// closing sample ends the run, and a plant that exits without one died.
    #[test]
    fn a_stop_before_the_first_tick_is_a_stop() {
        let mut w = watch(false, false);
        let before = Observation { at: At(None), stop_requested: true, ..healthy(MS) };
        assert_eq!(w.check(&before), Decision::StopPlant);
        let left = Observation { plant: Some(ChildEnd::Code(0)), ..before };
        assert_eq!(w.check(&left), Decision::Stopped);
        let early = Observation { plant: Some(ChildEnd::Signal(libc::SIGTERM)), ..before };
        assert_eq!(w.check(&early), Decision::Stopped, "our SIGTERM before its handlers");
        let killed = Observation { plant: Some(ChildEnd::Signal(libc::SIGKILL)), ..before };
        assert!(matches!(w.check(&killed), Decision::Fault(Fault::PlantDied { .. })));
        let mut w = watch(false, false);
        assert!(matches!(w.check(&left), Decision::Fault(Fault::PlantDied { .. })), "no stop asked: it died");
        let mut w = watch(false, false);
        assert_eq!(w.check(&Observation { stop_requested: true, ..healthy(MS) }), Decision::StopPlant);
        let ticked = Observation { plant: Some(ChildEnd::Code(0)), stop_requested: true, ..healthy(MS) };
        assert!(matches!(w.check(&ticked), Decision::Fault(Fault::PlantDied { .. })), "it ticked: no closing sample");
    }

    #[test]
    fn a_stop_request_asks_the_plant_once_then_times_out() {
        let mut w = watch(false, false);
        let stop = |now| Observation { stop_requested: true, ..healthy(now) };
        assert_eq!(w.check(&stop(0)), Decision::StopPlant);
        assert!(w.stopping());
        assert_eq!(w.check(&stop(MS)), Decision::Continue);
        assert_eq!(w.check(&stop(STOP_GRACE_NS)), Decision::Continue);
        assert_eq!(w.check(&stop(STOP_GRACE_NS + 1)), Decision::Fault(Fault::StopTimeout));
    }
}
