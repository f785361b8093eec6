//! The paper's three adaptive laws behind one small trait.
//!
//! Each law is a pure, allocation-free step: `(t_k, x_k)` in, `u_k` out, then the
//! internal forward-Euler update `â_{k+1} = â_k + T·â̇_k` (the loop contract of docs/DESIGN.md).
//! Lyapunov functions are evaluated with the true parameters, which only the simulation
//! knows, so they are free functions of the output, not part of the step.

pub mod baseline;
pub mod multi_input;
pub mod robust;
pub mod single_input;

use serde::{Deserialize, Serialize};

use crate::model::{Params, V3};

/// Most estimates any law carries (the ten of eq (2)).
pub const MAX_ESTIMATES: usize = 10;

/// What a controller sees of the plant at tick `k`: full state plus the measured
/// acceleration (left limit at `t_k`, with the inputs of the previous step held).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// `q_k`.
    pub q: V3,
    /// `q'_k`.
    pub dq: V3,
    /// `q''` at `t_k⁻`.
    pub ddq: V3,
}

/// What a law produced at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Generalised force `τ_k` (for IV.C only `τ3 = F` is non-zero).
    pub tau: V3,
    /// Sliding variable (IV.C: a scalar, in component 0).
    pub s: V3,
    /// The estimates used to compute `tau` (before this tick's update); unused slots 0.
    pub estimates: [f64; MAX_ESTIMATES],
}

/// One control law of Section IV.
pub trait ControlLaw {
    /// Computes `u_k` from `(t_k, x_k)` and the current estimates, then advances the
    /// estimates by one forward-Euler step of length `dt`.
    fn step(&mut self, t: f64, x: &Measurement, dt: f64) -> ControlOutput;
    /// The current estimates (what the next `step` will use).
    fn estimates(&self) -> [f64; MAX_ESTIMATES];
    /// Replaces the estimates, e.g. a restarted controller resuming from the last ones
    /// it published.
    fn set_estimates(&mut self, estimates: &[f64; MAX_ESTIMATES]);
}

/// Which law runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum LawKind {
    /// IV.A: `τ = Y â − K_d s`, `â̇ = −Γ Yᵀ s`, whatever the disturbance.
    MultiInput,
    /// IV.B: IV.A with the boundary layer `s_Δ` in the adaptation (`φ = 0` is IV.A).
    Robust,
    /// IV.C: one actuator force `F` on `x3`, tracking `x`.
    SingleInput,
    /// Baseline (not in the paper): `τ = −K_d s` on IV.A's surface, no model.
    Pd,
    /// Baseline (not in the paper): `τ = Y â₀ − K_d s` with the model `â₀` fixed (IV.A
    /// without adaptation; `--initial-estimate` sets `â₀`).
    ComputedTorque,
}

impl LawKind {
    /// Number of estimates the law carries.
    pub fn n_estimates(self) -> usize {
        match self {
            LawKind::SingleInput => 6,
            _ => 10,
        }
    }

    /// Trace/recording column names of the estimates.
    pub fn estimate_names(self) -> &'static [&'static str] {
        match self {
            LawKind::SingleInput => &["hhat", "alphahat1", "alphahat2", "alphahat3", "alphahat4", "alphahat5"],
            _ => &["ahat1", "ahat2", "ahat3", "ahat4", "ahat5", "ahat6", "ahat7", "ahat8", "ahat9", "ahat10"],
        }
    }

    /// Trace column names of the sliding variable.
    pub fn sliding_names(self) -> &'static [&'static str] {
        match self {
            LawKind::SingleInput => &["s"],
            _ => &["s1", "s2", "s3"],
        }
    }

    /// The true values of what the law estimates.
    pub fn truth(self, p: &Params) -> [f64; MAX_ESTIMATES] {
        match self {
            LawKind::MultiInput | LawKind::Robust | LawKind::Pd | LawKind::ComputedTorque => p.a,
            LawKind::SingleInput => {
                let mut v = [0.0; MAX_ESTIMATES];
                v[..6].copy_from_slice(&p.companion().as_vector());
                v
            }
        }
    }
}

/// The law in use, dispatched without a box so a tick never allocates.
#[derive(Debug, Clone)]
pub enum Law {
    /// IV.A.
    MultiInput(multi_input::MultiInput),
    /// IV.B.
    Robust(robust::Robust),
    /// IV.C.
    SingleInput(single_input::SingleInput),
    /// PD baseline.
    Pd(baseline::Baseline),
    /// Computed-torque baseline.
    ComputedTorque(baseline::Baseline),
}

impl Law {
    /// The Lyapunov function of the law (eqs 7, 14, 27) at the output of one tick,
    /// with the true parameters `truth`.
    pub fn lyapunov(&self, truth: &Params, out: &ControlOutput) -> f64 {
        match self {
            Law::MultiInput(l) => l.lyapunov(truth, out),
            Law::Robust(l) => l.lyapunov(truth, out),
            Law::SingleInput(l) => l.lyapunov(truth, out),
            Law::Pd(l) | Law::ComputedTorque(l) => l.lyapunov(truth, out),
        }
    }

    /// Which law this is.
    pub fn kind(&self) -> LawKind {
        match self {
            Law::MultiInput(_) => LawKind::MultiInput,
            Law::Robust(_) => LawKind::Robust,
            Law::SingleInput(_) => LawKind::SingleInput,
            Law::Pd(_) => LawKind::Pd,
            Law::ComputedTorque(_) => LawKind::ComputedTorque,
        }
    }
}

impl ControlLaw for Law {
    #[inline]
    fn step(&mut self, t: f64, x: &Measurement, dt: f64) -> ControlOutput {
        match self {
            Law::MultiInput(l) => l.step(t, x, dt),
            Law::Robust(l) => l.step(t, x, dt),
            Law::SingleInput(l) => l.step(t, x, dt),
            Law::Pd(l) | Law::ComputedTorque(l) => l.step(t, x, dt),
        }
    }

    fn estimates(&self) -> [f64; MAX_ESTIMATES] {
        match self {
            Law::MultiInput(l) => l.estimates(),
            Law::Robust(l) => l.estimates(),
            Law::SingleInput(l) => l.estimates(),
            Law::Pd(l) | Law::ComputedTorque(l) => l.estimates(),
        }
    }

    fn set_estimates(&mut self, estimates: &[f64; MAX_ESTIMATES]) {
        match self {
            Law::MultiInput(l) => l.set_estimates(estimates),
            Law::Robust(l) => l.set_estimates(estimates),
            Law::SingleInput(l) => l.set_estimates(estimates),
            Law::Pd(l) | Law::ComputedTorque(l) => l.set_estimates(estimates),
        }
    }
}
