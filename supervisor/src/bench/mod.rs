//! `supervisor bench`: the latency benchmark of the adaptive loop, with its floor and
//! its baseline measured side by side in one invocation, on the same machine state:
//! the round trip per wait strategy (`round_trip`), the hard-rate part against the
//! host's own floor (`hard_rate`), and with `--netns` the loop over Zenoh across two
//! network namespaces (`netns`).

pub mod core_probe;
pub mod hard_rate;
pub mod host;
pub mod loop_hops;
pub mod netns;
pub mod pictures;
pub mod pingpong;
pub mod round_trip;
pub mod rounds;
pub mod sem_floor;
pub mod socket;
pub mod zenoh_hops;

use std::io::Write;
use std::path::PathBuf;

use clap::Args;
use common::config::ExperimentArgs;
use common::error::Error;
use common::options::WaitMode;
use hdrhistogram::Histogram;
use serde::Serialize;

use common::summary::Summary;

use crate::run::child::ChildRun;

/// `supervisor bench` flags.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// The law and plant to run (defaults: robust, D = 0, i.e. IV.A with the paper's gains)
    #[command(flatten)]
    pub experiment: ExperimentArgs,
    /// Round trips per configuration (lockstep part), split evenly over the rounds
    #[arg(long, default_value_t = 100_000)]
    pub ticks: u64,
    /// Alternating rounds of the lockstep part: each configuration runs once per round,
    /// and each ratio is the median of its per-round ratios
    #[arg(long, default_value_t = 5)]
    pub rounds: usize,
    /// Write the latency percentile plots here (PNG and SVG per comparison)
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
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
    /// The floor's reader subscribes before the two ends instead of after them, as the
    /// supervisor did before it subscribed last (what that order costs: BENCHMARKS.md)
    #[arg(long)]
    pub floor_reader_first: bool,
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
    pub viewer: Option<re_sdk::external::re_uri::ProxyUri>,
    /// With all three: the round trip also runs the Zenoh loop over mutual TLS beside
    /// plain Zenoh (a certificate valid for 127.0.0.1: scripts/make-certs.sh)
    #[command(flatten)]
    pub tls: common::os::bus::secure::TlsArgs,
}

/// Percentiles of one configuration [µs].
#[derive(Debug, Clone, Serialize)]
pub struct Stats {
    /// Samples.
    pub count: u64,
    /// Min.
    pub min_us: f64,
    /// p50.
    pub p50_us: f64,
    /// p90.
    pub p90_us: f64,
    /// p99.
    pub p99_us: f64,
    /// p99.9.
    pub p999_us: f64,
    /// p99.99.
    pub p9999_us: f64,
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
            min_us: us(r.min_ns),
            p50_us: us(r.p50_ns),
            p90_us: us(r.p90_ns),
            p99_us: us(r.p99_ns),
            p999_us: us(r.p999_ns),
            p9999_us: us(r.p9999_ns),
            max_us: us(r.max_ns),
        }
    }

    /// The percentile curve these figures give: `(1/(1 − p), µs)` at p = 0, 50, 90, 99,
    /// 99.9, 99.99 % (those the count resolves) and the max at the count.
    pub fn curve(&self) -> Vec<(f64, f64)> {
        let at = [(1.0, self.min_us), (2.0, self.p50_us), (10.0, self.p90_us), (100.0, self.p99_us)];
        let tail = [(1e3, self.p999_us), (1e4, self.p9999_us)];
        let n = self.count as f64;
        let mut points: Vec<(f64, f64)> = at.into_iter().chain(tail).filter(|(x, _)| *x < n).collect();
        points.push((n.max(1.0), self.max_us));
        points
    }

    /// The histogram `name` of a live run's summary; a summary without it is an error.
    fn of_summary(s: &Summary, name: &str) -> Result<Stats, Error> {
        s.histogram(name)
            .map(Stats::of_row)
            .ok_or_else(|| Error::Internal(format!("a live run's summary has no histogram {name}")))
    }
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
    /// The experiment the loops ran, its duration `--ticks` long (each round of the
    /// round trip runs `ticks_per_round` ticks of it).
    pub experiment: common::config::Experiment,
    /// Round trips per wait strategy.
    pub round_trip: Vec<round_trip::RoundTrip>,
    /// Hard-rate figures (absent with `--skip-hard-rate`).
    pub hard_rate: Option<hard_rate::HardRate>,
    /// The loop over Zenoh across two network namespaces (`--netns`).
    pub netns: Option<Vec<netns::NetnsRun>>,
}

