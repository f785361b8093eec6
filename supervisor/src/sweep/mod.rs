//! `supervisor sweep --out DIR --vary FLAG=v1,v2 ...`: the cartesian product of the varied
//! experiment flags over the given ones, each combination run as `sim` on every core
//! (rayon), one row per run to `DIR/sweep.csv` and `DIR/sweep.json`, a table, and an SVG
//! plot of each metric against each numeric varied flag (`plots.rs`). Every
//! combination is resolved (validated) before anything runs or anything is written.

pub mod grid;
pub mod plots;

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::{Args, CommandFactory, Parser};
use common::config::{ConfigError, Experiment, ExperimentArgs};
use common::error::Error;
use common::exit::Exit;
use common::metrics::Metrics;
use rayon::prelude::*;
use serde::Serialize;

use grid::{parse_axis, product};

use crate::review::recording::{Recorder, Source, Targets};
use crate::run::child::{ChildRun, Scratch};

/// `supervisor sweep` flags.
#[derive(Debug, Clone, Args)]
pub struct SweepArgs {
    /// The experiment every run shares (a varied flag overrides it)
    #[command(flatten)]
    pub experiment: ExperimentArgs,
    /// Experiment file (TOML, same keys as the flags; flags win)
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// A varied experiment flag, without its dashes: FLAG=v1,v2,... or FLAG=A..B:N
    /// (linear) or FLAG=A..B:log:N; repeat for more axes (list values: entries with `/`).
    /// A `[sweep]` table in the --config file adds axes (`disturbance = [0, 5, 10]`,
    /// `rate = "10..1000:log:4"`)
    #[arg(long = "vary", value_name = "FLAG=VALUES")]
    pub vary: Vec<String>,
    /// Directory for sweep.csv and sweep.json (created)
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Run a grid above the run limit
    #[arg(long)]
    pub yes: bool,
    /// Run each combination live (plant, controller, supervisor over iceoryx2, realtime,
    /// one run at a time) instead of as `sim`; rows add misses and latency percentiles
    #[arg(long)]
    pub live: bool,
    /// The live loop's options for every run of a `--live` sweep (`--clock lockstep`,
    /// `--rt`, `--wait spin`, `--budget`, ...; not the per-run `--run-id`,
    /// `--histograms`, `--progress`)
    #[command(flatten)]
    pub live_options: crate::run::args::LiveArgs,
    /// All runs in one recording, overlaid: one plot per quantity and axis with a line
    /// per run, named by its varied values (as `supervisor compare`; about 0.5 KB per
    /// tick per run)
    #[arg(long, value_name = "FILE.rrd")]
    pub record: Option<PathBuf>,
}

/// One run's varied flags and values, in `--vary` order.
pub type Combination = Vec<(String, String)>;

/// The experiment flags alone, to parse one combination's overrides.
#[derive(Debug, Parser)]
#[command(no_binary_name = true)]
struct Overrides {
    #[command(flatten)]
    experiment: ExperimentArgs,
}

/// The experiment flags a sweep can vary (long names without dashes).
fn known_flags() -> Vec<String> {
    Overrides::command().get_arguments().filter_map(|a| a.get_long().map(str::to_owned)).collect()
}

/// One run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The varied flags and their values, in `--vary` order.
    pub values: Combination,
    /// Ticks run (fewer than asked if it diverged).
    pub ticks: u64,
    /// The tick it diverged at, and what diverged.
    pub diverged: Option<(u64, String)>,
    /// RMS of `q − q_d` per axis after the settling time `common::metrics::SETTLE_TIME`.
    pub rms_error: [f64; 3],
    /// Max `|q − q_d|` per axis after the settling time.
    pub max_error: [f64; 3],
    /// Max `|τ_i|` over the run.
    pub max_tau: [f64; 3],
    /// `‖â − a‖ / ‖a‖` at the end (the law's own estimates against their truth).
    pub estimate_error: f64,
    /// Largest one-tick rise of V (NaN when unknown, as the summary's `null`).
    pub v_max_rise: f64,
    /// What the plant's policy did (misses, rejections, safe-state entries).
    pub policy: common::summary::Policy,
    /// A live run's timing figures (`--live`).
    pub live: Option<LiveFigures>,
}

