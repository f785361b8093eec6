//! Tracking metrics of a run, accumulated row by row (RMS and max error per axis after
//! the transient, max |τ|, the largest disturbance, the Lyapunov function, the final
//! estimates against the truth).

use serde::{Deserialize, Serialize};

use crate::config::Experiment;
use crate::control::{LawKind, MAX_ESTIMATES};
use crate::identifiability::{Adaptation, Analysis, IdentifiabilityReport, Monitor};
use crate::model::{N_PARAMS, V3};
use crate::trace::TraceRow;

/// Errors are measured from this time on, past the initial transient [s] (or over the
/// whole run if it is shorter).
pub const SETTLE_TIME: f64 = 1.0;

/// Accumulates [`TraceRow`]s.
#[derive(Debug, Clone)]
pub struct Metrics {
    kind: LawKind,
    truth: [f64; MAX_ESTIMATES],
    window_start: f64,
    n_window: u64,
    ticks: u64,
    sum_sq: V3,
    max_err: V3,
    max_tau: V3,
    max_d: f64,
    v_first: f64,
    v_last: f64,
    v_prev: f64,
    v_max_rise: f64,
    last_estimates: [f64; MAX_ESTIMATES],
    monitor: Option<Monitor>,
}

/// Per-axis figures `[x, θ, x3]`.
pub type Axes = [f64; 3];

/// One estimate at the end of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimateReport {
    /// Column name.
    pub name: String,
    /// Value used at the last tick.
    pub last: f64,
    /// True value.
    pub truth: f64,
}

/// The tracking part of a run's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingSummary {
    /// Ticks seen.
    pub ticks: u64,
    /// Start of the window the errors are measured over [s].
    pub window_start: f64,
    /// RMS of `q − q_d` over the window.
    pub rms_error: Axes,
    /// Max |`q − q_d`| over the window.
    pub max_abs_error: Axes,
    /// Max |τ| over the whole run.
    pub max_abs_tau: Axes,
    /// Max ‖d‖₂ over the whole run.
    pub max_disturbance_norm: f64,
    /// V at the first tick (`None` when unknown: a live row whose control the
    /// supervisor never saw has no estimates, hence no V).
    #[serde(deserialize_with = "Option::deserialize")]
    pub lyapunov_first: Option<f64>,
    /// V at the last tick (`None` when unknown, as the first).
    #[serde(deserialize_with = "Option::deserialize")]
    pub lyapunov_last: Option<f64>,
    /// Largest `V_{k+1} − V_k` over consecutive ticks whose V is known (≤ 0 up to
    /// integration error for the undisturbed law); `None` when no such pair exists.
    #[serde(deserialize_with = "Option::deserialize")]
    pub lyapunov_max_rise: Option<f64>,
    /// Final estimates against the truth.
    pub estimates: Vec<EstimateReport>,
    /// What the adaptation can learn (IV.A and IV.B; `None` for the other laws).
    #[serde(deserialize_with = "Option::deserialize")]
    pub identifiability: Option<IdentifiabilityReport>,
}

impl Metrics {
    /// Metrics for `exp`.
    pub fn new(exp: &Experiment) -> Self {
        let window_start = if exp.duration > SETTLE_TIME { SETTLE_TIME } else { 0.0 };
        Metrics {
            kind: exp.controller,
            truth: exp.controller.truth(&exp.params()),
            window_start,
            n_window: 0,
            ticks: 0,
            sum_sq: V3::zeros(),
            max_err: V3::zeros(),
            max_tau: V3::zeros(),
            max_d: 0.0,
            v_first: f64::NAN,
            v_last: f64::NAN,
            v_prev: f64::NAN,
            v_max_rise: f64::NEG_INFINITY,
            last_estimates: [0.0; MAX_ESTIMATES],
            monitor: monitor_of(exp),
        }
    }

    /// The identifiability analysis expected before the run (IV.A and IV.B).
    pub fn expected_identifiability(&self) -> Option<&Analysis> {
        self.monitor.as_ref().map(Monitor::expected)
    }

