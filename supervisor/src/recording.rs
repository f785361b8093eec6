//! `--record run.rrd`: the run as a Rerun recording for offline review.
//!
//! Rerun is only ever called from the recorder's own thread: the loop hands it batches of
//! rows over a channel, and the thread logs each batch column-wise (`send_columns`), so a
//! slow disk or a stalling logger never reaches the loop. The file is complete (end-of-stream
//! marker written) when the thread drops the last stream at [`Recorder::finish`].
//!
//! Memory and size stay constant per tick, whatever the length of the run:
//! - no RRD footer while the loop runs: its manifest keeps every chunk's metadata in
//!   memory until the end (rerun#12623), so a long recorded run grew without bound; the
//!   footer is added after the loop (`crate::rrd_footer`);
//! - a batch is one second of ticks (one chunk per entity per second), so the fixed
//!   per-chunk cost of the encoding is spread over many rows;
//! - what is constant over the run (the true parameters, the bound D) is logged at the
//!   first and last tick of each batch only: the viewer draws the same flat line.

use std::path::Path;
use std::sync::mpsc::{channel, Receiver, Sender};
use std::thread::JoinHandle;

use common::config::Experiment;
use common::control::LawKind;
use common::trace::TraceRow;
use rerun::blueprint::{
    BarChartView, Blueprint, BlueprintPanel, ContainerLike, Grid, SelectionPanel, Tabs, TextLogView, TimePanel,
    TimeSeriesView, Vertical,
};
use rerun::{BarChart, RecordingStream, Scalars, SeriesLines, TextLog, TimeColumn};

/// Timeline of ticks.
pub const TICK: &str = "tick";
/// Timeline of simulated time.
pub const SIM_TIME: &str = "sim_time";

/// Entity paths, with their series names (and units).
pub mod entity {
    /// `q_k`.
    pub const STATE: &str = "/plant/q";
    /// `q_d(t_k)`.
    pub const REFERENCE: &str = "/reference/q";
    /// `q_k − q_d(t_k)`.
    pub const ERROR: &str = "/error/q";
    /// `u_k`.
    pub const TAU: &str = "/control/tau";
    /// Sliding variable.
    pub const SLIDING: &str = "/controller/s";
    /// Estimates used for `u_k`.
    pub const ESTIMATE: &str = "/estimate/a";
    /// Their true values (constants: logged at batch edges only).
    pub const TRUTH: &str = "/truth/a";
    /// Lyapunov function.
    pub const LYAPUNOV: &str = "/lyapunov/V";
    /// `d_k`.
    pub const DISTURBANCE: &str = "/disturbance/d";
    /// `‖d_k‖₂`.
    pub const DISTURBANCE_NORM: &str = "/disturbance/norm";
    /// The bound D (a constant: logged at batch edges only).
    pub const DISTURBANCE_BOUND: &str = "/disturbance/bound";
    /// Per-tick timing of a live run [µs].
    pub const TIMING: &str = "/timing/latency";
    /// Events.
    pub const EVENTS: &str = "/events";
    /// Histograms live under this path, one entity each.
    pub const HISTOGRAMS: &str = "/histograms";
}

/// Per-tick timing of a live run (absent in `sim`).
#[derive(Debug, Clone, Copy, Default)]
pub struct TickTiming {
    /// Actual wake − deadline [ns].
    pub wake_lateness_ns: u64,
    /// State published → control held [ns] (0 on a miss).
    pub sense_to_actuate_ns: u64,
    /// Controller compute time [ns].
    pub compute_ns: u64,
}

/// Severity of an event.
#[derive(Debug, Clone, Copy)]
pub enum Level {
    /// Start, stop, settings.
    Info,
    /// Misses, safe state.
    Warn,
    /// Faults.
    Error,
}

/// One histogram as bars: upper bucket bounds [µs] and counts.
#[derive(Debug, Clone)]
pub struct Bars {
    /// Entity name under `/histograms`.
    pub name: &'static str,
    /// Bucket upper bounds [µs].
    pub upper_us: Vec<f64>,
    /// Counts per bucket.
    pub counts: Vec<u64>,
}

