//! `supervisor compare A.rrd B.rrd ... --out C.rrd`: runs side by side in one plot.
//!
//! The viewer shows one recording at a time in a view, so two runs opened together
//! (`rerun a.rrd b.rrd`) can only be switched between. This copies each input's data
//! under an entity subtree of its own (`/run1/...`, `/run2/...`; the overlaid
//! three-axis entities split into one entity per axis) into one recording and
//! opens it on a layout that overlays the runs, one plot per quantity and axis, each
//! line named after what tells the runs apart (the parts of their recording names that
//! differ: `sim` / `live realtime`, `IV.A` / `IV.B`). With two runs it adds their
//! difference (run 2 − run 1) of the tracking error and the control, tick by tick: zero
//! where the runs agree, so a deadline miss shows as the first departure.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::Args;
use common::config::ConfigError;
use common::error::Error;
use common::exit::Exit;
use re_sdk::log::TimeColumn;
use re_sdk::log::{Chunk, ChunkId};
use re_sdk::RecordingStream;
use re_sdk_types::archetypes::Scalars;

use crate::review::blueprint::{Layout, Node, View, ViewKind};
use crate::review::palette;
use crate::review::recording::entity::*;
use crate::review::recording::{APP_ID, SIM_TIME, TICK};
use crate::review::rrd_reader::{columns, for_each_chunk};

/// `supervisor compare` flags.
#[derive(Debug, Clone, Args)]
pub struct CompareArgs {
    /// Recordings to compare (from `--record`, sim or live), two or more
    #[arg(value_name = "RUN.rrd", num_args = 2..)]
    pub runs: Vec<PathBuf>,
    /// The recording holding them all
    #[arg(long, value_name = "FILE.rrd")]
    pub out: PathBuf,
}

/// Runs longer than this get no difference plot (it holds both runs' values in memory).
const MAX_DIFF_TICKS: usize = 1_000_000;

/// What is overlaid: (entity, the entity of each of its series in the output, the
/// plot's title per series). A multi-series entity is split into one entity per series
/// (`/run1/error/q/x`), so each plot holds one line per run and its legend names only
/// the runs.
const OVERLAID: [(&str, &[&str], &[&str]); 3] = [
    (ERROR, &["x", "theta", "x3"], &ERROR_NAMES),
    (TAU, &["tau1", "tau2", "tau3"], &TAU_NAMES),
    (LYAPUNOV, &[""], &["Lyapunov function V"]),
];

/// Where series `part` of `entity` of the run under `prefix` goes.
fn overlay_path(prefix: &str, entity: &str, part: &str) -> String {
    if part.is_empty() {
        format!("{prefix}{entity}")
    } else {
        format!("{prefix}{entity}/{part}")
    }
}

/// Differenced when there are two runs: (entity, its difference's entity, title, series).
const DIFFERENCED: [(&str, &str, &str, [&str; 3]); 2] = [
    (ERROR, "/difference/error", "run 2 − run 1: tracking error", ERROR_NAMES),
    (TAU, "/difference/tau", "run 2 − run 1: control", TAU_NAMES),
];

fn bad(field: &str, value: &Path, accepted: &str) -> Error {
    ConfigError { field: field.into(), value: value.display().to_string(), accepted: accepted.into() }.into()
}

/// One input, read once to check it is a recording of a run: its name and length [s].
fn read_name(path: &Path) -> Result<(String, f64), Error> {
    if !path.is_file() {
        return Err(bad("RUN.rrd", path, "an existing, readable .rrd file"));
    }
    let name_component = re_sdk::RecordingInfo::descriptor_name().component;
    let mut name = None;
    let mut has_data = false;
    let mut last_ns = 0i64;
    let not_rrd = || bad("RUN.rrd", path, "a recording written by --record (rerun 0.36)");
    for_each_chunk(path, not_rrd, |chunk| {
        let entity = chunk.entity_path().to_string();
        if entity == "/__properties" {
            name = chunk.component_mono::<re_sdk_types::components::Name>(name_component, 0).and_then(Result::ok);
        } else if entity == ERROR {
            has_data = true;
            last_ns = chunk.iter_indices(&SIM_TIME.into()).map(|(t, _)| t.as_i64()).fold(last_ns, i64::max);
        }
        Ok(())
    })?;
    if !has_data {
        return Err(not_rrd());
    }
    let name = name.map(|n| n.to_string()).unwrap_or_else(|| path.display().to_string());
    Ok((name, last_ns as f64 / 1e9))
}

