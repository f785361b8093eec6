//! Each law is the paper's, term by term, not merely a law that tracks. Convergence tests
//! pass for a law with `2.2 λ` in place of `2 λ`; these do not. Every expected value is
//! computed here from the paper's formulas and the matrix form (H, C, K built from the
//! parameters), never from the code under test.
//!
//! - The sliding surfaces vanish exactly on the error the paper designs them to select:
//!   `q̃ = c e^{−λt}` for IV.A/IV.B (`s = q̃' + λ q̃`, eq 10), `e = (c0 + c1 t) e^{−λt}` for
//!   IV.C (`s = e'' + 2λe' + λ²e`, a double root, eq 21).
//! - The references are consistent with them: `s' = q'' − q''_r` (IV.A), `s' = x''' − x_r'''`
//!   (IV.C), checked by central differences along a smooth motion that is not the desired one.
//! - The force and the update are the formulas: `τ = H(â) q''_r + C(â) q' + K(â) q − K_d s`
//!   and `â_{k+1} − â_k = −T Γ Yᵀ e` (e = s or s_Δ), with `Yᵀ e` from the matrix form's
//!   linearity in `a`; IV.C's `u = ĥ x_r''' + Σ α̂_i f_i − k s` and eq (26).

use common::control::multi_input::{sliding_surface, Gains, MultiInput};
use common::control::robust::Robust;
use common::control::single_input::{self, SingleGains, SingleInput};
use common::control::{ControlLaw, ControlOutput, Measurement, MAX_ESTIMATES};
use common::model::{Params, Physical, N_PARAMS, V3};
use common::trajectory::Trajectory;

/// A smooth motion that is not the desired one: `q(t)` and its first three derivatives.
fn motion(t: f64) -> [V3; 4] {
    let w = V3::new(1.3, 2.9, 0.7);
    let amp = V3::new(0.4, 0.05, -0.3);
    let phase = V3::new(0.2, 1.1, -0.5);
    let mut out = [V3::zeros(); 4];
    for i in 0..3 {
        let (s, c) = (w[i] * t + phase[i]).sin_cos();
        out[0][i] = amp[i] * s + 0.1 * t;
        out[1][i] = amp[i] * w[i] * c + 0.1;
        out[2][i] = -amp[i] * w[i] * w[i] * s;
        out[3][i] = -amp[i] * w[i] * w[i] * w[i] * c;
    }
    out
}

fn measurement(m: &[V3; 4]) -> Measurement {
    Measurement { q: m[0], dq: m[1], ddq: m[2] }
}

/// `H(a) q''_r + C(a) q' + K(a) q`, the matrix form of eqs (3)–(6).
fn matrix_form(a: &[f64; N_PARAMS], q: &V3, dq: &V3, ddq_r: &V3) -> V3 {
    let p = Params { a: *a };
    p.mass() * ddq_r + p.damping() * dq + p.stiffness() * q
}

/// `Yᵀ e` through the matrix form: column i of Y is the matrix form with `a = e_i`.
fn regressor_transpose_times(e: &V3, q: &V3, dq: &V3, ddq_r: &V3) -> [f64; N_PARAMS] {
    std::array::from_fn(|i| {
        let mut unit = [0.0; N_PARAMS];
        unit[i] = 1.0;
        matrix_form(&unit, q, dq, ddq_r).dot(e)
    })
}

const LAMBDA: f64 = 50.0;

#[test]
fn iv_a_surface_vanishes_exactly_on_the_first_order_error() {
    let c = V3::new(0.3, -0.02, 0.5);
    for k in 0..50 {
        let t = 0.001 * k as f64;
        let d = Trajectory::Paper.at(t);
        let decay = (-LAMBDA * t).exp();
        let x = Measurement { q: d.q + c * decay, dq: d.dq - LAMBDA * c * decay, ddq: d.ddq };
        let (s, _) = sliding_surface(&x, &d.q, &d.dq, &d.ddq, LAMBDA);
        assert!(s.norm() <= 1e-13 * LAMBDA * c.norm(), "t = {t}: s = {s}");
    }
}