/// What a live row adds.
#[derive(Debug, Clone, Serialize)]
pub struct LiveFigures {
    /// Ticks the supervisor never saw (a row of its own exit code, 10).
    pub lost_ticks: u64,
    /// Sense → actuate p50 and p99 [µs].
    pub sense_to_actuate_us: [f64; 2],
    /// State → disturbance held p50 and p99 [µs] (0 without a disturbance).
    pub disturbance_latency_us: [f64; 2],
    /// The run's fault, if it ended with one other than divergence.
    pub fault: Option<String>,
}

/// `‖â − a‖ / ‖a‖` from `(â_i, a_i)` pairs (0 when `a` is zero).
fn relative_error(pairs: impl Iterator<Item = (f64, f64)>) -> f64 {
    let (num, den) = pairs.fold((0.0, 0.0), |(n, d), (last, truth)| (n + (last - truth).powi(2), d + truth * truth));
    if den > 0.0 {
        (num / den).sqrt()
    } else {
        0.0
    }
}

fn run_one(values: Combination, exp: &Experiment, record: Option<&Path>) -> Result<Row, Error> {
    let mut metrics = Metrics::new(exp);
    let targets = Targets { file: record.map(Path::to_path_buf), viewer: None };
    let mut recorder = Recorder::start(&targets, exp, Source::Sim)?;
    let outcome = common::sim::run(exp, |r| {
        let closed = metrics.add(r);
        if let Some(rec) = recorder.as_mut() {
            rec.row(r, None, closed);
        }
    });
    if let Some(report) = recorder.map(Recorder::finish) {
        if let Some(e) = report.error {
            return Err(Error::Internal(format!("recording run {}: {e}", label(&values))));
        }
    }
    let s = metrics.summary();
    // A run that diverged before the settling time has no error window: NaN, not 0.
    let windowed = |v: [f64; 3]| if s.ticks as f64 * exp.period() > s.window_start { v } else { [f64::NAN; 3] };
    Ok(Row {
        values,
        ticks: s.ticks,
        diverged: outcome.diverged.map(|(k, d)| (k, d.to_string())),
        rms_error: windowed(s.rms_error),
        max_error: windowed(s.max_abs_error),
        max_tau: s.max_abs_tau,
        estimate_error: relative_error(s.estimates.iter().map(|e| (e.last, e.truth))),
        v_max_rise: s.lyapunov_max_rise.unwrap_or(f64::NAN),
        policy: outcome.policy,
        live: None,
    })
}

/// A run's varied values, as its line is named (`controller=robust disturbance=10`).
fn label(values: &Combination) -> String {
    values.iter().map(|(f, v)| format!("{f}={v}")).collect::<Vec<_>>().join(" ")
}

/// Runs `exp` live (this executable as a child) and reads the row from its summary. A run that diverges or faults is a row too.
fn run_live(
    values: Combination,
    exp: &Experiment,
    i: usize,
    record: Option<&Path>,
    live: &crate::run::args::LiveArgs,
) -> Result<Row, Error> {
    // The run's live options as data: the sweep's, with this run's own id.
    let run = ChildRun {
        experiment: exp.to_args(),
        live: crate::run::args::LiveArgs { run_id: Some(format!("sweep{}-{i}", std::process::id())), ..live.clone() },
        record: record.map(Path::to_path_buf),
        viewer: None,
    }
    .run()?;
    let Some(s) = run.summary else {
        return Err(Error::Internal(format!("live run {}: no summary ({})", label(&values), run.stderr)));
    };
    let t = &s.tracking;
    let fault = s.fault.as_ref().map(|f| f.message.clone());
    let diverged = s.diverged.as_ref().map(|d| (d.tick, fault.clone().unwrap_or_else(|| d.what.clone())));
    let diverged = diverged.or_else(|| {
        // A live run whose plant diverged has the fault's code and no tick of its own.
        s.fault.as_ref().filter(|f| f.code == Exit::Diverged.code()).map(|f| (t.ticks, f.message.clone()))
    });
    let run_label = label(&values);
    let hist = |name: &str| -> Result<[f64; 2], Error> {
        let h = s
            .histogram(name)
            .ok_or_else(|| Error::Internal(format!("live run {run_label}: its summary has no histogram {name}")))?;
        Ok([h.p50_ns as f64 / 1e3, h.p99_ns as f64 / 1e3])
    };
    // The same window as a sim row's: the summary's own start of the error window.
    let windowed = |v: [f64; 3]| if t.ticks as f64 * exp.period() > t.window_start { v } else { [f64::NAN; 3] };
    Ok(Row {
        values,
        ticks: t.ticks,
        rms_error: windowed(t.rms_error),
        max_error: windowed(t.max_abs_error),
        max_tau: t.max_abs_tau,
        estimate_error: relative_error(t.estimates.iter().map(|e| (e.last, e.truth))),
        v_max_rise: t.lyapunov_max_rise.unwrap_or(f64::NAN),
        live: Some(LiveFigures {
            lost_ticks: s.lost.ticks,
            sense_to_actuate_us: hist("sense_to_actuate")?,
            disturbance_latency_us: hist("disturbance_latency")?,
            fault: if diverged.is_some() { None } else { fault },
        }),
        policy: s.misses,
        diverged,
    })
}

