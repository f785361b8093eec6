//! `supervisor bench`: the latency benchmark of the adaptive loop, with its floor and
//! its baseline measured side by side in one invocation, on the same machine state.
//!
//! 1. Round trip (lockstep, `--ticks` ticks), per wait strategy: the full loop (real
//!    `plant` and `controller` processes and laws, sense → actuate as the plant sees
//!    it), the floor (bare iceoryx2 ping-pong with the same payloads and waits) and the
//!    baseline (the same loop over a Unix domain socket).
//! 2. Hard rate: the host-stall profile of a spinning thread, `cyclictest` at each rate,
//!    then realtime runs at each rate (event with `--no-pin`; event, on one CPU by
//!    default; event + `--rt`, with the wake spin and with the plain sleep; spin +
//!    `--rt`; event with `--record`, without and with `--rt`; and, unless the user chose
//!    a profile, event + `--no-pin`, event and event + `--rt` with the state-dependent
//!    `worst-case` profile, whose answer is on
//!    the critical path), so the plant's wake lateness and misses, and the disturbance
//!    answer against the control, can be read against the machine's own.

pub mod host;
pub mod netns;
pub mod pingpong;
pub mod sem_floor;
pub mod socket;

use std::io::Write;
use std::path::PathBuf;

use clap::Args;
use common::config::ExperimentArgs;
use common::error::Error;
use common::options::WaitMode;
use hdrhistogram::Histogram;
use serde::Serialize;

use common::summary::Summary;

/// `supervisor bench` flags.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// The law and plant to run (defaults: robust, D = 0, i.e. IV.A with the paper's gains)
    #[command(flatten)]
    pub experiment: ExperimentArgs,
    /// Round trips per configuration (lockstep part)
    #[arg(long, default_value_t = 100_000)]
    pub ticks: u64,
    /// Wait strategies to compare
    #[arg(long, value_enum, value_delimiter = ',', default_value = "event,spin")]
    pub waits: Vec<WaitMode>,
    /// Rates of the hard-rate part [Hz]
    #[arg(long, value_delimiter = ',', default_value = "1000,10000", allow_negative_numbers = true)]
    pub rates: Vec<f64>,
    /// Length of each realtime run, of cyclictest and of the stall profile [s]
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub seconds: f64,
    /// Only the round-trip part
    #[arg(long, conflicts_with = "host_only")]
    pub skip_hard_rate: bool,
    /// Only the host's floor: the stall profile and cyclictest at each rate, no loop
    /// (the reference of a soak: scripts/soak.sh)
    #[arg(long)]
    pub host_only: bool,
    /// Write the figures as JSON
    #[arg(long, value_name = "FILE.json")]
    pub json: Option<PathBuf>,
    /// Disturbance bound D of the hard-rate runs (the main job; the round trip measures
    /// both D = 0 and this) [N]
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub hard_rate_disturbance: f64,
    /// Write the socket baseline's trace (to compare with `sim`)
    #[arg(long, value_name = "FILE.csv")]
    pub socket_trace: Option<PathBuf>,
    /// Also run the loop over Zenoh across two network namespaces joined by a veth pair,
    /// the controller in its own, at each --rates rate (needs root and iproute2)
    #[arg(long, conflicts_with = "host_only")]
    pub netns: bool,
    /// With --netns: one-way delays added each direction by `supervisor relay` [ms]
    /// (0: no relay)
    #[arg(long, value_delimiter = ',', default_value = "0,0.1,0.25", allow_negative_numbers = true)]
    pub netns_delays_ms: Vec<f64>,
    /// Add hard-rate runs recording and streaming to a running viewer at this address
    /// (no value: the viewer's default), beside the same runs recording only
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = crate::review::viewer_link::DEFAULT_URL,
          value_parser = crate::review::viewer_link::parse_url)]
    pub viewer: Option<rerun::external::re_uri::ProxyUri>,
}

/// Percentiles of one configuration [µs].
#[derive(Debug, Clone, Serialize)]
pub struct Stats {
    /// Samples.
    pub count: u64,
    /// p50.
    pub p50_us: f64,
    /// p90.
    pub p90_us: f64,
    /// p99.
    pub p99_us: f64,
    /// p99.9.
    pub p999_us: f64,
    /// Max.
    pub max_us: f64,
}

impl Stats {
    fn of(h: &Histogram<u64>) -> Stats {
        Stats::of_row(&crate::histograms::row_of("", h))
    }

    /// From a histogram row of a supervisor summary.
    fn of_row(r: &crate::histograms::Row) -> Stats {
        let us = |ns: u64| ns as f64 / 1e3;
        Stats {
            count: r.count,
            p50_us: us(r.p50_ns),
            p90_us: us(r.p90_ns),
            p99_us: us(r.p99_ns),
            p999_us: us(r.p999_ns),
            max_us: us(r.max_ns),
        }
    }

    /// The histogram `name` of a live run's summary; a summary without it is an error.
    fn of_summary(s: &Summary, name: &str) -> Result<Stats, Error> {
        s.histogram(name)
            .map(Stats::of_row)
            .ok_or_else(|| Error::Internal(format!("a live run's summary has no histogram {name}")))
    }
}

