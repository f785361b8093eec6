//! What a recording holds: its entity paths (with series names and units) and how one
//! batch of rows, the events and the histograms are logged to a stream. The same code
//! feeds the file and the live viewer.

use common::config::Experiment;
use common::control::LawKind;
use common::trace::TraceRow;
use re_sdk::log::TimeColumn;
use re_sdk::RecordingStream;
use re_sdk_types::archetypes::{BarChart, Scalars, SeriesLines, TextLog};

use super::{Event, Level, Msg, TickTiming, SIM_TIME, TICK};
use crate::histograms::Bars;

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
/// Each estimate over its true value (1 = converged).
pub const ESTIMATE_RATIO: &str = "/estimate/ratio";
/// The line 1.0 (a constant: logged at batch edges only).
pub const TRUTH_RATIO: &str = "/truth/ratio";
/// Lyapunov function.
pub const LYAPUNOV: &str = "/lyapunov/V";
/// The identifiability monitor: log₁₀ of the slowest adaptation rate [1/s] of each 5 s
/// window of the measured regressor (IV.A and IV.B), at the window's end.
pub const ADAPTATION_RATE: &str = "/adaptation/slowest_rate";
/// A rate that is not excited at all is drawn at this log₁₀ floor.
pub const ADAPTATION_RATE_FLOOR: f64 = -12.0;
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

fn series_names(kind: LawKind) -> [Vec<String>; 9] {
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let est: Vec<String> = kind.estimate_names().iter().map(|n| n.to_string()).collect();
    let truth: Vec<String> = kind.estimate_names().iter().map(|n| format!("{} (true)", n.replace("hat", ""))).collect();
    let ratio: Vec<String> = kind.estimate_names().iter().map(|n| format!("{n}/{}", n.replace("hat", ""))).collect();
    [
        s(&["x [m]", "θ [rad]", "x3 [m]"]),
        s(&["x_d [m]", "θ_d [rad]", "x3_d [m]"]),
        s(&["x − x_d [m]", "θ − θ_d [rad]", "x3 − x3_d [m]"]),
        s(&["τ1 [N]", "τ2 [N·m]", "τ3 [N]"]),
        if kind == LawKind::SingleInput { s(&["s [m/s²]"]) } else { s(&["s1 [m/s]", "s2 [rad/s]", "s3 [m/s]"]) },
        est,
        truth,
        ratio,
        s(&["truth (1)"]),
    ]
}

/// `â_i / a_i`, each estimate over its true value; NaN (a gap in the plot) where the
/// true value is zero, since no ratio says anything there.
pub fn estimate_ratio<'a>(estimates: &'a [f64], truth: &'a [f64]) -> impl Iterator<Item = f64> + 'a {
    estimates.iter().zip(truth).map(|(&e, &a)| if a == 0.0 { f64::NAN } else { e / a })
}

/// Logs a batch's events as one chunk on both timelines.
fn log_events(stream: &RecordingStream, events: &[Event]) -> Result<(), String> {
    if events.is_empty() {
        return Ok(());
    }
    let times = [
        TimeColumn::new_sequence(TICK, events.iter().map(|e| e.tick as i64)),
        TimeColumn::new_duration_secs(SIM_TIME, events.iter().map(|e| e.t)),
    ];
    let level = |l: Level| match l {
        Level::Info => re_sdk_types::components::TextLogLevel::INFO,
        Level::Warn => re_sdk_types::components::TextLogLevel::WARN,
        Level::Error => re_sdk_types::components::TextLogLevel::ERROR,
    };
    let columns = TextLog::update_fields()
        .with_many_text(events.iter().map(|e| e.text.clone()))
        .with_many_level(events.iter().map(|e| level(e.level)))
        .columns_of_unit_batches()
        .map_err(|e| e.to_string())?;
    stream.send_columns(EVENTS, times, columns).map_err(|e| e.to_string())
}

