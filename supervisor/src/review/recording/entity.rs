//! What a recording holds: its entity paths (with series names and units) and how one
//! batch of rows, the events and the histograms are logged to a stream. The same code
//! feeds the file and the live viewer.

use common::config::Experiment;
use common::control::LawKind;
use common::trace::TraceRow;
use re_sdk::log::TimeColumn;
use re_sdk::RecordingStream;
use re_sdk_types::archetypes::{EncodedImage, Scalars, SeriesLines, TextDocument, TextLog};
use re_sdk_types::components::{Color, MediaType};
use std::ops::Range;

use super::{Event, Level, Msg, TickTiming, SIM_TIME, TICK};
use crate::histograms::{Kind, Percentiles, LABELS};
use crate::percentile_plot::Curve;
use crate::review::palette::{self, Rgb};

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
/// Each estimate over its true value (1 = converged): `/estimate/ratio/1`, `/2`, one
/// entity per plot of them ([`ratio_groups`]).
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
/// The bound D (a constant between changes: logged at batch edges and on both sides of
/// a change only).
pub const DISTURBANCE_BOUND: &str = "/disturbance/bound";
/// Per-tick timing of a live run [µs].
pub const TIMING: &str = "/timing/latency";
/// Events.
pub const EVENTS: &str = "/events";
/// The series of [`ERROR`], per axis.
pub const ERROR_NAMES: [&str; 3] = ["x − x_d [m]", "θ − θ_d [rad]", "x3 − x3_d [m]"];
/// The series of [`TAU`], per axis.
pub const TAU_NAMES: [&str; 3] = ["τ1 [N]", "τ2 [N·m]", "τ3 [N]"];

/// Which samples the plant applied at each tick, and the change in force: the trace's
/// `control_tick, disturbance_tick, safe, tuning` (-1: none). Not drawn: what `supervisor
/// replay RUN.rrd` needs.
pub const APPLIED: &str = "/plant/applied";

/// The experiment the run started with, as JSON (a static text document).
pub const EXPERIMENT: &str = "/run/experiment";

/// The changes in force during the run, as JSON (`tuning::Applied`s; static, logged at
/// the end).
pub const CHANGES: &str = "/run/changes";

/// The timing histograms' percentile plot (a picture, logged at the end of a live run).
pub const PERCENTILES: &str = "/histograms/percentiles";

/// The percentile plot's size [pixels]: twice a half-width view at the README's window
/// size, so it is sharp on a 2× display.
const PERCENTILE_PLOT: (u32, u32) = (1600, 900);

/// How an entity's series are drawn: a name, a colour and a width each.
#[derive(Debug, Clone, PartialEq)]
pub struct Style {
    /// Legend names.
    pub names: Vec<String>,
    /// Colours.
    pub colors: Vec<Rgb>,
    /// Line widths [points].
    pub widths: Vec<f32>,
}

impl Style {
    /// `names` in `colors` (one each), all `width` wide.
    pub fn new<S: ToString>(names: &[S], colors: impl IntoIterator<Item = Rgb>, width: f32) -> Style {
        let colors: Vec<Rgb> = colors.into_iter().take(names.len()).collect();
        Style { names: names.iter().map(S::to_string).collect(), widths: vec![width; colors.len()], colors }
    }

    /// The measured series of the three axes, in the axes' colours.
    pub fn axes(names: &[&str]) -> Style {
        Style::new(names, palette::AXIS, palette::MEASURED_WIDTH)
    }

    /// The entity's static `SeriesLines`: what the viewer draws its series with.
    pub fn lines(&self) -> SeriesLines {
        let colors = self.colors.iter().map(|c| Color::from_rgb(c[0], c[1], c[2]));
        SeriesLines::new().with_names(self.names.clone()).with_colors(colors).with_widths(self.widths.clone())
    }
}

/// The estimates in the plots of their ratios: as few plots as hold at most six each
/// (so a legend fits), equally full: six in one, ten in two of five.
pub fn ratio_groups(kind: LawKind) -> Vec<Range<usize>> {
    let n = kind.n_estimates();
    let plots = n.div_ceil(6).max(1);
    (0..plots).map(|g| g * n / plots..(g + 1) * n / plots).collect()
}