#[test]
fn iv_a_reference_acceleration_is_the_surface_derivative() {
    let h = 1e-5;
    let surface = |t: f64| {
        let d = Trajectory::Paper.at(t);
        sliding_surface(&measurement(&motion(t)), &d.q, &d.dq, &d.ddq, LAMBDA)
    };
    for k in 0..20 {
        let t = 0.37 * k as f64;
        let ds = (surface(t + h).0 - surface(t - h).0) / (2.0 * h);
        let (_, ddq_r) = surface(t);
        let want = motion(t)[2] - ddq_r;
        assert!((ds - want).norm() <= 1e-5 * (1.0 + want.norm()), "t = {t}: s' = {ds}, q'' − q''_r = {want}");
    }
}

/// IV.A and IV.B (outside and inside the layer): the force and one tick's update.
#[test]
fn iv_a_and_iv_b_force_and_update_are_the_formulas() {
    let gains = Gains {
        lambda: LAMBDA,
        kd: V3::new(30.0, 7.0, 11.0),
        gamma: [0.5, 2.0, 3.0, 0.7, 1.1, 0.01, 4.0, 0.2, 0.9, 1.3],
    };
    let a_hat: [f64; N_PARAMS] = std::array::from_fn(|i| 10.0 + 3.0 * i as f64 - if i == 2 { 20.0 } else { 0.0 });
    let dt = 1e-3;
    for (k, phi) in [0.0, 0.05, 1e3].into_iter().enumerate() {
        let t = 0.9 + k as f64;
        let m = motion(t);
        let x = measurement(&m);
        let d = Trajectory::Paper.at(t);
        let e = m[0] - d.q;
        let de = m[1] - d.dq;
        let s = de + LAMBDA * e;
        let ddq_r = d.ddq - LAMBDA * de;
        let tau = matrix_form(&a_hat, &m[0], &m[1], &ddq_r) - gains.kd.component_mul(&s);
        let s_delta = s.map(|si| si - phi * (si / phi).clamp(-1.0, 1.0));
        let s_delta = if phi == 0.0 { s } else { s_delta };
        let yte = regressor_transpose_times(&s_delta, &m[0], &m[1], &ddq_r);
        let mut law: Box<dyn ControlLaw> = if phi == 0.0 {
            Box::new(MultiInput::new(gains, Trajectory::Paper, a_hat))
        } else {
            Box::new(Robust::new(gains, Trajectory::Paper, phi, a_hat))
        };
        let out = law.step(t, &x, dt);
        assert!((out.s - s).norm() <= 1e-12 * s.norm(), "φ = {phi}: s");
        assert!((out.tau - tau).norm() <= 1e-10 * tau.norm(), "φ = {phi}: τ = {} against {tau}", out.tau);
        let after = law.estimates();
        for i in 0..N_PARAMS {
            let want = -dt * gains.gamma[i] * yte[i];
            let got = after[i] - a_hat[i];
            assert!(
                (got - want).abs() <= 1e-9 * (want.abs() + 1e-9 * a_hat[i].abs()),
                "φ = {phi} a{}: Δâ {got} against {want}",
                i + 1
            );
        }
        if phi > s.amax() {
            assert_eq!(after[..N_PARAMS], a_hat[..], "inside the layer nothing moves");
        }
    }
}

const LAMBDA_C: f64 = 20.0;

#[test]
fn iv_c_surface_vanishes_exactly_on_the_double_root_error() {
    let (c0, c1) = (0.3, -2.0);
    for k in 0..50 {
        let t = 0.002 * k as f64;
        let d = Trajectory::SinSquared.at(t);
        let x_d = [d.q[0], d.dq[0], d.ddq[0], d.dddq[0]];
        let decay = (-LAMBDA_C * t).exp();
        let e = (c0 + c1 * t) * decay;
        let de = (c1 - LAMBDA_C * (c0 + c1 * t)) * decay;
        let dde = (-2.0 * LAMBDA_C * c1 + LAMBDA_C * LAMBDA_C * (c0 + c1 * t)) * decay;
        let mut x = measurement(&motion(t));
        x.q[0] = x_d[0] + e;
        x.dq[0] = x_d[1] + de;
        x.ddq[0] = x_d[2] + dde;
        let (s, _) = single_input::sliding_surface(&x, x_d, LAMBDA_C);
        assert!(s.abs() <= 1e-12 * LAMBDA_C * LAMBDA_C, "t = {t}: s = {s}");
    }
}