enum Msg {
    Rows(Vec<(TraceRow, Option<TickTiming>)>),
    Event { tick: u64, t: f64, level: Level, text: String },
    Histograms(Vec<Bars>),
}

/// An event waiting for the next batch.
struct Event {
    tick: u64,
    t: f64,
    level: Level,
    text: String,
}

/// Logs the waiting events as one chunk on both timelines, and empties the list.
fn log_events(stream: &RecordingStream, events: &mut Vec<Event>) -> Result<(), String> {
    if events.is_empty() {
        return Ok(());
    }
    let times = [
        TimeColumn::new_sequence(TICK, events.iter().map(|e| e.tick as i64)),
        TimeColumn::new_duration_secs(SIM_TIME, events.iter().map(|e| e.t)),
    ];
    let level = |l: Level| match l {
        Level::Info => rerun::TextLogLevel::INFO,
        Level::Warn => rerun::TextLogLevel::WARN,
        Level::Error => rerun::TextLogLevel::ERROR,
    };
    let columns = TextLog::update_fields()
        .with_many_text(events.iter().map(|e| e.text.clone()))
        .with_many_level(events.iter().map(|e| level(e.level)))
        .columns_of_unit_batches()
        .map_err(|e| e.to_string())?;
    events.clear();
    stream.send_columns(entity::EVENTS, times, columns).map_err(|e| e.to_string())
}

/// What happened to the recording.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    /// The file.
    pub path: String,
    /// Rows logged.
    pub rows: u64,
    /// Every row made it and the footer was written after them.
    pub complete: bool,
    /// What went wrong, if anything.
    pub error: Option<String>,
}

/// The loop's handle on the recorder thread.
pub struct Recorder {
    tx: Option<Sender<Msg>>,
    handle: Option<JoinHandle<Report>>,
    batch: Vec<(TraceRow, Option<TickTiming>)>,
    batch_rows: usize,
    path: std::path::PathBuf,
}

/// Rows per batch: one second of ticks, at most this many (the loop holds one batch).
const MAX_BATCH: usize = 10_000;

/// One second of ticks at `rate_hz`, within `1..=MAX_BATCH`.
fn batch_rows(rate_hz: f64) -> usize {
    (rate_hz.round() as usize).clamp(1, MAX_BATCH)
}

impl Recorder {
    /// Opens `path` (failing fast if it cannot be created) and starts the thread.
    pub fn start(path: &Path, exp: &Experiment, live: bool) -> Result<Recorder, common::error::Error> {
        let fail =
            |e: &dyn std::fmt::Display| common::error::Error::Internal(format!("--record {}: {e}", path.display()));
        let sink = rerun::sink::FileSink::with_options(path, rerun::sink::FileSinkOptions { write_footer: false })
            .map_err(|e| fail(&e))?;
        let stream = rerun::RecordingStreamBuilder::new("cmm-loop")
            .enabled(true)
            .with_blueprint(blueprint(exp.controller, live))
            .set_sinks((sink,))
            .map_err(|e| fail(&e))?;
        let (tx, rx) = channel();
        let batch_rows = batch_rows(exp.rate);
        let exp = exp.clone();
        let path_s = path.display().to_string();
        let handle = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || record(stream, rx, &exp, path_s))
            .map_err(|e| common::error::Error::io("start the recorder thread", e))?;
        Ok(Recorder {
            tx: Some(tx),
            handle: Some(handle),
            batch: Vec::with_capacity(batch_rows),
            batch_rows,
            path: path.to_owned(),
        })
    }

    /// Queues one tick (sent in batches).
    pub fn row(&mut self, row: &TraceRow, timing: Option<TickTiming>) {
        self.batch.push((*row, timing));
        if self.batch.len() >= self.batch_rows {
            self.flush();
        }
    }

    /// Hands what is queued to the thread.
    pub fn flush(&mut self) {
        if !self.batch.is_empty() {
            let rows = std::mem::replace(&mut self.batch, Vec::with_capacity(self.batch_rows));
            self.send(Msg::Rows(rows));
        }
    }

    /// Logs an event at tick `tick`.
    pub fn event(&mut self, tick: u64, t: f64, level: Level, text: impl Into<String>) {
        // No flush: the timelines order rows and events, and a flush per event would
        // turn a run with many misses into many small chunks.
        self.send(Msg::Event { tick, t, level, text: text.into() });
    }

    /// What the file holds so far [bytes] (`None` if it cannot be read).
    pub fn bytes_on_disk(&self) -> Option<u64> {
        std::fs::metadata(&self.path).ok().map(|m| m.len())
    }

    /// Logs the final histograms.
    pub fn histograms(&mut self, bars: Vec<Bars>) {
        self.send(Msg::Histograms(bars));
    }

    fn send(&mut self, msg: Msg) {
        if let Some(tx) = &self.tx {
            // A dead recorder thread already knows its error; the loop goes on.
            let _ = tx.send(msg);
        }
    }

    /// Flushes, closes the file (footer) and reports.
    pub fn finish(mut self) -> Report {
        self.flush();
        drop(self.tx.take());
        match self.handle.take().map(|h| h.join()) {
            Some(Ok(report)) => report,
            _ => Report {
                path: String::new(),
                rows: 0,
                complete: false,
                error: Some("the recorder thread panicked".into()),
            },
        }
    }
}

