//! Structure of the CMM model (eqs 2–6, 9, 20) asserted from physics and theory.

use common::model::{companion_signals, regressor, Params, Physical, N_PARAMS, V3};
use common::nalgebra::{Matrix3, SVector, Vector6};
use proptest::prelude::*;

fn nominal() -> Params {
    Physical::default().params()
}

/// The ten parameters of eq (2) for Table I, derived by hand as exact fractions:
/// the beam (M = 200 kg, L = 1.5 m, belts at its ends A and B) and the point mass
/// (m = 100 kg at l_a = 0.4 m from A) have their centre of mass at
/// x_cm = (200·0.75 + 100·0.4)/300 = 19/30 m from A, so l1 = 19/30, l2 = 1.5 − 19/30 = 13/15;
/// I_CM = M L²/12 + M (0.75 − 19/30)² + m (0.4 − 19/30)² = 37.5 + 200·(7/60)² + 100·(7/30)²
/// = 137/3 kg·m². With c1 = 50, c2 = 45, c = 50, k1 = 2000, k2 = 1500, m_a = 50:
/// a1 = I_CM = 137/3, a2 = c1 + c2 = 95, a3 = c1 l1 − c2 l2 = 95/3 − 39 = −22/3,
/// a4 = c1 l1² + c2 l2² = 361/18 + 169/5 = 4847/90, a5 = c1 + c2 + c = 145,
/// a6 = k1 + k2 = 3500, a7 = k1 l1 − k2 l2 = 3800/3 − 1300 = −100/3,
/// a8 = k1 l1² + k2 l2² = 7220/9 + 3380/3 = 17360/9, a9 = M + m = 300, a10 = m_a = 50.
#[test]
fn the_parameters_of_table_i_are_the_hand_derived_ones() {
    let want = [137.0 / 3.0, 95.0, -22.0 / 3.0, 4847.0 / 90.0, 145.0, 3500.0, -100.0 / 3.0, 17360.0 / 9.0, 300.0, 50.0];
    let a = nominal().a;
    for i in 0..N_PARAMS {
        assert!((a[i] - want[i]).abs() <= 1e-12 * want[i].abs(), "a{} = {} ≠ {}", i + 1, a[i], want[i]);
    }
    let g = Physical::default().geometry();
    assert!((g.l1 - 19.0 / 30.0).abs() < 1e-15 && (g.l2 - 13.0 / 15.0).abs() < 1e-15);
    // Eq (20)'s high-frequency gain: F reaches x''' only through the actuator mass and
    // the belts' damping, h = (M + m) m_a / (c1 + c2) = 300 · 50 / 95 = 3000/19.
    let h = nominal().companion().h;
    assert!((h - 3000.0 / 19.0).abs() <= 1e-12 * h, "h = {h}");
    // The numerator of F → x from the fractions above (its formula is derived in
    // `Params::f_to_x_numerator`; its zeros are checked against the state space below):
    // n3 = a2 a1 = 13015/3, n0 = a6 a8 − a7² = 3500 · 17360/9 − (100/3)² = (60760000 − 10000)/9.
    let n = nominal().f_to_x_numerator();
    for (got, want) in [(n[0], 13015.0 / 3.0), (n[3], (60_760_000.0 - 10_000.0) / 9.0)] {
        assert!((got - want).abs() <= 1e-12 * want.abs(), "{got} ≠ {want}");
    }
}

#[test]
fn matrices_are_symmetric() {
    let p = nominal();
    for m in [p.mass(), p.damping(), p.stiffness()] {
        assert_eq!(m, m.transpose());
    }
}

#[test]
fn rigid_translation_stretches_no_belt() {
    let k = nominal().stiffness();
    assert_eq!(k * V3::new(1.0, 0.0, 1.0), V3::zeros());
}

#[test]
fn damping_is_positive_definite_and_stiffness_semidefinite_of_rank_two() {
    let p = nominal();
    let c = p.damping().symmetric_eigen().eigenvalues;
    assert!(c.iter().all(|&l| l > 0.0), "C eigenvalues {c}");
    let mut k: Vec<f64> = p.stiffness().symmetric_eigen().eigenvalues.iter().cloned().collect();
    k.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let scale = k[2];
    assert!(k[0].abs() < 1e-12 * scale, "smallest K eigenvalue {} is not zero", k[0]);
    assert!(k[1] > 1e-6 * scale && k[2] > 0.0, "K eigenvalues {k:?}");
    assert_eq!(p.stiffness().rank(1e-9 * scale), 2);
}

/// The open loop has exactly one pole at the origin (the free rigid translation) and
/// all others in the open left half plane: only marginally stable.
#[test]
fn open_loop_is_marginally_stable_with_one_pole_at_zero() {
    let (a, _) = nominal().state_space();
    let poles = a.complex_eigenvalues();
    let at_zero = poles.iter().filter(|z| z.norm() < 1e-9).count();
    assert_eq!(at_zero, 1, "poles {poles}");
    assert!(poles.iter().filter(|z| z.norm() >= 1e-9).all(|z| z.re < 0.0), "poles {poles}");
}

fn params_strategy() -> impl Strategy<Value = [f64; N_PARAMS]> {
    prop::array::uniform10(-100.0f64..100.0)
}

