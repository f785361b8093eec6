//! Options of a live run (clock, budget, miss policy, wait strategy, real-time setup),
//! and the spec the supervisor hands to its children so all three agree.

use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, Experiment};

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
    /// ([`crate::rt::KeepAwake`]); needs `rt` or `pin` (absent in an older spec: off).
    #[serde(default)]
    pub keep_awake: bool,
    /// The CPU an event-driven loop placed on one CPU goes on, claimed for this run by
    /// the supervisor ([`crate::cpu_claim`]) so that runs side by side take different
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
    pub transport: crate::bus::Transport,
}

/// What `--wake-spin-us` accepts.
pub const WAKE_SPIN_MAX_US: u64 = 1_000_000;

impl Default for LiveOptions {
    /// The supervisor's flag defaults.
    fn default() -> Self {
        LiveOptions {
            clock: ClockMode::Realtime,
            budget: 0.8,
            miss_limit: 10,
            watchdog_ms: 2000,
            wait: WaitMode::Event,
            rt: false,
            // The flags resolve it from clock, wait and transport (`pins_by_default`);
            // a spec built from this default is placed only if asked.
            pin: false,
            keep_awake: false,
            loop_cpu: None,
            max_force: 1e7,
            wake_spin_us: 150,
            max_lag_ms: 200,
            transport: crate::bus::Transport::Iceoryx2,
        }
    }
}

impl LiveOptions {
    /// The budget in nanoseconds for period `period` [s].
    pub fn budget_ns(&self, period: f64) -> u64 {
        (self.budget * period * 1e9).round() as u64
    }

