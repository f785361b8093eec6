//! What IV.A/IV.B's adaptation can learn, and how fast (not in the paper).
//!
//! The averaging argument: when the estimates move slowly against the tracking loop,
//! `H s' + K_d s ≈ Y ã` leaves `s ≈ K_d⁻¹ Y ã`, and `â̇ = −Γ Yᵀ s` becomes
//! `ã' ≈ −Γ M ã` with the weighted Gram `M = mean(Yᵀ K_d⁻¹ Y)` over a window. With
//! `z = Γ^-½ ã` this is `z' = −B z`, `B = Γ^½ M Γ^½` symmetric: each eigenvalue of `B` is
//! the rate [1/s] at which the estimate error decays along one direction `Γ^½ v` of
//! parameter space. A zero eigenvalue is a combination the trajectory does not excite at
//! all; a small one, a combination that would need longer than the run.
//!
//! Everything here uses what the controller knows (the desired trajectory or the
//! measured regressor, its own gains), never the plant's parameters.

use nalgebra::{SMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

use crate::model::{regressor, Regressor, N_PARAMS, V3};
use crate::trajectory::Trajectory;

/// The weighted Gram `Yᵀ K_d⁻¹ Y` (10 × 10).
pub type Gram = SMatrix<f64, N_PARAMS, N_PARAMS>;

/// A direction whose rate is at most this fraction of the fastest is not excited at all
/// (round-off of an exact zero, about 1e-13 relative here, sits far below).
pub const NOT_EXCITED: f64 = 1e-9;

/// Components of a direction smaller than this (relative to its largest) are left out
/// when it is named.
pub const NAMED_COMPONENT: f64 = 0.01;

/// The running mean of `Yᵀ K_d⁻¹ Y`: add one regressor per tick, read the mean.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GramMean {
    sum: Gram,
    n: u64,
}

impl Default for GramMean {
    fn default() -> Self {
        GramMean { sum: Gram::zeros(), n: 0 }
    }
}

impl GramMean {
    /// Adds `Yᵀ K_d⁻¹ Y` for one sample (`kd` the diagonal of `K_d`, all entries > 0).
    #[inline]
    pub fn add(&mut self, y: &Regressor, kd: &V3) {
        let w = Regressor::from_fn(|r, c| y[(r, c)] / kd[r]);
        self.sum += y.transpose() * w;
        self.n += 1;
    }

    /// Samples added so far.
    pub fn samples(&self) -> u64 {
        self.n
    }

    /// The mean (zero before the first sample).
    pub fn mean(&self) -> Gram {
        if self.n == 0 {
            Gram::zeros()
        } else {
            self.sum / self.n as f64
        }
    }
}

/// `M = mean(Yᵀ K_d⁻¹ Y)` along the desired trajectory itself (`q = q_d`, so
/// `q''_r = q''_d`), sampled `samples` times over `[0, window)`.
pub fn desired_gram(trajectory: Trajectory, kd: &V3, window: f64, samples: usize) -> Gram {
    let mut m = GramMean::default();
    for j in 0..samples {
        let d = trajectory.at(window * j as f64 / samples as f64);
        m.add(&regressor(&d.q, &d.dq, &d.ddq), kd);
    }
    m.mean()
}

/// One eigen-direction of the averaged adaptation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Direction {
    /// Decay rate of the estimate error along it [1/s] (an eigenvalue of `Γ^½ M Γ^½`).
    pub rate: f64,
    /// The direction in parameter space, `Γ^½ v`, scaled so its largest entry is 1.
    pub combination: [f64; N_PARAMS],
}

impl Direction {
    /// The combination in words, e.g. `a8` or `a4 + 0.02 a1` (the largest first,
    /// components under [`NAMED_COMPONENT`] left out).
    pub fn name(&self) -> String {
        let mut terms: Vec<(usize, f64)> =
            self.combination.iter().copied().enumerate().filter(|(_, c)| c.abs() >= NAMED_COMPONENT).collect();
        terms.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
        let mut out = String::new();
        for (k, (i, c)) in terms.iter().enumerate() {
            let sign = if *c < 0.0 { "−" } else { "+" };
            let mag = c.abs();
            let coef = if (mag - 1.0).abs() < 5e-3 { String::new() } else { format!("{mag:.2} ") };
            match (k, *c < 0.0) {
                (0, false) => out.push_str(&format!("{coef}a{}", i + 1)),
                (0, true) => out.push_str(&format!("−{coef}a{}", i + 1)),
                _ => out.push_str(&format!(" {sign} {coef}a{}", i + 1)),
            }
        }
        out
    }

    /// The time constant `1 / rate` [s] (infinite when not excited).
    pub fn time_constant(&self) -> f64 {
        1.0 / self.rate
    }
}

