//! Exact replay of a recorded run in one process: the experiment and its changes from
//! the summary, and from the trace, for each tick, which control and which disturbance
//! the plant applied (their ticks: a held input is an earlier tick's, the safe state
//! none) and whether it was in its safe state. Everything else is computed again with
//! the code of `sim` and of the processes (`Machine`, the law, the sensor, the
//! profiles, `trace_row`) and compared with the recording, field by field as written:
//! a realtime run with misses, held inputs, safe-state entries and changes replays
//! identical, or the first tick and column that differ are named. The recorded
//! decisions themselves are checked against the plant policy's rules. Pure: plain
//! values in, a verdict out.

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
                crate::config::report_kebab(&exp.controller),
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

/// The plant's policy as a recording states it at tick `k`, checked against the rules
/// that make it the policy (`plant_policy.rs`): the control applied is this tick's, the
/// one held before, or none, and none exactly when the plant is in its safe state or
/// had none yet; the disturbance applied is this tick's or the one held before. What
/// the replay takes as given (which samples arrived in time) is at least one the
/// policy could have decided.
fn policy_consistent(
    k: u64,
    (control, disturbance, safe): (u64, u64, bool),
    held: (u64, u64),
    ever_applied: bool,
) -> Option<Difference> {
    let none_ok = safe || !ever_applied;
    let control_ok = if control == NO_CONTROL { none_ok } else { !safe && (control == k || control == held.0) };
    let disturbance_ok = disturbance == k || disturbance == held.1;
    let show = |t: u64| if t == NO_CONTROL { "-1".to_owned() } else { t.to_string() };
    let differs = |column: &str, recorded: u64, expected: String| {
        Some(Difference { tick: k, column: column.into(), recorded: show(recorded), replayed: expected })
    };
    if !control_ok {
        let expected =
            if safe { "-1 (the safe state applies none)".to_owned() } else { format!("{k} or {}", show(held.0)) };
        return differs("control_tick", control, expected);
    }
    if !disturbance_ok {
        return differs("disturbance_tick", disturbance, format!("{k} or {}", show(held.1)));
    }
    None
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
    let (mut held, mut ever_applied) = ((NO_CONTROL, NO_CONTROL), false);
    for k in 0..recorded.ticks() {
        let (control_tick, disturbance_tick, safe) = recorded.provenance(k)?;
        if let Some(d) = policy_consistent(k, (control_tick, disturbance_tick, safe), held, ever_applied) {
            return Ok(Verdict::Differs(d));
        }
        held = (control_tick, disturbance_tick);
        ever_applied |= control_tick != NO_CONTROL;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ExperimentArgs;
    use crate::timing_faults::{TickSet, TimingFaults};
    use crate::tuning::{Change, Schedule};

    /// A `sim` run with lost controls (the ninth to the fifteenth in the safe state),
    /// lost disturbances and a change at tick 200, as its trace's fields.
    fn recorded() -> (Experiment, Vec<Applied>, Vec<String>, Vec<Row>) {
        let exp =
            ExperimentArgs { duration: Some(0.4), disturbance: Some(10.0), ..Default::default() }.resolve().unwrap();
        let faults = TimingFaults {
            lost_controls: TickSet::parse("x", "100..115").unwrap(),
            lost_disturbances: TickSet::parse("x", "50..=52").unwrap(),
            ..TimingFaults::none()
        };
        let change = Change {
            at_tick: Some(200),
            kd: Some(vec![40.0]),
            profile: Some(crate::disturbance::Profile::WorstCase),
            ..Default::default()
        };
        let schedule = Schedule { change: vec![change] }.resolve(&exp).unwrap();
        let mut writer = TraceWriter::new(std::io::sink(), exp.controller).unwrap();
        let mut rows = Vec::new();
        crate::sim::run_scheduled(&exp, &faults, &schedule, |r| rows.push(writer.fields_of(r).to_vec()));
        let names = header(exp.controller).iter().map(|s| s.to_string()).collect();
        (exp, schedule, names, rows)
    }

    fn verdict(exp: &Experiment, schedule: &[Applied], names: &[String], rows: Vec<Row>) -> Verdict {
        let mut record = TraceRecord::new(exp, names.to_vec(), rows).unwrap();
        replay(exp, schedule, &mut record).unwrap()
    }

    fn edited(rows: &[Row], names: &[String], tick: usize, column: &str, value: &str) -> Vec<Row> {
        let mut rows = rows.to_vec();
        let i = names.iter().position(|n| n == column).unwrap();
        rows[tick][i] = value.to_owned();
        rows
    }

    #[test]
    fn a_run_with_misses_a_safe_state_and_a_change_replays_identical() {
        let (exp, schedule, names, rows) = recorded();
        let Verdict::Identical(c) = verdict(&exp, &schedule, &names, rows) else { panic!("differs") };
        assert_eq!((c.ticks, c.changes), (400, 1));
        assert_eq!(c.held_disturbances, 3);
        assert!(c.held_controls >= 8 && c.safe_ticks >= 6, "{c:?}");
    }

    #[test]
    fn an_edited_value_or_decision_is_named_at_its_tick_and_column() {
        let (exp, schedule, names, rows) = recorded();
        let differs = |rows: Vec<Row>| match verdict(&exp, &schedule, &names, rows) {
            Verdict::Differs(d) => (d.tick, d.column),
            Verdict::Identical(_) => panic!("identical"),
        };
        for (tick, column) in [(300, "x"), (250, "tau2"), (51, "d1"), (120, "ahat3"), (7, "V")] {
            let i = names.iter().position(|n| n == column).unwrap();
            let bumped = (rows[tick][i].parse::<f64>().unwrap() * (1.0 + 1e-12) + 1e-300).to_string();
            assert_eq!(differs(edited(&rows, &names, tick, column, &bumped)), (tick as u64, column.to_owned()));
        }
        // Decisions no policy makes: a control in the safe state, one from two ticks ago.
        assert_eq!(differs(edited(&rows, &names, 110, "control_tick", "99")), (110, "control_tick".into()));
        assert_eq!(differs(edited(&rows, &names, 60, "control_tick", "58")), (60, "control_tick".into()));
        assert_eq!(differs(edited(&rows, &names, 60, "disturbance_tick", "58")), (60, "disturbance_tick".into()));
        // A decision a policy could make, but not this run's: the physics says so.
        assert_eq!(differs(edited(&rows, &names, 60, "control_tick", "59")).0, 60);
        // Without its change the run is not what was recorded, from the change's tick.
        let Verdict::Differs(d) = verdict(&exp, &[], &names, rows) else { panic!("identical without the change") };
        assert_eq!(d.tick, 200);
    }
}
