//! The live loop's vocabulary: how the plant keeps time, how a process waits, what the
//! samples travel on, how much real-time setup it applies, and the validated options of
//! a live run. Pure values: the OS layer (`bus`, `rt`) and the child spec use them.

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// How the plant keeps time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ClockMode {
    /// Absolute deadlines every `T`; late samples are deadline misses.
    Realtime,
    /// No wall clock: each step waits for its inputs (watchdog ends a hung run).
    Lockstep,
}

/// How a process waits for its next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum WaitMode {
    /// Block on the inbox event (cheap; a wake-up costs a few µs).
    Event,
    /// Busy-poll (lowest latency, but only with a core of its own).
    Spin,
}

/// What `--watchdog-ms` and `--hang-timeout-ms` accept.
pub const MS_ACCEPTED: &str = "an integer in 1..=86400000 [ms] (at most a day)";

/// The longest duration a user may give in milliseconds (`--watchdog-ms`,
/// `--hang-timeout-ms`): a day. Anything longer is a typo, and the bound keeps every
/// deadline computed from it far from `u64` overflow.
pub const MAX_USER_MS: u64 = 86_400_000;

/// `ms` in nanoseconds, or `None` when it is 0 or beyond [`MAX_USER_MS`] (the caller
/// turns that into an input error naming its flag).
pub fn user_ms_to_ns(ms: u64) -> Option<u64> {
    if ms == 0 || ms > MAX_USER_MS {
        return None;
    }
    ms.checked_mul(1_000_000)
}

/// Live-run options, validated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LiveOptions {
    /// The plant's clock.
    pub clock: ClockMode,
    /// Share of the period the plant waits for `Control_k` after publishing `State_k`.
    pub budget: f64,
    /// Consecutive misses that put the plant in its safe state.
    pub miss_limit: u32,
    /// Lockstep: how long the plant waits for a sample before it declares a fault [ms].
    pub watchdog_ms: u64,
    /// How the controller (and the plant, for its inputs) waits.
    pub wait: WaitMode,
    /// Real-time setup of the loop processes.
    pub rt: bool,
    /// The CPU placement of `rt` alone (affinity, which needs no privileges): `--pin`,
    /// or the default where [`LiveOptions::pins_by_default`]; `rt` implies it (absent in
    /// the spec of an older build: off).
    #[serde(default)]
    pub pin: bool,
    /// Realtime: the plant keeps its CPU from idling with a `SCHED_IDLE` spinner
    /// ([`crate::os::rt::KeepAwake`]); needs `rt` or `pin` (absent in an older spec: off).
    #[serde(default)]
    pub keep_awake: bool,
    /// The CPU an event-driven loop placed on one CPU goes on, claimed for this run by
    /// the supervisor ([`crate::os::cpu_claim`]) so that runs side by side take different
    /// ones; `None`: each process takes the last CPU of its own mask (absent in an older
    /// spec: `None`).
    #[serde(default)]
    pub loop_cpu: Option<usize>,
    /// Control values beyond this magnitude (or non-finite) are rejected by the plant
    /// and count as a miss [N].
    pub max_force: f64,
    /// Realtime with `rt`: the plant sleeps to this long (at most T/3) before each
    /// deadline, then spins to it (0, or no `rt`: plain sleep) [µs].
    pub wake_spin_us: u64,
    /// Realtime: how far behind its schedule the plant may fall before the run stops
    /// because the rate cannot be kept [ms].
    pub max_lag_ms: u64,
    /// What the samples travel on (absent in the spec of an older build: iceoryx2).
    #[serde(default)]
    pub transport: Transport,
}

/// What `--wake-spin-us` accepts.
pub const WAKE_SPIN_MAX_US: u64 = 1_000_000;

/// The live options a run gets without flags: the supervisor's flag defaults, defined
/// here once (`LiveArgs` and `SimArgs` take theirs from it).
pub const DEFAULTS: LiveOptions = LiveOptions {
    clock: ClockMode::Realtime,
    budget: 0.8,
    miss_limit: 10,
    watchdog_ms: 2000,
    wait: WaitMode::Event,
    rt: false,
    // The flags resolve it from clock, wait and transport (`pins_by_default`); a spec
    // built from this default is placed only if asked.
    pin: false,
    keep_awake: false,
    loop_cpu: None,
    max_force: 1e7,
    wake_spin_us: 150,
    max_lag_ms: 200,
    transport: Transport::Iceoryx2,
};

impl Default for LiveOptions {
    fn default() -> Self {
        DEFAULTS
    }
}

/// How long a process may take to reach its peers, and the plant may wait for its
/// readers before tick 0 [ms].
pub const CONNECT_TIMEOUT_MS: u64 = 20_000;
/// The same wait of the plant for a controller started by hand on another host [ms].
pub const REMOTE_CONNECT_TIMEOUT_MS: u64 = 120_000;

impl LiveOptions {
    /// The budget in nanoseconds for period `period` [s].
    pub fn budget_ns(&self, period: f64) -> u64 {
        (self.budget * period * 1e9).round() as u64
    }

