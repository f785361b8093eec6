//! Bounded disturbance profiles `d(q, q', t)` of eq (6), each with `‖d‖₂ ≤ D` by
//! construction: every profile ends in [`clamp_to_ball`], so the bound holds whatever
//! the profile computes.

use serde::{Deserialize, Serialize};

use crate::control::robust::boundary_layer;
use crate::model::{Geometry, Physical, V3};
use crate::trajectory::Trajectory;

/// The disturbance profiles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    /// A point moving smoothly on the sphere of radius D: `‖d‖₂ = D` always (the largest
    /// energy the bound allows), independent of the state, so it maximises nothing in
    /// particular about the loop.
    Smooth,
    /// `(D/√3) sgn(s)` component-wise: pushes every axis of the sliding variable away
    /// from zero at once, switching as `s` does. Not the worst case of eq (17): among
    /// `‖d‖ ≤ D` it maximises `s_Δᵀ d` only when `|s_Δ1| = |s_Δ2| = |s_Δ3|`; `aligned` is
    /// the maximiser (the name is kept for the runs that use it).
    WorstCase,
    /// The unmodelled nonlinear (cubic, hardening) belt stiffness the paper lumps into
    /// `d`, clipped to the bound: a function of `q` alone, physical rather than worst.
    Belt,
    /// Seeded random: a new uniform point in the ball every `RANDOM_HOLD` seconds
    /// (uncorrelated with the state: what drives IV.A's parameter drift).
    Random,
    /// All of D on one axis: `D sgn(s_i) e_i` on the axis `i` of the largest `|s_i|`
    /// (ties: the lowest index). Maximises `|d_i|` on the axis that is furthest out of
    /// the boundary layer, so IV.B's per-axis bound `|s_i| ≤ φ` (eq 17 with
    /// `φ = D / k_d`) is met with no margin; `worst-case` spreads D over three axes.
    Axis,
    /// Coulomb plus viscous friction on each axis, opposing the velocity:
    /// `d_i = −(D/√3) (½ tanh(q'_i / FRICTION_V_COULOMB) + ½ sat(q'_i / FRICTION_V_SAT))`.
    /// Each component is within `D/√3`, so `‖d‖₂ ≤ D`; a function of `q'` alone.
    Friction,
    /// `D s_Δ / ‖s_Δ‖`: the maximiser of `s_Δᵀ d` over `‖d‖ ≤ D` (Cauchy–Schwarz), the
    /// disturbance that opposes IV.B's bound (eq 17) the most at every instant; for IV.A
    /// (`φ = 0`) it is `D s / ‖s‖`. Inside the layer (`s_Δ = 0`) it pushes along `s`,
    /// the fastest way out.
    Aligned,
}

/// Velocity below which the Coulomb part of `friction` is smoothed [m/s, rad/s].
pub const FRICTION_V_COULOMB: f64 = 1e-3;
/// Velocity at which the viscous part of `friction` saturates [m/s, rad/s].
pub const FRICTION_V_SAT: f64 = 1.0;

/// How long the random profile holds each value [s].
pub const RANDOM_HOLD: f64 = 0.01;

/// Scales `v` onto the closed ball of radius `bound` if it lies outside. After the
/// rescale, rounding may leave the norm one ulp above the bound; the loop shrinks it
/// until the computed norm is within, so the guarantee holds in floating point too.
/// A vector with a NaN has no direction: zero. One whose norm overflows (a huge or an
/// infinite component) keeps its direction (infinite components dominate). The norm
/// is [`ball_norm`], so a bound above `sqrt(f64::MAX)` (whose ball holds vectors whose
/// naive norm overflows) is kept too instead of chasing an infinite norm.
#[inline]
pub fn clamp_to_ball(v: V3, bound: f64) -> V3 {
    if v.iter().any(|x| x.is_nan()) {
        return V3::zeros();
    }
    let n = ball_norm(&v);
    if n <= bound {
        return v;
    }
    let mut out = if n.is_finite() {
        v * (bound / n)
    } else {
        // An infinite component, or finite ones so near f64::MAX that even the scaled
        // norm overflows: the direction, with infinite components dominating.
        let direction = if v.iter().any(|x| x.is_infinite()) {
            v.map(|x| if x.is_infinite() { x.signum() } else { 0.0 })
        } else {
            v / v.amax()
        };
        direction * (bound / ball_norm(&direction))
    };
    while ball_norm(&out) > bound {
        out *= 1.0 - f64::EPSILON;
    }
    out
}

