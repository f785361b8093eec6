//! The whole loop in one process, following the loop contract of docs/DESIGN.md exactly: the
//! reference that the multi-process runs must reproduce bit for bit.

use crate::config::Experiment;
use crate::control::{ControlLaw, ControlOutput, Law, Measurement};
use crate::divergence::{self, Divergence};
use crate::machine::Machine;
use crate::model::{Params, V3};
use crate::plant_policy::{Counters, PlantPolicy, PolicyConfig};
use crate::timing_faults::{lost_at_random, TimingFaults};
use crate::trace::{Provenance, TraceRow};
use crate::tuning::{self, Applied, Tuned};

/// Assembles the trace row of tick `k` (shared with the live supervisor, so that both
/// derive the same columns from the same values).
#[inline]
#[allow(clippy::too_many_arguments)] // the values of one row, each named
pub fn trace_row(
    law: &Law,
    truth: &Params,
    exp: &Experiment,
    tick: u64,
    x: &Measurement,
    out: &ControlOutput,
    d: V3,
    from: Provenance,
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
        from,
    }
}

/// How a `sim` run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The plant policy's counters.
    pub counters: Counters,
    /// What the policy did, as a summary reports it.
    pub policy: crate::summary::Policy,
    /// The tick at which the run diverged (the rows end just before it), and what diverged.
    pub diverged: Option<(u64, Divergence)>,
}

/// Runs `exp` to the end (or its divergence), handing each tick's row to `sink`:
/// [`run_with_faults`] with every sample on time.
pub fn run(exp: &Experiment, sink: impl FnMut(&TraceRow)) -> Outcome {
    run_with_faults(exp, &TimingFaults::none(), sink)
}

/// Runs `exp` to the end with the scripted timing `faults`; returns the plant policy's
/// counters.
///
/// Tick `k`: the plant's measurement of `x_k`; the law computes `u_k` from `(t_k, x_k)`
/// and `â_k`, then updates `â_{k+1} = â_k + T â̇_k` (undone while the plant is in its
/// safe state, as the controller process does); the disturbance `d_k = d(q_k, q'_k,
/// t_k)`; the plant policy decides what is applied (the samples arrive on time unless
/// `faults` loses them); the plant integrates `x_{k+1}` with it held over the step.
/// The row shows what was applied, and `s` and the estimates of the control applied
/// (the previous ones while none is), exactly as the live supervisor's ledger does.
/// A run that diverges (`divergence`) stops at the first tick whose state or estimates
/// diverged; the trace ends with the tick before it, as a live run's does.
pub fn run_with_faults(exp: &Experiment, faults: &TimingFaults, sink: impl FnMut(&TraceRow)) -> Outcome {
    run_scheduled(exp, faults, &[], sink)
}

