//! The supervisor's command line: `supervisor sim [flags]` runs the reference loop in
//! one process; `supervisor [flags]` runs the live loop. Both share the experiment flags.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use common::bus::Transport;
use common::config::{check_writable, ConfigError, Experiment, ExperimentArgs};
use common::live::{ClockMode, LiveOptions, WaitMode};

/// cmm-loop supervisor: runs the CMM and its adaptive controller, injects disturbances,
/// measures the loop and writes what happened.
#[derive(Debug, Parser)]
#[command(name = "supervisor", version = common::version::build(), args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub live: LiveArgs,
    /// Every live option at once, as a JSON file (the form `sweep --live` hands each of
    /// its runs); no other live flag with it
    #[arg(long, value_name = "FILE.json")]
    pub live_options: Option<PathBuf>,
}

/// Options of the live loop (not of `sim`). Serialised whole for a child run
/// (`--live-options`): every field is required, none is read with a default.
#[derive(Debug, Clone, PartialEq, Args, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveArgs {
    /// Plant clock: absolute deadlines, or lockstep (deterministic, the throughput test)
    #[arg(long, value_enum, default_value = "realtime")]
    pub clock: ClockMode,
    /// Share of the period the plant waits for Control_k after publishing State_k
    #[arg(long, default_value_t = 0.8, allow_negative_numbers = true)]
    pub budget: f64,
    /// Consecutive deadline misses that put the plant in its safe state (force zero)
    #[arg(long, default_value_t = 10)]
    pub miss_limit: u32,
    /// Lockstep: how long the plant waits for an input before the run fails [ms]
    #[arg(long, default_value_t = 2000)]
    pub watchdog_ms: u64,
    /// How controller and plant wait for samples (spin needs a core each)
    #[arg(long, value_enum, default_value = "event")]
    pub wait: WaitMode,
    /// Real-time setup: CPU affinity, SCHED_FIFO, mlockall, 1 ns timer slack
    #[arg(long)]
    pub rt: bool,
    /// The CPU placement of --rt alone (affinity needs no privileges): event-driven,
    /// plant, controller and injector share the last CPU, so no wake-up crosses cores.
    /// The default for realtime event-driven runs over iceoryx2 (--no-pin: off)
    #[arg(long)]
    pub pin: bool,
    /// Leave CPU placement to the kernel (realtime, event-driven, iceoryx2: the three
    /// participants share the last CPU otherwise)
    #[arg(long)]
    pub no_pin: bool,
    /// Realtime, with --rt or --pin: keep the loop's CPU from idling (a SCHED_IDLE
    /// spinner in the plant, preempted by anything else): a halted vCPU wakes late;
    /// costs that CPU, fully
    #[arg(long)]
    pub keep_awake: bool,
    /// Isolates this run's shared memory from other runs [default: cmm<pid>]
    #[arg(long)]
    pub run_id: Option<String>,
    /// A child that sends nothing for this long is declared hung [ms]
    #[arg(long, default_value_t = 500)]
    pub hang_timeout_ms: u64,
    /// Control forces beyond this (or non-finite) are rejected and count as misses [N]
    #[arg(long, default_value_t = 1e7, allow_negative_numbers = true)]
    pub max_force: f64,
    /// Realtime with --rt: the plant sleeps to this long (at most a third of the period)
    /// before each deadline, then spins to it, so it wakes on time (0: plain sleep;
    /// costs up to this much CPU per period) [µs]
    #[arg(long, default_value_t = 150)]
    pub wake_spin_us: u64,
    /// Realtime: a plant more than this far behind its schedule stops the run: the
    /// rate cannot be kept on this machine [ms]
    #[arg(long, default_value_t = 200)]
    pub max_lag_ms: u64,
    /// Write each timing histogram as DIR/<name>.hgrm (HdrHistogram percentile
    /// distribution, µs)
    #[arg(long, value_name = "DIR")]
    pub histograms: Option<PathBuf>,
    /// Every SECONDS of the run, one `progress key=value ...` line on stderr: this
    /// interval's ticks, misses (and rates), disturbance misses, overruns, the RSS of each
    /// process and the recording's size (for long runs and soaks; see scripts/soak.sh)
    #[arg(long, value_name = "SECONDS")]
    pub progress: Option<f64>,
    /// Re-spawn this child when it dies; it rejoins and resumes from its last estimates
    #[arg(long, value_enum)]
    pub restart: Option<Restart>,
    /// What the samples travel on: iceoryx2 shared memory (one host) or Zenoh over TCP
    /// (plant and controller may be on different hosts)
    #[arg(long, value_enum, default_value = "iceoryx2")]
    pub transport: Transport,
    /// With --transport zenoh: the address the run listens on, tcp/IP:PORT; the plant
    /// listens on PORT+1 of that IP (PORT 0: two free ports) [default: tcp/127.0.0.1:0]
    #[arg(long, value_name = "LOCATOR")]
    pub listen: Option<String>,
    /// With --transport zenoh: start no controller; wait for one started on another
    /// host with `controller --transport zenoh --connect LOCATOR --run-id ID`
    #[arg(long)]
    pub remote_controller: bool,
}