#[test]
fn iv_c_third_derivative_reference_is_the_surface_derivative() {
    let h = 1e-5;
    let surface = |t: f64| {
        let d = Trajectory::SinSquared.at(t);
        single_input::sliding_surface(&measurement(&motion(t)), [d.q[0], d.dq[0], d.ddq[0], d.dddq[0]], LAMBDA_C)
    };
    for k in 0..20 {
        let t = 0.41 * k as f64;
        let ds = (surface(t + h).0 - surface(t - h).0) / (2.0 * h);
        let want = motion(t)[3][0] - surface(t).1;
        assert!((ds - want).abs() <= 1e-5 * (1.0 + want.abs()), "t = {t}: s' = {ds}, x''' − x_r''' = {want}");
    }
}

/// IV.C: `u = ĥ x_r''' + Σ α̂_i f_i − k s` with `f = [x', x3', θ', θ, x − x3]` and
/// eq (26), `ĥ' = −γ sgn(h) s x_r'''`, `α̂_i' = −γ sgn(h) s f_i`.
#[test]
fn iv_c_force_and_update_are_the_formulas() {
    let gains = SingleGains { lambda: LAMBDA_C, k: 700.0, gamma: 3.0 };
    let est0 = [2.0, -5.0, 7.0, 0.3, 11.0, -13.0];
    let dt = 1e-3;
    for k in 0..5 {
        let t = 0.6 + 0.8 * k as f64;
        let m = motion(t);
        let d = Trajectory::SinSquared.at(t);
        let (e, de, dde) = (m[0][0] - d.q[0], m[1][0] - d.dq[0], m[2][0] - d.ddq[0]);
        let s = dde + 2.0 * LAMBDA_C * de + LAMBDA_C * LAMBDA_C * e;
        let dddx_r = d.dddq[0] - 2.0 * LAMBDA_C * dde - LAMBDA_C * LAMBDA_C * de;
        let f = [m[1][0], m[1][2], m[1][1], m[0][1], m[0][0] - m[0][2]];
        let u = est0[0] * dddx_r + (0..5).map(|i| est0[i + 1] * f[i]).sum::<f64>() - gains.k * s;
        let mut law = SingleInput::new(gains, Trajectory::SinSquared, est0);
        let out = law.step(t, &measurement(&m), dt);
        assert!((out.s[0] - s).abs() <= 1e-9 * s.abs(), "s {} against {s}", out.s[0]);
        assert!((out.tau[2] - u).abs() <= 1e-9 * u.abs(), "u {} against {u}", out.tau[2]);
        assert_eq!((out.tau[0], out.tau[1]), (0.0, 0.0), "IV.C acts through F alone");
        let after: [f64; MAX_ESTIMATES] = law.estimates();
        let regressors = [dddx_r, f[0], f[1], f[2], f[3], f[4]];
        for (i, r) in regressors.iter().enumerate() {
            let want = -dt * gains.gamma * s * r;
            let got = after[i] - est0[i];
            assert!((got - want).abs() <= 1e-9 * want.abs() + 1e-15, "estimate {i}: {got} against {want}");
        }
    }
}

/// IV.C's Lyapunov function is eq (27), `V = ½|h| s² + ½γ⁻¹(h̃² + Σ α̃_i²)`, with `h` and
/// `α` the companion form's (20) of the true parameters.
#[test]
fn iv_c_lyapunov_is_eq_27() {
    let gains = SingleGains { lambda: LAMBDA_C, k: 700.0, gamma: 3.0 };
    let truth = Physical::default().params();
    let c = truth.companion();
    let law = SingleInput::new(gains, Trajectory::SinSquared, [0.0; 6]);
    let tilde = [0.5, -1.0, 2.0, 0.25, -3.0, 4.0];
    let mut estimates = [0.0; MAX_ESTIMATES];
    estimates[0] = c.h + tilde[0];
    for i in 0..5 {
        estimates[i + 1] = c.alpha[i] + tilde[i + 1];
    }
    for s in [0.0, 0.7, -2.5] {
        let out = ControlOutput { tau: V3::zeros(), s: V3::new(s, 0.0, 0.0), estimates };
        let want = 0.5 * c.h.abs() * s * s + 0.5 * tilde.iter().map(|x| x * x).sum::<f64>() / gains.gamma;
        let got = law.lyapunov(&truth, &out);
        assert!((got - want).abs() <= 1e-9 * want, "s = {s}: {got} against {want}");
    }
}
