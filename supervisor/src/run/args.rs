//! The flags of a run: the experiment and its outputs (`RunArgs`, for `sim` and live
//! runs) and the live loop's own options (`LiveArgs`, also a child run's
//! `--live-options` file).

use std::path::PathBuf;

use clap::{Args, Parser};
use common::config::{check_writable, ConfigError, Experiment, ExperimentArgs};
use common::options::{ClockMode, LiveOptions, WaitMode, DEFAULTS};
use common::os::bus::net::{self, Scheme};
use common::os::bus::secure::{self, Identities, LinkArgs, LinkFiles};
use common::os::bus::Transport;

/// Options of the live loop (not of `sim`). Serialised whole for a child run
/// (`--live-options`): every field is required, none is read with a default.
#[derive(Debug, Clone, PartialEq, Args, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveArgs {
    /// Plant clock: absolute deadlines, or lockstep (deterministic, the throughput test)
    #[arg(long, value_enum, default_value_t = DEFAULTS.clock)]
    pub clock: ClockMode,
    /// Share of the period the plant waits for Control_k after publishing State_k
    #[arg(long, default_value_t = DEFAULTS.budget, allow_negative_numbers = true)]
    pub budget: f64,
    /// Consecutive deadline misses that put the plant in its safe state (force zero)
    #[arg(long, default_value_t = DEFAULTS.miss_limit)]
    pub miss_limit: u32,
    /// Lockstep: how long the plant waits for an input before the run fails [ms]
    #[arg(long, default_value_t = DEFAULTS.watchdog_ms)]
    pub watchdog_ms: u64,
    /// How controller and plant wait for samples (spin needs a core each)
    #[arg(long, value_enum, default_value_t = DEFAULTS.wait)]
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
    #[arg(long, default_value_t = DEFAULTS.max_force, allow_negative_numbers = true)]
    pub max_force: f64,
    /// Realtime with --rt: the plant sleeps to this long (at most a third of the period)
    /// before each deadline, then spins to it, so it wakes on time (0: plain sleep;
    /// costs up to this much CPU per period) [µs]
    #[arg(long, default_value_t = DEFAULTS.wake_spin_us)]
    pub wake_spin_us: u64,
    /// Realtime: a plant more than this far behind its schedule stops the run: the
    /// rate cannot be kept on this machine [ms]
    #[arg(long, default_value_t = DEFAULTS.max_lag_ms)]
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
    #[arg(long, value_enum, default_value_t = DEFAULTS.transport)]
    pub transport: Transport,
    /// With --transport zenoh: the address the run listens on, tcp/IP:PORT; the plant
    /// listens on PORT+1 of that IP (PORT 0: two free ports) [default: tcp/127.0.0.1:0]
    #[arg(long, value_name = "LOCATOR")]
    pub listen: Option<String>,
    /// With --transport zenoh: start no controller; wait for one started on another
    /// host with `controller --transport zenoh --connect LOCATOR --run-id ID`
    #[arg(long)]
    pub remote_controller: bool,
    /// Secure links (mutual TLS) and a Zenoh configuration
    #[command(flatten)]
    pub links: LinkArgs,
    /// With --remote-controller and TLS: the common name the controller's certificate
    /// must carry; a peer of any other name is refused [default: cmm-controller]
    #[arg(long, value_name = "NAME")]
    pub controller_name: Option<String>,
    /// With --transport zenoh: listen without TLS on an address other hosts reach;
    /// anyone who reaches it may then join the run and publish controls
    #[arg(long)]
    pub insecure: bool,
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
pub(crate) struct LiveOnly {
    #[command(flatten)]
    pub(crate) live: LiveArgs,
}

impl Default for LiveArgs {
    /// What a run without live flags gets.
    fn default() -> LiveArgs {
        LiveOnly::parse_from(std::iter::empty::<String>()).live
    }
}

/// Where a Zenoh run listens without `--listen` (port 0: two free ports).
pub const DEFAULT_LISTEN: std::net::SocketAddr =
    std::net::SocketAddr::V4(std::net::SocketAddrV4::new(std::net::Ipv4Addr::LOCALHOST, 0));