/// Which child `--restart` re-spawns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// The controller (the plant holds, then its safe state, until it is back).
    Controller,
}

/// The live flags alone, to parse them (defaults, round trips).
#[derive(Debug, Parser)]
#[command(no_binary_name = true)]
struct LiveOnly {
    #[command(flatten)]
    live: LiveArgs,
}

impl Default for LiveArgs {
    /// What a run without live flags gets.
    fn default() -> LiveArgs {
        LiveOnly::parse_from(std::iter::empty::<String>()).live
    }
}

impl LiveArgs {
    /// Writes these options to `path` for a child run's `--live-options`.
    pub fn write(&self, path: &std::path::Path) -> Result<(), common::error::Error> {
        let text = serde_json::to_string_pretty(self).expect("live options serialise");
        std::fs::write(path, text).map_err(|e| common::error::Error::io(format!("write {}", path.display()), e))
    }

    /// The options in the file `path` (`--live-options`).
    pub fn read(path: &std::path::Path) -> Result<LiveArgs, ConfigError> {
        let bad = |why: String| ConfigError {
            field: "--live-options".into(),
            value: path.display().to_string(),
            accepted: format!("a JSON file of every live option ({why})"),
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        serde_json::from_str(&text).map_err(|e| bad(e.to_string()))
    }

    /// The live flags given on the command line of `matches` (not by default).
    fn given_on_the_command_line(matches: &clap::ArgMatches) -> Option<String> {
        use clap::CommandFactory;
        LiveOnly::command().get_arguments().find_map(|a| {
            let id = a.get_id().as_str();
            (matches.value_source(id) == Some(clap::parser::ValueSource::CommandLine))
                .then(|| a.get_long().map_or(id.to_owned(), |l| format!("--{l}")))
        })
    }

    /// The validated live options and the run id.
    pub fn resolve(&self) -> Result<(LiveOptions, String), ConfigError> {
        let live = LiveOptions {
            clock: self.clock,
            budget: self.budget,
            miss_limit: self.miss_limit,
            watchdog_ms: self.watchdog_ms,
            wait: self.wait,
            rt: self.rt,
            pin: self.pin || (!self.no_pin && LiveOptions::pins_by_default(self.clock, self.wait, self.transport)),
            keep_awake: self.keep_awake,
            // Claimed by the run once it starts (`cpu_claim`).
            loop_cpu: None,
            max_force: self.max_force,
            wake_spin_us: self.wake_spin_us,
            max_lag_ms: self.max_lag_ms,
            transport: self.transport,
        };
        let bad = |field: &str, value: String, accepted: &str| ConfigError {
            field: field.into(),
            value,
            accepted: accepted.into(),
        };
        if self.no_pin && (self.pin || self.rt) {
            let other = if self.rt { "--rt" } else { "--pin" };
            return Err(bad("--no-pin", "set".into(), &format!("without {other} (it places the loop)")));
        }
        let cpus = common::rt::allowed_cpus().len();
        let realtime = self.clock == ClockMode::Realtime;
        if realtime && self.transport == Transport::Zenoh && self.wait == WaitMode::Spin && cpus < 3 {
            // Measured at 1 kHz on 2 CPUs: 15 % of the controls missed, placed or not
            // (lockstep has no deadline to miss: it runs, slower).
            return Err(bad(
                "--wait",
                "spin".into(),
                &format!(
                    "event with --transport zenoh on {cpus} CPUs: spinning plant and controller take both CPUs \
                     from Zenoh's threads, which deliver their samples (a realtime loop spinning over Zenoh needs \
                     3 CPUs; lockstep may spin)"
                ),
            ));
        }
        live.validate()?;
        if let Some(p) = self.progress {
            if !(p.is_finite() && (0.1..=86_400.0).contains(&p)) {
                return Err(bad("--progress", p.to_string(), "seconds in 0.1..=86400"));
            }
        }
        if common::clock::user_ms_to_ns(self.hang_timeout_ms).is_none() {
            return Err(bad("--hang-timeout-ms", self.hang_timeout_ms.to_string(), common::live::MS_ACCEPTED));
        }
        if let Some(dir) = &self.histograms {
            if dir.exists() && !dir.is_dir() {
                return Err(bad("--histograms", dir.display().to_string(), "a directory"));
            }
            let probe = if dir.exists() {
                dir.clone()
            } else {
                dir.parent()
                    .map(|p| if p.as_os_str().is_empty() { PathBuf::from(".") } else { p.to_path_buf() })
                    .unwrap_or_else(|| PathBuf::from("."))
            };
            if !probe.is_dir() {
                return Err(bad(
                    "--histograms",
                    dir.display().to_string(),
                    "a directory that exists or can be created",
                ));
            }
        }
        if self.transport != Transport::Zenoh {
            let only_zenoh = "only with --transport zenoh";
            if let Some(l) = &self.listen {
                return Err(bad("--listen", l.clone(), only_zenoh));
            }
            if self.remote_controller {
                return Err(bad("--remote-controller", "set".into(), only_zenoh));
            }
        }
        if let Some(l) = &self.listen {
            if common::bus::net::parse_locator("--listen", l)?.ip().is_unspecified() {
                // The plant's address is derived from it and handed to the controller.
                return Err(bad(
                    "--listen",
                    l.clone(),
                    "an address of this host the other hosts reach (not 0.0.0.0 or ::)",
                ));
            }
        }
        if self.remote_controller && self.restart.is_some() {
            return Err(bad(
                "--restart",
                "controller".into(),
                "no --restart with --remote-controller (the supervisor does not start it)",
            ));
        }
        let run_id = self.run_id.clone().unwrap_or_else(|| format!("cmm{}", std::process::id()));
        common::bus::validate_run_id(&run_id)?;
        Ok((live, run_id))
    }
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The whole loop in one process: the reference the live processes reproduce.
    Sim(SimArgs),
    /// A grid of experiments run as `sim` on every core: one row per run to CSV and JSON
    Sweep(crate::sweep::SweepArgs),
    /// Runs side by side: recordings overlaid in one, one plot per quantity and axis
    Compare(crate::compare::CompareArgs),
    /// A TCP relay adding a one-way delay both ways: a slower network for the loop over
    /// Zenoh where the kernel has no netem
    Relay(crate::relay::RelayArgs),
    /// Latency benchmark: the loop against the iceoryx2 floor and a socket baseline,
    /// then hard-rate runs against cyclictest and the host's stalls.
    Bench(crate::bench::BenchArgs),
    /// Internal: the peer processes of `bench`.
    #[command(hide = true)]
    BenchPeer {
        #[command(subcommand)]
        peer: BenchPeer,
    },
}

/// The benchmark's peer processes.
#[derive(Debug, Subcommand)]
pub enum BenchPeer {
    /// Echo of the ping-pong floor.
    Pingpong {
        #[arg(long)]
        run_id: String,
        #[arg(long, value_enum)]
        wait: WaitMode,
        /// Woken through iceoryx2 events instead of the loop's inboxes
        #[arg(long)]
        iceoryx2_event: bool,
    },
    /// Echo of the ping-pong floor over the semaphore event.
    PingpongSemaphore {
        #[arg(long)]
        run_id: String,
    },
    /// Controller of the socket baseline.
    SocketController {
        #[arg(long)]
        socket: PathBuf,
        #[arg(long)]
        spec: String,
    },
}

/// `supervisor sim`: the experiment, its outputs, and scripted timing faults that go
/// through the live plant's own policy.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Ticks whose control sample misses its deadline (K, A..B, A..=B, comma-separated):
    /// the plant holds, counts, and after --miss-limit in a row enters its safe state
    #[arg(long, value_name = "TICKS")]
    pub lose_controls: Option<String>,
    /// Ticks whose disturbance sample misses its deadline (held, counted)
    #[arg(long, value_name = "TICKS")]
    pub lose_disturbances: Option<String>,
    /// Consecutive control misses that put the plant in its safe state
    #[arg(long, default_value_t = 10)]
    pub miss_limit: u32,
    /// Control forces beyond this (or non-finite) are rejected and count as misses, as
    /// in the live plant [N]
    #[arg(long, default_value_t = 1e7, allow_negative_numbers = true)]
    pub max_force: f64,
}

