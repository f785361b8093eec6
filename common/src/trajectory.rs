//! Desired trajectories `q_d(t)` with their first three derivatives (IV.C needs `x_d'''`).

use serde::{Deserialize, Serialize};

use crate::model::V3;

/// A desired trajectory and its derivatives at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Desired {
    /// `q_d`.
    pub q: V3,
    /// `q_d'`.
    pub dq: V3,
    /// `q_d''`.
    pub ddq: V3,
    /// `q_d'''`.
    pub dddq: V3,
}

/// The trajectories on offer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Trajectory {
    /// IV.A/IV.B: `q_d = (sin 4t, 0, sin 3t)`.
    Paper,
    /// IV.C: `x_d = sin² t` (the actuator asked to follow the body, `θ_d = 0`).
    SinSquared,
    /// Not in the paper: three incommensurate sines per axis, persistently exciting
    /// for the ten parameters, so that the estimates can converge.
    Exciting,
}

/// `A sin(ω t)` and its first three derivatives.
#[inline]
fn sine(amp: f64, w: f64, t: f64) -> [f64; 4] {
    let (s, c) = (w * t).sin_cos();
    [amp * s, amp * w * c, -amp * w * w * s, -amp * w * w * w * c]
}

#[inline]
fn sum_of_sines(terms: &[(f64, f64)], t: f64) -> [f64; 4] {
    let mut out = [0.0; 4];
    for &(amp, w) in terms {
        let s = sine(amp, w, t);
        for i in 0..4 {
            out[i] += s[i];
        }
    }
    out
}

const EXCITING_X: [(f64, f64); 3] = [(0.5, 1.3), (0.3, 4.1), (0.2, 7.7)];
const EXCITING_THETA: [(f64, f64); 2] = [(0.02, 2.3), (0.01, 5.9)];
const EXCITING_X3: [(f64, f64); 3] = [(0.5, 1.7), (0.3, 3.7), (0.2, 6.1)];

impl Trajectory {
    /// `q_d(t)` and its derivatives.
    pub fn at(&self, t: f64) -> Desired {
        let axes: [[f64; 4]; 3] = match self {
            Trajectory::Paper => [sine(1.0, 4.0, t), [0.0; 4], sine(1.0, 3.0, t)],
            Trajectory::SinSquared => {
                // sin² t = (1 − cos 2t)/2.
                let (s2, c2) = (2.0 * t).sin_cos();
                let x = [0.5 - 0.5 * c2, s2, 2.0 * c2, -4.0 * s2];
                [x, [0.0; 4], x]
            }
            Trajectory::Exciting => {
                [sum_of_sines(&EXCITING_X, t), sum_of_sines(&EXCITING_THETA, t), sum_of_sines(&EXCITING_X3, t)]
            }
        };
        let col = |i: usize| V3::new(axes[0][i], axes[1][i], axes[2][i]);
        Desired { q: col(0), dq: col(1), ddq: col(2), dddq: col(3) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each derivative is the central difference of the one before it.
    #[test]
    fn derivatives_are_consistent() {
        let h = 1e-5;
        for traj in [Trajectory::Paper, Trajectory::SinSquared, Trajectory::Exciting] {
            for i in 0..50 {
                let t = 0.37 * i as f64;
                let (m, p, c) = (traj.at(t - h), traj.at(t + h), traj.at(t));
                for (lo, hi, d) in [(m.q, p.q, c.dq), (m.dq, p.dq, c.ddq), (m.ddq, p.ddq, c.dddq)] {
                    let fd = (hi - lo) / (2.0 * h);
                    assert!((fd - d).norm() < 1e-5 * (1.0 + d.norm()), "{traj:?} t={t}");
                }
            }
        }
    }

    #[test]
    fn sin_squared_is_sin_squared() {
        for i in 0..20 {
            let t = 0.3 * i as f64;
            assert!((Trajectory::SinSquared.at(t).q[0] - t.sin().powi(2)).abs() < 1e-15);
        }
    }
}