/// The ten directions of `Γ^½ M Γ^½`, slowest first.
pub fn directions(gram: &Gram, gamma: &[f64; N_PARAMS]) -> [Direction; N_PARAMS] {
    let root: [f64; N_PARAMS] = std::array::from_fn(|i| gamma[i].sqrt());
    let b = Gram::from_fn(|r, c| root[r] * gram[(r, c)] * root[c]);
    let b = 0.5 * (b + b.transpose());
    let eig = SymmetricEigen::new(b);
    let mut out: [Direction; N_PARAMS] = std::array::from_fn(|k| {
        let v = eig.eigenvectors.column(k);
        let mut combination: [f64; N_PARAMS] = std::array::from_fn(|i| root[i] * v[i]);
        let big = combination.iter().copied().max_by(|a, b| a.abs().total_cmp(&b.abs())).unwrap_or(1.0);
        for c in &mut combination {
            *c /= big;
        }
        Direction { rate: eig.eigenvalues[k].max(0.0), combination }
    });
    out.sort_by(|a, b| a.rate.total_cmp(&b.rate));
    out
}

/// Why a direction will not be learned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Its rate is at most [`NOT_EXCITED`] of the fastest: the trajectory does not excite it.
    NotExcited,
    /// Its time constant is longer than the run.
    TooSlow,
}

/// The directions that will not be learned in a run of `duration` seconds, slowest first.
pub fn unlearnable(dirs: &[Direction; N_PARAMS], duration: f64) -> Vec<(Direction, Verdict)> {
    let fastest = dirs.iter().map(|d| d.rate).fold(0.0, f64::max);
    dirs.iter()
        .filter_map(|d| {
            if d.rate <= NOT_EXCITED * fastest {
                Some((*d, Verdict::NotExcited))
            } else if d.time_constant() > duration {
                Some((*d, Verdict::TooSlow))
            } else {
                None
            }
        })
        .collect()
}

/// One line for the user: what cannot be learned in `duration` seconds, or that every
/// direction can.
pub fn report(dirs: &[Direction; N_PARAMS], duration: f64) -> String {
    let bad = unlearnable(dirs, duration);
    let slowest = dirs[0];
    if bad.is_empty() {
        return format!(
            "identifiability: every parameter direction learnable in {duration} s (slowest {}, time constant {:.3} s)",
            slowest.name(),
            slowest.time_constant()
        );
    }
    let parts: Vec<String> = bad
        .iter()
        .map(|(d, v)| match v {
            Verdict::NotExcited => format!("{} (not excited)", d.name()),
            Verdict::TooSlow => format!("{} (time constant {:.3e} s)", d.name(), d.time_constant()),
        })
        .collect();
    format!("identifiability: cannot be learned in {duration} s: {}", parts.join("; "))
}

/// The monitor's windows [s]: long enough to average a trajectory's slowest period.
pub const MONITOR_WINDOW: f64 = 5.0;

/// Most samples of `q_d` the expected analysis takes over a run.
pub const EXPECTED_SAMPLES: usize = 50_000;

/// One direction that will not be learned, as the summary reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Unlearned {
    /// The combination of parameters, e.g. `a8` or `a4 + 0.02 a1`.
    pub combination: String,
    /// Its rate [1/s] (0 when not excited at all).
    pub rate: f64,
    /// Not excited at all (otherwise: slower than the run).
    pub not_excited: bool,
}

/// The directions of one analysis: all ten rates, slowest first, and what will not be
/// learned in the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Analysis {
    /// The ten rates [1/s], slowest first.
    pub rates: Vec<f64>,
    /// What cannot be learned in the run's duration.
    pub unlearned: Vec<Unlearned>,
    /// The one line printed for it.
    pub line: String,
}

impl Analysis {
    /// The analysis of `gram` with `gamma` for a run of `duration` seconds.
    pub fn of(gram: &Gram, gamma: &[f64; N_PARAMS], duration: f64) -> Analysis {
        let dirs = directions(gram, gamma);
        Analysis {
            rates: dirs.iter().map(|d| d.rate).collect(),
            unlearned: unlearnable(&dirs, duration)
                .into_iter()
                .map(|(d, v)| Unlearned { combination: d.name(), rate: d.rate, not_excited: v == Verdict::NotExcited })
                .collect(),
            line: report(&dirs, duration),
        }
    }
}

/// The identifiability part of a run's summary (IV.A and IV.B).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentifiabilityReport {
    /// Before the run: along `q_d` over the run's duration.
    pub expected: Analysis,
    /// From the measured regressor `Y(q, q', q''_r)` over the whole run (`None` before
    /// the first tick).
    #[serde(deserialize_with = "Option::deserialize")]
    pub measured: Option<Analysis>,
    /// The slowest rate [1/s] in each complete [`MONITOR_WINDOW`] of the run (from the
    /// plant's state, not the law's reading of it).
    pub window_slowest_rates: Vec<f64>,
}

/// What a law's adaptation sees: its trajectory, λ, `K_d` and Γ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Adaptation {
    /// The desired trajectory.
    pub trajectory: Trajectory,
    /// `λ` of the sliding surface.
    pub lambda: f64,
    /// Diagonal of `K_d`.
    pub kd: V3,
    /// Diagonal of Γ.
    pub gamma: [f64; N_PARAMS],
}

/// The monitor of a run: the expected analysis before it, then the measured regressor
/// tick by tick, in windows of [`MONITOR_WINDOW`] and over the whole run.
#[derive(Debug, Clone)]
pub struct Monitor {
    law: Adaptation,
    duration: f64,
    expected: Analysis,
    whole: GramMean,
    window: GramMean,
    window_end: f64,
    window_slowest: Vec<f64>,
    period: f64,
}