    /// Adds one tick; returns the slowest adaptation rate [1/s] of the identifiability
    /// window this tick closed, if it closed one (IV.A and IV.B), for the recording.
    pub fn add(&mut self, r: &TraceRow) -> Option<f64> {
        if self.ticks == 0 {
            self.v_first = r.v;
        } else if self.v_prev.is_finite() && r.v.is_finite() {
            self.v_max_rise = self.v_max_rise.max(r.v - self.v_prev);
        }
        self.ticks += 1;
        self.v_prev = r.v;
        self.v_last = r.v;
        if r.t >= self.window_start {
            let e = r.error();
            self.n_window += 1;
            self.sum_sq += e.component_mul(&e);
            self.max_err = self.max_err.sup(&e.abs());
        }
        let closed = self.monitor.as_mut().and_then(|m| m.add(r.t, &r.q, &r.dq));
        self.max_tau = self.max_tau.sup(&r.tau.abs());
        self.max_d = self.max_d.max(crate::disturbance::ball_norm(&r.d));
        // A row whose control the supervisor never saw has NaN estimates: the last
        // estimates reported are the last ones known.
        if r.estimates.iter().all(|v| v.is_finite()) {
            self.last_estimates = r.estimates;
        }
        closed
    }

    /// Ticks are missing before the next row (a live run's lost ticks): the next V is
    /// not compared with the one before the gap (no "one-tick" rise across seconds).
    pub fn gap(&mut self) {
        self.v_prev = f64::NAN;
    }

    /// The summary so far.
    pub fn summary(&self) -> TrackingSummary {
        let n = self.n_window.max(1) as f64;
        let names = self.kind.estimate_names();
        TrackingSummary {
            ticks: self.ticks,
            window_start: self.window_start,
            rms_error: (self.sum_sq / n).map(f64::sqrt).into(),
            max_abs_error: self.max_err.into(),
            max_abs_tau: self.max_tau.into(),
            max_disturbance_norm: self.max_d,
            // JSON has no NaN or infinity (serde writes null): an unknown V is `None`.
            lyapunov_first: Some(self.v_first).filter(|v| v.is_finite()),
            lyapunov_last: Some(self.v_last).filter(|v| v.is_finite()),
            lyapunov_max_rise: Some(self.v_max_rise).filter(|v| v.is_finite()),
            estimates: names
                .iter()
                .enumerate()
                .map(|(i, &name)| EstimateReport {
                    name: name.to_owned(),
                    last: self.last_estimates[i],
                    truth: self.truth[i],
                })
                .collect(),
            identifiability: self.monitor.as_ref().map(Monitor::report),
        }
    }
}

/// The identifiability monitor for the laws that adapt `â` (IV.A, IV.B).
fn monitor_of(exp: &Experiment) -> Option<Monitor> {
    if !matches!(exp.controller, LawKind::MultiInput | LawKind::Robust) {
        return None;
    }
    let gamma: [f64; N_PARAMS] = std::array::from_fn(|i| exp.gamma[i]);
    let law = Adaptation { trajectory: exp.trajectory, lambda: exp.lambda, kd: V3::from(exp.kd), gamma };
    Some(Monitor::new(law, exp.duration, exp.rate))
}