/// Resolves every combination, or the first that is refused.
fn experiments(args: &SweepArgs) -> Result<Vec<(Combination, Experiment)>, ConfigError> {
    let known = known_flags();
    let (file, table_axes) = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| ConfigError {
                field: "--config".into(),
                value: p.display().to_string(),
                accepted: format!("a readable TOML file ({e})"),
            })?;
            grid::split_sweep_table(&text, &p.display().to_string())?
        }
        None => (ExperimentArgs::default(), Vec::new()),
    };
    let texts: Vec<&String> = table_axes.iter().chain(&args.vary).collect();
    if texts.is_empty() {
        return Err(ConfigError {
            field: "--vary".into(),
            value: "(none)".into(),
            accepted: "at least one axis: --vary FLAG=VALUES or a [sweep] table in --config".into(),
        });
    }
    let axes = texts.iter().map(|v| parse_axis(v, &known)).collect::<Result<Vec<_>, _>>()?;
    let combinations = product(&axes, args.yes)?;
    let base = args.experiment.clone().or(file);
    combinations
        .into_iter()
        .map(|c| {
            let text = c.iter().map(|(f, v)| format!("{f}={v}")).collect::<Vec<_>>().join(" ");
            let argv = c.iter().flat_map(|(f, v)| [format!("--{f}"), v.clone()]);
            let over = Overrides::try_parse_from(argv).map_err(|e| ConfigError {
                field: "--vary".into(),
                value: text.clone(),
                accepted: e.to_string().lines().next().unwrap_or("").trim_start_matches("error: ").to_owned(),
            })?;
            let exp = over.experiment.or(base.clone()).resolve()?;
            Ok((c, exp))
        })
        .collect()
}

/// The live options are for `--live` sweeps only, valid, and not per-run outputs.
fn check_live_options(args: &SweepArgs) -> Result<(), ConfigError> {
    let given = &args.live_options;
    let refuse = |field: &str, value: String, accepted: &str| ConfigError {
        field: field.into(),
        value,
        accepted: accepted.into(),
    };
    let per_run = [
        ("--run-id", given.run_id.clone()),
        ("--histograms", given.histograms.as_ref().map(|p| p.display().to_string())),
        ("--progress", given.progress.map(|p| p.to_string())),
        ("--listen", given.listen.clone()),
        ("--remote-controller", given.remote_controller.then(|| "set".to_string())),
    ];
    if let Some((flag, Some(v))) = per_run.into_iter().find(|(_, v)| v.is_some()) {
        return Err(refuse(flag, v, "nothing: a sweep gives each run its own (per-run outputs are not swept)"));
    }
    if !args.live {
        // The first option whose value is not the default names what needs --live.
        let fields = |l: &crate::run::args::LiveArgs| match serde_json::to_value(l) {
            Ok(serde_json::Value::Object(m)) => m,
            _ => unreachable!("live options serialise to an object"),
        };
        let (default, given) = (fields(&crate::run::args::LiveArgs::default()), fields(given));
        if let Some((key, value)) = given.iter().find(|(k, v)| default.get(*k) != Some(*v)) {
            let value = value.as_str().map_or_else(|| value.to_string(), str::to_owned);
            return Err(refuse(
                &format!("--{}", key.replace('_', "-")),
                value,
                "a live option: add --live (a sim sweep has no live loop)",
            ));
        }
        return Ok(());
    }
    given.resolve().map(|_| ())
}

