//! What more than one test of the laws computes apart from the code it checks.

use common::model::regressor;
use common::trajectory::Trajectory;

/// The diagonal of `M = mean(Yᵀ K_d⁻¹ Y)` along `trajectory`'s desired motion, over
/// `[0, window)` sampled at `n` points: the averaged adaptation's matrix (MODEL-NOTES),
/// with `Y` the regressor of eq (9) at `q_d, q_d', q_d''`.
pub fn mean_gram_diagonal(trajectory: Trajectory, kd: &[f64; 3], window: f64, n: usize) -> [f64; 10] {
    let mut m = [0.0f64; 10];
    for j in 0..n {
        let d = trajectory.at(window * j as f64 / n as f64);
        let y = regressor(&d.q, &d.dq, &d.ddq);
        for (i, mi) in m.iter_mut().enumerate() {
            *mi += (0..3).map(|r| y[(r, i)] * y[(r, i)] / kd[r]).sum::<f64>() / n as f64;
        }
    }
    m
}