/// The entity of the ratios of group `g` of [`ratio_groups`].
pub fn ratio_entity(g: usize) -> String {
    format!("{ESTIMATE_RATIO}/{}", g + 1)
}

/// The histograms whose value is also plotted per tick (`TIMING`, in this order).
const TIMED: [usize; 3] =
    [Kind::WakeLateness as usize, Kind::SenseToActuate as usize, Kind::ControllerCompute as usize];

/// The colour of timing histogram `k` ([`NAMES`]' order), per tick and in the percentile
/// plot alike.
pub fn timing_colour(k: usize) -> Rgb {
    palette::categorical(k)
}

/// The colour of estimate `i`: its place in its ratio plot (the first of each plot
/// share one), the same in every view.
fn estimate_colour(kind: LawKind, i: usize) -> Rgb {
    let start = ratio_groups(kind).iter().find(|g| g.contains(&i)).map_or(0, |g| g.start);
    palette::categorical(i - start)
}

/// Every entity drawn as lines, with its style.
pub fn styles(kind: LawKind) -> Vec<(String, Style)> {
    let names = kind.estimate_names();
    let plain = |n: &str| n.replace("hat", "");
    let estimate_colours = (0..names.len()).map(|i| estimate_colour(kind, i));
    let sliding =
        if kind == LawKind::SingleInput { vec!["s [m/s²]"] } else { vec!["s1 [m/s]", "s2 [rad/s]", "s3 [m/s]"] };
    let mut styles = vec![
        (STATE, Style::axes(&["x [m]", "θ [rad]", "x3 [m]"])),
        (REFERENCE, Style::new(&["x_d [m]", "θ_d [rad]", "x3_d [m]"], palette::DESIRED, palette::GUIDE_WIDTH)),
        (ERROR, Style::axes(&ERROR_NAMES)),
        (TAU, Style::axes(&TAU_NAMES)),
        (SLIDING, Style::axes(&sliding)),
        (ESTIMATE, Style::new(names, estimate_colours, palette::MEASURED_WIDTH)),
        (
            TRUTH,
            Style::new(
                &names.iter().map(|n| format!("{} (true)", plain(n))).collect::<Vec<_>>(),
                std::iter::repeat(palette::REFERENCE),
                palette::GUIDE_WIDTH,
            ),
        ),
        (TRUTH_RATIO, Style::new(&["truth (1)"], [palette::REFERENCE], palette::GUIDE_WIDTH)),
        (LYAPUNOV, Style::new(&["V"], [palette::categorical(3)], palette::MEASURED_WIDTH)),
        (
            ADAPTATION_RATE,
            Style::new(&["log₁₀ slowest rate [1/s]"], [palette::categorical(4)], palette::MEASURED_WIDTH),
        ),
        (DISTURBANCE, Style::axes(&["d1 [N]", "d2 [N·m]", "d3 [N]"])),
        (DISTURBANCE_NORM, Style::new(&["‖d‖₂ [N]"], [palette::REFERENCE], palette::MEASURED_WIDTH)),
        (DISTURBANCE_BOUND, Style::new(&["bound D [N]"], [palette::BOUND], palette::GUIDE_WIDTH)),
        (TIMING, Style::new(&TIMED.map(|k| LABELS[k]), TIMED.map(timing_colour), palette::MEASURED_WIDTH)),
    ]
    .into_iter()
    .map(|(e, s)| (e.to_string(), s))
    .collect::<Vec<_>>();
    for (g, range) in ratio_groups(kind).into_iter().enumerate() {
        let group: Vec<String> = range.clone().map(|i| format!("{}/{}", names[i], plain(names[i]))).collect();
        let colours = range.map(|i| estimate_colour(kind, i));
        styles.push((ratio_entity(g), Style::new(&group, colours, palette::MEASURED_WIDTH)));
    }
    styles
}

