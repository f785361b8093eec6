//! Exact replay of a recorded run in one process: the experiment and its changes from
//! the summary, and from the trace, for each tick, which control and which disturbance
//! the plant applied (their ticks: a held input is an earlier tick's, the safe state
//! none) and whether it was in its safe state. Everything else is computed again with
//! the code of `sim` and of the processes (`Machine`, the law, the sensor, the
//! profiles, `trace_row`) and compared with the recording, field by field as written:
//! a realtime run with misses, held inputs, safe-state entries and changes replays
//! identical, or the first tick and column that differ are named. Pure: plain values in,
//! a verdict out.

use crate::config::Experiment;
use crate::control::{ControlLaw, ControlOutput};
use crate::machine::Machine;
use crate::model::V3;
use crate::plant_policy::NO_CONTROL;
use crate::sim::trace_row;
use crate::trace::{header, Provenance, TraceRow, TraceWriter};
use crate::tuning::{self, Applied, Tuned};

/// How a replay ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Every field of every row is what the replay computes.
    Identical(Counts),
    /// The first field that is not.
    Differs(Difference),
}

/// What the replayed run went through.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Rows replayed.
    pub ticks: u64,
    /// Ticks that applied an earlier tick's control (a miss held it).
    pub held_controls: u64,
    /// Ticks that applied an earlier tick's disturbance.
    pub held_disturbances: u64,
    /// Ticks closed in the safe state.
    pub safe_ticks: u64,
    /// Changes in force by the end.
    pub changes: u64,
}

/// The first field where the recording and the replay disagree.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    /// Its tick.
    pub tick: u64,
    /// Its column.
    pub column: String,
    /// As recorded.
    pub recorded: String,
    /// As replayed.
    pub replayed: String,
}

impl std::fmt::Display for Difference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "tick {}, column {}: recorded {}, replayed {}", self.tick, self.column, self.recorded, self.replayed)
    }
}

/// Why a recording cannot be replayed at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct Unreplayable(pub String);

/// A recorded run, as `replay` reads it: what the plant applied at each tick, and
/// whether a replayed row is what was recorded. A trace ([`TraceRecord`]) holds every
/// column; a recording holds most of them (the supervisor's `replay RUN.rrd`).
pub trait Recorded {
    /// Ticks recorded (rows `0..ticks`).
    fn ticks(&self) -> u64;
    /// Tick `k`: the ticks of the control and the disturbance the plant applied
    /// ([`NO_CONTROL`]: none) and whether it was in its safe state after the tick.
    fn provenance(&self, k: u64) -> Result<(u64, u64, bool), Unreplayable>;
    /// The first recorded field of tick `k` that is not `replayed`'s.
    fn compare(&mut self, k: u64, replayed: &TraceRow) -> Option<Difference>;
}

/// One recorded row: its fields as written, in [`header`] order.
pub type Row = Vec<String>;

/// Where the provenance columns are, and reading them.
struct Columns {
    control_tick: usize,
    disturbance_tick: usize,
    safe: usize,
}

impl Columns {
    fn of(names: &[&str]) -> Columns {
        let at = |n: &str| names.iter().position(|c| *c == n).expect("the trace header has it");
        Columns { control_tick: at("control_tick"), disturbance_tick: at("disturbance_tick"), safe: at("safe") }
    }

    /// The provenance a recorded row states.
    fn read(&self, row: &Row, k: u64) -> Result<(u64, u64, bool), Unreplayable> {
        let tick =
            |i: usize| -> Result<u64, Unreplayable> {
                match row[i].as_str() {
                    "-1" => Ok(NO_CONTROL),
                    s => s.parse::<u64>().ok().filter(|&j| j <= k).ok_or_else(|| {
                        Unreplayable(format!("tick {k}: column {i} is `{s}`, not a tick up to {k} or -1"))
                    }),
                }
            };
        let safe = match row[self.safe].as_str() {
            "0" => false,
            "1" => true,
            s => return Err(Unreplayable(format!("tick {k}: safe is `{s}`, not 0 or 1"))),
        };
        Ok((tick(self.control_tick)?, tick(self.disturbance_tick)?, safe))
    }
}

/// A trace read back: its header and rows, as written.
pub struct TraceRecord {
    names: Vec<String>,
    rows: Vec<Row>,
    columns: Columns,
    writer: TraceWriter<std::io::Sink>,
}