/// Loop, floor and socket baseline with both ends on one CPU (event waits): no wake-up
/// crosses cores, so what is left is each mechanism's own cost, not the VM's IPI.
#[derive(Debug, Clone, Serialize)]
pub struct OneCpu {
    /// The CPU (the last allowed one, where `--pin` puts an event-driven loop).
    pub cpu: usize,
    /// The full loop with `--pin`.
    pub loop_iceoryx2: Stats,
    /// The bare ping-pong, leader and echo on the CPU (the loop's futex inboxes).
    pub floor_pingpong: Stats,
    /// The same ping-pong woken through iceoryx2 events instead.
    pub floor_pingpong_iceoryx2_event: Stats,
    /// The socket loop, leader and controller on the CPU.
    pub socket_loop: Stats,
    /// socket / loop at p50 (> 1: the loop is faster).
    pub socket_over_loop_p50: f64,
    /// ... at p99.
    pub socket_over_loop_p99: f64,
    /// loop / floor at p50.
    pub loop_over_floor_p50: f64,
}

/// The round-trip part for one wait strategy.
#[derive(Debug, Clone, Serialize)]
pub struct RoundTrip {
    /// Event waits: the same three on one CPU (`None` for spin: two spinners cannot
    /// share a CPU).
    pub one_cpu: Option<OneCpu>,
    /// Wait strategy.
    pub wait: WaitMode,
    /// Full loop over iceoryx2 (sense → actuate).
    pub loop_iceoryx2: Stats,
    /// Bare iceoryx2 ping-pong.
    pub floor_pingpong: Stats,
    /// The loop over a Unix domain socket.
    pub socket_loop: Stats,
    /// The same loop over Zenoh on loopback (`--transport zenoh`): TCP, three processes.
    pub loop_zenoh: Stats,
    /// Zenoh loop / socket loop at p50.
    pub zenoh_over_socket_p50: f64,
    /// ... at p99.
    pub zenoh_over_socket_p99: f64,
    /// The ping-pong floor woken through iceoryx2 events instead of the loop's futex
    /// inboxes (event waits only).
    pub floor_pingpong_iceoryx2_event: Option<Stats>,
    /// The ping-pong floor with a shared-memory semaphore as the event (event waits only).
    pub floor_pingpong_semaphore: Option<Stats>,
    /// Share of a core its leader used (the semaphore's timed wait polls).
    pub floor_pingpong_semaphore_cpu: Option<f64>,
    /// loop / floor at p50.
    pub loop_over_floor_p50: f64,
    /// loop / floor at p99.
    pub loop_over_floor_p99: f64,
    /// socket / loop at p50.
    pub socket_over_loop_p50: f64,
    /// socket / loop at p99.
    pub socket_over_loop_p99: f64,
    /// The full loop with `D > 0`: sense → control held.
    pub loop_with_disturbance: Stats,
    /// ... and sense → disturbance held (the injector's answer).
    pub disturbance_latency: Stats,
    /// disturbance latency / sense → actuate (both with `D > 0`) at p50.
    pub disturbance_over_control_p50: f64,
    /// ... at p99.
    pub disturbance_over_control_p99: f64,
}

/// One realtime run.
#[derive(Debug, Clone, Serialize)]
pub struct HardRateRun {
    /// Rate [Hz].
    pub rate: f64,
    /// Wait strategy.
    pub wait: WaitMode,
    /// `--rt` asked.
    pub rt: bool,
    /// On one CPU without `--rt` (the placement of `--rt` alone: the default of event
    /// waits; `false` there is `--no-pin`).
    pub pin: bool,
    /// `--keep-awake` asked (the loop's CPU kept from idling).
    pub keep_awake: bool,
    /// The disturbance profile (a state-dependent one is answered on the state, the
    /// others a tick ahead).
    pub profile: String,
    /// Recording on.
    pub record: bool,
    /// Streaming to a viewer too (`--viewer`).
    pub viewer: bool,
    /// The live view's summary (`recording.viewer`), if streaming.
    pub viewer_report: Option<common::summary::ViewerReport>,
    /// What `--rt` got (plant; controller).
    pub rt_granted: String,
    /// Ticks run.
    pub ticks: u64,
    /// Plant wake lateness.
    pub wake_lateness: Stats,
    /// Period jitter.
    pub period_jitter: Stats,
    /// Sense → actuate.
    pub sense_to_actuate: Stats,
    /// Sense → disturbance held.
    pub disturbance_latency: Stats,
    /// disturbance latency / sense → actuate at p50.
    pub disturbance_over_control_p50: f64,
    /// ... at p99.
    pub disturbance_over_control_p99: f64,
    /// Disturbance deadline misses.
    pub disturbance_misses: u64,
    /// Disturbance misses / ticks.
    pub disturbance_miss_rate: f64,
    /// CPU time of plant, controller, injector, supervisor [s] (the run's summary).
    pub cpu_seconds: common::summary::CpuSeconds,
    /// The plant's wake spin margin [µs] (0: plain sleep).
    pub wake_spin_us: u64,
    /// Control deadline misses.
    pub misses: u64,
    /// Misses / ticks.
    pub miss_rate: f64,
    /// Overruns (plant woke > 1 period late).
    pub overruns: u64,
    /// Overruns / ticks.
    pub overrun_rate: f64,
    /// Host stalls longer than the budget per tick, from the stall profile (what the
    /// machine alone would cost).
    pub host_stall_rate_over_budget: f64,
    /// cyclictest at the same rate and priority, if installed.
    pub cyclictest: Option<host::Cyclictest>,
}