/// [`run_with_faults`] with the changes `schedule` (resolved by
/// `tuning::Schedule::resolve`): each is in force from its tick on, for the law, the
/// disturbance and the plant's bound D alike, as in a tuned live run.
pub fn run_scheduled(
    exp: &Experiment,
    faults: &TimingFaults,
    schedule: &[Applied],
    mut sink: impl FnMut(&TraceRow),
) -> Outcome {
    let truth = exp.params();
    let dt = exp.period();
    let period_ns = exp.period_ns();
    let mut machine = Machine::new(truth, exp.initial_state(), dt, exp.substeps);
    let mut law = exp.law();
    let mut reader = exp.reader();
    // The injector exists when the run starts with D > 0; a change to D = 0 answers 0.
    let injected = exp.disturbance().is_some();
    let mut tuned = Tuned::new(exp);
    for a in schedule {
        tuned.schedule(a.epoch, a.tick, &a.change).expect("a resolved schedule");
    }
    let mut policy = PlantPolicy::new(PolicyConfig {
        miss_limit: faults.miss_limit,
        max_force: faults.max_force,
        disturbance_bound: exp.disturbance,
        lockstep: false,
    });
    let mut shown = (V3::zeros(), law.estimates());
    let mut watch = crate::summary::PolicyWatch::default();
    let bound = divergence::EstimateBound::around(&law.estimates()[..exp.controller.n_estimates()]);
    // `--delay-ticks N`: the output computed from x_k is applied at tick k + N; the first
    // N ticks apply zero force (the pipeline filling), not counted as misses.
    let delay = exp.delay_ticks as usize;
    let mut pipeline: std::collections::VecDeque<ControlOutput> = std::collections::VecDeque::with_capacity(delay + 1);
    let filling = ControlOutput { tau: V3::zeros(), s: V3::zeros(), estimates: law.estimates() };
    for k in 0..exp.ticks() {
        let t = exp.time_of(k);
        let x = machine.measurement();
        // As the live plant: a diverged state ends the run before its tick (no row).
        if let Some(d) = divergence::check_state(&x.q, &x.dq) {
            return Outcome { counters: policy.counters(), policy: watch.report(), diverged: Some((k, d)) };
        }
        if let Some(now) = tuned.advance(k) {
            law = tuning::retuned(&law, now);
            policy.retune_disturbance_bound(k, now.disturbance);
        }
        let frozen = (policy.safe() || !tuned.current().adapts()).then(|| law.estimates());
        let computed = law.step(t, &reader.read(k, &x), dt);
        if let Some(before) = frozen {
            law.set_estimates(&before);
        }
        let out = if delay == 0 {
            computed
        } else {
            pipeline.push_back(computed);
            if pipeline.len() > delay {
                pipeline.pop_front().unwrap_or(filling)
            } else {
                filling
            }
        };
        let d = tuned.disturbance_at(k).map_or(V3::zeros(), |d| d.eval(&x.q, &x.dq, t));
        let publish = k.saturating_mul(period_ns);
        policy.open(k, publish, publish.saturating_add(period_ns), 0, period_ns);
        if !faults.lost_controls.contains(k) && !lost_at_random(exp.seed, k, exp.miss_rate) {
            policy.control(k, out.tau.into(), publish);
        }
        if injected && !faults.lost_disturbances.contains(k) {
            policy.disturbance(k, d.into(), publish);
        }
        let applied = policy.close(false).expect("a realtime policy never faults");
        watch.observe(k, &policy.counters(), policy.safe(), applied.control_tick);
        if applied.control_tick == k {
            shown = (out.s, out.estimates);
        }
        if let Some(d) = divergence::check_estimates(&computed.estimates, &bound) {
            return Outcome { counters: policy.counters(), policy: watch.report(), diverged: Some((k, d)) };
        }
        let row = ControlOutput { tau: applied.tau, s: shown.0, estimates: shown.1 };
        let from = Provenance {
            control_tick: applied.control_tick,
            disturbance_tick: applied.disturbance_tick,
            safe: policy.safe(),
            tuning: tuned.epoch_in_force(),
        };
        sink(&trace_row(&law, &truth, exp, k, &x, &row, applied.d, from));
        machine.step(&applied.tau, &applied.d);
    }
    Outcome { counters: policy.counters(), policy: watch.report(), diverged: None }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // rows are compared tick by tick
mod tests {
    use super::*;
    use crate::config::ExperimentArgs;
    use crate::timing_faults::TickSet;

    fn rows(exp: &Experiment, faults: &TimingFaults) -> (Vec<TraceRow>, Counters) {
        let mut v = Vec::new();
        let c = run_with_faults(exp, faults, |r| v.push(*r)).counters;
        (v, c)
    }

    #[test]
    fn a_diverging_run_stops_at_the_first_tick_beyond_the_bound() {
        // 10 Hz: the paper's IV.A is unstable there (it needs about 250 Hz).
        let exp = ExperimentArgs { rate: Some(10.0), duration: Some(10.0), ..Default::default() }.resolve().unwrap();
        let mut v = Vec::new();
        let o = run(&exp, |r| v.push(*r));
        let (k, d) = o.diverged.expect("diverges");
        assert_eq!(v.len() as u64, k, "the rows end with the tick before the divergence");
        for r in &v {
            assert!(divergence::check_state(&r.q, &r.dq).is_none(), "tick {}: diverged before", r.tick);
        }
        assert!(d.value.abs() > d.bound || !d.value.is_finite(), "{d}");
        // The paper's rate does not diverge.
        let exp = ExperimentArgs { duration: Some(2.0), ..Default::default() }.resolve().unwrap();
        assert_eq!(run(&exp, |_| {}).diverged, None);
    }

    fn faults(controls: &str, disturbances: &str) -> TimingFaults {
        let set = |s: &str| if s.is_empty() { TickSet::default() } else { TickSet::parse("x", s).unwrap() };
        TimingFaults { lost_controls: set(controls), lost_disturbances: set(disturbances), ..TimingFaults::none() }
    }

    #[test]
    fn lost_controls_are_held_then_the_safe_state_zeroes_the_force_until_three_fresh() {
        let exp = ExperimentArgs { duration: Some(0.3), ..Default::default() }.resolve().unwrap();
        let (clean, c0) = rows(&exp, &TimingFaults::none());
        assert_eq!(c0, Counters::default());
        // Three lost: the force of tick 99 is held over 100..=102, and the physics departs.
        let (r, c) = rows(&exp, &faults("100..103", ""));
        assert_eq!((c.misses, c.longest_miss_run), (3, 3));
        assert_eq!(&r[..100], &clean[..100], "identical up to the first loss");
        for k in 100..103 {
            assert_eq!(r[k].tau, clean[99].tau, "tick {k} holds the last force");
        }
        assert_ne!(r[103].q, clean[103].q, "a held force changes the motion");
        // Fifteen lost with --miss-limit 10: the tenth miss (tick 109) enters the safe
        // state; ticks 115, 116, 117 are fresh and the third is applied again.
        let (r, c) = rows(&exp, &faults("100..115", ""));
        assert_eq!(c.misses, 15);
        for k in 100..109 {
            assert_eq!(r[k].tau, clean[99].tau, "tick {k}: held");
        }
        for k in 109..117 {
            assert_eq!(r[k].tau, V3::zeros(), "tick {k}: safe state");
        }
        assert_ne!(r[117].tau, V3::zeros(), "tick 117: recovered");
        for k in 109..117 {
            assert_eq!(r[k].estimates, clean[99].estimates, "tick {k}: the estimates of the last applied control");
        }
    }

    #[test]
    fn a_lost_disturbance_is_held_and_counted_apart() {
        let exp =
            ExperimentArgs { duration: Some(0.2), disturbance: Some(10.0), ..Default::default() }.resolve().unwrap();
        let (clean, _) = rows(&exp, &TimingFaults::none());
        let (r, c) = rows(&exp, &faults("", "50..=52"));
        assert_eq!((c.disturbance_misses, c.misses), (3, 0));
        assert_eq!(&r[..50], &clean[..50]);
        for k in 50..=52 {
            assert_eq!(r[k].d, clean[49].d, "tick {k} holds d_49");
        }
        assert_ne!(r[53].q, clean[53].q);
    }
}
