//! Classic RK4 of the plant `H q'' + C q' + K q = F` with the input `F = u_k + d_k` held
//! over the step (zero-order hold, as a sampled controller applies it).

use crate::model::{Params, V3};

/// The plant's state `x = (q, q')`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    /// `q = [x, θ, x3]`.
    pub q: V3,
    /// `q'`.
    pub dq: V3,
}

impl PlantState {
    /// At rest at the origin.
    pub fn rest() -> Self {
        PlantState { q: V3::zeros(), dq: V3::zeros() }
    }
}

/// One classic RK4 step of length `dt` with `force` held constant.
#[inline]
pub fn rk4_step(p: &Params, x: &PlantState, force: &V3, dt: f64) -> PlantState {
    let f = |q: &V3, dq: &V3| p.acceleration(q, dq, force);
    let h2 = 0.5 * dt;
    let (q1, v1) = (x.q, x.dq);
    let a1 = f(&q1, &v1);
    let (q2, v2) = (q1 + h2 * v1, v1 + h2 * a1);
    let a2 = f(&q2, &v2);
    let (q3, v3) = (q1 + h2 * v2, v1 + h2 * a2);
    let a3 = f(&q3, &v3);
    let (q4, v4) = (q1 + dt * v3, v1 + dt * a3);
    let a4 = f(&q4, &v4);
    let sixth = dt / 6.0;
    PlantState { q: q1 + sixth * (v1 + 2.0 * v2 + 2.0 * v3 + v4), dq: v1 + sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4) }
}

/// Advances one control period `period` in `substeps` equal RK4 steps, `force` held.
#[inline]
pub fn advance(p: &Params, x: &PlantState, force: &V3, period: f64, substeps: u32) -> PlantState {
    let dt = period / substeps as f64;
    let mut y = *x;
    for _ in 0..substeps {
        y = rk4_step(p, &y, force, dt);
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Physical;

    /// With no input the belts and dampers only dissipate: the mechanical energy
    /// `½ q'ᵀ H q' + ½ qᵀ K q` never increases (C is positive definite).
    #[test]
    fn free_motion_dissipates_energy() {
        let p = Physical::default().params();
        let energy = |x: &PlantState| 0.5 * x.dq.dot(&(p.mass() * x.dq)) + 0.5 * x.q.dot(&(p.stiffness() * x.q));
        let mut x = PlantState { q: V3::new(0.1, 0.02, -0.05), dq: V3::new(0.0, 0.1, 0.3) };
        let mut e = energy(&x);
        for _ in 0..20_000 {
            x = rk4_step(&p, &x, &V3::zeros(), 1e-3);
            let e_next = energy(&x);
            assert!(e_next <= e * (1.0 + 1e-12), "{e_next} > {e}");
            e = e_next;
        }
    }

    /// RK4 is fourth order: halving the step shrinks the error ~16×.
    #[test]
    fn rk4_converges_at_fourth_order() {
        let p = Physical::default().params();
        let x0 = PlantState { q: V3::new(0.1, 0.02, -0.05), dq: V3::zeros() };
        let f = V3::new(100.0, -5.0, 30.0);
        let run = |dt: f64| {
            let n = (1.0 / dt).round() as u32;
            advance(&p, &x0, &f, 1.0, n)
        };
        let reference = run(1e-5);
        let e1 = (run(0.005).q - reference.q).norm();
        let e2 = (run(0.0025).q - reference.q).norm();
        let order = (e1 / e2).log2();
        assert!((3.6..4.4).contains(&order), "observed order {order}");
    }

    /// `--substeps n` is exactly n RK4 steps of `period/n`.
    #[test]
    fn substeps_split_the_period() {
        let p = Physical::default().params();
        let x0 = PlantState::rest();
        let f = V3::new(10.0, 0.0, 0.0);
        let a = advance(&p, &x0, &f, 1e-3, 4);
        let mut b = x0;
        for _ in 0..4 {
            b = rk4_step(&p, &b, &f, 1e-3 / 4.0);
        }
        assert_eq!(a, b);
    }
}
