//! IV.C: single-input adaptive control of `x` through the actuator force `F` on `x3`.
//!
//! Companion form `h x''' + Σ α_i f_i = u` (eq 20, five terms, see `model::Companion`),
//! `e = x − x_d`, `s = e'' + 2λe' + λ²e = x'' − x_r''` (eq 21) with the **third**-derivative
//! reference `x_r''' = x_d''' − 2λ e'' − λ² e'` (the dots lost in (20)–(24), docs/MODEL-NOTES.md),
//! `u = Σ α̂_i f_i + ĥ x_r''' − k s` and the adaptation of eq (26):
//! `ĥ' = −γ sgn(h) s x_r'''`, `α̂_i' = −γ sgn(h) s f_i`, giving `V' = −sgn(h) k s²` (eq 27).
//!
//! `e''` needs `x''`; the plant reports its measured acceleration with each state.

use super::{ControlLaw, ControlOutput, Measurement, MAX_ESTIMATES};
use crate::model::{companion_signals, Params, N_COMPANION, V3};
use crate::trajectory::Trajectory;

/// Number of IV.C estimates: `ĥ` and `α̂_1..α̂_5`.
pub const N_SINGLE: usize = N_COMPANION + 1;

/// IV.C gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingleGains {
    /// `λ > 0`.
    pub lambda: f64,
    /// `k > 0`.
    pub k: f64,
    /// `γ > 0`.
    pub gamma: f64,
}

impl SingleGains {
    /// The paper gives none; these track `sin² t` well (docs/MODEL-NOTES.md).
    pub const DEFAULT: SingleGains = SingleGains { lambda: 20.0, k: 5000.0, gamma: 1000.0 };
}

/// The IV.C law.
#[derive(Debug, Clone)]
pub struct SingleInput {
    /// Gains.
    pub gains: SingleGains,
    /// Desired trajectory (only `x_d` is used).
    pub trajectory: Trajectory,
    /// `sgn(h)`, assumed known (Lemma 8.1 of Slotine & Li): `h = (M+m) m_a/(c1+c2) > 0`
    /// for any physical masses and damping.
    pub h_sign: f64,
    est: [f64; N_SINGLE],
}

/// The IV.C sliding variable and the third-derivative reference: `(s, x_r''')`.
#[inline]
pub fn sliding_surface(x: &Measurement, x_d: [f64; 4], lambda: f64) -> (f64, f64) {
    let e = x.q[0] - x_d[0];
    let de = x.dq[0] - x_d[1];
    let dde = x.ddq[0] - x_d[2];
    let s = dde + 2.0 * lambda * de + lambda * lambda * e;
    let dddx_r = x_d[3] - 2.0 * lambda * dde - lambda * lambda * de;
    (s, dddx_r)
}

impl SingleInput {
    /// A law starting from `[ĥ, α̂1..α̂5]`.
    pub fn new(gains: SingleGains, trajectory: Trajectory, est0: [f64; N_SINGLE]) -> Self {
        SingleInput { gains, trajectory, h_sign: 1.0, est: est0 }
    }

    /// Eq (27) at the output of a tick: `V = ½|h| s² + ½γ⁻¹(h̃² + Σ α̃_i²)`.
    #[allow(clippy::needless_range_loop)] // the sum of eq (27), index by index
    pub fn lyapunov(&self, truth: &Params, out: &ControlOutput) -> f64 {
        let c = truth.companion().as_vector();
        let s = out.s[0];
        let mut sq = 0.0;
        for i in 0..N_SINGLE {
            let err = out.estimates[i] - c[i];
            sq += err * err;
        }
        0.5 * c[0].abs() * s * s + 0.5 * sq / self.gains.gamma
    }
}

impl ControlLaw for SingleInput {
    #[inline]
    #[allow(clippy::needless_range_loop)] // eqs (25), (26) term by term: est[i + 1] pairs with f[i]
    fn step(&mut self, t: f64, x: &Measurement, dt: f64) -> ControlOutput {
        let d = self.trajectory.at(t);
        let x_d = [d.q[0], d.dq[0], d.ddq[0], d.dddq[0]];
        let g = self.gains;
        let (s, dddx_r) = sliding_surface(x, x_d, g.lambda);
        let f = companion_signals(&x.q, &x.dq);
        let mut u = self.est[0] * dddx_r - g.k * s;
        for i in 0..N_COMPANION {
            u += self.est[i + 1] * f[i];
        }
        let mut used = [0.0; MAX_ESTIMATES];
        used[..N_SINGLE].copy_from_slice(&self.est);
        let rate = -g.gamma * self.h_sign * s;
        self.est[0] += dt * (rate * dddx_r);
        for i in 0..N_COMPANION {
            self.est[i + 1] += dt * (rate * f[i]);
        }
        ControlOutput { tau: V3::new(0.0, 0.0, u), s: V3::new(s, 0.0, 0.0), estimates: used }
    }

    fn estimates(&self) -> [f64; MAX_ESTIMATES] {
        let mut v = [0.0; MAX_ESTIMATES];
        v[..N_SINGLE].copy_from_slice(&self.est);
        v
    }

    fn set_estimates(&mut self, estimates: &[f64; MAX_ESTIMATES]) {
        self.est.copy_from_slice(&estimates[..N_SINGLE]);
    }
}
