//! The simulated machine: the plant's state, the input held over the last step, the
//! measured acceleration, and one tick of physics. `sim` and the `plant` process both
//! run exactly this, which is what makes their traces bit-identical.

use crate::control::Measurement;
use crate::integrate::{advance, PlantState};
use crate::model::{Params, V3};

/// The CMM being simulated.
#[derive(Debug, Clone)]
pub struct Machine {
    params: Params,
    state: PlantState,
    /// `u + d` applied over the previous step (zero before the first).
    held: V3,
    period: f64,
    substeps: u32,
}

impl Machine {
    /// A machine in state `x0` with nothing applied yet.
    pub fn new(params: Params, x0: PlantState, period: f64, substeps: u32) -> Self {
        Machine { params, state: x0, held: V3::zeros(), period, substeps }
    }

    /// The state at `t_k` and the acceleration at `t_k⁻`, i.e. with the previous step's
    /// input held (what an accelerometer reads just before the new input arrives).
    #[inline]
    pub fn measurement(&self) -> Measurement {
        let x = &self.state;
        Measurement { q: x.q, dq: x.dq, ddq: self.params.acceleration(&x.q, &x.dq, &self.held) }
    }

    /// The current state.
    pub fn state(&self) -> PlantState {
        self.state
    }

    /// The force held over the last step.
    pub fn held(&self) -> V3 {
        self.held
    }

    /// Integrates `x_{k+1}` with `u_k + d_k` held over `[t_k, t_{k+1})`.
    #[inline]
    pub fn step(&mut self, u: &V3, d: &V3) {
        self.held = u + d;
        self.state = advance(&self.params, &self.state, &self.held, self.period, self.substeps);
    }
}
