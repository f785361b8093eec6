//! Position-only measurement (the paper's future work): the controller receives `q`
//! alone, as a CMM's encoders give it, and reconstructs `q'` (and `q''` for IV.C) with a
//! discrete-time high-gain observer per axis.
//!
//! Each axis is modelled as a chain of `N` integrators sampled at `T` (`N = 2`: position
//! and velocity; `N = 3`: also acceleration, for IV.C), the unknown highest derivative
//! acting as a bounded input. The current estimator `ẑ⁻ = A ẑ_{k−1}`,
//! `ẑ_k = ẑ⁻ + K (y_k − ẑ⁻₁)` has error dynamics `e_k = (I − K C) A e_{k−1} + w_k`, and `K`
//! places every eigenvalue of `(I − K C) A` at `μ = e^{−ω T}`: the sampled version of
//! a high-gain observer with all poles at `−ω` (Dabroom & Khalil, "Discrete-time
//! implementation of high-gain observers for numerical differentiation", Int. J.
//! Control 72(17), 1999). With `|μ| < 1` the error is input-to-state stable in the unknown
//! derivative and the measurement noise, and as `ω` grows the output feedback recovers
//! the state-feedback law's behaviour (the separation principle of Atassi & Khalil, IEEE
//! TAC 44(9), 1999), at the price of noise amplified about `ω^j` in the `j`-th derivative.
//!
//! Pure and allocation-free: the gains are computed once, a tick is a few multiply-adds.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::control::Measurement;
use crate::model::V3;

/// What the controller measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum MeasurementMode {
    /// `q`, `q'` and `q''` (the paper's assumption).
    #[default]
    Full,
    /// `q` alone; `q'` and `q''` come from the high-gain observer.
    Position,
}

/// Default observer bandwidth ω [rad/s], or one radian per tick at rates below 1 kHz.
/// Slower observers let IV.A's and IV.C's high-gain loops go unstable on the lag; faster
/// ones amplify 1 µm encoder counts in `q̂''` until IV.C diverges (docs/FINDINGS.md,
/// "Position-only measurement").
pub const DEFAULT_BANDWIDTH: f64 = 1000.0;

/// Most ticks the observer predicts across a gap (lost states) before it restarts from
/// the next measurement at rest (0.1 s at 1 kHz: longer, the third-order observer's
/// `½ q̂'' t²` extrapolation is no estimate).
pub const MAX_GAP: u64 = 100;

/// The observer gain `K` of the current estimator for a chain of `N` integrators sampled
/// at `dt`, with every eigenvalue of `(I − K C) A` at `mu` (Ackermann's formula for the
/// pair `(A, C A)`). `None` if `N` is not 2 or 3 or the values are not usable.
pub fn gains<const N: usize>(mu: f64, dt: f64) -> Option<SVector<f64, N>> {
    let usable = (2..=3).contains(&N) && mu.is_finite() && (0.0..1.0).contains(&mu) && dt > 0.0 && dt.is_finite();
    if !usable {
        return None;
    }
    let a = chain::<N>(dt);
    // O = [C A; C A²; …; C Aᴺ], C = e₁ᵀ.
    let mut o = SMatrix::<f64, N, N>::zeros();
    let mut power = a;
    for r in 0..N {
        o.set_row(r, &power.row(0));
        power *= a;
    }
    // φ(A) = (A − μ I)ᴺ.
    let shifted = a - SMatrix::<f64, N, N>::identity() * mu;
    let mut phi = SMatrix::<f64, N, N>::identity();
    for _ in 0..N {
        phi *= shifted;
    }
    let mut last = SVector::<f64, N>::zeros();
    last[N - 1] = 1.0;
    Some(phi * o.try_inverse()? * last)
}

/// The sampled chain of `N` integrators: `A_ij = T^(j−i) / (j−i)!` for `j ≥ i`.
pub fn chain<const N: usize>(dt: f64) -> SMatrix<f64, N, N> {
    SMatrix::<f64, N, N>::from_fn(|i, j| {
        if j < i {
            0.0
        } else {
            let p = (j - i) as i32;
            dt.powi(p) / (1..=p).product::<i32>() as f64
        }
    })
}

/// One axis-wise observer of order `N`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chain<const N: usize> {
    a: SMatrix<f64, N, N>,
    k: SVector<f64, N>,
    /// The state estimate of each of the three axes.
    axes: [SVector<f64, N>; 3],
    last_tick: Option<u64>,
}