proptest! {
    /// `Y a = H q''_r + C q' + K q` for the true and for arbitrary parameter vectors.
    #[test]
    fn regressor_is_linear_in_the_parameters(
        q in prop::array::uniform3(-1.0f64..1.0),
        dq in prop::array::uniform3(-5.0f64..5.0),
        ddq_r in prop::array::uniform3(-50.0f64..50.0),
        a in params_strategy(),
    ) {
        let (q, dq, ddq_r) = (V3::from(q), V3::from(dq), V3::from(ddq_r));
        let y = regressor(&q, &dq, &ddq_r);
        for p in [nominal(), Params::new(a)] {
            let lhs = y * SVector::<f64, N_PARAMS>::from_column_slice(&p.a);
            let rhs = p.mass() * ddq_r + p.damping() * dq + p.stiffness() * q;
            prop_assert!((lhs - rhs).norm() <= 1e-10 * (1.0 + rhs.norm()), "{lhs} vs {rhs}");
        }
    }

    /// The companion form (20) reproduces x''' of the state space, for any state, any
    /// actuator force, and plants with other parameters than the nominal ones.
    #[test]
    fn companion_form_reproduces_the_third_derivative(
        x in prop::array::uniform6(-1.0f64..1.0),
        u in -1e4f64..1e4,
        scale in prop::array::uniform10(0.5f64..2.0),
    ) {
        for p in [nominal(), Params::new(std::array::from_fn(|i| nominal().a[i] * scale[i]))] {
            let (a, b) = p.state_space();
            let state = Vector6::from_column_slice(&x);
            let force = V3::new(0.0, 0.0, u);
            let dx = a * state + b * force;
            // x''' is the derivative of x'' = row 3 of dx along the flow (u held).
            let dddx = (a.row(3) * dx)[0];
            let c = p.companion();
            let q = V3::new(x[0], x[1], x[2]);
            let dq = V3::new(x[3], x[4], x[5]);
            let f = companion_signals(&q, &dq);
            let sum: f64 = c.alpha.iter().zip(f.iter()).map(|(a, f)| a * f).sum();
            let lhs = c.h * dddx + sum;
            prop_assert!((lhs - u).abs() <= 1e-8 * (1.0 + u.abs() + sum.abs()), "{lhs} vs {u}");
        }
    }
}

/// α1 + α2 = c: in a common translation of body and actuator only the actuator's own
/// damper acts.
#[test]
fn companion_velocity_terms_sum_to_the_actuator_damping() {
    let phys = Physical::default();
    let c = phys.params().companion();
    assert!((c.alpha[0] + c.alpha[1] - phys.c).abs() < 1e-9);
    assert!((c.h - (phys.big_m + phys.m) * phys.m_a / (phys.c1 + phys.c2)).abs() < 1e-12);
}

/// F → x has relative degree 3: the first two Markov parameters vanish, the third not.
#[test]
fn force_to_position_has_relative_degree_three() {
    let (a, b) = nominal().state_space();
    let b3 = b.column(2).into_owned();
    let markov = |n: u32| (a.pow(n) * b3)[0];
    assert_eq!(markov(0), 0.0);
    assert_eq!(markov(1), 0.0);
    let m2 = markov(2);
    assert!(m2 > 0.0);
    // And it is 1/h, the high-frequency gain of the companion form.
    assert!((m2 - 1.0 / nominal().companion().h).abs() < 1e-12 * m2);
}

/// The numerator used for the zeros is the transfer function of the state space.
#[test]
fn numerator_matches_the_state_space_transfer_function() {
    let p = nominal();
    let (a, b) = p.state_space();
    let n = p.f_to_x_numerator();
    for s in [0.3, 1.0, 2.7, 11.0, 40.0] {
        let resolvent = (common::nalgebra::SMatrix::<f64, 6, 6>::identity() * s - a).try_inverse().unwrap();
        let g = (resolvent * b.column(2))[0];
        let pm: Matrix3<f64> = p.mass() * s * s + p.damping() * s + p.stiffness();
        let num = ((n[0] * s + n[1]) * s + n[2]) * s + n[3];
        let g2 = num / pm.determinant();
        assert!((g - g2).abs() < 1e-9 * g.abs(), "s={s}: {g} vs {g2}");
    }
}

#[test]
fn force_to_position_is_minimum_phase() {
    let zeros = nominal().f_to_x_zeros();
    // Each is a root of the numerator, to rounding of its terms.
    let n = nominal().f_to_x_numerator();
    for z in zeros {
        let value = ((z * n[0] + n[1]) * z + n[2]) * z + n[3];
        let scale = n[0].abs() * z.norm().powi(3) + n[1].abs() * z.norm_sqr() + n[2].abs() * z.norm() + n[3].abs();
        assert!(value.norm() < 1e-9 * scale, "{z} is not a zero of {n:?}: {value}");
    }
    assert!(zeros.iter().all(|z| z.re < 0.0), "zeros {zeros:?}");
    // A complex pair sits almost on the rotational pole pair (docs/MODEL-NOTES.md): lightly
    // damped, so the internal dynamics ring but stay bounded.
    assert_eq!(zeros.iter().filter(|z| z.im.abs() > 1e-9).count(), 2);
}