impl Monitor {
    /// A monitor for a run of `duration` seconds at `rate` Hz.
    pub fn new(law: Adaptation, duration: f64, rate: f64) -> Monitor {
        let samples = ((duration * rate).round() as usize).clamp(1, EXPECTED_SAMPLES);
        let gram = desired_gram(law.trajectory, &law.kd, duration, samples);
        Monitor {
            law,
            duration,
            expected: Analysis::of(&gram, &law.gamma, duration),
            whole: GramMean::default(),
            window: GramMean::default(),
            window_end: MONITOR_WINDOW,
            window_slowest: Vec::new(),
            period: 1.0 / rate,
        }
    }

    /// The expected analysis (before the run).
    pub fn expected(&self) -> &Analysis {
        &self.expected
    }

    /// Adds the state at `t` (the plant's, as the trace has it): `Y(q, q', q''_r)` with
    /// `q''_r = q''_d − λ (q' − q'_d)`. A window closes on its last tick (`t + T` reaches
    /// its end), so a run of whole windows reports all of them; rows missing across a
    /// window's end close it with what it had (a window with no sample reports nothing).
    /// Returns the slowest rate [1/s] of the last window this sample closed.
    pub fn add(&mut self, t: f64, q: &V3, dq: &V3) -> Option<f64> {
        if !(q.iter().chain(dq.iter()).all(|v| v.is_finite())) {
            return None;
        }
        let mut closed = None;
        while t >= self.window_end - 0.5 * self.period {
            closed = self.close_window().or(closed);
        }
        let d = self.law.trajectory.at(t);
        let ddq_r = d.ddq - self.law.lambda * (dq - d.dq);
        let y = regressor(q, dq, &ddq_r);
        self.whole.add(&y, &self.law.kd);
        self.window.add(&y, &self.law.kd);
        if t + 1.5 * self.period > self.window_end {
            closed = self.close_window().or(closed);
        }
        closed
    }

    /// Ends the current window: its slowest rate, if it had samples.
    fn close_window(&mut self) -> Option<f64> {
        let slowest = (self.window.samples() > 0).then(|| directions(&self.window.mean(), &self.law.gamma)[0].rate);
        self.window_slowest.extend(slowest);
        self.window = GramMean::default();
        self.window_end += MONITOR_WINDOW;
        slowest
    }

    /// The report so far.
    pub fn report(&self) -> IdentifiabilityReport {
        IdentifiabilityReport {
            expected: self.expected.clone(),
            measured: (self.whole.samples() > 0)
                .then(|| Analysis::of(&self.whole.mean(), &self.law.gamma, self.duration)),
            window_slowest_rates: self.window_slowest.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Gram that is diagonal gives back its own entries, times Γ, as rates, each along
    /// one parameter.
    #[test]
    fn a_diagonal_gram_has_one_parameter_per_direction() {
        let diag = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 0.0];
        let gamma = [2.0; N_PARAMS];
        let dirs = directions(&Gram::from_diagonal(&diag.into()), &gamma);
        assert_eq!(dirs[0].rate, 0.0);
        assert_eq!(dirs[0].name(), "a10");
        for (k, d) in dirs[1..].iter().enumerate() {
            assert!((d.rate - 2.0 * (k + 1) as f64).abs() < 1e-12, "{d:?}");
            assert_eq!(d.name(), format!("a{}", k + 1));
        }
        let bad = unlearnable(&dirs, 1.0);
        assert_eq!(bad.len(), 1);
        assert_eq!(bad[0].1, Verdict::NotExcited);
        // 1/2 s is the slowest excited time constant: a run of 0.4 s is too short for it.
        assert_eq!(unlearnable(&dirs, 0.4).len(), 2);
    }

    /// Two equal columns (up to a factor) leave one combination unexcited: `c a1 = −a2`
    /// along `Y ã = 0`, named with its ratio.
    #[test]
    fn proportional_columns_leave_their_null_combination() {
        let mut m = GramMean::default();
        let kd = V3::new(1.0, 1.0, 1.0);
        for k in 0..100 {
            let t = k as f64 * 0.1;
            let mut y = Regressor::zeros();
            y[(0, 0)] = t.sin();
            y[(0, 1)] = -4.0 * t.sin();
            for i in 2..N_PARAMS {
                y[(i % 3, i)] = (t * (i as f64)).cos();
            }
            m.add(&y, &kd);
        }
        let dirs = directions(&m.mean(), &[1.0; N_PARAMS]);
        assert!(dirs[0].rate < NOT_EXCITED * dirs[9].rate, "{:?}", dirs[0]);
        let c = dirs[0].combination;
        // Y ã = 0 needs ã1 = 4 ã2: the direction is a1 + 0.25 a2.
        assert!((c[0] - 1.0).abs() < 1e-9 && (c[1] - 0.25).abs() < 1e-9, "{c:?}");
        assert_eq!(dirs[0].name(), "a1 + 0.25 a2");
    }
}