/// The style of `entity` (an entity of [`styles`]).
pub fn style(kind: LawKind, entity: &str) -> Style {
    styles(kind)
        .into_iter()
        .find(|(e, _)| e == entity)
        .map(|(_, s)| s)
        .unwrap_or_else(|| Style::new::<&str>(&[], [], 0.0))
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
    for (path, style) in styles(exp.controller) {
        stream.log_static(path, &style.lines()).map_err(|e| e.to_string())?;
    }
    log_json(stream, EXPERIMENT, exp)
}

/// `value` as a static JSON text document at `path`.
fn log_json(stream: &RecordingStream, path: &str, value: &impl serde::Serialize) -> Result<(), String> {
    let json = serde_json::to_string(value).map_err(|e| e.to_string())?;
    let doc = TextDocument::new(json).with_media_type(MediaType::plain_text());
    stream.log_static(path, &doc).map_err(|e| e.to_string())
}

fn log_rows(
    stream: &RecordingStream,
    rows: &[(TraceRow, Option<TickTiming>)],
    truth: &[f64],
    n_s: usize,
    bound: &[(u64, f64, f64)],
    groups: &[Range<usize>],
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
    send(APPLIED, 4, rows.iter().flat_map(|(r, _)| r.from.values()).collect())?;
    send(DISTURBANCE, 3, v3(&|r| r.d.into()))?;
    send(SLIDING, n_s, rows.iter().flat_map(|(r, _)| r.s.iter().take(n_s).copied().collect::<Vec<_>>()).collect())?;
    let k = truth.len();
    send(ESTIMATE, k, rows.iter().flat_map(|(r, _)| r.estimates[..k].to_vec()).collect())?;
    send_constant(TRUTH, truth)?;
    for (g, range) in groups.iter().enumerate() {
        let ratios = rows.iter().flat_map(|(r, _)| estimate_ratio(&r.estimates[range.clone()], &truth[range.clone()]));
        send(&ratio_entity(g), range.len(), ratios.collect())?;
    }
    send_constant(TRUTH_RATIO, &[1.0])?;
    send(LYAPUNOV, 1, rows.iter().map(|(r, _)| r.v).collect())?;
    send(DISTURBANCE_NORM, 1, rows.iter().map(|(r, _)| common::disturbance::ball_norm(&r.d)).collect())?;
    let bound_times = [
        TimeColumn::new_sequence(TICK, bound.iter().map(|b| b.0 as i64)),
        TimeColumn::new_duration_secs(SIM_TIME, bound.iter().map(|b| b.1)),
    ];
    let cols = Scalars::new(bound.iter().map(|b| b.2)).columns(std::iter::repeat_n(1, bound.len()));
    stream.send_columns(DISTURBANCE_BOUND, bound_times, cols.map_err(|e| e.to_string())?).map_err(|e| e.to_string())?;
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

/// Draws the timing histograms' percentile plot and logs it as a picture.
fn log_percentiles(stream: &RecordingStream, curves: &[Percentiles]) -> Result<(), String> {
    crate::plotting::register_font().map_err(|e| e.to_string())?;
    let curves: Vec<Curve> = curves
        .iter()
        .map(|p| Curve { label: LABELS[p.index].to_string(), color: timing_colour(p.index), points: p.points.clone() })
        .collect();
    let title = if curves.is_empty() {
        "Timing: latency percentiles (no samples: the run had no tick)"
    } else {
        "Timing: latency percentiles (every tick of the run)"
    };
    let png = crate::plotting::png_bytes(PERCENTILE_PLOT, |area| {
        crate::percentile_plot::draw(area, title, &curves, crate::percentile_plot::DARK, 2)
    })
    .map_err(|e| format!("percentile plot: {e}"))?;
    let image = EncodedImage::from_file_contents(png).with_media_type(MediaType::PNG);
    stream.log_static(PERCENTILES, &image).map_err(|e| e.to_string())
}

/// The identifiability windows a batch closed: `(tick, t, slowest rate [1/s])`, logged
/// as log₁₀ at the window's last tick.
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

/// Where the bound D is drawn in a batch: `(tick, t, D)` at its first and last row, and
/// at the last row before and the first row from each change (`changes`: the ticks
/// from which a new D is in force), so the line steps where D changed. `now`: D in
/// force before the batch, then after it.
fn bound_points(
    rows: &[(TraceRow, Option<TickTiming>)],
    now: &mut f64,
    changes: &[(u64, f64)],
) -> Vec<(u64, f64, f64)> {
    fn push(points: &mut Vec<(u64, f64, f64)>, r: &TraceRow, d: f64) {
        if points.last().is_none_or(|p| p.0 != r.tick) {
            points.push((r.tick, r.t, d));
        }
    }
    let mut points: Vec<(u64, f64, f64)> = Vec::new();
    let mut prev: Option<&TraceRow> = None;
    for (r, _) in rows {
        let d = changes.iter().rev().find(|c| c.0 <= r.tick).map_or(*now, |c| c.1);
        if let Some(p) = prev.filter(|_| d != *now) {
            push(&mut points, p, *now);
        }
        if prev.is_none() || d != *now {
            push(&mut points, r, d);
        }
        prev = Some(r);
        *now = d;
    }
    if let Some(r) = prev {
        push(&mut points, r, *now);
    }
    points
}

/// One stream's logging state: what each batch needs (truth, sizes, D, the ratio
/// plots). The first error is kept; logging goes on after it.
pub struct Logger {
    stream: RecordingStream,
    truth: Vec<f64>,
    n_s: usize,
    bound: f64,
    groups: Vec<Range<usize>>,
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
            groups: ratio_groups(exp.controller),
            rows: 0,
        }
    }

    /// Logs one message.
    pub fn log(&mut self, msg: &Msg) {
        let result = match msg {
            Msg::Batch { rows, events, windows, bounds } => {
                self.rows += rows.len() as u64;
                let bound = bound_points(rows, &mut self.bound, bounds);
                let logged = if rows.is_empty() {
                    Ok(())
                } else {
                    log_rows(&self.stream, rows, &self.truth, self.n_s, &bound, &self.groups)
                };
                logged
                    .and_then(|()| log_adaptation_rates(&self.stream, windows))
                    .and_then(|()| log_events(&self.stream, events))
            }
            Msg::Histograms(curves) => log_percentiles(&self.stream, curves),
            Msg::Changes(applied) => log_json(&self.stream, CHANGES, &**applied),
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

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(ticks: std::ops::Range<u64>) -> Vec<(TraceRow, Option<TickTiming>)> {
        let exp = common::config::ExperimentArgs { duration: Some(1.0), ..Default::default() }.resolve().unwrap();
        let mut all = Vec::new();
        common::sim::run(&exp, |r| all.push(*r));
        all.into_iter().filter(|r| ticks.contains(&r.tick)).map(|r| (r, None)).collect()
    }

    fn ticks_and_bounds(points: &[(u64, f64, f64)]) -> Vec<(u64, f64)> {
        points.iter().map(|p| (p.0, p.2)).collect()
    }

    #[test]
    fn the_bound_is_drawn_at_batch_edges_and_steps_where_it_changed() {
        let mut now = 10.0;
        assert_eq!(ticks_and_bounds(&bound_points(&rows(0..10), &mut now, &[])), vec![(0, 10.0), (9, 10.0)]);
        let steps = bound_points(&rows(10..20), &mut now, &[(15, 20.0)]);
        assert_eq!(ticks_and_bounds(&steps), vec![(10, 10.0), (14, 10.0), (15, 20.0), (19, 20.0)]);
        assert_eq!(now, 20.0, "in force after the batch");
        let at_first = bound_points(&rows(20..30), &mut now, &[(20, 0.0)]);
        assert_eq!(ticks_and_bounds(&at_first), vec![(20, 0.0), (29, 0.0)], "the previous batch ended at 20");
        assert_eq!(ticks_and_bounds(&bound_points(&rows(30..31), &mut now, &[])), vec![(30, 0.0)]);
        assert!(bound_points(&[], &mut now, &[]).is_empty());
    }
}