fn log_static(stream: &RecordingStream, exp: &Experiment) -> Result<(), String> {
    let names = series_names(exp.controller);
    let paths = [STATE, REFERENCE, ERROR, TAU, SLIDING, ESTIMATE, TRUTH, ESTIMATE_RATIO, TRUTH_RATIO];
    for (path, n) in paths.iter().zip(names.iter()) {
        stream.log_static(*path, &SeriesLines::new().with_names(n.clone())).map_err(|e| e.to_string())?;
    }
    let statics: [(&str, Vec<&str>); 6] = [
        (LYAPUNOV, vec!["V"]),
        (ADAPTATION_RATE, vec!["log₁₀ slowest rate [1/s] per 5 s (−12: not excited)"]),
        (DISTURBANCE, vec!["d1 [N]", "d2 [N·m]", "d3 [N]"]),
        (DISTURBANCE_NORM, vec!["‖d‖₂ [N]"]),
        (DISTURBANCE_BOUND, vec!["bound D [N]"]),
        (TIMING, vec!["wake lateness", "sense → actuate", "controller compute"]),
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
    send(STATE, 3, v3(&|r| r.q.into()))?;
    send(REFERENCE, 3, v3(&|r| r.q_des.into()))?;
    send(ERROR, 3, v3(&|r| r.error().into()))?;
    send(TAU, 3, v3(&|r| r.tau.into()))?;
    send(DISTURBANCE, 3, v3(&|r| r.d.into()))?;
    send(SLIDING, n_s, rows.iter().flat_map(|(r, _)| r.s.iter().take(n_s).copied().collect::<Vec<_>>()).collect())?;
    let k = truth.len();
    send(ESTIMATE, k, rows.iter().flat_map(|(r, _)| r.estimates[..k].to_vec()).collect())?;
    send_constant(TRUTH, truth)?;
    send(ESTIMATE_RATIO, k, rows.iter().flat_map(|(r, _)| estimate_ratio(&r.estimates[..k], truth)).collect())?;
    send_constant(TRUTH_RATIO, &[1.0])?;
    send(LYAPUNOV, 1, rows.iter().map(|(r, _)| r.v).collect())?;
    send(DISTURBANCE_NORM, 1, rows.iter().map(|(r, _)| common::disturbance::ball_norm(&r.d)).collect())?;
    send_constant(DISTURBANCE_BOUND, &[bound])?;
    if rows.iter().all(|(_, t)| t.is_some()) {
        let us = |ns: u64| ns as f64 / 1e3;
        let timing = rows
            .iter()
            .flat_map(|(_, t)| {
                let t = t.unwrap_or_default();
                [us(t.wake_lateness_ns), us(t.sense_to_actuate_ns), us(t.compute_ns)]
            })
            .collect();
        send(TIMING, 3, timing)?;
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
        stream.log_static(format!("{}/{}", HISTOGRAMS, b.name), &chart).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The identifiability monitor's window ends in `rows`: `(tick, t, log₁₀ rate)`.
fn log_adaptation_rates(stream: &RecordingStream, closed: &[(u64, f64, f64)]) -> Result<(), String> {
    if closed.is_empty() {
        return Ok(());
    }
    let times = [
        TimeColumn::new_sequence(TICK, closed.iter().map(|c| c.0 as i64)),
        TimeColumn::new_duration_secs(SIM_TIME, closed.iter().map(|c| c.1)),
    ];
    let values = closed.iter().map(|c| c.2.max(10f64.powf(ADAPTATION_RATE_FLOOR)).log10()).collect::<Vec<f64>>();
    let cols = Scalars::new(values).columns(std::iter::repeat_n(1, closed.len())).map_err(|e| e.to_string())?;
    stream.send_columns(ADAPTATION_RATE, times, cols).map_err(|e| e.to_string())
}

/// One stream's logging state: what each batch needs (truth, sizes, D, the
/// identifiability monitor). The first error is kept; logging goes on after it.
pub struct Logger {
    stream: RecordingStream,
    truth: Vec<f64>,
    n_s: usize,
    bound: f64,
    monitor: Option<common::identifiability::Monitor>,
    /// Rows logged.
    pub rows: u64,
    /// The first error.
    pub error: Option<String>,
}

impl Logger {
    /// Logs what is static (series names) on `stream`.
    pub fn start(stream: RecordingStream, exp: &Experiment) -> Logger {
        let truth = exp.controller.truth(&exp.params())[..exp.controller.n_estimates()].to_vec();
        Logger {
            error: log_static(&stream, exp).err(),
            stream,
            truth,
            n_s: exp.controller.sliding_names().len(),
            bound: exp.disturbance,
            monitor: common::metrics::monitor_of(exp),
            rows: 0,
        }
    }

    /// Logs one message.
    pub fn log(&mut self, msg: &Msg) {
        let result = match msg {
            Msg::Batch { rows, events } => {
                self.rows += rows.len() as u64;
                let logged = if rows.is_empty() {
                    Ok(())
                } else {
                    log_rows(&self.stream, rows, &self.truth, self.n_s, self.bound)
                };
                let closed: Vec<(u64, f64, f64)> = match self.monitor.as_mut() {
                    None => vec![],
                    Some(m) => {
                        rows.iter().filter_map(|(r, _)| m.add(r.t, &r.q, &r.dq).map(|v| (r.tick, r.t, v))).collect()
                    }
                };
                logged
                    .and_then(|()| log_adaptation_rates(&self.stream, &closed))
                    .and_then(|()| log_events(&self.stream, events))
            }
            Msg::Histograms(bars) => log_histograms(&self.stream, bars),
        };
        if let Err(e) = result {
            self.error.get_or_insert(e);
        }
    }

    /// Flushes and closes the stream.
    pub fn close(mut self) -> (u64, Option<String>) {
        if let Err(e) = self.stream.flush_blocking() {
            self.error.get_or_insert(format!("flush: {e}"));
        }
        (self.rows, self.error)
    }
}