fn series_names(kind: LawKind) -> [Vec<String>; 7] {
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let est: Vec<String> = kind.estimate_names().iter().map(|n| n.to_string()).collect();
    let truth: Vec<String> = kind.estimate_names().iter().map(|n| format!("{} (true)", n.replace("hat", ""))).collect();
    [
        s(&["x [m]", "θ [rad]", "x3 [m]"]),
        s(&["x_d [m]", "θ_d [rad]", "x3_d [m]"]),
        s(&["x − x_d [m]", "θ − θ_d [rad]", "x3 − x3_d [m]"]),
        s(&["τ1 [N]", "τ2 [N·m]", "τ3 [N]"]),
        if kind == LawKind::SingleInput { s(&["s [m/s²]"]) } else { s(&["s1 [m/s]", "s2 [rad/s]", "s3 [m/s]"]) },
        est,
        truth,
    ]
}

/// The layout the file opens with: the paper's figures first (states vs desired,
/// errors, control inputs, estimates), then V, s, the disturbance, timing, events.
fn blueprint(kind: LawKind, live: bool) -> Blueprint {
    use entity::*;
    let ts = |name: &str, contents: &[&str]| -> ContainerLike {
        TimeSeriesView::new(name).with_contents(contents.iter().map(|c| c.to_string())).into()
    };
    let estimates =
        if kind == LawKind::SingleInput { "Estimates ĥ, α̂ vs truth" } else { "Parameter estimates â vs truth" };
    let mut views = vec![
        ts("States vs desired (Fig. 3, 6)", &[STATE, REFERENCE]),
        ts("Tracking error (Fig. 4, 7)", &[ERROR]),
        ts("Control inputs (Fig. 5, 8)", &[TAU]),
        ts(estimates, &[ESTIMATE, TRUTH]),
        ts("Lyapunov function V", &[LYAPUNOV]),
        ts("Sliding variable s", &[SLIDING]),
        ts("Disturbance d and ‖d‖₂ vs D", &[DISTURBANCE, DISTURBANCE_NORM, DISTURBANCE_BOUND]),
    ];
    if live {
        views.push(ts("Timing [µs]", &[TIMING]));
        let bars: Vec<ContainerLike> = crate::histograms::NAMES
            .iter()
            .map(|n| BarChartView::new(*n).with_contents([format!("{HISTOGRAMS}/{n}")]).into())
            .collect();
        views.push(Tabs::new(bars).with_name("Histograms").into());
    }
    views.push(TextLogView::new("Events").with_contents([EVENTS.to_string()]).into());
    use rerun::blueprint::components::{PanelState, PlayState};
    // Paused: every plot shows the whole run, like the paper's figures (following would
    // show a trailing window only).
    Blueprint::new(Vertical::new([Grid::new(views).with_grid_columns(3).into()]))
        .with_auto_layout(false)
        .with_auto_views(false)
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new().with_timeline(TICK).with_play_state(PlayState::Paused).with_state(PanelState::Collapsed),
        )
}