/// The host's stalls against one rate's budget.
#[derive(Debug, Clone, Serialize)]
pub struct HostStallsAt {
    /// Rate [Hz].
    pub rate: f64,
    /// The budget, 0.8 of a period (the default `--budget`) [µs].
    pub budget_us: f64,
    /// Stalls longer than the budget per tick.
    pub per_tick: f64,
}

/// One hard-rate configuration.
#[derive(Debug, Clone, Copy)]
struct RunConfig {
    wait: WaitMode,
    rt: bool,
    pin: bool,
    keep_awake: bool,
    record: bool,
    viewer: bool,
    wake_spin_us: u64,
    /// Run the state-dependent `worst-case` profile instead of the experiment's.
    answered_on_the_state: bool,
}

/// Whether a hard-rate row leaves the placement to the kernel where the default would
/// place it (event-driven without `--rt`).
fn no_pin(wait: WaitMode, rt: bool, pin: bool) -> bool {
    wait == WaitMode::Event && !rt && !pin
}

/// The budget of the hard-rate runs at `rate` (the default `--budget`) [ns].
fn budget_ns(rate: f64) -> u64 {
    (common::options::DEFAULTS.budget * 1e9 / rate) as u64
}

/// The hard-rate part.
#[derive(Debug, Clone, Serialize)]
pub struct HardRate {
    /// The spinning thread's stall profile.
    pub stall_profile: host::StallProfile,
    /// Per rate: the stalls longer than the budget per tick (what the machine alone
    /// would cost a loop at that rate).
    pub host_stalls_over_budget: Vec<HostStallsAt>,
    /// Realtime runs.
    pub runs: Vec<HardRateRun>,
}

/// Where the figures were taken.
#[derive(Debug, Clone, Serialize)]
pub struct MachineInfo {
    /// CPUs available.
    pub cpus: usize,
    /// `uname -sr`.
    pub kernel: String,
    /// /proc/loadavg at the start.
    pub load_average: String,
}

/// Everything `supervisor bench` measures.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The machine.
    pub machine: MachineInfo,
    /// The experiment the loops ran.
    pub experiment: common::config::Experiment,
    /// Round trips per wait strategy.
    pub round_trip: Vec<RoundTrip>,
    /// Hard-rate figures (absent with `--skip-hard-rate`).
    pub hard_rate: Option<HardRate>,
    /// The loop over Zenoh across two network namespaces (`--netns`).
    pub netns: Option<Vec<netns::NetnsRun>>,
}

fn machine_info() -> MachineInfo {
    let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let kernel = std::process::Command::new("uname")
        .arg("-sr")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_default();
    let load_average = std::fs::read_to_string("/proc/loadavg").map(|s| s.trim().to_owned()).unwrap_or_default();
    MachineInfo { cpus, kernel, load_average }
}

/// Runs `supervisor <args>` (this executable) and returns its summary JSON; a run that
/// does not succeed is an error (the bench's runs are set up never to fault).
fn live_run(args: &[String]) -> Result<Summary, Error> {
    let run = crate::child_run::run(args)?;
    match run.summary {
        Some(summary) if run.status.success() => Ok(summary),
        _ => Err(Error::Internal(format!("supervisor {}: {}", args.join(" "), run.stderr))),
    }
}

/// The user's experiment flags for a child run: written as an experiment TOML file
/// (same keys as the flags), so every flag the bench was given reaches the live runs
/// exactly as it reaches the in-process floor and baseline.
fn experiment_flags(dir: &std::path::Path, args: &ExperimentArgs) -> Result<Vec<String>, Error> {
    let path = dir.join("experiment.toml");
    let text = toml::to_string(args).map_err(|e| Error::Internal(format!("experiment as TOML: {e}")))?;
    std::fs::write(&path, text).map_err(|e| Error::io(path.display().to_string(), e))?;
    Ok(vec!["--config".into(), path.display().to_string()])
}

pub(crate) fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 {
        a / b
    } else {
        f64::NAN
    }
}

/// An input error of a bench flag.
fn bad(field: &str, value: String, accepted: &str) -> Error {
    common::config::ConfigError { field: field.into(), value, accepted: accepted.into() }.into()
}

/// One line of the round-trip table.
fn round_trip_row(out: &mut impl Write, name: &str, s: &Stats) {
    let _ = writeln!(
        out,
        "{:<34} {:>8} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>9.1}",
        name, s.count, s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us
    );
}

/// The ping-pong floor of run `id` (its files removed after, whatever the outcome).
fn floor(id: &str, exp: &common::config::Experiment, wait: WaitMode, iceoryx2_event: bool) -> Result<Stats, Error> {
    let h = pingpong::lead(id, exp.ticks(), 1000.min(exp.ticks()), wait, iceoryx2_event);
    common::os::bus::remove_run_files(id);
    Ok(Stats::of(&h?))
}