impl SimArgs {
    /// The scripted timing faults, validated.
    pub fn faults(&self) -> Result<common::timing_faults::TimingFaults, ConfigError> {
        use common::timing_faults::{TickSet, TimingFaults};
        if self.miss_limit == 0 {
            return Err(ConfigError {
                field: "--miss-limit".into(),
                value: "0".into(),
                accepted: "an integer ≥ 1".into(),
            });
        }
        let set =
            |field: &str, v: &Option<String>| v.as_deref().map_or(Ok(TickSet::default()), |t| TickSet::parse(field, t));
        Ok(TimingFaults {
            lost_controls: set("--lose-controls", &self.lose_controls)?,
            lost_disturbances: set("--lose-disturbances", &self.lose_disturbances)?,
            miss_limit: self.miss_limit,
            max_force: self.max_force,
        })
    }
}

/// What every run takes: the experiment and where its outputs go.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub experiment: ExperimentArgs,
    /// Experiment file (TOML, same keys as the flags; flags win)
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Write one CSV row per tick
    #[arg(long, value_name = "FILE.csv")]
    pub trace: Option<PathBuf>,
    /// Write a machine-readable summary
    #[arg(long, value_name = "FILE.json")]
    pub summary: Option<PathBuf>,
    /// Record the run for the Rerun viewer (opens with a layout like the paper's figures)
    #[arg(long, value_name = "FILE.rrd")]
    pub record: Option<PathBuf>,
    /// Stream the same recording to a running Rerun viewer (`rerun`) while the run goes
    /// on; without a value, the viewer's default address. A viewer that is not there, or
    /// goes away, is reported once; the run goes on
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = crate::viewer_link::DEFAULT_URL,
          value_parser = crate::viewer_link::parse_url)]
    pub viewer: Option<rerun::external::re_uri::ProxyUri>,
}