impl<const N: usize> Chain<N> {
    fn new(bandwidth: f64, dt: f64) -> Option<Self> {
        let k = gains::<N>((-bandwidth * dt).exp(), dt)?;
        Some(Chain { a: chain::<N>(dt), k, axes: [SVector::zeros(); 3], last_tick: None })
    }

    /// The estimate after the measurement `y` of tick `tick`: `[q̂, q̂', q̂'']` per axis
    /// (`q̂''` zero for `N = 2`). The first measurement, or one after a gap of more than
    /// [`MAX_GAP`] ticks, starts the observer at `y` at rest; a tick at or before the
    /// last one (a stale sample) changes nothing.
    fn update(&mut self, tick: u64, y: &V3) -> [V3; 3] {
        if self.last_tick.is_some_and(|l| tick <= l) {
            return self.estimate();
        }
        let steps = self.last_tick.map(|l| tick - l).filter(|s| *s <= MAX_GAP);
        for (axis, z) in self.axes.iter_mut().enumerate() {
            match steps {
                None => {
                    *z = SVector::zeros();
                    z[0] = y[axis];
                }
                Some(n) => {
                    for _ in 0..n {
                        *z = self.a * *z;
                    }
                    let innovation = y[axis] - z[0];
                    *z += self.k * innovation;
                }
            }
        }
        self.last_tick = Some(tick);
        self.estimate()
    }

    /// `[q̂, q̂', q̂'']` per axis.
    fn estimate(&self) -> [V3; 3] {
        let mut out = [V3::zeros(); 3];
        for (axis, z) in self.axes.iter().enumerate() {
            for (j, o) in out.iter_mut().enumerate().take(N) {
                o[axis] = z[j];
            }
        }
        out
    }
}

/// The observer a law needs: order 2 for IV.A/IV.B and the baselines, 3 for IV.C (which
/// feeds back `q''`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Observer {
    /// Position and velocity.
    Second(Chain<2>),
    /// Position, velocity and acceleration.
    Third(Chain<3>),
}

impl Observer {
    /// An observer with all poles at `−bandwidth` rad/s for a loop of period `dt`;
    /// `None` if the values are not usable (`bandwidth · dt` must be positive and finite).
    pub fn new(needs_acceleration: bool, bandwidth: f64, dt: f64) -> Option<Observer> {
        if needs_acceleration {
            Chain::new(bandwidth, dt).map(Observer::Third)
        } else {
            Chain::new(bandwidth, dt).map(Observer::Second)
        }
    }

    /// What the law is given at tick `tick` from the position reading `y`: the estimated
    /// `q`, `q'`, `q''` (`q''` zero for the second-order observer).
    #[inline]
    pub fn update(&mut self, tick: u64, y: &V3) -> Measurement {
        let [q, dq, ddq] = match self {
            Observer::Second(c) => c.update(tick, y),
            Observer::Third(c) => c.update(tick, y),
        };
        Measurement { q, dq, ddq }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The gains place every eigenvalue of the error dynamics at μ: the characteristic
    /// polynomial of `(I − K C) A` is `(λ − μ)ᴺ` (its trace and determinant for N = 2,
    /// and the closed forms `k₁ = 1 − μ²`, `k₂ = (1 − μ)²/T`).
    #[test]
    fn second_order_gains_are_the_closed_form() {
        let (mu, dt) = (0.8, 1e-3);
        let k = gains::<2>(mu, dt).unwrap();
        assert!((k[0] - (1.0 - mu * mu)).abs() < 1e-12);
        assert!((k[1] - (1.0 - mu) * (1.0 - mu) / dt).abs() < 1e-9 * k[1]);
        let c = nalgebra::RowVector2::new(1.0, 0.0);
        let m = (SMatrix::<f64, 2, 2>::identity() - k * c) * chain::<2>(dt);
        assert!((m.trace() - 2.0 * mu).abs() < 1e-12 && (m.determinant() - mu * mu).abs() < 1e-12);
    }

    #[test]
    fn unusable_values_give_no_observer() {
        assert!(gains::<2>(1.0, 1e-3).is_none());
        assert!(gains::<3>(0.5, 0.0).is_none());
        assert!(gains::<4>(0.5, 1e-3).is_none());
        assert!(Observer::new(false, f64::NAN, 1e-3).is_none());
    }
}