/// Loop, floor and socket baseline on one CPU (event waits). The loop (`pinned_loop`:
/// the D = 0 loop's flags with `--pin`) places itself; the floor's and the baseline's
/// leaders are this thread, bound to the CPU while they run, and their peers inherit the
/// binding when they are spawned.
fn one_cpu_round_trip(exp: &common::config::Experiment, pinned_loop: &[String], w: &str) -> Result<OneCpu, Error> {
    let cpu = common::os::rt::event_loop_cpu();
    let loop_iceoryx2 = Stats::of_summary(&live_run(pinned_loop)?, "sense_to_actuate")?;
    let (floor_pingpong, floor_pingpong_iceoryx2_event, socket_loop) = {
        let _pin = common::os::rt::PinnedThread::to(cpu)
            .ok_or_else(|| Error::Internal(format!("cannot bind the bench to CPU {cpu}")))?;
        let id = format!("benchpp{}-{w}-pin", std::process::id());
        (
            floor(&id, exp, WaitMode::Event, false)?,
            floor(&id, exp, WaitMode::Event, true)?,
            Stats::of(&socket::run(exp, WaitMode::Event, |_| {})?),
        )
    };
    Ok(OneCpu {
        cpu,
        socket_over_loop_p50: ratio(socket_loop.p50_us, loop_iceoryx2.p50_us),
        socket_over_loop_p99: ratio(socket_loop.p99_us, loop_iceoryx2.p99_us),
        loop_over_floor_p50: ratio(loop_iceoryx2.p50_us, floor_pingpong.p50_us),
        loop_iceoryx2,
        floor_pingpong,
        floor_pingpong_iceoryx2_event,
        socket_loop,
    })
}