/// Runs the sweep.
pub fn run(args: &SweepArgs) -> Result<Exit, Error> {
    check_live_options(args)?;
    let runs = experiments(args)?;
    let longest = runs.iter().map(|(_, exp)| exp.duration).fold(0.0, f64::max);
    if args.out.exists() && !args.out.is_dir() {
        return Err(ConfigError {
            field: "--out".into(),
            value: args.out.display().to_string(),
            accepted: "a directory (created if missing)".into(),
        }
        .into());
    }
    if let Some(p) = &args.record {
        common::config::check_writable("--record", p)?;
    }
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(format!("--out {}", args.out.display()), e))?;
    // Each run's recording, until they are merged into --record.
    let rrd_scratch = args.record.as_ref().map(|_| Scratch::new("cmm-sweep-rrd")).transpose()?;
    let rrd_of = |i: usize| rrd_scratch.as_ref().map(|s| s.0.join(format!("run{i}.rrd")));
    let bar = indicatif::ProgressBar::new(runs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs [{elapsed}] eta {eta}").expect("template"),
    );
    let started = std::time::Instant::now();
    let rows: Vec<Row> = if args.live {
        // One loop at a time: live runs share the machine's cores with nothing else.
        let mut rows = Vec::with_capacity(runs.len());
        for (i, (values, exp)) in runs.into_iter().enumerate() {
            rows.push(run_live(values, &exp, i, rrd_of(i).as_deref(), &args.live_options)?);
            bar.inc(1);
        }
        rows
    } else {
        runs.into_par_iter()
            .enumerate()
            .map(|(i, (values, exp))| {
                let row = run_one(values, &exp, rrd_of(i).as_deref());
                bar.inc(1);
                row
            })
            .collect::<Result<Vec<_>, _>>()?
    };
    bar.finish_and_clear();
    let run_seconds = started.elapsed().as_secs_f64();
    write_csv(args, &rows)?;
    let json = serde_json::to_string_pretty(&rows).expect("rows serialise");
    let path = args.out.join("sweep.json");
    std::fs::write(&path, json + "\n").map_err(|e| Error::io(path.display().to_string(), e))?;
    let plots = plots::write(&args.out, &rows)?;
    if let Some(out) = &args.record {
        // A live run that faulted before recording has no file: it has no line.
        let (files, labels): (Vec<PathBuf>, Vec<String>) = rows
            .iter()
            .enumerate()
            .filter_map(|(i, r)| rrd_of(i).filter(|p| p.exists()).map(|p| (p, label(&r.values))))
            .unzip();
        crate::review::compare::merge(&files, &labels, longest, out)?;
    }
    print_table(&rows);
    let ticks: u64 = rows.iter().map(|r| r.ticks).sum();
    let threads = if args.live { 1 } else { rayon::current_num_threads() };
    // The throughput of the runs alone (not the outputs): for sim, what the machine's
    // cores do with the loop in one process (compare `cargo bench -p common`).
    println!(
        "ran {} runs, {ticks} ticks in {run_seconds:.3} s wall: {:.2} M ticks/s, {:.2} M per thread ({threads} {})",
        rows.len(),
        ticks as f64 / run_seconds.max(1e-9) / 1e6,
        ticks as f64 / run_seconds.max(1e-9) / 1e6 / threads as f64,
        if args.live { "live run at a time" } else { "rayon threads" }
    );
    println!("wrote {} (sweep.csv, sweep.json, {} plots, SVG and PNG)", args.out.display(), plots.len());
    if let Some(out) = &args.record {
        println!("wrote {} (every run overlaid: rerun {})", out.display(), out.display());
    }
    Ok(Exit::Success)
}

