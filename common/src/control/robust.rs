//! IV.B: the multi-input law under a bounded disturbance `‖d‖₂ ≤ D`, with a dead zone in
//! the adaptation: `τ = Y â − K_d s`, `â̇ = −Γ Yᵀ s_Δ`, `s_Δ = s − φ sat(s/φ)` (eq 15).
//! With `k_d φ = D` the trajectory enters `|s_i| ≤ φ`, hence `|q̃_i| ≤ φ/λ`.

use super::multi_input::{lyapunov_multi, Gains, MultiInput};
use super::{ControlLaw, ControlOutput, Measurement, MAX_ESTIMATES};
use crate::model::{Params, N_PARAMS, V3};
use crate::trajectory::Trajectory;

/// The boundary layer `s_Δ = s − φ sat(s/φ)` of eq (15), component-wise: zero inside
/// `|s_i| ≤ φ`, `s_i ∓ φ` outside. `φ = 0` gives `s_Δ = s` (IV.A), the limit of (15).
#[inline]
pub fn boundary_layer(s: &V3, phi: f64) -> V3 {
    s.map(|si| {
        if si > phi {
            si - phi
        } else if si < -phi {
            si + phi
        } else {
            0.0
        }
    })
}

/// The IV.B law.
#[derive(Debug, Clone)]
pub struct Robust {
    /// The IV.A machinery (gains, trajectory, estimates).
    pub inner: MultiInput,
    /// Boundary-layer thickness `φ ≥ 0`.
    pub phi: f64,
}

impl Robust {
    /// A law starting from the estimate `a_hat0`.
    pub fn new(gains: Gains, trajectory: Trajectory, phi: f64, a_hat0: [f64; N_PARAMS]) -> Self {
        Robust { inner: MultiInput::new(gains, trajectory, a_hat0), phi }
    }

    /// Eq (14) at the output of a tick.
    pub fn lyapunov(&self, truth: &Params, out: &ControlOutput) -> f64 {
        let s_delta = boundary_layer(&out.s, self.phi);
        lyapunov_multi(truth, &self.inner.gains.gamma, &s_delta, &out.estimates)
    }
}

impl ControlLaw for Robust {
    #[inline]
    fn step(&mut self, t: f64, x: &Measurement, dt: f64) -> ControlOutput {
        let phi = self.phi;
        self.inner.step_with(t, x, dt, |s| boundary_layer(s, phi))
    }

    fn estimates(&self) -> [f64; MAX_ESTIMATES] {
        self.inner.estimates()
    }

    fn set_estimates(&mut self, estimates: &[f64; MAX_ESTIMATES]) {
        self.inner.set_estimates(estimates)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// s_Δ vanishes inside the layer, keeps the sign of s, and |s − s_Δ| ≤ φ.
        #[test]
        fn boundary_layer_is_a_dead_zone(s in prop::array::uniform3(-10.0f64..10.0), phi in 0.0f64..5.0) {
            let s = V3::from(s);
            let sd = boundary_layer(&s, phi);
            for i in 0..3 {
                if s[i].abs() <= phi { prop_assert_eq!(sd[i], 0.0); }
                else {
                    prop_assert!(sd[i].signum() == s[i].signum());
                    prop_assert!(((s[i] - sd[i]).abs() - phi).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn zero_layer_is_the_identity() {
        let s = V3::new(1.5, -2e-9, 0.0);
        assert_eq!(boundary_layer(&s, 0.0), s);
    }
}