/// Runs the benchmark; prints the tables and writes the JSON.
pub fn run(args: &BenchArgs) -> Result<(), Error> {
    if args.ticks == 0 {
        return Err(bad("--ticks", "0".into(), "an integer ≥ 1"));
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        return Err(bad("--seconds", args.seconds.to_string(), "a finite number > 0"));
    }
    if let Some(r) = args.rates.iter().find(|r| !(r.is_finite() && **r > 0.0 && **r <= 1e6)) {
        return Err(bad("--rates", r.to_string(), "rates in (0, 1e6] Hz"));
    }
    if let Some(d) = args.netns_delays_ms.iter().find(|d| !(d.is_finite() && (0.0..=10_000.0).contains(*d))) {
        return Err(bad("--netns-delays-ms", d.to_string(), "delays in 0..=10000 [ms]"));
    }
    if let Some(p) = &args.json {
        common::config::check_writable("--json", p)?;
    }
    if let Some(p) = &args.socket_trace {
        common::config::check_writable("--socket-trace", p)?;
    }
    // Experiment files and recordings of the child runs; removed on every way out.
    let scratch = crate::child_run::Scratch::new("cmm-bench")?;
    let rate = args.experiment.rate.unwrap_or(1000.0);
    let exp = ExperimentArgs { duration: Some(args.ticks as f64 / rate), ..args.experiment.clone() }.resolve()?;
    let machine = machine_info();
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "bench: {} CPUs, {}, load {}", machine.cpus, machine.kernel, machine.load_average);
    if !args.host_only {
        let _ = writeln!(
            out,
            "loop: {}, {} ticks per configuration (lockstep)",
            crate::spelling::exp_line(&exp),
            exp.ticks()
        );
    }

    let mut round_trip = Vec::new();
    let waits: &[WaitMode] = if args.host_only { &[] } else { &args.waits };
    for &wait in waits {
        let w = crate::spelling::kebab(&wait);
        let mut base: Vec<String> = experiment_flags(&scratch.0, &args.experiment)?;
        base.extend(
            ["--clock", "lockstep", "--wait", &w, "--rate", &rate.to_string(), "--duration", &exp.duration.to_string()]
                .map(String::from),
        );
        // Every variant of the loop is the base with flags of its own (and a run id of
        // its own): over iceoryx2, over Zenoh on loopback, with D > 0, on one CPU.
        let variant = |extra: &[String]| -> Vec<String> { base.iter().chain(extra).cloned().collect() };
        let loop_args = variant(&["--run-id".into(), format!("bench{}-{w}", std::process::id())]);
        let summary = live_run(&loop_args)?;
        let loop_stats = Stats::of_summary(&summary, "sense_to_actuate")?;
        let zenoh_args = variant(&[
            "--transport".into(),
            "zenoh".into(),
            "--run-id".into(),
            format!("benchz{}-{w}", std::process::id()),
        ]);
        let loop_zenoh = Stats::of_summary(&live_run(&zenoh_args)?, "sense_to_actuate")?;
        // The same loop with the injector on the critical path.
        let d = if exp.disturbance > 0.0 { exp.disturbance } else { args.hard_rate_disturbance.max(1.0) };
        let with_d = live_run(&[&loop_args[..], &["--disturbance".into(), d.to_string()]].concat())?;
        let loop_with_disturbance = Stats::of_summary(&with_d, "sense_to_actuate")?;
        let disturbance_latency = Stats::of_summary(&with_d, "disturbance_latency")?;
        let floor_stats = floor(&format!("benchpp{}-{w}", std::process::id()), &exp, wait, false)?;
        let floor_pingpong_iceoryx2_event = if wait == WaitMode::Event {
            Some(floor(&format!("benchev{}", std::process::id()), &exp, wait, true)?)
        } else {
            None
        };
        let (floor_pingpong_semaphore, floor_pingpong_semaphore_cpu) = if wait == WaitMode::Event {
            let id = format!("benchsem{}", std::process::id());
            let r = sem_floor::lead(&id, exp.ticks(), 1000.min(exp.ticks()));
            common::os::bus::remove_run_files(&id);
            let (h, cpu) = r?;
            (Some(Stats::of(&h)), Some(cpu))
        } else {
            (None, None)
        };
        let mut trace = match (&args.socket_trace, wait) {
            (Some(p), WaitMode::Event) => Some(
                common::trace::TraceWriter::create(p, exp.controller).map_err(|e| Error::Internal(e.to_string()))?,
            ),
            _ => None,
        };
        let mut trace_err = None;
        let sock = socket::run(&exp, wait, |row| {
            if let Some(t) = trace.as_mut() {
                if let Err(e) = t.write(row) {
                    trace_err.get_or_insert(e);
                }
            }
        })?;
        if let Some(t) = trace.as_mut() {
            t.flush().map_err(|e| Error::Internal(e.to_string()))?;
        }
        if let Some(e) = trace_err {
            return Err(Error::Internal(format!("--socket-trace: {e}")));
        }
        let sock = Stats::of(&sock);
        let one_cpu = if wait == WaitMode::Event {
            let pinned = variant(&["--run-id".into(), format!("bench{}-{w}-pin", std::process::id()), "--pin".into()]);
            Some(one_cpu_round_trip(&exp, &pinned, w.as_str())?)
        } else {
            None
        };
        round_trip.push(RoundTrip {
            one_cpu,
            wait,
            loop_over_floor_p50: ratio(loop_stats.p50_us, floor_stats.p50_us),
            loop_over_floor_p99: ratio(loop_stats.p99_us, floor_stats.p99_us),
            socket_over_loop_p50: ratio(sock.p50_us, loop_stats.p50_us),
            socket_over_loop_p99: ratio(sock.p99_us, loop_stats.p99_us),
            zenoh_over_socket_p50: ratio(loop_zenoh.p50_us, sock.p50_us),
            zenoh_over_socket_p99: ratio(loop_zenoh.p99_us, sock.p99_us),
            loop_zenoh,
            loop_iceoryx2: loop_stats,
            floor_pingpong: floor_stats,
            floor_pingpong_iceoryx2_event,
            floor_pingpong_semaphore,
            floor_pingpong_semaphore_cpu,
            socket_loop: sock,
            disturbance_over_control_p50: ratio(disturbance_latency.p50_us, loop_with_disturbance.p50_us),
            disturbance_over_control_p99: ratio(disturbance_latency.p99_us, loop_with_disturbance.p99_us),
            loop_with_disturbance,
            disturbance_latency,
        });
    }
    if !round_trip.is_empty() {
        let _ = writeln!(out, "\nround trip, sense → actuate [µs]");
        let _ = writeln!(
            out,
            "{:<34} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9}",
            "configuration", "count", "p50", "p90", "p99", "p99.9", "max"
        );
    }
    for r in &round_trip {
        let w = crate::spelling::kebab(&r.wait);
        let sem = r.floor_pingpong_semaphore.clone();
        for (name, s) in [
            ("loop over iceoryx2", Some(&r.loop_iceoryx2)),
            ("floor: iceoryx2 ping-pong", Some(&r.floor_pingpong)),
            ("floor, iceoryx2 event", r.floor_pingpong_iceoryx2_event.as_ref()),
            ("floor, semaphore event", sem.as_ref()),
            ("baseline: loop over Unix socket", Some(&r.socket_loop)),
            ("loop over Zenoh, loopback TCP", Some(&r.loop_zenoh)),
            ("loop with D > 0", Some(&r.loop_with_disturbance)),
            ("  its disturbance latency", Some(&r.disturbance_latency)),
        ] {
            let Some(s) = s else { continue };
            round_trip_row(&mut out, &format!("{name} ({w})"), s);
        }
        let _ = writeln!(
            out,
            "  ratios ({w}): loop/floor p50 {:.2}, p99 {:.2}; socket/loop p50 {:.2}, p99 {:.2}; zenoh/socket p50 {:.2}, p99 {:.2}; disturbance/control p50 {:.2}, p99 {:.2}",
            r.loop_over_floor_p50,
            r.loop_over_floor_p99,
            r.socket_over_loop_p50,
            r.socket_over_loop_p99,
            r.zenoh_over_socket_p50,
            r.zenoh_over_socket_p99,
            r.disturbance_over_control_p50,
            r.disturbance_over_control_p99
        );
        if let Some(o) = &r.one_cpu {
            for (name, s) in [
                ("loop over iceoryx2, one CPU", &o.loop_iceoryx2),
                ("floor: ping-pong, one CPU", &o.floor_pingpong),
                ("floor, iceoryx2 event, one CPU", &o.floor_pingpong_iceoryx2_event),
                ("baseline: socket loop, one CPU", &o.socket_loop),
            ] {
                round_trip_row(&mut out, &format!("{name} ({w})"), s);
            }
            let _ = writeln!(
                out,
                "  ratios ({w}, all on CPU {}): loop/floor p50 {:.2}; socket/loop p50 {:.2}, p99 {:.2}",
                o.cpu, o.loop_over_floor_p50, o.socket_over_loop_p50, o.socket_over_loop_p99
            );
        }
        if let Some(cpu) = r.floor_pingpong_semaphore_cpu {
            let _ = writeln!(
                out,
                "  semaphore floor: its leader used {:.0} % of a core (the timed wait polls)",
                100.0 * cpu
            );
        }
    }

    let hard_rate = if args.skip_hard_rate { None } else { Some(hard_rate(args, &scratch.0, &mut out)?) };
    let netns = if args.netns { Some(netns_rows(args, &scratch.0, &mut out)?) } else { None };
    let report = Report { machine, experiment: exp, round_trip, hard_rate, netns };
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&report).expect("report serialises");
        std::fs::write(p, text + "\n").map_err(|e| Error::Internal(format!("--json {}: {e}", p.display())))?;
    }
    Ok(())
}