fn write_csv(args: &SweepArgs, rows: &[Row]) -> Result<(), Error> {
    let path = args.out.join("sweep.csv");
    let io = |e: csv::Error| Error::io(path.display().to_string(), e.into());
    let mut f = csv::Writer::from_path(&path).map_err(io)?;
    let Some(first) = rows.first() else { return Ok(()) };
    let mut header: Vec<String> = first.values.iter().map(|(k, _)| k.clone()).collect();
    header.extend(
        [
            "ticks",
            "diverged_at_tick",
            "rms_x",
            "rms_theta",
            "rms_x3",
            "max_x",
            "max_theta",
            "max_x3",
            "max_tau1",
            "max_tau2",
            "max_tau3",
            "estimate_error",
            "v_max_rise",
            "misses",
            "disturbance_misses",
            "rejected_controls",
            "rejected_disturbances",
            "safe_state_entries",
            "first_safe_state_tick",
        ]
        .map(String::from),
    );
    let live = first.live.is_some();
    if live {
        header.extend(["lost_ticks", "s2a_p50_us", "s2a_p99_us", "d_p50_us", "d_p99_us", "fault"].map(String::from));
    }
    f.write_record(&header).map_err(io)?;
    for r in rows {
        let mut cells: Vec<String> = r.values.iter().map(|(_, v)| v.clone()).collect();
        cells.push(r.ticks.to_string());
        cells.push(r.diverged.as_ref().map(|(k, _)| k.to_string()).unwrap_or_default());
        for v in r.rms_error.iter().chain(&r.max_error).chain(&r.max_tau).chain([&r.estimate_error, &r.v_max_rise]) {
            cells.push(v.to_string());
        }
        let p = &r.policy;
        cells.extend(
            [p.control, p.disturbance, p.rejected_controls, p.rejected_disturbances, p.safe_state_entries]
                .map(|n| n.to_string()),
        );
        cells.push(p.first_safe_state_tick.map(|k| k.to_string()).unwrap_or_default());
        if let Some(l) = &r.live {
            cells.push(l.lost_ticks.to_string());
            for v in l.sense_to_actuate_us.iter().chain(&l.disturbance_latency_us) {
                cells.push(v.to_string());
            }
            cells.push(l.fault.clone().unwrap_or_default());
        }
        f.write_record(&cells).map_err(io)?;
    }
    f.flush().map_err(|e| Error::io(path.display().to_string(), e))
}

fn print_table(rows: &[Row]) {
    let mut out = std::io::stdout().lock();
    let Some(first) = rows.first() else { return };
    let names: Vec<&str> = first.values.iter().map(|(k, _)| k.as_str()).collect();
    let width = |i: usize| rows.iter().map(|r| r.values[i].1.len()).max().unwrap_or(0).max(names[i].len());
    for (i, n) in names.iter().enumerate() {
        let _ = write!(out, "{n:<w$}  ", w = width(i));
    }
    let live = first.live.is_some();
    // The policy's columns whenever it did anything in any run (or the runs are live).
    let policy = live || rows.iter().any(|r| r.policy != common::summary::Policy::default());
    let _ = write!(out, "{:>10} {:>10} {:>10} {:>10}  ", "rms x", "rms θ", "rms x3", "‖â−a‖/‖a‖");
    if policy {
        let _ = write!(out, "{:>7} {:>7} {:>8} {:>5}  ", "misses", "d miss", "rejected", "safe");
    }
    if live {
        let _ = write!(out, "{:>6} {:>11}  ", "lost", "s→a p99 µs");
    }
    let _ = writeln!(out, "diverged");
    for r in rows {
        for (i, (_, v)) in r.values.iter().enumerate() {
            let _ = write!(out, "{v:<w$}  ", w = width(i));
        }
        let div = r.diverged.as_ref().map(|(k, d)| format!("at tick {k}: {d}")).unwrap_or_else(|| "no".into());
        let _ = write!(
            out,
            "{:>10.3e} {:>10.3e} {:>10.3e} {:>10.3e}  ",
            r.rms_error[0], r.rms_error[1], r.rms_error[2], r.estimate_error
        );
        if policy {
            let p = &r.policy;
            let rejected = p.rejected_controls + p.rejected_disturbances;
            let _ = write!(out, "{:>7} {:>7} {:>8} {:>5}  ", p.control, p.disturbance, rejected, p.safe_state_entries);
        }
        if let Some(l) = &r.live {
            let _ = write!(out, "{:>6} {:>11.1}  ", l.lost_ticks, l.sense_to_actuate_us[1]);
        }
        let div = match (&r.diverged, r.live.as_ref().and_then(|l| l.fault.as_deref())) {
            (None, Some(fault)) => format!("fault: {fault}"),
            _ => div,
        };
        let _ = writeln!(out, "{div}");
    }
}