/// What tells each name apart: its words that not every name has (the start time only
/// if nothing else differs); `run N` if the names are the same.
pub fn labels(names: &[String]) -> Vec<String> {
    let words: Vec<Vec<&str>> = names.iter().map(|n| n.split(' ').collect()).collect();
    let in_all = |w: &str| words.iter().all(|ws| ws.contains(&w));
    let is_time = |w: &str| w.parse::<re_sdk::time::Timestamp>().is_ok();
    let pick = |keep_time: bool| -> Vec<String> {
        words
            .iter()
            .map(|ws| {
                ws.iter().filter(|w| !in_all(w) && (keep_time || !is_time(w))).copied().collect::<Vec<_>>().join(" ")
            })
            .collect()
    };
    let without_time = pick(false);
    let distinct = |v: &[String]| v.iter().all(|l| !l.is_empty()) && (1..v.len()).all(|i| !v[..i].contains(&v[i]));
    if distinct(&without_time) {
        return without_time;
    }
    let with_time = pick(true);
    if distinct(&with_time) {
        return with_time;
    }
    (1..=names.len()).map(|i| format!("run {i}")).collect()
}

/// Per tick, the `sim_time` [ns] and values of one entity (for the difference).
type Series = BTreeMap<i64, (i64, Vec<f64>)>;

/// Both time columns of the output, from `tick` and `sim_time` [ns].
fn time_columns(ticks: &[i64], ns: &[i64]) -> [TimeColumn; 2] {
    [
        TimeColumn::new_sequence(TICK, ticks.iter().copied()),
        TimeColumn::new_duration_nanos(SIM_TIME, ns.iter().copied()),
    ]
}

/// Copies the recording store of `path` under `prefix` into `stream`. With `keep`, also
/// returns the values of the differenced entities, unless the run is longer than
/// [`MAX_DIFF_TICKS`] (then `None`, and they were not kept).
fn copy(stream: &RecordingStream, path: &Path, prefix: &str, keep: bool) -> Result<Option<[Series; 2]>, Error> {
    let fail = |e: &dyn std::fmt::Display| Error::Internal(format!("{}: {e}", path.display()));
    let mut kept: Option<[Series; 2]> = keep.then(Default::default);
    let unreadable = || fail(&"cannot be read or decoded (it could when checked)");
    for_each_chunk(path, unreadable, |chunk| {
        let entity = chunk.entity_path().to_string();
        if entity.starts_with("/__") {
            return Ok(()); // recording properties: the output has its own
        }
        let differenced = DIFFERENCED.iter().position(|(from, ..)| *from == entity);
        let split: Option<&[&str]> =
            OVERLAID.iter().find(|(e, parts, _)| *e == entity && parts.len() > 1).map(|(_, parts, _)| *parts);
        if (differenced.is_some() || split.is_some()) && !chunk.is_static() {
            let (ticks, ns, rows) = columns(&chunk);
            if let (Some(i), Some(series)) = (differenced, kept.as_mut()) {
                let s = &mut series[i];
                s.extend(ticks.iter().zip(&ns).zip(&rows).map(|((k, t), v)| (*k, (*t, v.clone()))));
                if s.len() > MAX_DIFF_TICKS {
                    kept = None;
                }
            }
            // Split: one single-series entity per part (its static names are the run's).
            for (i, part) in split.unwrap_or_default().iter().enumerate() {
                let cols = Scalars::new(rows.iter().map(|r| r[i]))
                    .columns(std::iter::repeat_n(1, rows.len()))
                    .map_err(|e| fail(&e))?;
                stream
                    .send_columns(overlay_path(prefix, &entity, part), time_columns(&ticks, &ns), cols)
                    .map_err(|e| fail(&e))?;
            }
        }
        if split.is_some() {
            return Ok(());
        }
        let moved = Chunk::from_native_row_ids(
            ChunkId::new(),
            format!("{prefix}{entity}").into(),
            None,
            chunk.row_ids_slice(),
            chunk.timelines().clone(),
            chunk.components().clone(),
        )
        .map_err(|e| fail(&e))?;
        stream.send_chunk(moved);
        Ok(())
    })?;
    Ok(kept)
}