impl TraceRecord {
    /// The trace `rows` (header `names`) of a run of `exp`: refused unless its columns
    /// are those this build writes for `exp`'s law, every row complete and in order.
    pub fn new(exp: &Experiment, names: Vec<String>, rows: Vec<Row>) -> Result<TraceRecord, Unreplayable> {
        let expected = header(exp.controller);
        if names.iter().map(String::as_str).ne(expected.iter().copied()) {
            return Err(Unreplayable(format!(
                "the trace's columns are not those of this build for the {} law ({} columns, expected {})",
                crate::tuning::kebab(&exp.controller),
                names.len(),
                expected.len()
            )));
        }
        for (k, row) in (0u64..).zip(&rows) {
            if row.len() != names.len() || row[0] != k.to_string() || row.iter().any(|f| f == "NaN") {
                return Err(Unreplayable(format!(
                    "row {k} is not a complete row of tick {k} (a tick the supervisor lost?)"
                )));
            }
        }
        let writer = TraceWriter::new(std::io::sink(), exp.controller).expect("a sink takes the header");
        Ok(TraceRecord { columns: Columns::of(&expected), names, rows, writer })
    }
}

impl Recorded for TraceRecord {
    fn ticks(&self) -> u64 {
        self.rows.len() as u64
    }

    fn provenance(&self, k: u64) -> Result<(u64, u64, bool), Unreplayable> {
        self.columns.read(&self.rows[k as usize], k)
    }

    fn compare(&mut self, k: u64, replayed: &TraceRow) -> Option<Difference> {
        let row = &self.rows[k as usize];
        let mine = self.writer.fields_of(replayed);
        let i = mine.iter().zip(row).position(|(a, b)| a != b)?;
        Some(Difference { tick: k, column: self.names[i].clone(), recorded: row[i].clone(), replayed: mine[i].clone() })
    }
}

/// Replays `recorded`, a run of `exp` with the changes `schedule`.
pub fn replay(exp: &Experiment, schedule: &[Applied], recorded: &mut impl Recorded) -> Result<Verdict, Unreplayable> {
    if exp.delay_ticks != 0 {
        return Err(Unreplayable(
            "a run with --delay-ticks applies a control ticks after its own: run sim again".into(),
        ));
    }
    let truth = exp.params();
    let dt = exp.period();
    let mut machine = Machine::new(truth, exp.initial_state(), dt, exp.substeps);
    let mut law = exp.law();
    let mut reader = exp.reader();
    let mut tuned = Tuned::new(exp);
    for a in schedule {
        tuned
            .schedule(a.epoch, a.tick, &a.change)
            .map_err(|e| Unreplayable(format!("the summary's change {}: {e}", a.epoch)))?;
    }
    let n = recorded.ticks() as usize;
    let mut outputs: Vec<ControlOutput> = Vec::with_capacity(n);
    let mut disturbances: Vec<V3> = Vec::with_capacity(n);
    let mut shown = (V3::zeros(), law.estimates());
    let (mut counts, mut prev_safe) = (Counts::default(), false);
    for k in 0..recorded.ticks() {
        let (control_tick, disturbance_tick, safe) = recorded.provenance(k)?;
        let x = machine.measurement();
        if let Some(now) = tuned.advance(k) {
            law = tuning::retuned(&law, now);
        }
        // The controller's step, as it took it: frozen while State_k said safe.
        let frozen = (prev_safe || !tuned.current().adapts()).then(|| law.estimates());
        let out = law.step(exp.time_of(k), &reader.read(k, &x), dt);
        if let Some(before) = frozen {
            law.set_estimates(&before);
        }
        outputs.push(out);
        // d_k as the injector answers it: the profile in force at k, on x_k or t_k alone.
        let t = exp.time_of(k);
        disturbances.push(tuned.disturbance_at(k).map_or(V3::zeros(), |p| p.eval(&x.q, &x.dq, t)));
        // What the plant applied: the recorded ticks' samples, recomputed.
        let tau = if control_tick == NO_CONTROL { V3::zeros() } else { outputs[control_tick as usize].tau };
        if control_tick != NO_CONTROL {
            let used = &outputs[control_tick as usize];
            shown = (used.s, used.estimates);
        }
        let d = if disturbance_tick == NO_CONTROL { V3::zeros() } else { disturbances[disturbance_tick as usize] };
        let from = Provenance { control_tick, disturbance_tick, safe, tuning: tuned.epoch_in_force() };
        let mine = ControlOutput { tau, s: shown.0, estimates: shown.1 };
        let replayed = trace_row(&law, &truth, exp, k, &x, &mine, d, from);
        if let Some(d) = recorded.compare(k, &replayed) {
            return Ok(Verdict::Differs(d));
        }
        counts.ticks += 1;
        counts.held_controls += u64::from(control_tick != NO_CONTROL && control_tick < k);
        counts.held_disturbances += u64::from(disturbance_tick != NO_CONTROL && disturbance_tick < k);
        counts.safe_ticks += u64::from(safe);
        prev_safe = safe;
        machine.step(&tau, &d);
    }
    counts.changes = tuned.epoch_in_force();
    Ok(Verdict::Identical(counts))
}