/// The Euclidean norm, computed without overflow: the naive `v.norm()` where it is
/// finite (bit for bit what every caller that checks `‖d‖ ≤ D` computes), otherwise
/// scaled by the largest component, so a finite vector has a finite norm up to
/// `f64::MAX`.
#[inline]
pub fn ball_norm(v: &V3) -> f64 {
    let n = v.norm();
    if n.is_finite() || v.iter().any(|x| !x.is_finite()) {
        return n;
    }
    let m = v.amax();
    m * (v / m).norm()
}

/// A configured disturbance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// The profile.
    pub profile: Profile,
    /// `D ≥ 0`.
    pub bound: f64,
    /// Seed of the random profile.
    pub seed: u64,
    /// `λ` of the sliding variable the worst case pushes against.
    pub lambda: f64,
    /// The desired trajectory the worst case measures `s` against.
    pub trajectory: Trajectory,
    /// Belt attachment points (belt profile).
    pub geometry: Geometry,
    /// Cubic belt stiffness `κ_j = η k_j` [N/m³] for belts 1, 2 (belt profile).
    pub kappa: [f64; 2],
    /// The boundary layer `φ` of the law it opposes (aligned profile; 0 for IV.A).
    pub phi: f64,
}

impl Disturbance {
    /// A disturbance on the plant described by `physical`, with belt hardening
    /// `eta` [1/m²] (`κ_j = η k_j`: at a stretch of `1/√η` the cubic term equals the
    /// linear one).
    pub fn new(
        profile: Profile,
        bound: f64,
        seed: u64,
        lambda: f64,
        trajectory: Trajectory,
        physical: &Physical,
        eta: f64,
    ) -> Self {
        Disturbance {
            profile,
            bound,
            seed,
            lambda,
            trajectory,
            geometry: physical.geometry(),
            kappa: [eta * physical.k1, eta * physical.k2],
            phi: 0.0,
        }
    }

    /// The same disturbance against a law with boundary layer `phi` (IV.B's `φ`).
    pub fn against_layer(self, phi: f64) -> Self {
        Disturbance { phi, ..self }
    }

    /// Whether `d` depends on the state: `smooth` and `random` are functions of `t`
    /// alone, so `d_{k+1}` is known at tick `k` (the injector answers them a tick
    /// ahead, off the loop's critical path).
    pub fn needs_state(&self) -> bool {
        !matches!(self.profile, Profile::Smooth | Profile::Random)
    }

    /// `d_k = d(q_k, q'_k, t_k)` with `‖d_k‖₂ ≤ D`. A non-finite input gives zero: the
    /// state has diverged, which the plant's own guard reports.
    #[inline]
    pub fn eval(&self, q: &V3, dq: &V3, t: f64) -> V3 {
        if !(q.iter().chain(dq.iter()).all(|x| x.is_finite()) && t.is_finite()) {
            return V3::zeros();
        }
        let raw = match self.profile {
            Profile::Smooth => {
                let (sp, cp) = (0.7 * t + 0.5).sin_cos();
                let (sa, ca) = (1.9 * t).sin_cos();
                V3::new(sp * ca, sp * sa, cp) * self.bound
            }
            Profile::WorstCase => {
                let s = self.sliding(q, dq, t);
                let side = self.bound / 3f64.sqrt();
                s.map(|si| if si == 0.0 { 0.0 } else { side * si.signum() })
            }
            Profile::Belt => {
                let g = &self.geometry;
                let d1 = q[0] + g.l1 * q[1] - q[2];
                let d2 = q[0] - g.l2 * q[1] - q[2];
                let f1 = -self.kappa[0] * d1 * d1 * d1;
                let f2 = -self.kappa[1] * d2 * d2 * d2;
                V3::new(f1 + f2, g.l1 * f1 - g.l2 * f2, -(f1 + f2))
            }
            Profile::Random => {
                let slot = (t / RANDOM_HOLD).floor() as u64;
                random_in_ball(self.seed, slot) * self.bound
            }
            Profile::Axis => {
                let s = self.sliding(q, dq, t);
                let i = s.iamax();
                let mut d = V3::zeros();
                if s[i] != 0.0 {
                    d[i] = self.bound * s[i].signum();
                }
                d
            }
            Profile::Aligned => {
                let s = self.sliding(q, dq, t);
                let s_delta = boundary_layer(&s, self.phi);
                let push = if s_delta == V3::zeros() { s } else { s_delta };
                let n = push.norm();
                if n > 0.0 && n.is_finite() {
                    push * (self.bound / n)
                } else {
                    V3::zeros()
                }
            }
            Profile::Friction => {
                let side = self.bound / 3f64.sqrt();
                dq.map(|v| {
                    -side * (0.5 * (v / FRICTION_V_COULOMB).tanh() + 0.5 * (v / FRICTION_V_SAT).clamp(-1.0, 1.0))
                })
            }
        };
        clamp_to_ball(raw, self.bound)
    }