/// Logs `b − a` at the ticks both have.
fn log_difference(stream: &RecordingStream, to: &str, a: &Series, b: &Series) -> Result<(), String> {
    let both: Vec<(i64, i64, Vec<f64>)> = a
        .iter()
        .filter_map(|(k, (t, va))| b.get(k).map(|(_, vb)| (*k, *t, vb.iter().zip(va).map(|(y, x)| y - x).collect())))
        .collect();
    let Some(n) = both.first().map(|(_, _, v)| v.len()) else { return Ok(()) };
    let (ticks, ns): (Vec<i64>, Vec<i64>) = both.iter().map(|(k, t, _)| (*k, *t)).unzip();
    let values: Vec<f64> = both.iter().flat_map(|(_, _, v)| v.iter().copied()).collect();
    let cols = Scalars::new(values).columns(std::iter::repeat_n(n, both.len())).map_err(|e| e.to_string())?;
    stream.send_columns(to, time_columns(&ticks, &ns), cols).map_err(|e| e.to_string())
}

/// The subtree of run `i` (0-based) in the output.
fn run_prefix(i: usize) -> String {
    format!("/run{}", i + 1)
}

/// The overlay layout: for two runs their difference first, then a tab per quantity
/// with one full-width plot per axis and a line per run (in the run's colour), every
/// run's events.
fn layout(labels: &[String], differences: bool, duration: f64) -> Layout {
    let prefix = run_prefix;
    let overlay = |(entity, parts, titles): (&str, &[&str], &[&str])| -> Vec<Node> {
        parts
            .iter()
            .zip(titles.iter())
            .map(|(part, title)| {
                let paths: Vec<String> = (0..labels.len()).map(|i| overlay_path(&prefix(i), entity, part)).collect();
                let contents: Vec<&str> = paths.iter().map(String::as_str).collect();
                Node::View(View::new(ViewKind::TimeSeries, *title, &contents).legend(labels))
            })
            .collect()
    };
    let [error, tau, lyapunov] = OVERLAID.map(overlay);
    let events: Vec<String> = (0..labels.len()).map(|i| format!("{}{EVENTS}", prefix(i))).collect();
    let events =
        Node::View(View::new(ViewKind::TextLog, "Events", &events.iter().map(String::as_str).collect::<Vec<_>>()));
    let mut tabs = vec![
        Node::Column(Some("Tracking error".into()), error),
        Node::Column(Some("Control".into()), tau),
        Node::Column(Some("Lyapunov V, events".into()), lyapunov.into_iter().chain([events]).collect()),
    ];
    if differences {
        let views = DIFFERENCED
            .iter()
            .map(|(_, to, title, names)| Node::View(View::new(ViewKind::TimeSeries, *title, &[to]).legend(names)))
            .collect();
        // First: where two runs depart is what their comparison is for.
        tabs.insert(0, Node::Column(Some("run 2 − run 1".into()), views));
    }
    Layout { root: Node::Tabs(None, tabs), timeline: SIM_TIME, duration }
}

/// `supervisor compare`.
pub fn run(args: &CompareArgs) -> Result<Exit, Error> {
    // Every input is read (and checked) before the output exists.
    let (names, durations): (Vec<String>, Vec<f64>) =
        args.runs.iter().map(|p| read_name(p)).collect::<Result<Vec<_>, _>>()?.into_iter().unzip();
    if args.runs.iter().any(|p| p == &args.out) {
        return Err(bad("--out", &args.out, "a file other than the inputs"));
    }
    common::config::check_writable("--out", &args.out)?;
    let labels = labels(&names);
    merge(&args.runs, &labels, durations.iter().copied().fold(0.0, f64::max), &args.out)?;
    for (path, label) in args.runs.iter().zip(&labels) {
        println!("run {label:<24} {}", path.display());
    }
    println!("wrote {} (open it with `rerun {}`)", args.out.display(), args.out.display());
    Ok(Exit::Success)
}

