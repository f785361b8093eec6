//! The hard-rate part of `supervisor bench`: the host-stall profile of a spinning
//! thread, `cyclictest` at each rate (plain, at the loop's priority, and on the loop's
//! CPU kept awake), then realtime runs at each rate: event with `--no-pin`; event, on one
//! CPU by default; event + `--rt`, with the wake spin and with the plain sleep; spin +
//! `--rt`; event with `--record`, without and with `--rt`; and, unless the user chose a
//! profile, event + `--no-pin`, event and event + `--rt` with the state-dependent
//! `worst-case` profile, whose answer is on the critical path. So the plant's wake
//! lateness and misses, and the disturbance answer against the control, can be read
//! against the machine's own.

use std::io::Write;

use common::config::ExperimentArgs;
use common::error::Error;
use common::options::WaitMode;
use hdrhistogram::Histogram;
use serde::Serialize;

use super::{host, live_run, ratio, BenchArgs, Stats};
use crate::run::args::LiveArgs;
use crate::run::child::ChildRun;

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

/// What the host alone costs: the stall profile, its histogram, and cyclictest per
/// (rate, `--rt`, kept awake).
struct Host {
    stall_profile: host::StallProfile,
    stall_hist: Histogram<u64>,
    cyclic: Vec<(f64, bool, bool, Option<host::Cyclictest>)>,
}

impl Host {
    fn cyclictest(&self, rate: f64, rt: bool, awake: bool) -> Option<&host::Cyclictest> {
        self.cyclic.iter().find(|c| c.0 == rate && c.1 == rt && c.2 == awake).and_then(|c| c.3.as_ref())
    }

    /// Host stalls longer than the budget at `rate`, per tick.
    fn stalls_over_budget(&self, rate: f64) -> f64 {
        self.stall_profile.rate_over(&self.stall_hist, budget_ns(rate)) / rate
    }
}

/// Measures the host and prints its lines.
fn measure_host(args: &BenchArgs, out: &mut impl Write) -> Host {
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
    let mut cyclic = Vec::new();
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
    Host { stall_profile, stall_hist, cyclic }
}

