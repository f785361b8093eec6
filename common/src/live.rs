//! Options of a live run (clock, budget, miss policy, wait strategy, real-time setup),
//! and the spec the supervisor hands to its children so all three agree.

use serde::{Deserialize, Serialize};

use crate::clock::RtRequest;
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
    /// Control values beyond this magnitude (or non-finite) are rejected by the plant
    /// and count as a miss [N].
    pub max_force: f64,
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
        if self.watchdog_ms == 0 {
            return Err(bad("--watchdog-ms", "0".into(), "an integer ≥ 1 [ms]"));
        }
        Ok(())
    }

    /// What a loop process asks for under `--rt`: a CPU, SCHED_FIFO `priority`,
    /// mlockall, 1 ns timer slack.
    ///
    /// CPU placement follows the wait strategy. Event-driven, plant and controller take
    /// turns (one always waits for the other), so both go on the last CPU: a wake-up on
    /// the same core is a few µs, across cores of an idle VM it is an IPI to a halted
    /// vCPU (~70 µs measured here). Spinning, each needs a core of its own: the plant
    /// on the last CPU, the controller on the one before. CPU 0 is left to the
    /// supervisor and the rest of the machine where there are more than two.
    pub fn rt_request(&self, role: Role, priority: i32) -> RtRequest {
        let n_cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        let last = n_cpus - 1;
        let cpu = match (self.wait, role) {
            (WaitMode::Event, _) | (WaitMode::Spin, Role::Plant) => last,
            (WaitMode::Spin, Role::Controller) => last.saturating_sub(1),
        };
        RtRequest { cpu: Some(cpu), fifo_priority: Some(priority), mlock: true, min_timer_slack: true }
    }
}

/// The two loop processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// `plant`.
    Plant,
    /// `controller`.
    Controller,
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
}

impl Spec {
    /// One JSON argument; floats round-trip exactly.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a spec always serialises")
    }

    /// The spec a child was started with (`<role> --spec JSON`), or a one-line error.
    pub fn from_args(role: &str) -> Result<Spec, String> {
        let args: Vec<String> = std::env::args().collect();
        match args.iter().position(|a| a == "--spec").and_then(|i| args.get(i + 1)) {
            Some(json) => Spec::from_json(json).map_err(|e| format!("{role}: {e}")),
            None => Err(format!("{role}: missing --spec JSON (the {role} is started by `supervisor`)")),
        }
    }

    /// Parses [`Spec::to_json`].
    pub fn from_json(s: &str) -> Result<Spec, String> {
        serde_json::from_str(s).map_err(|e| format!("invalid --spec: expected the JSON the supervisor passes ({e})"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{EstimateSpec, ExperimentArgs};
    use proptest::prelude::*;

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
            let live = LiveOptions { clock: ClockMode::Realtime, budget: 0.8, miss_limit: 10, watchdog_ms: 2000, wait: WaitMode::Event, rt: false, max_force: 1e7 };
            let spec = Spec { run_id: "x".into(), experiment: exp, live, resume_estimates: Some([f * 0.1; crate::control::MAX_ESTIMATES]) };
            let back = Spec::from_json(&spec.to_json()).unwrap();
            prop_assert_eq!(back.to_json(), spec.to_json());
            let bits = |s: &Spec| s.experiment.initial_estimate.iter().chain(s.resume_estimates.as_ref().unwrap()).map(|v| v.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&back), bits(&spec));
            prop_assert_eq!(back.experiment.rate.to_bits(), spec.experiment.rate.to_bits());
            prop_assert_eq!(back.experiment.phi.to_bits(), spec.experiment.phi.to_bits());
        }
    }
}