    /// Validates on a machine of `cpus` CPUs ([`crate::os::rt::configured_cpus`]); `field`
    /// names are the supervisor's flags.
    pub fn validate(&self, cpus: usize) -> Result<(), ConfigError> {
        let bad = |field: &str, value: String, accepted: &str| ConfigError {
            field: field.into(),
            value,
            accepted: accepted.into(),
        };
        if !(self.budget.is_finite() && self.budget > 0.0 && self.budget < 1.0) {
            return Err(bad("--budget", self.budget.to_string(), "a fraction of the period in (0, 1)"));
        }
        if self.miss_limit == 0 {
            return Err(bad("--miss-limit", "0".into(), "an integer ≥ 1"));
        }
        if !(self.max_force.is_finite() && self.max_force > 0.0) {
            return Err(bad("--max-force", self.max_force.to_string(), "a finite force > 0 [N]"));
        }
        if user_ms_to_ns(self.watchdog_ms).is_none() {
            return Err(bad("--watchdog-ms", self.watchdog_ms.to_string(), MS_ACCEPTED));
        }
        if self.wake_spin_us > WAKE_SPIN_MAX_US {
            return Err(bad("--wake-spin-us", self.wake_spin_us.to_string(), "an integer in 0..=1000000 [µs]"));
        }
        if user_ms_to_ns(self.max_lag_ms).is_none() {
            return Err(bad("--max-lag-ms", self.max_lag_ms.to_string(), MS_ACCEPTED));
        }
        if let Some(cpu) = self.loop_cpu {
            // CPU_SET beyond the set's size is out of bounds; a CPU the machine does not
            // have would fail at sched_setaffinity in a child, mid-start. (Not this
            // process's mask: a child starts off the loop's CPU and moves onto it.)
            let n = cpus;
            if cpu >= n {
                return Err(bad("--spec live.loop_cpu", cpu.to_string(), &format!("a CPU of this machine, 0..{n}")));
            }
        }
        if self.keep_awake && self.rt_setup() == Setup::Off {
            return Err(bad(
                "--keep-awake",
                "on".into(),
                "with --rt, or the one-CPU placement (--pin, the default of realtime event-driven runs over \
                 iceoryx2; not --no-pin): it spins on the loop's CPU, which only they choose",
            ));
        }
        Ok(())
    }

    /// What the loop participants set up for real time: everything with `rt`, the
    /// CPU placement alone with `pin`.
    pub fn rt_setup(&self) -> Setup {
        match (self.rt, self.pin) {
            (true, _) => Setup::Full,
            (false, true) => Setup::Placement,
            (false, false) => Setup::Off,
        }
    }

    /// Whether a run is placed on one CPU when neither `--pin` nor `--no-pin` is given:
    /// realtime, event-driven, over shared memory. There the three participants take
    /// turns, and on the 2-vCPU VM of BENCHMARKS.md a wake-up that crosses vCPUs costs
    /// 20–70 µs (an IPI to a halted vCPU) where one on the same CPU costs a few:
    /// unplaced, the answer woken second (the injector's, on a state-dependent
    /// profile) came about twice as late as the controller's, and `--pin` took the
    /// ratio to 1.0. Lockstep keeps the kernel's placement (it measures the loop
    /// across CPUs, beside its socket baseline); spinning needs a core per spinner;
    /// over Zenoh the runtime's threads need the other CPUs.
    pub fn pins_by_default(clock: ClockMode, wait: WaitMode, transport: Transport) -> bool {
        clock == ClockMode::Realtime && wait == WaitMode::Event && transport == Transport::Iceoryx2
    }

    /// Whether this run's loop is placed on one CPU of this host (the event column of
    /// the placement: `--pin`, its default, or `--rt` with event waits, over shared
    /// memory), which the supervisor then claims ([`crate::os::cpu_claim`]).
    pub fn on_one_cpu(&self) -> bool {
        self.rt_setup() != Setup::Off && self.wait == WaitMode::Event && self.transport == Transport::Iceoryx2
    }

    /// Whether spinning readers nap between ticks ([`Nap`]): spin, `--rt`, realtime.
    pub fn naps(&self) -> bool {
        self.wait == WaitMode::Spin && self.rt && self.clock == ClockMode::Realtime
    }

    /// The lockstep watchdog [ns] (validated: never wraps).
    pub fn watchdog_ns(&self) -> u64 {
        user_ms_to_ns(self.watchdog_ms).unwrap_or(u64::MAX)
    }
}

/// Which transport a run's samples travel on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// iceoryx2 zero-copy shared memory: plant, controller and supervisor on one host.
    #[default]
    Iceoryx2,
    /// Zenoh peer to peer over TCP: the processes may be on different hosts.
    Zenoh,
}

/// How much of its request a loop participant applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Setup {
    /// Nothing: the normal scheduler places and runs it.
    Off,
    /// The CPU placement alone (`--pin`): affinity needs no privileges, and it is the
    /// part that matters for event-driven wake-ups on a VM (the three participants take
    /// turns, so one CPU serves them and every wake-up stays on that core).
    Placement,
    /// Everything (`--rt`).
    Full,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn user_durations_convert_exactly_or_not_at_all() {
        assert_eq!(user_ms_to_ns(1), Some(1_000_000));
        assert_eq!(user_ms_to_ns(MAX_USER_MS), Some(MAX_USER_MS * 1_000_000));
        assert_eq!(user_ms_to_ns(0), None);
        assert_eq!(user_ms_to_ns(MAX_USER_MS + 1), None);
        assert_eq!(user_ms_to_ns(u64::MAX), None, "would wrap when multiplied");
    }
}