    /// Validates; `field` names are the supervisor's flags.
    pub fn validate(&self) -> Result<(), ConfigError> {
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
        if crate::clock::user_ms_to_ns(self.watchdog_ms).is_none() {
            return Err(bad("--watchdog-ms", self.watchdog_ms.to_string(), MS_ACCEPTED));
        }
        if self.wake_spin_us > WAKE_SPIN_MAX_US {
            return Err(bad("--wake-spin-us", self.wake_spin_us.to_string(), "an integer in 0..=1000000 [µs]"));
        }
        if crate::clock::user_ms_to_ns(self.max_lag_ms).is_none() {
            return Err(bad("--max-lag-ms", self.max_lag_ms.to_string(), MS_ACCEPTED));
        }
        if let Some(cpu) = self.loop_cpu {
            // CPU_SET beyond the set's size is out of bounds; a CPU the machine does not
            // have would fail at sched_setaffinity in a child, mid-start. (Not this
            // process's mask: a child starts off the loop's CPU and moves onto it.)
            let n = crate::rt::configured_cpus();
            if cpu >= n {
                return Err(bad("--spec live.loop_cpu", cpu.to_string(), &format!("a CPU of this machine, 0..{n}")));
            }
        }
        if self.keep_awake && self.rt_setup() == crate::rt::Setup::Off {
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
    pub fn rt_setup(&self) -> crate::rt::Setup {
        match (self.rt, self.pin) {
            (true, _) => crate::rt::Setup::Full,
            (false, true) => crate::rt::Setup::Placement,
            (false, false) => crate::rt::Setup::Off,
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
    pub fn pins_by_default(clock: ClockMode, wait: WaitMode, transport: crate::bus::Transport) -> bool {
        clock == ClockMode::Realtime && wait == WaitMode::Event && transport == crate::bus::Transport::Iceoryx2
    }

    /// Whether this run's loop is placed on one CPU of this host (the event column of
    /// the placement: `--pin`, its default, or `--rt` with event waits, over shared
    /// memory), which the supervisor then claims ([`crate::cpu_claim`]).
    pub fn on_one_cpu(&self) -> bool {
        self.rt_setup() != crate::rt::Setup::Off
            && self.wait == WaitMode::Event
            && self.transport == crate::bus::Transport::Iceoryx2
    }

    /// Whether spinning readers nap between ticks ([`Nap`]): spin, `--rt`, realtime.
    pub fn naps(&self) -> bool {
        self.wait == WaitMode::Spin && self.rt && self.clock == ClockMode::Realtime
    }

    /// The lockstep watchdog [ns] (validated: never wraps).
    pub fn watchdog_ns(&self) -> u64 {
        crate::clock::user_ms_to_ns(self.watchdog_ms).unwrap_or(u64::MAX)
    }
}

/// How a spinning real-time reader (controller, disturbance injector) rests between
/// ticks. A SCHED_FIFO thread that spins without pause is throttled by the kernel for
/// 5 % of every second (sched_rt_runtime_us = 950000), and every tick in those 50 ms is
/// a deadline miss; so after each answer it sleeps until shortly before the next state
/// is due and spins only from there. The plant publishes `State_k` at
/// origin + k·T + its wake lateness; the earliest publish seen, minus k·T, estimates the
/// origin of that grid. The guard is a quarter period, at least 30 µs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Nap {
    period_ns: u64,
    guard_ns: u64,
    origin_ns: u64,
}

impl Nap {
    /// For period `period_ns`.
    pub fn new(period_ns: u64) -> Self {
        Nap { period_ns, guard_ns: (period_ns / 4).max(30_000), origin_ns: u64::MAX }
    }

    /// After answering `State_tick` (published at `publish_ns`): when to wake for the
    /// next one, or `None` when the period is too short to nap.
    pub fn wake_after(&mut self, tick: u64, publish_ns: u64) -> Option<u64> {
        if self.period_ns <= self.guard_ns {
            return None;
        }
        self.origin_ns = self.origin_ns.min(publish_ns.saturating_sub(tick.saturating_mul(self.period_ns)));
        let next = self.origin_ns.saturating_add((tick + 1).saturating_mul(self.period_ns));
        Some(next - self.guard_ns)
    }
}

/// What a child process is started with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spec {
    /// The run id (iceoryx2 prefix).
    pub run_id: String,
    /// The experiment.
    pub experiment: Experiment,
    /// The live options.
    pub live: LiveOptions,
    /// A restarted controller resumes from these estimates (the last it published).
    pub resume_estimates: Option<[f64; crate::control::MAX_ESTIMATES]>,
    /// The supervisor's build ([`crate::version::build`]); a child of another build
    /// refuses the spec (absent in a spec of a build before this field: refused too).
    #[serde(default)]
    pub build: String,
    /// With `transport = zenoh`: the run's two listening addresses.
    #[serde(default)]
    pub net: Option<crate::bus::net::Rendezvous>,
    /// The controller is started by hand on another host (the plant waits longer for it).
    #[serde(default)]
    pub remote_controller: bool,
}

impl Spec {
    /// How long the plant waits for its readers before tick 0 [ns]: a controller
    /// started by hand on another host gets two minutes.
    pub fn connect_timeout_ns(&self) -> u64 {
        if self.remote_controller {
            120_000_000_000
        } else {
            20_000_000_000
        }
    }
}

impl Spec {
    /// The spec of a run of this build.
    pub fn new(run_id: &str, experiment: Experiment, live: LiveOptions) -> Spec {
        Spec {
            run_id: run_id.to_owned(),
            experiment,
            live,
            resume_estimates: None,
            build: crate::version::build().to_owned(),
            net: None,
            remote_controller: false,
        }
    }

    /// Where process `peer` of this run meets the others.
    pub fn route(&self, peer: crate::bus::net::Peer) -> crate::bus::Route {
        crate::bus::Route {
            run_id: self.run_id.clone(),
            net: self.net.as_ref().map(|r| r.links(peer)),
            hold: crate::bus::hold_for(self.experiment.rate),
        }
    }

    /// Refuses a spec written by a supervisor of another build (`ours_as`: this
    /// process's name, for the message).
    pub fn check_build(&self, ours_as: &str) -> Result<(), crate::error::Error> {
        crate::version::check("supervisor", &self.build, ours_as)
    }

    /// One JSON argument; floats round-trip exactly.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a spec always serialises")
    }

    /// The spec a child was started with (`<role> --spec JSON`), validated like every
    /// other input: a hand-written spec gets the same one-line errors as the flags.
    pub fn from_args() -> Result<Spec, ConfigError> {
        let args: Vec<String> = std::env::args().collect();
        match args.iter().position(|a| a == "--spec").and_then(|i| args.get(i + 1)) {
            Some(json) => Spec::from_json(json),
            None => Err(ConfigError {
                field: "--spec".into(),
                value: "(missing)".into(),
                accepted: "the JSON the supervisor passes (this process is started by `supervisor`)".into(),
            }),
        }
    }

    /// Parses [`Spec::to_json`] and validates every field.
    pub fn from_json(s: &str) -> Result<Spec, ConfigError> {
        let spec: Spec = serde_json::from_str(s).map_err(|e| ConfigError {
            field: "--spec".into(),
            value: abbreviate(s),
            accepted: format!("the JSON the supervisor passes ({e})"),
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Checks every field as the supervisor's flags are checked.
    pub fn validate(&self) -> Result<(), ConfigError> {
        crate::bus::validate_run_id(&self.run_id)?;
        self.experiment.validate()?;
        self.live.validate()?;
        if (self.live.transport == crate::bus::Transport::Zenoh) != self.net.is_some() {
            return Err(ConfigError {
                field: "--spec net".into(),
                value: format!("{:?}", self.net),
                accepted: "the run's addresses exactly when the transport is zenoh".into(),
            });
        }
        if let Some(r) = &self.net {
            crate::bus::net::parse_locator("--spec net.supervisor", &r.supervisor)?;
            crate::bus::net::parse_locator("--spec net.plant", &r.plant)?;
        }
        if let Some(est) = &self.resume_estimates {
            if est.iter().any(|v| !v.is_finite()) {
                let value = est.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",");
                return Err(ConfigError {
                    field: "--spec resume_estimates".into(),
                    value,
                    accepted: "finite estimates".into(),
                });
            }
        }
        Ok(())
    }
}

/// At most 60 characters of `s`, for an error line.
fn abbreviate(s: &str) -> String {
    let one_line = s.replace('\n', " ");
    match one_line.char_indices().nth(60) {
        Some((i, _)) => format!("{}…", &one_line[..i]),
        None => one_line,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nap_wakes_a_guard_before_the_next_state_of_the_earliest_grid_seen() {
        let t = 1_000_000;
        let mut nap = Nap::new(t);
        // States published late by 40 µs, then 10 µs: the grid is the earlier one.
        assert_eq!(nap.wake_after(5, 5 * t + 40_000), Some(6 * t + 40_000 - 250_000));
        assert_eq!(nap.wake_after(6, 6 * t + 10_000), Some(7 * t + 10_000 - 250_000));
        assert_eq!(nap.wake_after(7, 7 * t + 90_000), Some(8 * t + 10_000 - 250_000), "a later state keeps the grid");
        // At 40 kHz the period is not longer than the 30 µs guard: no nap.
        assert_eq!(Nap::new(25_000).wake_after(1, 25_000), None);
    }
    use crate::config::{EstimateSpec, ExperimentArgs};
    use proptest::prelude::*;

    /// A spec says Zenoh exactly when it carries the run's addresses, and those are
    /// locators; a Zenoh spec survives JSON with its addresses, and each peer's route
    /// comes from them.
    #[test]
    fn a_zenoh_spec_carries_its_addresses_and_only_it_does() {
        use crate::bus::net::{Peer, Rendezvous};
        use crate::bus::Transport;
        let exp = ExperimentArgs { duration: Some(0.1), ..Default::default() }.resolve().unwrap();
        let zenoh = LiveOptions { transport: Transport::Zenoh, ..LiveOptions::default() };
        let r =
            Rendezvous { supervisor: "tcp/10.0.0.1:7447".into(), plant: "tcp/10.0.0.1:7448".into(), lossless: false };
        let spec = Spec { net: Some(r.clone()), ..Spec::new("z", exp.clone(), zenoh) };
        let back = Spec::from_json(&spec.to_json()).unwrap();
        assert_eq!(back, spec);
        assert_eq!(back.route(Peer::Controller).net.unwrap().connect, vec![r.supervisor.clone(), r.plant.clone()]);
        assert_eq!(Spec::new("s", exp.clone(), LiveOptions::default()).route(Peer::Plant).net, None, "shared memory");
        let field = |s: &Spec| Spec::from_json(&s.to_json()).unwrap_err().field;
        assert_eq!(field(&Spec::new("z", exp.clone(), zenoh)), "--spec net", "zenoh without addresses");
        let shm_with_net = Spec { net: Some(r.clone()), ..Spec::new("s", exp.clone(), LiveOptions::default()) };
        assert_eq!(field(&shm_with_net), "--spec net", "addresses without zenoh");
        let bad = Rendezvous { plant: "10.0.0.1:7448".into(), ..r };
        assert_eq!(field(&Spec { net: Some(bad), ..Spec::new("z", exp, zenoh) }), "--spec net.plant");
    }

    proptest! {
        /// The spec the children get reproduces every float bit for bit: the processes
        /// must compute with exactly the supervisor's numbers.
        #[test]
        fn spec_json_round_trips_bit_for_bit(d in 0.0f64..1e3, rate in 1.0f64..1e5, f in -2.0f64..2.0, lambda in 1e-3f64..1e3) {
            let exp = ExperimentArgs {
                disturbance: Some(d),
                rate: Some(rate),
                duration: Some(1.0),
                initial_estimate: Some(EstimateSpec::Fraction(f)),
                lambda: Some(lambda),
                ..Default::default()
            }
            .resolve()
            .unwrap();
            let live = LiveOptions::default();
            let spec =
                Spec { resume_estimates: Some([f * 0.1; crate::control::MAX_ESTIMATES]), ..Spec::new("x", exp, live) };
            let back = Spec::from_json(&spec.to_json()).unwrap();
            prop_assert_eq!(back.to_json(), spec.to_json());
            let bits = |s: &Spec| s.experiment.initial_estimate.iter().chain(s.resume_estimates.as_ref().unwrap()).map(|v| v.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&back), bits(&spec));
            prop_assert_eq!(back.experiment.rate.to_bits(), spec.experiment.rate.to_bits());
            prop_assert_eq!(back.experiment.phi.to_bits(), spec.experiment.phi.to_bits());
        }
    }
}
