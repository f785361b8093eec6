//! Baselines to compare the adaptive laws against (not in the paper), on IV.A's sliding
//! surface `s = q̃' + λ q̃` and with its gains:
//! - computed torque: `τ = Y(q, q', q''_r) â₀ − K_d s` with the model `â₀` fixed (what
//!   IV.A is without its adaptation `â̇ = −Γ Yᵀ s`; `--initial-estimate` mis-sets it);
//! - PD: `τ = −K_d s` (the same feedback with no model, i.e. computed torque with
//!   `â₀ = 0`).
//!
//! Neither adapts, so the estimate part of eq (7) is constant (computed torque) or the
//! model is absent (PD); their Lyapunov function is the kinetic part `½ sᵀ H s`.

use nalgebra::SVector;

use super::multi_input::{sliding_surface, Gains};
use super::{ControlLaw, ControlOutput, Measurement, MAX_ESTIMATES};
use crate::model::{param_vector, regressor, Params, N_PARAMS, V3};
use crate::trajectory::Trajectory;

/// A fixed-model law: computed torque, or PD when the model is zero.
#[derive(Debug, Clone)]
pub struct Baseline {
    /// `λ` and `K_d` (`Γ` is not used).
    pub gains: Gains,
    /// Desired trajectory `q_d(t)`.
    pub trajectory: Trajectory,
    /// `â₀`; `None` is PD (no model, `Y` is never evaluated).
    model: Option<SVector<f64, N_PARAMS>>,
}

impl Baseline {
    /// Computed torque with the fixed model `a_hat`.
    pub fn computed_torque(gains: Gains, trajectory: Trajectory, a_hat: [f64; N_PARAMS]) -> Self {
        Baseline { gains, trajectory, model: Some(param_vector(&a_hat)) }
    }

    /// PD on the sliding surface.
    pub fn pd(gains: Gains, trajectory: Trajectory) -> Self {
        Baseline { gains, trajectory, model: None }
    }

    /// `½ sᵀ H s` with the true `H` at the output of a tick.
    pub fn lyapunov(&self, truth: &Params, out: &ControlOutput) -> f64 {
        0.5 * out.s.dot(&(truth.mass() * out.s))
    }
}

impl ControlLaw for Baseline {
    #[inline]
    fn step(&mut self, t: f64, x: &Measurement, _dt: f64) -> ControlOutput {
        let d = self.trajectory.at(t);
        let (s, ddq_r) = sliding_surface(x, &d.q, &d.dq, &d.ddq, self.gains.lambda);
        let feedback = self.gains.kd.component_mul(&s);
        let tau: V3 = match &self.model {
            Some(a) => regressor(&x.q, &x.dq, &ddq_r) * a - feedback,
            None => -feedback,
        };
        ControlOutput { tau, s, estimates: self.estimates() }
    }

    fn estimates(&self) -> [f64; MAX_ESTIMATES] {
        let mut v = [0.0; MAX_ESTIMATES];
        if let Some(a) = &self.model {
            v[..N_PARAMS].copy_from_slice(a.as_slice());
        }
        v
    }

    /// A fixed model does not move; a restarted controller starts from its own.
    fn set_estimates(&mut self, _estimates: &[f64; MAX_ESTIMATES]) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::multi_input::MultiInput;
    use crate::model::Physical;

    fn x() -> Measurement {
        Measurement { q: V3::new(0.1, -0.02, 0.3), dq: V3::new(-0.5, 0.1, 0.2), ddq: V3::new(1.0, 0.0, -1.0) }
    }

    /// Computed torque is IV.A's control without the update: the same `τ` from the same
    /// estimates, and its estimates never move while IV.A's do.
    #[test]
    fn computed_torque_is_iv_a_frozen() {
        let a = Physical::default().params().a;
        let a0: [f64; N_PARAMS] = std::array::from_fn(|i| 0.7 * a[i]);
        let mut ct = Baseline::computed_torque(Gains::PAPER, Trajectory::Paper, a0);
        let mut iv_a = MultiInput::new(Gains::PAPER, Trajectory::Paper, a0);
        let (o1, o2) = (ct.step(0.3, &x(), 1e-3), iv_a.step(0.3, &x(), 1e-3));
        assert_eq!(o1.tau, o2.tau);
        assert_eq!(o1.s, o2.s);
        assert_eq!(o1.estimates, o2.estimates);
        assert_ne!(iv_a.estimates(), o2.estimates, "IV.A adapts");
        assert_eq!(ct.estimates(), o1.estimates, "computed torque does not");
        ct.set_estimates(&[1.0; MAX_ESTIMATES]);
        assert_eq!(ct.estimates(), o1.estimates);
    }

    /// PD is `−K_d s`: computed torque with a zero model.
    #[test]
    fn pd_is_the_feedback_alone() {
        let mut pd = Baseline::pd(Gains::PAPER, Trajectory::Paper);
        let mut zero = Baseline::computed_torque(Gains::PAPER, Trajectory::Paper, [0.0; N_PARAMS]);
        let o = pd.step(0.3, &x(), 1e-3);
        assert_eq!(o.tau, -Gains::PAPER.kd.component_mul(&o.s));
        assert_eq!(o.tau, zero.step(0.3, &x(), 1e-3).tau);
        assert_eq!(o.estimates, [0.0; MAX_ESTIMATES]);
        let truth = Physical::default().params();
        let v = pd.lyapunov(&truth, &o);
        assert!((v - 0.5 * o.s.dot(&(truth.mass() * o.s))).abs() <= 1e-12 * v.abs() && v > 0.0);
    }
}