/// An empty latency histogram [ns]: 1 ns to 60 s, 3 significant digits.
fn histogram() -> Histogram<u64> {
    Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).expect("bounds")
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

/// Runs `run` (this executable as a child) and returns its summary; a run that does not
/// succeed is an error (the bench's runs are set up never to fault).
fn live_run(run: &ChildRun) -> Result<Summary, Error> {
    let done = run.run()?;
    let id = run.live.run_id.as_deref().unwrap_or("(no id)");
    match done.summary {
        Some(summary) if done.status.success() => Ok(summary),
        None if done.status.success() => {
            Err(Error::Internal(format!("its supervisor run {id} wrote no summary: {}", done.stderr)))
        }
        _ => {
            let code = done.status.code();
            let what = code.and_then(common::exit::Exit::from_code).map_or(String::new(), |e| format!(" ({e:?})"));
            let status = code.map_or_else(|| done.status.to_string(), |c| format!("exit {c}{what}"));
            Err(Error::Internal(format!("its supervisor run {id} ended with {status}: {}", done.stderr)))
        }
    }
}

/// `e` saying which of the bench's runs it ended (input errors keep their one line and
/// their exit code; every other error is internal, and stays so).
fn in_run(e: Error, which: impl FnOnce() -> String) -> Error {
    match e {
        Error::Input(_) | Error::BuildMismatch { .. } => e,
        other => Error::Internal(format!("{}: {other}", which())),
    }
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

impl BenchArgs {
    /// When the floor's reader subscribes (`--floor-reader-first`).
    fn reader_order(&self) -> pingpong::ReaderOrder {
        if self.floor_reader_first {
            pingpong::ReaderOrder::First
        } else {
            pingpong::ReaderOrder::Last
        }
    }

    /// Every flag checked before anything runs.
    fn validate(&self) -> Result<(), Error> {
        if self.ticks == 0 {
            return Err(bad("--ticks", "0".into(), "an integer ≥ 1"));
        }
        if !(1..=1000).contains(&self.rounds) {
            return Err(bad("--rounds", self.rounds.to_string(), "an integer in 1..=1000"));
        }
        if self.ticks < self.rounds as u64 {
            return Err(bad("--ticks", self.ticks.to_string(), "at least one tick per round (--rounds)"));
        }
        if let Some(p) = &self.plots {
            if p.exists() && !p.is_dir() {
                return Err(bad("--plots", p.display().to_string(), "a directory (created if missing)"));
            }
            // Before the bench's minutes: a directory that cannot be written, or created.
            let probe = if p.is_dir() { p.join("round-trip-event.png") } else { p.clone() };
            common::config::check_writable("--plots", &probe)?;
        }
        if !(self.seconds.is_finite() && self.seconds > 0.0) {
            return Err(bad("--seconds", self.seconds.to_string(), "a finite number > 0"));
        }
        if let Some(r) = self.rates.iter().find(|r| !(r.is_finite() && **r > 0.0 && **r <= 1e6)) {
            return Err(bad("--rates", r.to_string(), "rates in (0, 1e6] Hz"));
        }
        if let Some(d) = self.netns_delays_ms.iter().find(|d| !(d.is_finite() && (0.0..=10_000.0).contains(*d))) {
            return Err(bad("--netns-delays-ms", d.to_string(), "delays in 0..=10000 [ms]"));
        }
        if let Some(p) = &self.json {
            common::config::check_writable("--json", p)?;
        }
        if let Some(tls) = self.tls.resolve()? {
            // The TLS row's run listens where a run does by default.
            let serves = common::os::bus::secure::CertUse::Serves(crate::run::args::DEFAULT_LISTEN.ip());
            common::os::bus::secure::check_use(&tls.cert, serves)?;
        }
        if let Some(p) = &self.socket_trace {
            common::config::check_writable("--socket-trace", p)?;
        }
        Ok(())
    }
}

/// Runs the benchmark; prints the tables and writes the JSON.
pub fn run(args: &BenchArgs) -> Result<(), Error> {
    args.validate()?;
    // Experiment files and recordings of the child runs; removed on every way out.
    let scratch = crate::run::child::Scratch::new("cmm-bench")?;
    let rate = args.experiment.rate.unwrap_or(1000.0);
    let exp = ExperimentArgs { duration: Some(args.ticks as f64 / rate), ..args.experiment.clone() }.resolve()?;
    let machine = machine_info();
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "bench: {} CPUs, {}, load {}", machine.cpus, machine.kernel, machine.load_average);
    let waits: &[WaitMode] = if args.host_only { &[] } else { &args.waits };
    if !waits.is_empty() {
        let line = crate::spelling::exp_line(&exp);
        let per_round = (exp.ticks() / args.rounds as u64).max(1);
        let _ = writeln!(out, "loop: {line}; lockstep, {} rounds of {per_round} ticks per configuration", args.rounds);
    }
    let round_trip = waits.iter().map(|&w| round_trip::measure(args, &exp, w)).collect::<Result<Vec<_>, _>>()?;
    round_trip::print(&mut out, &round_trip);
    let hard_rate = if args.skip_hard_rate { None } else { Some(hard_rate::measure(args, &scratch.0, &mut out)?) };
    let netns = if args.netns { Some(netns_rows(args, &mut out)?) } else { None };
    if let Some(dir) = &args.plots {
        let written = pictures::write_all(dir, &round_trip, hard_rate.as_ref())?;
        let _ = writeln!(out, "\nplots: {} files in {}", written.len(), dir.display());
    }
    let report = Report { machine, experiment: exp, round_trip, hard_rate, netns };
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&report).expect("report serialises");
        std::fs::write(p, text + "\n").map_err(|e| Error::Internal(format!("--json {}: {e}", p.display())))?;
    }
    Ok(())
}