impl TrackingSummary {
    /// A short human-readable report.
    pub fn print(&self, out: &mut impl std::io::Write) -> std::io::Result<()> {
        writeln!(out, "ticks                {}", self.ticks)?;
        writeln!(out, "error after {:.1} s    {:>12} {:>12} {:>12}", self.window_start, "x [m]", "θ [rad]", "x3 [m]")?;
        writeln!(
            out,
            "  rms                {:>12.4e} {:>12.4e} {:>12.4e}",
            self.rms_error[0], self.rms_error[1], self.rms_error[2]
        )?;
        writeln!(
            out,
            "  max                {:>12.4e} {:>12.4e} {:>12.4e}",
            self.max_abs_error[0], self.max_abs_error[1], self.max_abs_error[2]
        )?;
        writeln!(
            out,
            "max |τ|              {:>12.4e} {:>12.4e} {:>12.4e}",
            self.max_abs_tau[0], self.max_abs_tau[1], self.max_abs_tau[2]
        )?;
        writeln!(out, "max ‖d‖₂             {:.4}", self.max_disturbance_norm)?;
        let known = |v: Option<f64>, digits: usize| v.map_or("unknown".to_owned(), |v| format!("{v:.digits$e}"));
        writeln!(
            out,
            "Lyapunov V           first {}  last {}  largest one-tick rise {}",
            known(self.lyapunov_first, 6),
            known(self.lyapunov_last, 6),
            known(self.lyapunov_max_rise, 3)
        )?;
        writeln!(out, "estimates            {:>10} {:>14} {:>14}", "", "last", "truth")?;
        for e in &self.estimates {
            writeln!(out, "                     {:>10} {:>14.6} {:>14.6}", e.name, e.last, e.truth)?;
        }
        if let Some(id) = &self.identifiability {
            writeln!(out, "expected on q_d      {}", id.expected.line)?;
            if let Some(m) = &id.measured {
                writeln!(out, "measured             {}", m.line)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ExperimentArgs;

    fn run() -> (Experiment, Vec<TraceRow>) {
        let exp = ExperimentArgs { duration: Some(0.05), ..Default::default() }.resolve().unwrap();
        let mut rows = Vec::new();
        crate::sim::run(&exp, |r| rows.push(*r));
        (exp, rows)
    }

    fn summary_of(exp: &Experiment, rows: &[TraceRow]) -> TrackingSummary {
        let mut m = Metrics::new(exp);
        for r in rows {
            m.add(r);
        }
        m.summary()
    }

    /// The summary as written, read back and written again (a summary is JSON, which
    /// has no NaN: serde writes one as null, which an `f64` refuses).
    fn rewritten(s: &TrackingSummary) -> String {
        let back: TrackingSummary = serde_json::from_str(&serde_json::to_string(s).unwrap()).expect("reads back");
        serde_json::to_string(&back).unwrap()
    }

    #[test]
    fn the_lyapunov_figures_are_the_rows_own() {
        let (exp, rows) = run();
        let s = summary_of(&exp, &rows);
        let rise = rows.windows(2).map(|w| w[1].v - w[0].v).fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(s.lyapunov_first, Some(rows[0].v));
        assert_eq!(s.lyapunov_last, Some(rows[rows.len() - 1].v));
        assert_eq!(s.lyapunov_max_rise, Some(rise));
        assert_eq!(rewritten(&s), serde_json::to_string(&s).unwrap());
    }

    #[test]
    fn an_unknown_v_is_none_and_the_summary_still_reads_back() {
        let (exp, mut rows) = run();
        let n = rows.len();
        // A live run's rows whose controls the supervisor never saw have no V: here the
        // first, the last and every other one, so no two consecutive V are known.
        for (k, r) in rows.iter_mut().enumerate() {
            if k == 0 || k == n - 1 || k % 2 == 1 {
                r.v = f64::NAN;
            }
        }
        let s = summary_of(&exp, &rows);
        assert_eq!((s.lyapunov_first, s.lyapunov_last, s.lyapunov_max_rise), (None, None, None));
        assert_eq!(rewritten(&s), serde_json::to_string(&s).unwrap());
        // Two consecutive V known, ticks 2 and 3 (and none after): the rise is theirs.
        let (v2, v3) = (rows[2].v, 0.5);
        rows[3].v = v3;
        rows[4..].iter_mut().for_each(|r| r.v = f64::NAN);
        assert_eq!(summary_of(&exp, &rows).lyapunov_max_rise, Some(v3 - v2));
        assert_eq!(summary_of(&exp, &rows[2..3]).lyapunov_max_rise, None, "one tick has no rise");
    }
}