impl LiveArgs {
    /// The run's links: where it listens, its files and who may take part (`None`: no
    /// TLS), all checked before anything starts. Without TLS the run listens only on
    /// loopback unless `--insecure` says otherwise (and then says so on stderr).
    pub fn security(
        &self,
    ) -> Result<(Scheme, Option<std::net::SocketAddr>, LinkFiles, Option<Identities>), ConfigError> {
        let bad = |field: &str, value: &str, accepted: &str| common::config::ConfigError {
            field: field.into(),
            value: value.into(),
            accepted: accepted.into(),
        };
        if self.transport != Transport::Zenoh {
            let only_zenoh = "only with --transport zenoh";
            let given = [
                ("--listen", self.listen.is_some()),
                ("--remote-controller", self.remote_controller),
                ("--tls-ca", self.links.tls.any()),
                ("--zenoh-config", self.links.zenoh_config.is_some()),
                ("--controller-name", self.controller_name.is_some()),
                ("--insecure", self.insecure),
            ];
            return match given.iter().find(|(_, g)| *g) {
                Some((flag, _)) => Err(bad(flag, "set", only_zenoh)),
                None => Ok((Scheme::Tcp, None, LinkFiles::default(), None)),
            };
        }
        let files = self.links.resolve()?;
        let listen = match &self.listen {
            Some(l) => Some(net::parse_any_locator("--listen", l)?),
            None => None,
        };
        if let Some((_, addr)) = listen.filter(|(_, a)| a.ip().is_unspecified()) {
            // The plant's address is derived from it and handed to the controller.
            let accepted = "an address of this host the other hosts reach (not 0.0.0.0 or ::)";
            return Err(bad("--listen", &net::locator(Scheme::Tcp, addr), accepted));
        }
        let Some(tls) = &files.tls else {
            if let Some((Scheme::Tls, addr)) = listen {
                let accepted = "tcp/IP:PORT, or tls/ with --tls-ca, --tls-cert and --tls-key";
                return Err(bad("--listen", &net::locator(Scheme::Tls, addr), accepted));
            }
            if let Some(name) = &self.controller_name {
                return Err(bad("--controller-name", name, "only with TLS (--tls-ca, --tls-cert, --tls-key)"));
            }
            if let Some((_, addr)) = listen.filter(|(_, a)| !a.ip().is_loopback()) {
                if !self.insecure {
                    let accepted = "a loopback address; another host's controller needs TLS \
                                    (--tls-ca, --tls-cert, --tls-key), or --insecure to let anyone who reaches it join";
                    return Err(bad("--listen", &net::locator(Scheme::Tcp, addr), accepted));
                }
            }
            return Ok((Scheme::Tcp, listen.map(|(_, a)| a), files, None));
        };
        if self.insecure {
            return Err(bad("--insecure", "set", "not with TLS (--tls-cert): the links are secure"));
        }
        let ip = listen.map_or(DEFAULT_LISTEN, |(_, a)| a).ip();
        secure::check_use(&tls.cert, secure::CertUse::Serves(ip))?;
        let run = secure::common_name("--tls-cert", &tls.cert)?;
        let controller = match (self.remote_controller, &self.controller_name) {
            (true, name) => {
                let name = name.clone().unwrap_or_else(|| secure::DEFAULT_CONTROLLER_NAME.to_owned());
                if name == run || name.is_empty() {
                    let accepted = "the name of the controller's own certificate (not empty, not the run's)";
                    return Err(bad("--controller-name", &name, accepted));
                }
                Some(name)
            }
            (false, Some(name)) => {
                return Err(bad("--controller-name", name, "only with --remote-controller"));
            }
            (false, None) => None,
        };
        Ok((Scheme::Tls, listen.map(|(_, a)| a), files, Some(Identities { run, controller })))
    }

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
    pub(crate) fn given_on_the_command_line(matches: &clap::ArgMatches) -> Option<String> {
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
        let cpus = common::os::rt::allowed_cpus().len();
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
        live.validate(common::os::rt::configured_cpus())?;
        if let Some(p) = self.progress {
            if !(p.is_finite() && (0.1..=86_400.0).contains(&p)) {
                return Err(bad("--progress", p.to_string(), "seconds in 0.1..=86400"));
            }
        }
        if common::options::user_ms_to_ns(self.hang_timeout_ms).is_none() {
            return Err(bad("--hang-timeout-ms", self.hang_timeout_ms.to_string(), common::options::MS_ACCEPTED));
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
        self.security()?;
        if self.remote_controller && self.restart.is_some() {
            return Err(bad(
                "--restart",
                "controller".into(),
                "no --restart with --remote-controller (the supervisor does not start it)",
            ));
        }
        let run_id = self.run_id.clone().unwrap_or_else(|| format!("cmm{}", std::process::id()));
        common::os::bus::validate_run_id(&run_id)?;
        Ok((live, run_id))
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
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = crate::review::viewer_link::DEFAULT_URL,
          value_parser = crate::review::viewer_link::parse_url)]
    pub viewer: Option<re_sdk::external::re_uri::ProxyUri>,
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
    #[arg(long, default_value_t = DEFAULTS.miss_limit)]
    pub miss_limit: u32,
    /// Control forces beyond this (or non-finite) are rejected and count as misses, as
    /// in the live plant [N]
    #[arg(long, default_value_t = DEFAULTS.max_force, allow_negative_numbers = true)]
    pub max_force: f64,
    /// Changes from a tick on, as `supervisor tune` makes them in a live run: a TOML
    /// file of `[[change]]` tables (`at_tick` or `at_time`, and any of kd, gamma,
    /// lambda, phi, k, sigma, disturbance, profile, adaptation)
    #[arg(long, value_name = "FILE.toml")]
    pub schedule: Option<std::path::PathBuf>,
}

impl SimArgs {
    /// The `--schedule` changes, validated in order over `exp`.
    pub fn schedule(&self, exp: &common::config::Experiment) -> Result<Vec<common::tuning::Applied>, ConfigError> {
        match &self.schedule {
            None => Ok(Vec::new()),
            Some(path) => common::tuning::Schedule::read(path)?.resolve(exp),
        }
    }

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
