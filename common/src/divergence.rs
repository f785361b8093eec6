//! When a run has diverged: the state is non-finite or beyond [`STATE_BOUND`], or the
//! estimates are non-finite. The machine's travel is about a metre and its speeds are
//! metres per second, so a state a thousand times larger is no longer a control
//! experiment but a numerical blow-up (the paper's gains are unstable below about
//! 250 Hz: docs/MODEL-NOTES.md). `sim` and the live plant stop at the first such tick
//! and say so; the exit code is `Exit::Diverged`.

use std::fmt;

use crate::model::V3;

/// The largest |q_i| [m, rad] and |q'_i| [m/s, rad/s] of a run that has not diverged.
pub const STATE_BOUND: f64 = 1e3;

/// What diverged, and its value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Divergence {
    /// The quantity, as the trace names it (`x`, `dtheta`, `ahat3`, ...).
    pub what: &'static str,
    /// Its value.
    pub value: f64,
}

impl fmt::Display for Divergence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.value.is_finite() {
            write!(f, "|{}| = {:.3e} (bound {STATE_BOUND:e})", self.what, self.value.abs())
        } else {
            write!(f, "{} = {}", self.what, self.value)
        }
    }
}

const Q: [&str; 3] = ["x", "theta", "x3"];
const DQ: [&str; 3] = ["dx", "dtheta", "dx3"];
const EST: [&str; 10] = ["ahat1", "ahat2", "ahat3", "ahat4", "ahat5", "ahat6", "ahat7", "ahat8", "ahat9", "ahat10"];

/// The first component of `(q, q')` that is non-finite or beyond the bound.
pub fn check_state(q: &V3, dq: &V3) -> Option<Divergence> {
    let bad = |v: f64| !v.is_finite() || v.abs() > STATE_BOUND;
    (0..3)
        .find(|&i| bad(q[i]))
        .map(|i| Divergence { what: Q[i], value: q[i] })
        .or_else(|| (0..3).find(|&i| bad(dq[i])).map(|i| Divergence { what: DQ[i], value: dq[i] }))
}

/// The first non-finite estimate.
pub fn check_estimates(estimates: &[f64]) -> Option<Divergence> {
    estimates
        .iter()
        .position(|v| !v.is_finite())
        .map(|i| Divergence { what: EST.get(i).copied().unwrap_or("estimate"), value: estimates[i] })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bound_and_non_finite_values_are_divergence_and_nothing_else_is() {
        let z = V3::zeros();
        assert_eq!(check_state(&V3::new(0.5, -3.0, STATE_BOUND), &V3::new(-STATE_BOUND, 0.0, 2.0)), None);
        let d = check_state(&V3::new(0.0, STATE_BOUND * 1.0001, 0.0), &z).unwrap();
        assert_eq!(d.what, "theta");
        assert!(d.to_string().starts_with("|theta| = 1.000e3"), "{d}");
        assert_eq!(check_state(&z, &V3::new(0.0, 0.0, f64::NAN)).unwrap().what, "dx3");
        assert_eq!(check_state(&V3::new(f64::NEG_INFINITY, 0.0, 0.0), &z).unwrap().to_string(), "x = -inf");
        assert_eq!(check_estimates(&[1.0, -1e300, 3.0]), None);
        assert_eq!(check_estimates(&[1.0, 2.0, f64::INFINITY]).unwrap().what, "ahat3");
    }
}
