//! The per-tick trace: one row per tick, the columns of docs/DESIGN.md, written as CSV with
//! floats in Rust's shortest round-trip form (`{}`), so they read back to the same bits.

use std::io::Write;
use std::path::Path;

use crate::control::{LawKind, MAX_ESTIMATES};
use crate::model::V3;

/// One tick of a run: `x_k`, the desired values at `t_k`, `u_k` applied over
/// `[t_k, t_{k+1})`, `d_k`, `s_k`, the estimates used for `u_k`, and `V_k`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// `k`.
    pub tick: u64,
    /// `t_k = k·T`.
    pub t: f64,
    /// `q_k`.
    pub q: V3,
    /// `q'_k`.
    pub dq: V3,
    /// `q_d(t_k)`.
    pub q_des: V3,
    /// `u_k`.
    pub tau: V3,
    /// `d_k`.
    pub d: V3,
    /// Sliding variable (IV.C: component 0).
    pub s: V3,
    /// Estimates used for `u_k`.
    pub estimates: [f64; MAX_ESTIMATES],
    /// Lyapunov function with the true parameters.
    pub v: f64,
    /// Where the applied inputs came from (what `supervisor replay` re-runs).
    pub from: Provenance,
}

/// Which samples the plant applied over a tick, and what was in force: enough to re-run
/// a realtime run, misses and all, in one process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Provenance {
    /// Tick of the control applied ([`crate::plant_policy::NO_CONTROL`]: none).
    pub control_tick: u64,
    /// Tick of the disturbance applied (`NO_CONTROL`: none).
    pub disturbance_tick: u64,
    /// The plant was in its safe state after this tick closed.
    pub safe: bool,
    /// The change in force (`tuning.rs`: 0 before the first).
    pub tuning: u64,
}

impl Provenance {
    /// As numbers, in the trace's column order (a tick of none is -1): what a
    /// recording logs per tick.
    pub fn values(&self) -> [f64; 4] {
        let tick = |k: u64| if k == crate::plant_policy::NO_CONTROL { -1.0 } else { k as f64 };
        [tick(self.control_tick), tick(self.disturbance_tick), f64::from(u8::from(self.safe)), self.tuning as f64]
    }
}

/// A tick column: the tick, or -1 for none.
fn tick_field(k: u64) -> String {
    if k == crate::plant_policy::NO_CONTROL {
        "-1".to_owned()
    } else {
        k.to_string()
    }
}

impl TraceRow {
    /// Tracking error `q_k − q_d(t_k)`.
    pub fn error(&self) -> V3 {
        self.q - self.q_des
    }
}

/// Column names for a law, in order.
pub fn header(kind: LawKind) -> Vec<&'static str> {
    let mut h = vec![
        "tick", "t", "x", "theta", "x3", "dx", "dtheta", "dx3", "xd", "thetad", "x3d", "ex", "etheta", "ex3", "tau1",
        "tau2", "tau3", "d1", "d2", "d3",
    ];
    h.extend_from_slice(kind.sliding_names());
    h.extend_from_slice(kind.estimate_names());
    h.extend_from_slice(&["V", "control_tick", "disturbance_tick", "safe", "tuning"]);
    h
}

/// Streams rows to a CSV file.
pub struct TraceWriter<W: Write> {
    out: csv::Writer<W>,
    kind: LawKind,
    fields: Vec<String>,
}

impl TraceWriter<std::fs::File> {
    /// Creates `path` and writes the header.
    pub fn create(path: &Path, kind: LawKind) -> std::io::Result<Self> {
        TraceWriter::new(std::fs::File::create(path)?, kind)
    }
}

impl<W: Write> TraceWriter<W> {
    /// Writes the header to `w`.
    pub fn new(w: W, kind: LawKind) -> std::io::Result<Self> {
        let mut out = csv::WriterBuilder::new().buffer_capacity(1 << 16).from_writer(w);
        out.write_record(header(kind))?;
        Ok(TraceWriter { out, kind, fields: Vec::with_capacity(48) })
    }

    /// Appends one row.
    pub fn write(&mut self, r: &TraceRow) -> std::io::Result<()> {
        self.fill(r);
        self.out.write_record(&self.fields)?;
        Ok(())
    }

    /// The fields `write` writes for `r`, in header order (what `replay` compares).
    pub fn fields_of(&mut self, r: &TraceRow) -> &[String] {
        self.fill(r);
        &self.fields
    }

    fn fill(&mut self, r: &TraceRow) {
        let f = &mut self.fields;
        f.clear();
        f.push(r.tick.to_string());
        f.push(r.t.to_string());
        let e = r.error();
        for v in [&r.q, &r.dq, &r.q_des, &e, &r.tau, &r.d] {
            f.extend(v.iter().map(|x| x.to_string()));
        }
        f.extend(r.s.iter().take(self.kind.sliding_names().len()).map(|x| x.to_string()));
        f.extend(r.estimates.iter().take(self.kind.n_estimates()).map(|x| x.to_string()));
        f.push(r.v.to_string());
        f.push(tick_field(r.from.control_tick));
        f.push(tick_field(r.from.disturbance_tick));
        f.push(u8::from(r.from.safe).to_string());
        f.push(r.from.tuning.to_string());
    }

    /// Appends the marker row of a tick whose samples never reached the writer: its tick
    /// and time, every other field `NaN` (no value from another tick stands in).
    pub fn write_lost(&mut self, tick: u64, t: f64) -> std::io::Result<()> {
        let f = &mut self.fields;
        f.clear();
        f.push(tick.to_string());
        f.push(t.to_string());
        f.resize(header(self.kind).len(), "NaN".to_owned());
        self.out.write_record(&*f)?;
        Ok(())
    }

    /// Flushes everything written so far.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// A trace read back: the header and every row as numbers.
pub type Table = (Vec<String>, Vec<Vec<f64>>);

/// Reads a trace back: the header and every row as numbers (`tick` as f64 too).
pub fn read(path: &Path) -> Result<Table, Box<dyn std::error::Error>> {
    let mut rd = csv::Reader::from_path(path)?;
    let header = rd.headers()?.iter().map(str::to_owned).collect();
    let mut rows = Vec::new();
    for rec in rd.records() {
        let rec = rec?;
        rows.push(rec.iter().map(|s| s.parse::<f64>()).collect::<Result<Vec<_>, _>>()?);
    }
    Ok((header, rows))
}