/// `--netns`: the Zenoh loop across two network namespaces at each rate and delay.
fn netns_rows(args: &BenchArgs, out: &mut impl Write) -> Result<Vec<netns::NetnsRun>, Error> {
    let experiment = ExperimentArgs {
        disturbance: args.experiment.disturbance.or(Some(args.hard_rate_disturbance)),
        ..args.experiment.clone()
    };
    let rows = netns::run(&experiment, &args.rates, args.seconds, &args.netns_delays_ms)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_run_is_named_and_an_input_error_keeps_its_line_and_code() {
        let e =
            in_run(Error::Internal("its supervisor run b1 ended with exit 10".into()), || "round 2/5, zenoh".into());
        assert_eq!(e.to_string(), "round 2/5, zenoh: its supervisor run b1 ended with exit 10");
        let input = bad("--ticks", "0".into(), "an integer ≥ 1");
        let line = input.to_string();
        let e = in_run(input, || "round 1/5, loop".into());
        assert_eq!((e.to_string(), e.exit()), (line, common::exit::Exit::BadInput));
        let io =
            in_run(Error::io("start a live run", std::io::Error::other("no such file")), || "round 1/5, loop".into());
        assert_eq!(
            (io.to_string(), io.exit()),
            ("round 1/5, loop: start a live run: no such file".into(), common::exit::Exit::Internal)
        );
    }
}