/// Writes the recordings `runs` (checked, the longest `duration` seconds), their lines
/// named `labels`, overlaid into `out`; with two runs, their difference too.
pub fn merge(runs: &[PathBuf], labels: &[String], duration: f64, out: &Path) -> Result<(), Error> {
    let differences = runs.len() == 2;
    let fail = |e: &dyn std::fmt::Display| Error::Internal(format!("{}: {e}", out.display()));
    let stream = re_sdk::RecordingStreamBuilder::new(APP_ID)
        .recording_name(format!("compare: {}", labels.join(" | ")))
        .save(out)
        .map_err(|e| fail(&e))?;
    crate::review::blueprint::send(&stream, APP_ID, &layout(labels, differences, duration)).map_err(|e| fail(&e))?;
    if runs.len() > palette::CATEGORICAL.len() {
        eprintln!(
            "compare: {} runs and {} colours: runs {} apart share a colour, and legends beyond nine lines scroll",
            runs.len(),
            palette::CATEGORICAL.len(),
            palette::CATEGORICAL.len()
        );
    }
    let mut kept = Vec::new();
    for (i, (path, label)) in runs.iter().zip(labels).enumerate() {
        let prefix = run_prefix(i);
        kept.push(copy(&stream, path, &prefix, differences)?);
        // The line of each overlaid series is named after its run and drawn in its
        // colour (after the copy: the run's own static style is replaced).
        // Earlier runs wider: where runs agree, each line shows inside the one before.
        let width = palette::MEASURED_WIDTH * (1 + (runs.len() - 1 - i).min(3)) as f32;
        let lines = Style::new(&[label], [palette::categorical(i)], width).lines();
        for (entity, parts, _) in OVERLAID {
            for part in parts.iter() {
                stream.log_static(overlay_path(&prefix, entity, part), &lines).map_err(|e| fail(&e))?;
            }
        }
    }
    if differences {
        let both: Option<Vec<[Series; 2]>> = kept.into_iter().collect();
        for (i, (_, to, _, names)) in DIFFERENCED.iter().enumerate() {
            stream.log_static(*to, &Style::axes(names).lines()).map_err(|e| fail(&e))?;
            if let Some([a, b]) = both.as_deref() {
                log_difference(&stream, to, &a[i], &b[i]).map_err(|e| fail(&e))?;
            }
        }
        if both.is_none() {
            eprintln!("compare: runs longer than {MAX_DIFF_TICKS} ticks: no difference plot");
        }
    }
    stream.flush_blocking().map_err(|e| fail(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn labels_are_what_differs() {
        let l = labels(&names(&[
            "IV.B D=10 smooth 1000 Hz sim 2026-12-13T14:00:00Z",
            "IV.B D=10 smooth 1000 Hz live realtime 2026-12-13T14:00:05Z",
        ]));
        assert_eq!(l, ["sim", "live realtime"]);
        let l = labels(&names(&[
            "IV.A D=10 smooth 1000 Hz sim 2026-12-13T14:00:00Z",
            "IV.B D=10 smooth 1000 Hz sim 2026-12-13T14:00:00Z",
        ]));
        assert_eq!(l, ["IV.A", "IV.B"]);
    }

    #[test]
    fn the_start_time_tells_runs_apart_when_nothing_else_does() {
        let l = labels(&names(&["IV.A D=0 sim 2026-12-13T14:00:00Z", "IV.A D=0 sim 2026-12-13T14:00:09Z"]));
        assert_eq!(l, ["2026-12-13T14:00:00Z", "2026-12-13T14:00:09Z"]);
        let same = names(&["IV.A D=0 sim 2026-12-13T14:00:00Z", "IV.A D=0 sim 2026-12-13T14:00:00Z"]);
        assert_eq!(labels(&same), ["run 1", "run 2"]);
    }
}
