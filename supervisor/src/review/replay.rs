//! `supervisor replay`: re-runs a recorded run in this process (`common::replay`) and
//! says "identical" or the first tick and column that differ (exit 11). From the
//! recording (`RUN.rrd`: the experiment, the changes and per tick what the plant
//! applied are in it; every recorded per-tick value is compared) or from the trace and
//! the summary (every column of the trace is compared).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use common::config::{ConfigError, Experiment};
use common::control::LawKind;
use common::error::Error;
use common::exit::Exit;
use common::plant_policy::NO_CONTROL;
use common::replay::{self, Difference, Recorded, TraceRecord, Unreplayable, Verdict};
use common::trace::TraceRow;
use common::tuning::Applied;

use crate::review::recording::entity::{
    APPLIED, CHANGES, DISTURBANCE, ESTIMATE, EXPERIMENT, LYAPUNOV, SLIDING, STATE, TAU,
};
use crate::review::rrd_reader::{columns, for_each_chunk, text};

/// `supervisor replay` flags: a recording, or a trace with its summary.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The run's recording (`--record` of the run)
    #[arg(value_name = "RUN.rrd", required_unless_present = "trace", conflicts_with_all = ["trace", "summary"])]
    pub recording: Option<PathBuf>,
    /// The run's trace (`--trace` of the run): which samples the plant applied, per tick
    #[arg(long, value_name = "FILE.csv", requires = "summary")]
    pub trace: Option<PathBuf>,
    /// The run's summary (`--summary` of the run): its experiment and changes
    #[arg(long, value_name = "FILE.json", requires = "trace")]
    pub summary: Option<PathBuf>,
}

fn bad(field: &str, path: &Path, accepted: String) -> Error {
    ConfigError { field: field.into(), value: path.display().to_string(), accepted }.into()
}

fn read_rows(path: &Path) -> Result<(Vec<String>, Vec<replay::Row>), Error> {
    let fail = |e: csv::Error| bad("--trace", path, format!("a trace a run wrote ({e})"));
    let mut rd = csv::Reader::from_path(path).map_err(fail)?;
    let names = rd.headers().map_err(fail)?.iter().map(str::to_owned).collect();
    let rows = rd.records().map(|r| r.map(|r| r.iter().map(str::to_owned).collect())).collect::<Result<_, _>>();
    Ok((names, rows.map_err(fail)?))
}

/// A per-tick entity a replay compares: its path, the trace's names of its components,
/// and where a replayed row has them.
type Compared = (&'static str, Vec<&'static str>, fn(&TraceRow, LawKind) -> Vec<f64>);

/// The entities a recording holds per tick that a replay compares.
fn compared(kind: LawKind) -> Vec<Compared> {
    vec![
        (STATE, vec!["x", "theta", "x3"], |r, _| r.q.iter().copied().collect()),
        (TAU, vec!["tau1", "tau2", "tau3"], |r, _| r.tau.iter().copied().collect()),
        (APPLIED, vec!["control_tick", "disturbance_tick", "safe", "tuning"], |r, _| r.from.values().to_vec()),
        (DISTURBANCE, vec!["d1", "d2", "d3"], |r, _| r.d.iter().copied().collect()),
        (SLIDING, kind.sliding_names().to_vec(), |r, k| r.s.iter().take(k.sliding_names().len()).copied().collect()),
        (ESTIMATE, kind.estimate_names().to_vec(), |r, k| r.estimates[..k.n_estimates()].to_vec()),
        (LYAPUNOV, vec!["V"], |r, _| vec![r.v]),
    ]
}

/// A recording read back: per compared entity, its values by tick.
struct RrdRecord {
    kind: LawKind,
    values: BTreeMap<&'static str, BTreeMap<i64, Vec<f64>>>,
    ticks: u64,
}

/// What a recording holds for a replay: the experiment, the changes, the per-tick values.
fn read_rrd(path: &Path) -> Result<(Experiment, Vec<Applied>, RrdRecord), Error> {
    let not_rrd = || bad("RUN.rrd", path, "a recording written by --record (rerun 0.36)".into());
    let (mut exp_json, mut changes_json) = (None, None);
    let mut values: BTreeMap<&'static str, BTreeMap<i64, Vec<f64>>> = BTreeMap::new();
    let entities = compared(LawKind::Robust).into_iter().map(|c| c.0).collect::<Vec<_>>();
    for_each_chunk(path, not_rrd, |chunk| {
        let entity = chunk.entity_path().to_string();
        if entity == EXPERIMENT {
            exp_json = text(&chunk);
        } else if entity == CHANGES {
            changes_json = text(&chunk);
        } else if let Some(e) = entities.iter().find(|e| **e == entity).filter(|_| !chunk.is_static()) {
            let (ticks, _, rows) = columns(&chunk);
            values.entry(e).or_default().extend(ticks.into_iter().zip(rows));
        }
        Ok(())
    })?;
    let unreplayable = |what: &str| bad("RUN.rrd", path, format!("a recording of this build ({what})"));
    let exp: Experiment = serde_json::from_str(&exp_json.ok_or_else(|| unreplayable("no /run/experiment"))?)
        .map_err(|e| unreplayable(&format!("/run/experiment: {e}")))?;
    let changes: Vec<Applied> =
        serde_json::from_str(&changes_json.ok_or_else(|| unreplayable("no /run/changes: it did not end cleanly"))?)
            .map_err(|e| unreplayable(&format!("/run/changes: {e}")))?;
    let ticks = values.get(APPLIED).map_or(0, |v| v.len() as u64);
    Ok((exp.clone(), changes, RrdRecord { kind: exp.controller, values, ticks }))
}