fn record(stream: RecordingStream, rx: Receiver<Msg>, exp: &Experiment, path: String) -> Report {
    let mut report = Report { path, rows: 0, complete: true, error: None };
    let fail = |report: &mut Report, e: String| {
        report.complete = false;
        report.error.get_or_insert(e);
    };
    if let Err(e) = log_static(&stream, exp) {
        fail(&mut report, e);
    }
    let truth = exp.controller.truth(&exp.params());
    let n_est = exp.controller.n_estimates();
    let n_s = exp.controller.sliding_names().len();
    // Events go out with the rows, as one column chunk per batch, not one chunk each.
    let mut events: Vec<Event> = Vec::new();
    while let Ok(msg) = rx.recv() {
        let result = match msg {
            Msg::Rows(rows) => {
                report.rows += rows.len() as u64;
                log_rows(&stream, &rows, &truth[..n_est], n_s, exp.disturbance)
                    .and_then(|()| log_events(&stream, &mut events))
            }
            Msg::Event { tick, t, level, text } => {
                events.push(Event { tick, t, level, text });
                Ok(())
            }
            Msg::Histograms(bars) => log_histograms(&stream, &bars),
        };
        if let Err(e) = result {
            fail(&mut report, e);
        }
    }
    if let Err(e) = log_events(&stream, &mut events) {
        fail(&mut report, e);
    }
    if let Err(e) = stream.flush_blocking() {
        fail(&mut report, format!("flush: {e}"));
    }
    // Dropping the last stream closes the file; then the footer, unless rows are missing.
    drop(stream);
    if report.complete {
        if let Err(e) = crate::rrd_footer::add(Path::new(&report.path)) {
            fail(&mut report, e);
        }
    }
    report
}