/// The host's stalls over each rate's budget, printed with cyclictest's figures.
fn stalls_over_budget(args: &BenchArgs, host: &Host, out: &mut impl Write) -> Vec<HostStallsAt> {
    let rows: Vec<HostStallsAt> = args
        .rates
        .iter()
        .map(|&rate| HostStallsAt {
            rate,
            budget_us: budget_ns(rate) as f64 / 1e3,
            per_tick: host.stalls_over_budget(rate),
        })
        .collect();
    for h in &rows {
        let cyc: String = [(false, false, "plain"), (true, false, "--rt"), (true, true, "--rt, CPU kept awake")]
            .iter()
            .filter_map(|&(rt, awake, name)| {
                let c = host.cyclictest(h.rate, rt, awake)?;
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
    rows
}

/// The realtime configurations, in table order. Every row runs the flags' defaults
/// except where it says otherwise: event-driven without --rt is on one CPU
/// (`LiveOptions::pins_by_default`), and the `--no-pin` rows show what that placement
/// buys; the plain sleep once, so the table shows what the wake spin buys and costs.
fn configs(args: &BenchArgs) -> Vec<RunConfig> {
    let spin = common::options::DEFAULTS.wake_spin_us;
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
    let (event, spinning) = (WaitMode::Event, WaitMode::Spin);
    let mut configs = vec![
        unplaced(config(event, false, false, false, spin)),
        config(event, false, false, false, spin),
        config(event, true, false, false, spin),
        awake(config(event, true, false, false, spin)),
        config(event, true, false, false, 0),
        config(spinning, true, false, false, spin),
        config(event, false, true, false, spin),
        config(event, true, true, false, spin),
    ];
    // The default profile is answered a tick ahead (its latency is 0); a state-dependent
    // one shows the injector's answer against the controller's, unless the user chose
    // the profile (then every row runs it).
    if args.experiment.profile.is_none() {
        configs.push(on_the_state(unplaced(config(event, false, false, false, spin))));
        configs.push(on_the_state(config(event, false, false, false, spin)));
        configs.push(on_the_state(config(event, true, false, false, spin)));
    }
    if args.viewer.is_some() {
        configs.push(config(event, false, true, true, spin));
        configs.push(config(event, true, true, true, spin));
    }
    configs
}

/// The child run of configuration `c` at `rate`.
fn child_of(args: &BenchArgs, dir: &std::path::Path, rate: f64, c: &RunConfig) -> Result<ChildRun, Error> {
    let mut experiment = ExperimentArgs { rate: Some(rate), duration: Some(args.seconds), ..args.experiment.clone() };
    if c.answered_on_the_state {
        experiment.profile = Some(common::disturbance::Profile::WorstCase);
    }
    experiment.disturbance = experiment.disturbance.or(Some(args.hard_rate_disturbance));
    let live = LiveArgs {
        wait: c.wait,
        rt: c.rt,
        no_pin: no_pin(c.wait, c.rt, c.pin),
        keep_awake: c.keep_awake,
        wake_spin_us: c.wake_spin_us,
        run_id: Some(format!("benchrt{}", std::process::id())),
        // A run where the host stalls must not end as "hung": the figures are the point.
        miss_limit: u32::MAX,
        hang_timeout_ms: 10_000,
        ..LiveArgs::default()
    };
    let record = if c.record {
        let rrd_dir = dir.join("rrd");
        std::fs::create_dir_all(&rrd_dir).map_err(|e| Error::Internal(e.to_string()))?;
        Some(rrd_dir.join("run.rrd"))
    } else {
        None
    };
    let viewer = if c.viewer { args.viewer.clone() } else { None };
    Ok(ChildRun { experiment, live, record, viewer })
}

/// Runs configuration `c` at `rate` and reads its row from the summary.
fn run_one(
    args: &BenchArgs,
    dir: &std::path::Path,
    rate: f64,
    c: &RunConfig,
    host: &Host,
) -> Result<HardRateRun, Error> {
    let s = live_run(&child_of(args, dir, rate, c)?)?;
    let ticks = s.tracking.ticks;
    let (misses, disturbance_misses, overruns) = (s.misses.control, s.misses.disturbance, s.misses.overruns);
    let sense_to_actuate = Stats::of_summary(&s, "sense_to_actuate")?;
    let disturbance_latency = Stats::of_summary(&s, "disturbance_latency")?;
    let granted =
        s.rt_granted.as_ref().ok_or_else(|| Error::Internal("a live run's summary has no rt_granted".into()))?;
    Ok(HardRateRun {
        rate,
        wait: c.wait,
        rt: c.rt,
        pin: c.pin,
        keep_awake: c.keep_awake,
        profile: crate::spelling::kebab(&s.experiment.profile),
        record: c.record,
        viewer: c.viewer,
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
        wake_spin_us: c.wake_spin_us,
        misses,
        miss_rate: ratio(misses as f64, ticks as f64),
        overruns,
        overrun_rate: ratio(overruns as f64, ticks as f64),
        host_stall_rate_over_budget: host.stalls_over_budget(rate),
        cyclictest: host.cyclictest(rate, c.rt, c.keep_awake).cloned(),
    })
}

/// The name of a run's configuration in the table.
pub fn config_name(r: &HardRateRun) -> String {
    let c = RunConfig {
        wait: r.wait,
        rt: r.rt,
        pin: r.pin,
        keep_awake: r.keep_awake,
        record: r.record,
        viewer: r.viewer,
        wake_spin_us: r.wake_spin_us,
        answered_on_the_state: false,
    };
    c.label(Some(&r.profile))
}

impl RunConfig {
    /// Its name in the table, with the disturbance profile `profile` (kebab-case; `None`:
    /// the experiment's, not named).
    fn label(&self, profile: Option<&str>) -> String {
        format!(
            "{}{}{}{}{}{}{}{}",
            crate::spelling::kebab(&self.wait),
            if self.rt { " --rt" } else { "" },
            if no_pin(self.wait, self.rt, self.pin) { " --no-pin" } else { "" },
            if self.keep_awake { " --keep-awake" } else { "" },
            if self.record { " --record" } else { "" },
            if self.viewer { " --viewer" } else { "" },
            if self.wake_spin_us == 0 { " spin 0" } else { "" },
            profile.filter(|p| *p != "smooth").map_or(String::new(), |p| format!(" {p}"))
        )
    }
}

/// The hard-rate table.
fn print_runs(out: &mut impl Write, seconds: f64, runs: &[HardRateRun]) {
    let _ = writeln!(out, "\nhard rate, {seconds} s per run [µs]; cyclictest at the same rate and priority");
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
    for r in runs {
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
            config_name(r),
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
}

/// The whole hard-rate part (`--host-only`: the host's figures alone).
pub fn measure(args: &BenchArgs, dir: &std::path::Path, out: &mut impl Write) -> Result<HardRate, Error> {
    let host = measure_host(args, out);
    let host_stalls_over_budget = stalls_over_budget(args, &host, out);
    let mut runs = Vec::new();
    if !args.host_only {
        for &rate in &args.rates {
            for c in &configs(args) {
                let run = run_one(args, dir, rate, c, &host);
                let given = args.experiment.profile.map(|p| crate::spelling::kebab(&p));
                let profile = if c.answered_on_the_state { Some("worst-case") } else { given.as_deref() };
                let what = || format!("hard-rate run at {rate} Hz, {}", c.label(profile));
                runs.push(run.map_err(|e| super::in_run(e, what))?);
            }
        }
        print_runs(out, args.seconds, &runs);
    }
    Ok(HardRate { stall_profile: host.stall_profile, host_stalls_over_budget, runs })
}
