//! The supervisor's command line: `supervisor sim [flags]` runs the reference loop in
//! one process; `supervisor [flags]` runs the live loop. Both share the experiment flags.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use common::config::ConfigError;
use common::options::WaitMode;

use crate::run::args::{LiveArgs, RunArgs, SimArgs};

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

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The whole loop in one process: the reference the live processes reproduce.
    Sim(SimArgs),
    /// A grid of experiments run as `sim` on every core: one row per run to CSV and JSON
    Sweep(crate::sweep::SweepArgs),
    /// Changes a running loop from a tick on: gains, disturbance, adaptation
    Tune(crate::tune::TuneArgs),
    /// Re-runs a recorded run in this process from its trace and summary: identical,
    /// or the first tick and column that differ
    Replay(crate::review::replay::ReplayArgs),
    /// Runs side by side: recordings overlaid in one, one plot per quantity and axis
    Compare(crate::review::compare::CompareArgs),
    /// The docs' figures, drawn from runs in this process (parameter convergence)
    Figure(crate::review::figures::FigureArgs),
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
        /// What carries the ping-pong and wakes its ends
        #[arg(long, value_enum)]
        bus: crate::bench::pingpong::FloorBus,
        /// Over Zenoh: the leader's locator
        #[arg(long)]
        connect: Option<String>,
        /// Samples each subscriber holds (the leader's)
        #[arg(long)]
        hold: usize,
    },
    /// Third process of the ping-pong floor: reads every sample as the supervisor does.
    PingpongReader {
        #[arg(long)]
        run_id: String,
        /// Samples each subscriber holds (the leader's)
        #[arg(long)]
        hold: usize,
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

/// Parses the command line; a usage error becomes one line on stderr and exit code 2
/// (help and version print as usual).
pub fn parse() -> Cli {
    match try_parse(std::env::args_os()) {
        Ok(cli) => cli,
        Err(Parsed::Input(e)) => {
            eprintln!("error: {}", common::error::Error::from(e));
            std::process::exit(2);
        }
        Err(Parsed::Clap(e)) => common::command_line::exit_on(e, None),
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
    use crate::run::args::{LiveOnly, Restart};
    use common::options::{ClockMode, LiveOptions};
    use common::os::bus::Transport;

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
        let dir = crate::run::child::Scratch::new("cmm-live-options").unwrap();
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
        use common::options::Setup;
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
            tls in any::<bool>(),
            controller_name in proptest::option::of("[a-z][a-z0-9-]{0,12}"),
            insecure in any::<bool>(),
        ) {
            let file = |name: &str| tls.then(|| PathBuf::from(format!("/etc/cmm/{name}.pem")));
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
                links: common::os::bus::secure::LinkArgs {
                    tls: common::os::bus::secure::TlsArgs {
                        tls_ca: file("ca"),
                        tls_cert: file("run"),
                        tls_key: file("run.key"),
                    },
                    zenoh_config: file("zenoh.json5"),
                },
                controller_name,
                insecure,
            };
            let back: LiveArgs = serde_json::from_str(&serde_json::to_string(&given).unwrap()).unwrap();
            prop_assert_eq!(back, given);
        }
    }
}