    /// IV.A's sliding variable `s = q̃' + λ q̃` against the desired trajectory.
    #[inline]
    fn sliding(&self, q: &V3, dq: &V3, t: f64) -> V3 {
        let d = self.trajectory.at(t);
        (dq - d.dq) + self.lambda * (q - d.q)
    }
}

/// SplitMix64: a counter-based generator, so `d` is a function of `(seed, t)` alone and
/// every process computing it gets the same value without sharing generator state.
#[inline]
pub(crate) fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform point in the unit ball for `(seed, slot)` (rejection from the cube).
fn random_in_ball(seed: u64, slot: u64) -> V3 {
    let mut state = splitmix64(seed ^ splitmix64(slot));
    loop {
        let mut c = [0.0; 3];
        for ci in &mut c {
            state = splitmix64(state);
            // 53 random bits to [−1, 1).
            *ci = (state >> 11) as f64 / (1u64 << 52) as f64 - 1.0;
        }
        let v = V3::from(c);
        if v.norm_squared() <= 1.0 {
            return v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn all_profiles() -> [Profile; 7] {
        [
            Profile::Smooth,
            Profile::WorstCase,
            Profile::Belt,
            Profile::Random,
            Profile::Axis,
            Profile::Friction,
            Profile::Aligned,
        ]
    }

    /// Any f64 bits, and the values at the edges.
    fn wild() -> impl Strategy<Value = f64> {
        prop_oneof![
            any::<u64>().prop_map(f64::from_bits),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(f64::MAX),
            -1e300f64..1e300,
        ]
    }

    fn make(profile: Profile, bound: f64, seed: u64) -> Disturbance {
        // A very hard belt so that the belt profile actually reaches the clip.
        Disturbance::new(profile, bound, seed, 50.0, Trajectory::Paper, &Physical::default(), 1e3)
    }

    proptest! {
        #[test]
        fn every_profile_obeys_the_bound(
            q in prop::array::uniform3(-2.0f64..2.0),
            dq in prop::array::uniform3(-20.0f64..20.0),
            t in 0.0f64..1000.0,
            bound in prop_oneof![Just(0.0), 0.0f64..100.0],
            seed in any::<u64>(),
        ) {
            for p in all_profiles() {
                let d = make(p, bound, seed).eval(&V3::from(q), &V3::from(dq), t);
                prop_assert!(d.iter().all(|v| v.is_finite()));
                prop_assert!(d.norm() <= bound, "{:?}: ‖d‖ = {} > D = {}", p, d.norm(), bound);
            }
        }

        /// Huge and non-finite states and times: still finite and within D (zero for a
        /// non-finite input).
        #[test]
        fn every_profile_is_defined_and_bounded_for_any_state(
            q in prop::array::uniform3(wild()),
            dq in prop::array::uniform3(wild()),
            t in wild(),
            bound in 0.0f64..100.0,
        ) {
            let finite = q.iter().chain(&dq).all(|x| x.is_finite()) && t.is_finite();
            for p in all_profiles() {
                let d = make(p, bound, 3).eval(&V3::from(q), &V3::from(dq), t);
                prop_assert!(d.iter().all(|v| v.is_finite()), "{:?}: {:?}", p, d);
                prop_assert!(d.norm() <= bound, "{:?}: ‖d‖ = {} > D = {}", p, d.norm(), bound);
                if !finite {
                    prop_assert_eq!(d, V3::zeros());
                }
            }
        }

        #[test]
        fn clamp_of_any_vector_is_in_the_ball(v in prop::array::uniform3(wild()), bound in 0.0f64..1e3) {
            let c = clamp_to_ball(V3::from(v), bound);
            prop_assert!(c.iter().all(|x| x.is_finite()) && c.norm() <= bound, "{:?} -> {:?}", v, c);
        }

        /// Any finite bound, up to `f64::MAX`: the ball of a bound above `sqrt(f64::MAX)`
        /// holds vectors whose naive norm overflows; the clamp still ends (it once
        /// recursed until the stack overflowed on `--disturbance 1e300`) and lands in the
        /// ball, measured without overflow, keeping the direction.
        #[test]
        fn clamp_to_a_huge_ball_ends_in_it(
            v in prop::array::uniform3(wild()),
            exponent in 0.0f64..308.0,
            mantissa in 1.0f64..1.797,
        ) {
            let bound = mantissa * 10f64.powf(exponent);
            prop_assume!(bound.is_finite());
            let v = V3::from(v);
            let c = clamp_to_ball(v, bound);
            prop_assert!(c.iter().all(|x| x.is_finite()), "{:?} -> {:?}", v, c);
            prop_assert!(ball_norm(&c) <= bound, "{:?} -> {:?}: {} > {}", v, c, ball_norm(&c), bound);
            prop_assert_eq!(clamp_to_ball(c, bound), c);
            if v.iter().all(|x| x.is_finite()) && ball_norm(&v) > bound && bound > 0.0 {
                let unit = |x: V3| (x / x.amax()).normalize();
                prop_assert!((unit(c) - unit(v)).norm() < 1e-9, "{:?} -> {:?}", v, c);
            }
        }

        /// Friction opposes the velocity on every axis and depends on nothing else.
        #[test]
        fn friction_opposes_the_velocity(
            dq in prop::array::uniform3(-50.0f64..50.0),
            q in prop::array::uniform3(-2.0f64..2.0),
            t in 0.0f64..100.0,
        ) {
            let f = make(Profile::Friction, 10.0, 0);
            let d = f.eval(&V3::from(q), &V3::from(dq), t);
            prop_assert_eq!(d, f.eval(&V3::zeros(), &V3::from(dq), 0.0));
            for i in 0..3 {
                prop_assert!(d[i] * dq[i] <= 0.0, "axis {}: d {} against q' {}", i, d[i], dq[i]);
            }
        }

        #[test]
        fn clamp_is_idempotent_and_keeps_direction(v in prop::array::uniform3(-1e6f64..1e6), bound in 0.0f64..1e3) {
            let v = V3::from(v);
            let c = clamp_to_ball(v, bound);
            prop_assert!(c.norm() <= bound);
            prop_assert_eq!(clamp_to_ball(c, bound), c);
            if v.norm() > 0.0 && c.norm() > 0.0 {
                prop_assert!((c.normalize() - v.normalize()).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn smooth_profile_lives_on_the_sphere() {
        let d = make(Profile::Smooth, 10.0, 0);
        for i in 0..1000 {
            let v = d.eval(&V3::zeros(), &V3::zeros(), i as f64 * 0.01);
            assert!((v.norm() - 10.0).abs() < 1e-12);
        }
    }

    #[test]
    fn worst_case_pushes_along_s() {
        let d = make(Profile::WorstCase, 10.0, 0);
        let t = 0.3;
        let des = Trajectory::Paper.at(t);
        let q = des.q + V3::new(0.01, -0.02, 0.005);
        let v = d.eval(&q, &des.dq, t);
        let s = 50.0 * (q - des.q);
        for i in 0..3 {
            assert_eq!(v[i].signum(), s[i].signum());
        }
        assert!((v.norm() - 10.0).abs() < 1e-12);
    }

    /// `axis` puts all of D on the axis of the largest |s_i|, with its sign: there
    /// `s_iᵀ d_i = D |s_i|`, the most any `‖d‖ ≤ D` can push that axis.
    #[test]
    fn axis_puts_all_of_d_on_the_axis_furthest_out() {
        let d = make(Profile::Axis, 10.0, 0);
        let t = 0.3;
        let des = Trajectory::Paper.at(t);
        for (offset, axis) in
            [(V3::new(0.01, -0.03, 0.005), 1), (V3::new(-0.04, 0.0, 0.02), 0), (V3::new(0.0, 0.0, -1e-6), 2)]
        {
            let q = des.q + offset;
            let v = d.eval(&q, &des.dq, t);
            let s = 50.0 * offset;
            assert_eq!(v.norm(), 10.0);
            assert_eq!(v[axis], 10.0 * s[axis].signum(), "{offset:?}");
        }
        assert_eq!(d.eval(&des.q, &des.dq, t), V3::zeros(), "on the trajectory there is no side to push");
    }

    proptest! {
        /// `aligned` maximises `s_Δᵀ d` over the ball: no `‖d‖ ≤ D` (any random one,
        /// `worst-case`, `axis`) pushes the boundary layer harder.
        #[test]
        fn aligned_is_the_maximiser_of_the_push_on_the_layer(
            offset in prop::array::uniform3(-0.05f64..0.05),
            other in prop::array::uniform3(-1.0f64..1.0),
            phi in prop_oneof![Just(0.0), 0.0f64..1.0],
            t in 0.0f64..10.0,
        ) {
            let bound = 10.0;
            let des = Trajectory::Paper.at(t);
            let q = des.q + V3::from(offset);
            let s = 50.0 * V3::from(offset);
            let s_delta = boundary_layer(&s, phi);
            let aligned = make(Profile::Aligned, bound, 0).against_layer(phi).eval(&q, &des.dq, t);
            prop_assert!(aligned.norm() <= bound);
            let best = aligned.dot(&s_delta);
            prop_assert!((best - bound * s_delta.norm()).abs() <= 1e-9 * (1.0 + best.abs()));
            let rivals = [
                clamp_to_ball(V3::from(other) * bound, bound),
                make(Profile::WorstCase, bound, 0).eval(&q, &des.dq, t),
                make(Profile::Axis, bound, 0).eval(&q, &des.dq, t),
            ];
            for d in rivals {
                prop_assert!(d.dot(&s_delta) <= best + 1e-9 * (1.0 + best.abs()), "{d:?} beats {aligned:?}");
            }
        }
    }

    /// Inside the layer `aligned` pushes along `s`; on the trajectory it has no side.
    #[test]
    fn aligned_inside_the_layer_pushes_along_s() {
        let d = make(Profile::Aligned, 10.0, 0).against_layer(1.0);
        let t = 0.3;
        let des = Trajectory::Paper.at(t);
        let offset = V3::new(0.001, -0.002, 0.0005);
        let v = d.eval(&(des.q + offset), &des.dq, t);
        assert!((v - offset.normalize() * 10.0).norm() < 1e-12, "{v}");
        assert_eq!(d.eval(&des.q, &des.dq, t), V3::zeros());
    }

    #[test]
    fn random_profile_is_reproducible_and_seeded() {
        let (a, b, c) = (make(Profile::Random, 1.0, 7), make(Profile::Random, 1.0, 7), make(Profile::Random, 1.0, 8));
        let z = V3::zeros();
        let mut differs = false;
        for i in 0..200 {
            let t = i as f64 * 1e-3;
            assert_eq!(a.eval(&z, &z, t), b.eval(&z, &z, t));
            differs |= a.eval(&z, &z, t) != c.eval(&z, &z, t);
        }
        assert!(differs);
    }

    #[test]
    fn belt_force_is_zero_for_a_rigid_translation_and_conserves_momentum() {
        let d = make(Profile::Belt, 1e9, 0);
        let z = V3::zeros();
        assert_eq!(d.eval(&V3::new(0.3, 0.0, 0.3), &z, 0.0).norm(), 0.0);
        let v = d.eval(&V3::new(0.05, 0.01, -0.02), &z, 0.0);
        // Internal forces: what acts on the body acts back on the actuator.
        assert!((v[0] + v[2]).abs() < 1e-12 * v[0].abs().max(1.0));
        assert!(v.norm() > 0.0);
    }
}