impl RunArgs {
    /// Resolves and validates the experiment and checks every output path, so that bad
    /// input fails before anything starts.
    pub fn resolve(&self) -> Result<Experiment, ConfigError> {
        let exp = self.experiment.clone().resolve_with_file(self.config.as_deref())?;
        if let Some(p) = &self.trace {
            check_writable("--trace", p)?;
        }
        if let Some(p) = &self.summary {
            check_writable("--summary", p)?;
        }
        if let Some(p) = &self.record {
            check_writable("--record", p)?;
        }
        Ok(exp)
    }
}

/// The per-tick outputs of a run, opened.
pub type Outputs = (Option<common::trace::TraceWriter<std::fs::File>>, Option<crate::recording::Recorder>);

impl RunArgs {
    /// Creates the trace file and starts the recording (with a first event saying
    /// `start`), before anything runs.
    pub fn open_outputs(
        &self,
        exp: &Experiment,
        source: crate::recording::Source,
        start: String,
    ) -> Result<Outputs, common::error::Error> {
        let trace = match &self.trace {
            Some(p) => Some(
                common::trace::TraceWriter::create(p, exp.controller)
                    .map_err(|e| common::error::Error::io(format!("--trace {}", p.display()), e))?,
            ),
            None => None,
        };
        let targets = crate::recording::Targets { file: self.record.clone(), viewer: self.viewer.clone() };
        let mut recorder = crate::recording::Recorder::start(&targets, exp, source)?;
        if let Some(r) = recorder.as_mut() {
            r.event(0, 0.0, crate::recording::Level::Info, start);
        }
        Ok((trace, recorder))
    }
}