fn log_static(stream: &RecordingStream, exp: &Experiment) -> Result<(), String> {
    let names = series_names(exp.controller);
    let paths = [
        entity::STATE,
        entity::REFERENCE,
        entity::ERROR,
        entity::TAU,
        entity::SLIDING,
        entity::ESTIMATE,
        entity::TRUTH,
    ];
    for (path, n) in paths.iter().zip(names.iter()) {
        stream.log_static(*path, &SeriesLines::new().with_names(n.clone())).map_err(|e| e.to_string())?;
    }
    let statics: [(&str, Vec<&str>); 5] = [
        (entity::LYAPUNOV, vec!["V"]),
        (entity::DISTURBANCE, vec!["d1 [N]", "d2 [N·m]", "d3 [N]"]),
        (entity::DISTURBANCE_NORM, vec!["‖d‖₂ [N]"]),
        (entity::DISTURBANCE_BOUND, vec!["bound D [N]"]),
        (entity::TIMING, vec!["wake lateness", "sense → actuate", "controller compute"]),
    ];
    for (path, n) in statics {
        stream.log_static(path, &SeriesLines::new().with_names(n)).map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn log_rows(
    stream: &RecordingStream,
    rows: &[(TraceRow, Option<TickTiming>)],
    truth: &[f64],
    n_s: usize,
    bound: f64,
) -> Result<(), String> {
    let n = rows.len();
    let times = || {
        [
            TimeColumn::new_sequence(TICK, rows.iter().map(|(r, _)| r.tick as i64)),
            TimeColumn::new_duration_secs(SIM_TIME, rows.iter().map(|(r, _)| r.t)),
        ]
    };
    let send = |path: &str, k: usize, values: Vec<f64>| -> Result<(), String> {
        let cols = Scalars::new(values).columns(std::iter::repeat_n(k, n)).map_err(|e| e.to_string())?;
        stream.send_columns(path, times(), cols).map_err(|e| e.to_string())
    };
    // A constant: at the batch's first and last tick (once if the batch has one row).
    let edges: Vec<&TraceRow> = match rows {
        [] => vec![],
        [only] => vec![&only.0],
        [first, .., last] => vec![&first.0, &last.0],
    };
    let send_constant = |path: &str, value: &[f64]| -> Result<(), String> {
        let edge_times = [
            TimeColumn::new_sequence(TICK, edges.iter().map(|r| r.tick as i64)),
            TimeColumn::new_duration_secs(SIM_TIME, edges.iter().map(|r| r.t)),
        ];
        let values = edges.iter().flat_map(|_| value.iter().copied()).collect::<Vec<f64>>();
        let cols =
            Scalars::new(values).columns(std::iter::repeat_n(value.len(), edges.len())).map_err(|e| e.to_string())?;
        stream.send_columns(path, edge_times, cols).map_err(|e| e.to_string())
    };
    let v3 = |f: &dyn Fn(&TraceRow) -> [f64; 3]| rows.iter().flat_map(|(r, _)| f(r)).collect::<Vec<f64>>();
    send(entity::STATE, 3, v3(&|r| r.q.into()))?;
    send(entity::REFERENCE, 3, v3(&|r| r.q_des.into()))?;
    send(entity::ERROR, 3, v3(&|r| r.error().into()))?;
    send(entity::TAU, 3, v3(&|r| r.tau.into()))?;
    send(entity::DISTURBANCE, 3, v3(&|r| r.d.into()))?;
    send(
        entity::SLIDING,
        n_s,
        rows.iter().flat_map(|(r, _)| r.s.iter().take(n_s).copied().collect::<Vec<_>>()).collect(),
    )?;
    let k = truth.len();
    send(entity::ESTIMATE, k, rows.iter().flat_map(|(r, _)| r.estimates[..k].to_vec()).collect())?;
    send_constant(entity::TRUTH, truth)?;
    send(entity::LYAPUNOV, 1, rows.iter().map(|(r, _)| r.v).collect())?;
    send(entity::DISTURBANCE_NORM, 1, rows.iter().map(|(r, _)| r.d.norm()).collect())?;
    send_constant(entity::DISTURBANCE_BOUND, &[bound])?;
    if rows.iter().all(|(_, t)| t.is_some()) {
        let us = |ns: u64| ns as f64 / 1e3;
        let timing = rows
            .iter()
            .flat_map(|(_, t)| {
                let t = t.unwrap_or_default();
                [us(t.wake_lateness_ns), us(t.sense_to_actuate_ns), us(t.compute_ns)]
            })
            .collect();
        send(entity::TIMING, 3, timing)?;
    }
    Ok(())
}

fn log_histograms(stream: &RecordingStream, bars: &[Bars]) -> Result<(), String> {
    for b in bars {
        // Bars centred on their bucket, as wide as it (the default width is 1 x-unit).
        let lower = std::iter::once(0.0).chain(b.upper_us.iter().copied());
        let (centres, widths): (Vec<f64>, Vec<f32>) =
            b.upper_us.iter().zip(lower).map(|(&hi, lo)| (0.5 * (lo + hi), (hi - lo) as f32)).unzip();
        let chart = BarChart::new(b.counts.clone()).with_abscissa(centres).with_widths(widths);
        stream.log_static(format!("{}/{}", entity::HISTOGRAMS, b.name), &chart).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// One line for the summary: where the recording is and whether it is complete.
pub fn describe(r: &Report) -> String {
    match &r.error {
        None => format!("recording            {} ({} ticks, complete)", r.path, r.rows),
        Some(e) => format!("recording            {} INCOMPLETE ({} ticks logged): {e}", r.path, r.rows),
    }
}
