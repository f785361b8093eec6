//! The whole loop in one process, following the loop contract of docs/DESIGN.md exactly: the
//! reference that the multi-process runs must reproduce bit for bit.

use crate::config::Experiment;
use crate::control::{ControlLaw, ControlOutput, Law, Measurement};
use crate::machine::Machine;
use crate::model::{Params, V3};
use crate::trace::TraceRow;

/// Assembles the trace row of tick `k` (shared with the live supervisor, so that both
/// derive the same columns from the same values).
#[inline]
pub fn trace_row(
    law: &Law,
    truth: &Params,
    exp: &Experiment,
    tick: u64,
    x: &Measurement,
    out: &ControlOutput,
    d: V3,
) -> TraceRow {
    let t = exp.time_of(tick);
    TraceRow {
        tick,
        t,
        q: x.q,
        dq: x.dq,
        q_des: exp.trajectory.at(t).q,
        tau: out.tau,
        d,
        s: out.s,
        estimates: out.estimates,
        v: law.lyapunov(truth, out),
    }
}

/// Runs `exp` to the end, handing each tick's row to `sink`.
///
/// Tick `k`: the plant's measurement of `x_k`; the law computes `u_k` from `(t_k, x_k)`
/// and `â_k`, then updates `â_{k+1} = â_k + T â̇_k`; the disturbance `d_k = d(q_k, q'_k,
/// t_k)`; the plant integrates `x_{k+1}` with `u_k + d_k` held over the step.
pub fn run(exp: &Experiment, mut sink: impl FnMut(&TraceRow)) {
    let truth = exp.params();
    let dt = exp.period();
    let mut machine = Machine::new(truth, exp.initial_state(), dt, exp.substeps);
    let mut law = exp.law();
    let disturbance = exp.disturbance();
    for k in 0..exp.ticks() {
        let t = exp.time_of(k);
        let x = machine.measurement();
        let out = law.step(t, &x, dt);
        let d = disturbance.map_or(V3::zeros(), |d| d.eval(&x.q, &x.dq, t));
        sink(&trace_row(&law, &truth, exp, k, &x, &out, d));
        machine.step(&out.tau, &d);
    }
}