/// Parses the command line; a usage error becomes one line on stderr and exit code 2
/// (help and version print as usual).
pub fn parse() -> Cli {
    match try_parse(std::env::args_os()) {
        Ok(cli) => cli,
        Err(Parsed::Input(e)) => {
            eprintln!("error: {}", common::error::Error::from(e));
            std::process::exit(2);
        }
        Err(Parsed::Clap(e)) if !e.use_stderr() => e.exit(),
        Err(Parsed::Clap(e)) => {
            let text = e.to_string();
            let line = text
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with("Usage:") && !l.starts_with("For more information"))
                .collect::<Vec<_>>()
                .join(" ");
            eprintln!("{line}");
            std::process::exit(2);
        }
    }
}

/// Why the command line did not parse.
enum Parsed {
    /// clap's own error (or help, version).
    Clap(clap::Error),
    /// `--live-options` unreadable, or given with live flags.
    Input(ConfigError),
}

/// Parses `argv`; `--live-options FILE` replaces every live flag (none may be given).
fn try_parse(argv: impl IntoIterator<Item = std::ffi::OsString>) -> Result<Cli, Parsed> {
    use clap::{CommandFactory, FromArgMatches};
    let matches = Cli::command().try_get_matches_from(argv).map_err(Parsed::Clap)?;
    let mut cli = Cli::from_arg_matches(&matches).map_err(Parsed::Clap)?;
    if let Some(path) = &cli.live_options {
        if let Some(flag) = LiveArgs::given_on_the_command_line(&matches) {
            return Err(Parsed::Input(ConfigError {
                field: flag,
                value: "set".into(),
                accepted: "not with --live-options (the file holds every live option)".into(),
            }));
        }
        cli.live = LiveArgs::read(path).map_err(Parsed::Input)?;
    }
    Ok(cli)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flags_defaults_are_the_live_options_defaults() {
        let cli = Cli::try_parse_from(["supervisor"]).unwrap();
        let (live, _) = cli.live.resolve().unwrap();
        // `pin` is resolved from clock, wait and transport: on for these defaults.
        assert_eq!(live, LiveOptions { pin: true, ..LiveOptions::default() });
    }

    use proptest::prelude::*;

    fn parse(argv: &[String]) -> LiveArgs {
        LiveOnly::try_parse_from(argv).expect("parses").live
    }

    #[test]
    fn the_default_is_what_no_flags_give() {
        let d = LiveArgs::default();
        assert_eq!((d.clock, d.budget, d.rt, d.run_id.clone()), (ClockMode::Realtime, 0.8, false, None));
    }

    /// `--live-options FILE` gives a run exactly the options in the file, and refuses
    /// to be given with a live flag (one would silently lose to the other).
    #[test]
    fn the_live_options_file_replaces_every_live_flag() {
        let dir = crate::summary_run::Scratch::new("cmm-live-options").unwrap();
        let path = dir.0.join("live.json");
        let given = LiveArgs { rt: true, budget: 0.5, run_id: Some("x".into()), ..LiveArgs::default() };
        given.write(&path).unwrap();
        let argv = |extra: &[&str]| {
            ["supervisor", "--live-options", path.to_str().unwrap()]
                .iter()
                .chain(extra)
                .map(|s| s.into())
                .collect::<Vec<std::ffi::OsString>>()
        };
        let cli = try_parse(argv(&["--duration", "1"])).ok().unwrap();
        assert_eq!(cli.live, given);
        match try_parse(argv(&["--wait", "spin"])) {
            Err(Parsed::Input(e)) => assert_eq!(e.field, "--wait"),
            _ => panic!("a live flag beside --live-options is refused"),
        }
        std::fs::write(&path, r#"{"clock": "realtime"}"#).unwrap();
        match try_parse(argv(&[])) {
            Err(Parsed::Input(e)) => {
                assert!(e.field == "--live-options" && e.accepted.contains("missing field"), "{e}")
            }
            _ => panic!("a file missing a field is refused"),
        }
    }

    /// Realtime event-driven runs over iceoryx2 are on one CPU unless `--no-pin`; lockstep,
    /// spinning and Zenoh runs are not unless `--pin`; `--rt` places every run.
    #[test]
    fn the_one_cpu_placement_is_the_default_of_realtime_event_waits_over_iceoryx2() {
        use common::rt::Setup;
        let setup = |args: &[&str]| parse(&args.iter().map(|s| s.to_string()).collect::<Vec<_>>()).resolve();
        let placed = |args: &[&str]| setup(args).unwrap().0.rt_setup();
        assert_eq!(placed(&[]), Setup::Placement);
        assert_eq!(placed(&["--no-pin"]), Setup::Off);
        assert_eq!(placed(&["--clock", "lockstep"]), Setup::Off);
        assert_eq!(placed(&["--clock", "lockstep", "--pin"]), Setup::Placement);
        assert_eq!(placed(&["--wait", "spin"]), Setup::Off);
        assert_eq!(placed(&["--transport", "zenoh"]), Setup::Off);
        assert_eq!(placed(&["--rt"]), Setup::Full);
        assert_eq!(placed(&["--keep-awake"]), Setup::Placement, "the default placement takes --keep-awake");
        for refused in [&["--no-pin", "--pin"][..], &["--no-pin", "--rt"], &["--no-pin", "--keep-awake"]] {
            assert!(setup(refused).is_err(), "{refused:?}");
        }
    }

    proptest! {
        /// A child given these options as its `--live-options` file runs with exactly them.
        #[test]
        fn live_options_survive_the_command_line(
            lockstep in any::<bool>(),
            budget in 0.01f64..1.0,
            miss_limit in 1u32..1000,
            watchdog_ms in 1u64..100_000,
            spin in any::<bool>(),
            rt in any::<bool>(),
            pin in any::<bool>(),
            no_pin in any::<bool>(),
            keep_awake in any::<bool>(),
            hang in 1u64..100_000,
            max_force in 1.0f64..1e12,
            wake_spin_us in 0u64..1000,
            max_lag_ms in 1u64..10_000,
            run_id in proptest::option::of("[a-z][a-z0-9-]{0,12}"),
            histograms in proptest::option::of("[a-z]{1,8}"),
            progress in proptest::option::of(0.1f64..100.0),
            restart in any::<bool>(),
            zenoh in any::<bool>(),
            listen in proptest::option::of(0u16..),
            remote_controller in any::<bool>(),
        ) {
            let given = LiveArgs {
                clock: if lockstep { ClockMode::Lockstep } else { ClockMode::Realtime },
                budget,
                miss_limit,
                watchdog_ms,
                wait: if spin { WaitMode::Spin } else { WaitMode::Event },
                rt,
                pin,
                no_pin,
                keep_awake,
                run_id,
                hang_timeout_ms: hang,
                max_force,
                wake_spin_us,
                max_lag_ms,
                histograms: histograms.map(PathBuf::from),
                progress,
                restart: restart.then_some(Restart::Controller),
                transport: if zenoh { Transport::Zenoh } else { Transport::Iceoryx2 },
                listen: listen.map(|p| format!("tcp/127.0.0.1:{p}")),
                remote_controller,
            };
            let back: LiveArgs = serde_json::from_str(&serde_json::to_string(&given).unwrap()).unwrap();
            prop_assert_eq!(back, given);
        }
    }
}