/// `--netns`: the Zenoh loop across two network namespaces at each rate and delay.
fn netns_rows(args: &BenchArgs, dir: &std::path::Path, out: &mut impl Write) -> Result<Vec<netns::NetnsRun>, Error> {
    let mut flags = experiment_flags(dir, &args.experiment)?;
    if args.experiment.disturbance.is_none() {
        flags.extend(["--disturbance".into(), args.hard_rate_disturbance.to_string()]);
    }
    flags.extend(["--hang-timeout-ms".into(), "10000".into()]);
    let rows = netns::run(&flags, &args.rates, args.seconds, &args.netns_delays_ms)?;
    let _ = writeln!(
        out,
        "
zenoh across two network namespaces (veth; the controller in its own), realtime, {} s per run [µs]",
        args.seconds
    );
    let _ = writeln!(
        out,
        "{:>6} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8}  fault",
        "rate", "delay ms", "s→a50", "s→a99", "s→aMax", "miss %", "dmiss %"
    );
    for r in &rows {
        // Every control past its budget: no sense → actuate was measured.
        let us = |v: f64| if r.sense_to_actuate.count > 0 { format!("{v:.1}") } else { "–".into() };
        let _ = writeln!(
            out,
            "{:>6} {:>9} {:>8} {:>8} {:>8} {:>8.3} {:>8.3}  {}",
            r.rate,
            r.delay_ms,
            us(r.sense_to_actuate.p50_us),
            us(r.sense_to_actuate.p99_us),
            us(r.sense_to_actuate.max_us),
            100.0 * r.miss_rate,
            100.0 * r.disturbance_miss_rate,
            r.fault.as_deref().unwrap_or("–")
        );
    }
    Ok(rows)
}

