//! When a run has diverged: the state is non-finite, beyond the machine's travel
//! ([`TRAVEL`]) or beyond [`STATE_BOUND`], or an estimate is non-finite or has left any
//! plausible range ([`EstimateBound`]). The trajectories stay within ±1 m and ±0.03
//! rad, so a carriage twice as far out, or a speed a thousand times the trajectory's,
//! is no longer a control experiment but a blow-up (the paper's gains are unstable
//! below about 250 Hz: docs/MODEL-NOTES.md). `sim` and the live loop stop at the first
//! such tick and say so; the exit code is `Exit::Diverged`.

use std::fmt;

use crate::model::V3;

/// The largest |q_i| [m, rad] and |q'_i| [m/s, rad/s] of a run that has not diverged.
pub const STATE_BOUND: f64 = 1e3;

/// The machine's travel, |x|, |θ|, |x3| [m, rad, m]: twice the trajectories' ±1 m for
/// the carriages; a beam tilted a radian (its belt ends some 0.7 m apart in height) is
/// no longer the small-angle model of the paper.
pub const TRAVEL: [f64; 3] = [2.0, 1.0, 2.0];

/// How many times the largest initial estimate an estimate may reach before the run
/// has diverged: no parameter of the model is within orders of magnitude of that
/// (Table I's largest, a6 = 3500, is 2× the largest initial estimate at â₀ = 0.5 a).
pub const ESTIMATE_FACTOR: f64 = 1e3;

/// The plausible range of the estimates, from what the controller knows (its initial
/// estimate, never the truth): |â_i| ≤ [`ESTIMATE_FACTOR`] × max(max_j |â₀_j|, 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateBound(pub f64);

impl EstimateBound {
    /// The bound around the initial estimates `initial`.
    pub fn around(initial: &[f64]) -> EstimateBound {
        let largest = initial.iter().map(|v| v.abs()).filter(|v| v.is_finite()).fold(1.0, f64::max);
        EstimateBound(ESTIMATE_FACTOR * largest)
    }
}

/// What diverged, and its value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Divergence {
    /// The quantity, as the trace names it (`x`, `dtheta`, `ahat3`, ...).
    pub what: &'static str,
    /// Its value.
    pub value: f64,
    /// The bound it crossed (a non-finite value crosses any).
    pub bound: f64,
}

impl fmt::Display for Divergence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.value.is_finite() {
            write!(f, "|{}| = {:.3e} (bound {:e})", self.what, self.value.abs(), self.bound)
        } else {
            write!(f, "{} = {}", self.what, self.value)
        }
    }
}

const Q: [&str; 3] = ["x", "theta", "x3"];
const DQ: [&str; 3] = ["dx", "dtheta", "dx3"];
const EST: [&str; 10] = ["ahat1", "ahat2", "ahat3", "ahat4", "ahat5", "ahat6", "ahat7", "ahat8", "ahat9", "ahat10"];

/// The first component of `(q, q')` that is non-finite or beyond its bound: the travel
/// for `q`, [`STATE_BOUND`] for `q'`.
pub fn check_state(q: &V3, dq: &V3) -> Option<Divergence> {
    let bad = |v: f64, bound: f64| !v.is_finite() || v.abs() > bound;
    (0..3).find(|&i| bad(q[i], TRAVEL[i])).map(|i| Divergence { what: Q[i], value: q[i], bound: TRAVEL[i] }).or_else(
        || {
            (0..3).find(|&i| bad(dq[i], STATE_BOUND)).map(|i| Divergence {
                what: DQ[i],
                value: dq[i],
                bound: STATE_BOUND,
            })
        },
    )
}

/// The first estimate that is non-finite or beyond `bound`.
pub fn check_estimates(estimates: &[f64], bound: &EstimateBound) -> Option<Divergence> {
    estimates.iter().position(|v| !v.is_finite() || v.abs() > bound.0).map(|i| Divergence {
        what: EST.get(i).copied().unwrap_or("estimate"),
        value: estimates[i],
        bound: bound.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bounds_and_non_finite_values_are_divergence_and_nothing_else_is() {
        let z = V3::zeros();
        let edge = V3::new(-TRAVEL[0], TRAVEL[1], TRAVEL[2]);
        assert_eq!(check_state(&edge, &V3::new(-STATE_BOUND, 0.0, STATE_BOUND)), None, "on the bounds");
        let d = check_state(&V3::new(0.0, 0.0, TRAVEL[2] * 1.0001), &z).unwrap();
        assert_eq!(d.what, "x3");
        assert!(d.to_string().starts_with("|x3| = 2.000e0 (bound 2e0)"), "{d}");
        assert_eq!(check_state(&V3::new(0.0, -1.01, 0.0), &z).unwrap().what, "theta", "beyond a radian");
        let d = check_state(&z, &V3::new(0.0, STATE_BOUND * 1.0001, 0.0)).unwrap();
        assert!(d.to_string().starts_with("|dtheta| = 1.000e3 (bound 1e3)"), "{d}");
        assert_eq!(check_state(&z, &V3::new(0.0, 0.0, f64::NAN)).unwrap().what, "dx3");
        assert_eq!(check_state(&V3::new(f64::NEG_INFINITY, 0.0, 0.0), &z).unwrap().to_string(), "x = -inf");
    }

    #[test]
    fn estimates_diverge_beyond_a_thousand_times_the_largest_initial_one() {
        let bound = EstimateBound::around(&[-3.0, 1750.0, 0.0]);
        assert_eq!(bound, EstimateBound(1.75e6));
        assert_eq!(check_estimates(&[1.0, -1.75e6, 3.0], &bound), None, "on the bound");
        let d = check_estimates(&[1.0, 2.0, -7.6e9], &bound).unwrap();
        assert_eq!((d.what, d.value), ("ahat3", -7.6e9));
        assert_eq!(check_estimates(&[1.0, f64::INFINITY], &bound).unwrap().what, "ahat2");
        assert_eq!(check_estimates(&[f64::NAN], &bound).unwrap().what, "ahat1");
        // A zero or tiny initial estimate still leaves room: the floor is 1.
        assert_eq!(EstimateBound::around(&[0.0, 1e-9]), EstimateBound(ESTIMATE_FACTOR));
    }
}