impl RrdRecord {
    /// Refuses a recording whose per-tick values have a gap (a tick the supervisor lost).
    fn check(&self) -> Result<(), Unreplayable> {
        for (entity, names, _) in compared(self.kind) {
            let series = self.values.get(entity);
            let complete = series.is_some_and(|s| {
                s.len() as u64 == self.ticks
                    && s.keys().copied().eq(0..self.ticks as i64)
                    && s.values().all(|v| v.len() == names.len())
            });
            if !complete {
                return Err(Unreplayable(format!("{entity} does not hold ticks 0..{} (a lost tick?)", self.ticks)));
            }
        }
        Ok(())
    }
}

impl Recorded for RrdRecord {
    fn ticks(&self) -> u64 {
        self.ticks
    }

    fn provenance(&self, k: u64) -> Result<(u64, u64, bool), Unreplayable> {
        let v = &self.values[APPLIED][&(k as i64)];
        let tick = |x: f64| match x {
            -1.0 => Ok(NO_CONTROL),
            x if x >= 0.0 && x <= k as f64 && x.fract() == 0.0 => Ok(x as u64),
            x => Err(Unreplayable(format!("tick {k}: {APPLIED} holds {x}, not a tick up to {k} or -1"))),
        };
        Ok((tick(v[0])?, tick(v[1])?, v[2] == 1.0))
    }

    fn compare(&mut self, k: u64, replayed: &TraceRow) -> Option<Difference> {
        for (entity, names, of) in compared(self.kind) {
            let recorded = &self.values[entity][&(k as i64)];
            let mine = of(replayed, self.kind);
            if let Some(i) = mine.iter().zip(recorded).position(|(a, b)| a.to_bits() != b.to_bits()) {
                let column = names[i].to_owned();
                return Some(Difference {
                    tick: k,
                    column,
                    recorded: recorded[i].to_string(),
                    replayed: mine[i].to_string(),
                });
            }
        }
        None
    }
}

/// Why `path` cannot be replayed, as bad input (exit 2).
fn unreplayable<'a>(field: &'static str, path: &'a Path) -> impl Fn(Unreplayable) -> Error + 'a {
    move |e| bad(field, path, format!("a run that can be replayed ({e})"))
}

/// A trace and its summary, checked to belong together.
fn trace_and_summary(trace: &Path, summary: &Path) -> Result<(common::summary::Summary, TraceRecord), Error> {
    let summary = common::summary::Summary::read(summary)?;
    let fail = unreplayable("--trace", trace);
    if summary.misses.controller_restarts > 0 {
        let why = "its controller was restarted, and resumed from estimates the trace does not hold";
        return Err(fail(Unreplayable(why.into())));
    }
    let (names, rows) = read_rows(trace)?;
    if rows.len() as u64 != summary.tracking.ticks {
        let why = format!(
            "{} rows where its summary has {} ticks: another run's, or cut short",
            rows.len(),
            summary.tracking.ticks
        );
        return Err(fail(Unreplayable(why)));
    }
    let record = TraceRecord::new(&summary.experiment, names, rows).map_err(&fail)?;
    Ok((summary, record))
}

/// Runs `supervisor replay`.
pub fn run(args: &ReplayArgs) -> Result<Exit, Error> {
    let started = std::time::Instant::now();
    let (what, verdict) = match (&args.recording, &args.trace, &args.summary) {
        (Some(rrd), _, _) => {
            let (exp, changes, mut record) = read_rrd(rrd)?;
            let fail = unreplayable("RUN.rrd", rrd);
            record.check().map_err(&fail)?;
            (rrd, replay::replay(&exp, &changes, &mut record).map_err(&fail)?)
        }
        (None, Some(trace), Some(summary)) => {
            let (summary, mut record) = trace_and_summary(trace, summary)?;
            let verdict = replay::replay(&summary.experiment, &summary.tuning, &mut record);
            (trace, verdict.map_err(unreplayable("--trace", trace))?)
        }
        _ => unreachable!("clap requires a recording, or a trace with its summary"),
    };
    let seconds = started.elapsed().as_secs_f64();
    match verdict {
        Verdict::Identical(c) => {
            println!(
                "identical: {} ticks of {} replayed in {seconds:.2} s, every field as recorded ({} held controls, {} held disturbances, {} ticks in the safe state, {} changes)",
                c.ticks,
                what.display(),
                c.held_controls,
                c.held_disturbances,
                c.safe_ticks,
                c.changes
            );
            Ok(Exit::Success)
        }
        Verdict::Differs(d) => {
            println!("differs: {d}");
            Ok(Exit::NotAsRecorded)
        }
    }
}