fn hard_rate(args: &BenchArgs, dir: &std::path::Path, out: &mut impl Write) -> Result<HardRate, Error> {
    let _ = writeln!(out, "\nhost: a spinning thread for {} s", args.seconds);
    let (stall_profile, stall_hist) = host::stall_profile(args.seconds);
    let sp = &stall_profile;
    let _ = writeln!(
        out,
        "  gaps ≥10 µs: {} (≥100 µs {}, ≥1 ms {}, ≥10 ms {}), not run {:.3} % of the time, longest {:.1} µs",
        sp.stalls,
        sp.stalls_over_100us,
        sp.stalls_over_1ms,
        sp.stalls_over_10ms,
        100.0 * sp.stalled_fraction,
        sp.max_gap_us
    );
    // cyclictest plain, at the loop's priority, and at that priority on the loop's CPU
    // kept awake as `--keep-awake` keeps it (so that row has its own floor).
    let loop_cpu = common::os::rt::event_loop_cpu();
    let mut cyclic: Vec<(f64, bool, bool, Option<host::Cyclictest>)> = Vec::new();
    for &rate in &args.rates {
        for (rt, awake) in [(false, false), (true, false), (true, true)] {
            let kept = if awake { host::keep_awake_on(loop_cpu) } else { None };
            if awake && kept.is_none() {
                continue;
            }
            let on_cpu = kept.as_ref().map(|_| loop_cpu);
            let c = match host::cyclictest(rate, args.seconds, rt, budget_ns(rate) / 1000, on_cpu) {
                None => None,
                Some(Ok(c)) => Some(c),
                Some(Err(e)) => {
                    let _ = writeln!(out, "  cyclictest failed: {e}");
                    None
                }
            };
            drop(kept);
            cyclic.push((rate, rt, awake, c));
        }
    }
    let cyclic_at = |rate: f64, rt: bool, awake: bool| {
        cyclic.iter().find(|c| c.0 == rate && c.1 == rt && c.2 == awake).and_then(|c| c.3.as_ref())
    };
    let host_stalls_over_budget: Vec<HostStallsAt> = args
        .rates
        .iter()
        .map(|&rate| HostStallsAt {
            rate,
            budget_us: budget_ns(rate) as f64 / 1e3,
            per_tick: sp.rate_over(&stall_hist, budget_ns(rate)) / rate,
        })
        .collect();
    for h in &host_stalls_over_budget {
        let cyc: String = [(false, false, "plain"), (true, false, "--rt"), (true, true, "--rt, CPU kept awake")]
            .iter()
            .filter_map(|&(rt, awake, name)| {
                let c = cyclic_at(h.rate, rt, awake)?;
                Some(format!(
                    "; cyclictest {name} p50/p99/max {:.0}/{:.0}/{:.0} µs, later than the budget {:.4} %",
                    c.p50_us,
                    c.p99_us,
                    c.max_us,
                    100.0 * c.late_over_budget_per_tick
                ))
            })
            .collect();
        let _ = writeln!(
            out,
            "  at {} Hz: stalls > budget ({:.0} µs) {:.4} % of ticks{}",
            h.rate,
            h.budget_us,
            100.0 * h.per_tick,
            cyc
        );
    }
    let mut runs = Vec::new();
    if args.host_only {
        return Ok(HardRate { stall_profile, host_stalls_over_budget, runs });
    }
    // The plant's default wake margin, and once the plain sleep, so the table shows
    // what the spin buys and costs; recording, and (with --viewer) streaming too.
    let default_spin = common::options::LiveOptions::default().wake_spin_us;
    // Every row runs the flags' defaults except where it says otherwise: event-driven
    // without --rt is on one CPU (`LiveOptions::pins_by_default`), and the `--no-pin`
    // rows show what that placement buys.
    let config = |wait, rt, record, viewer, wake_spin_us| RunConfig {
        wait,
        rt,
        pin: wait == WaitMode::Event && !rt,
        keep_awake: false,
        record,
        viewer,
        wake_spin_us,
        answered_on_the_state: false,
    };
    let unplaced = |c: RunConfig| RunConfig { pin: false, ..c };
    let awake = |c: RunConfig| RunConfig { keep_awake: true, ..c };
    let on_the_state = |c: RunConfig| RunConfig { answered_on_the_state: true, ..c };
    let mut configs = vec![
        unplaced(config(WaitMode::Event, false, false, false, default_spin)),
        config(WaitMode::Event, false, false, false, default_spin),
        config(WaitMode::Event, true, false, false, default_spin),
        awake(config(WaitMode::Event, true, false, false, default_spin)),
        config(WaitMode::Event, true, false, false, 0),
        config(WaitMode::Spin, true, false, false, default_spin),
        config(WaitMode::Event, false, true, false, default_spin),
        config(WaitMode::Event, true, true, false, default_spin),
    ];
    // The default profile is answered a tick ahead (its latency is 0); a state-dependent
    // one shows the injector's answer against the controller's, unless the user chose
    // the profile (then every row runs it).
    if args.experiment.profile.is_none() {
        configs.push(on_the_state(unplaced(config(WaitMode::Event, false, false, false, default_spin))));
        configs.push(on_the_state(config(WaitMode::Event, false, false, false, default_spin)));
        configs.push(on_the_state(config(WaitMode::Event, true, false, false, default_spin)));
    }
    if args.viewer.is_some() {
        configs.push(config(WaitMode::Event, false, true, true, default_spin));
        configs.push(config(WaitMode::Event, true, true, true, default_spin));
    }
    let rrd_dir = dir.join("rrd");
    for &rate in &args.rates {
        for &RunConfig { wait, rt, pin, keep_awake, record, viewer, wake_spin_us, answered_on_the_state } in &configs {
            let w = crate::spelling::kebab(&wait);
            let mut experiment = args.experiment.clone();
            if answered_on_the_state {
                experiment.profile = Some(common::disturbance::Profile::WorstCase);
            }
            let mut a: Vec<String> = experiment_flags(dir, &experiment)?;
            if args.experiment.disturbance.is_none() {
                a.extend(["--disturbance".into(), args.hard_rate_disturbance.to_string()]);
            }
            a.extend(["--wake-spin-us".into(), wake_spin_us.to_string()]);
            a.extend(
                ["--rate", &rate.to_string(), "--duration", &args.seconds.to_string(), "--wait", &w].map(String::from),
            );
            a.extend(["--run-id".into(), format!("benchrt{}", std::process::id())]);
            // A run where the host stalls must not end as "hung": the figures are the point.
            a.extend(["--miss-limit".into(), u32::MAX.to_string(), "--hang-timeout-ms".into(), "10000".into()]);
            if rt {
                a.push("--rt".into());
            }
            if no_pin(wait, rt, pin) {
                a.push("--no-pin".into());
            }
            if keep_awake {
                a.push("--keep-awake".into());
            }
            if record {
                std::fs::create_dir_all(&rrd_dir).map_err(|e| Error::Internal(e.to_string()))?;
                a.extend(["--record".into(), rrd_dir.join("run.rrd").display().to_string()]);
            }
            if let (true, Some(url)) = (viewer, &args.viewer) {
                a.extend(["--viewer".into(), url.to_string()]);
            }
            let s = live_run(&a)?;
            let ticks = s.tracking.ticks;
            let (misses, disturbance_misses, overruns) = (s.misses.control, s.misses.disturbance, s.misses.overruns);
            let sense_to_actuate = Stats::of_summary(&s, "sense_to_actuate")?;
            let disturbance_latency = Stats::of_summary(&s, "disturbance_latency")?;
            let granted = s
                .rt_granted
                .as_ref()
                .ok_or_else(|| Error::Internal("a live run's summary has no rt_granted".into()))?;
            runs.push(HardRateRun {
                rate,
                wait,
                rt,
                pin,
                keep_awake,
                profile: crate::spelling::kebab(&s.experiment.profile),
                record,
                viewer,
                viewer_report: s.recording.as_ref().and_then(|r| r.viewer.clone()),
                rt_granted: format!("plant {}; controller {}", granted.plant, granted.controller),
                ticks,
                wake_lateness: Stats::of_summary(&s, "wake_lateness")?,
                period_jitter: Stats::of_summary(&s, "period_jitter")?,
                disturbance_over_control_p50: ratio(disturbance_latency.p50_us, sense_to_actuate.p50_us),
                disturbance_over_control_p99: ratio(disturbance_latency.p99_us, sense_to_actuate.p99_us),
                sense_to_actuate,
                disturbance_latency,
                disturbance_misses,
                disturbance_miss_rate: ratio(disturbance_misses as f64, ticks as f64),
                cpu_seconds: s.cpu_seconds.unwrap_or_default(),
                wake_spin_us,
                misses,
                miss_rate: ratio(misses as f64, ticks as f64),
                overruns,
                overrun_rate: ratio(overruns as f64, ticks as f64),
                host_stall_rate_over_budget: sp.rate_over(&stall_hist, budget_ns(rate)) / rate,
                cyclictest: cyclic_at(rate, rt, keep_awake).cloned(),
            });
        }
    }
    let _ = writeln!(out, "\nhard rate, {} s per run [µs]; cyclictest at the same rate and priority", args.seconds);
    let _ = writeln!(
        out,
        "{:>6} {:<26} {:>7} {:>7} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8} {:>9} {:>9} {:>10} {:>11}",
        "rate",
        "config",
        "wake50",
        "wake99",
        "wakeMax",
        "s→a50",
        "s→a99",
        "d50",
        "d99",
        "miss %",
        "dmiss %",
        "overrun %",
        "stall>bud %",
        "cyc>bud %",
        "cyclic50/99",
        "cpu p/c/i/s %"
    );
    for r in &runs {
        let cfg = format!(
            "{}{}{}{}{}{}{}{}",
            crate::spelling::kebab(&r.wait),
            if r.rt { " --rt" } else { "" },
            if no_pin(r.wait, r.rt, r.pin) { " --no-pin" } else { "" },
            if r.keep_awake { " --keep-awake" } else { "" },
            if r.record { " --record" } else { "" },
            if r.viewer { " --viewer" } else { "" },
            if r.wake_spin_us == 0 { " spin 0" } else { "" },
            if r.profile == "smooth" { "".to_string() } else { format!(" {}", r.profile) }
        );
        let cyc =
            r.cyclictest.as_ref().map(|c| format!("{:.0}/{:.0}", c.p50_us, c.p99_us)).unwrap_or_else(|| "n/a".into());
        let cyc_late = r
            .cyclictest
            .as_ref()
            .map(|c| format!("{:.3}", 100.0 * c.late_over_budget_per_tick))
            .unwrap_or_else(|| "n/a".into());
        let secs = r.ticks as f64 / r.rate;
        let pct = |v: Option<f64>| v.map(|c| format!("{:.0}", 100.0 * c / secs)).unwrap_or("-".into());
        let c = &r.cpu_seconds;
        let cpu = format!("{}/{}/{}/{}", pct(c.plant), pct(c.controller), pct(c.injector), pct(c.supervisor));
        let _ = writeln!(
            out,
            "{:>6} {:<26} {:>7.1} {:>7.1} {:>8.1} {:>7.1} {:>7.1} {:>7.1} {:>7.1} {:>7.3} {:>8.3} {:>8.3} {:>9.3} {:>9} {:>10} {:>11}",
            r.rate,
            cfg,
            r.wake_lateness.p50_us,
            r.wake_lateness.p99_us,
            r.wake_lateness.max_us,
            r.sense_to_actuate.p50_us,
            r.sense_to_actuate.p99_us,
            r.disturbance_latency.p50_us,
            r.disturbance_latency.p99_us,
            100.0 * r.miss_rate,
            100.0 * r.disturbance_miss_rate,
            100.0 * r.overrun_rate,
            100.0 * r.host_stall_rate_over_budget,
            cyc_late,
            cyc,
            cpu
        );
    }
    for r in runs.iter().filter(|r| r.rt).take(1) {
        let _ = writeln!(out, "  --rt granted: {}", r.rt_granted);
    }
    for r in runs.iter().filter(|r| r.viewer) {
        let rt = if r.rt { " --rt" } else { "" };
        let _ = match &r.viewer_report {
            Some(v) => writeln!(
                out,
                "  --viewer at {} Hz{rt}: {}, {} rerun messages sent, {} of {} batches lost while the viewer was behind",
                r.rate, v.state, v.forwarded, v.behind, v.offered
            ),
            None => writeln!(out, "  --viewer at {} Hz{rt}: the run's summary has no live view", r.rate),
        };
    }
    Ok(HardRate { stall_profile, host_stalls_over_budget, runs })
}
