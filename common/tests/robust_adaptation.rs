//! Leakage (σ- and e-modification, not in the paper) against IV.A's parameter drift
//! under a bounded disturbance, and what it costs: the estimates are pulled toward the
//! prior `a₀`, so with σ > 0 they no longer converge to `a` exactly.

mod support;

use common::config::{EstimateSpec, Experiment, ExperimentArgs, Start};
use common::control::multi_input::{GainPreset, Leakage};
use common::control::LawKind;
use common::disturbance::Profile;
use common::trajectory::Trajectory;

/// RMS over the ten parameters of `â_i / a_i − 1` at the end of the run.
fn estimate_error(exp: &Experiment) -> f64 {
    let a = exp.params().a;
    let mut last = [0.0; 10];
    let outcome = common::sim::run(exp, |r| last.copy_from_slice(&r.estimates[..10]));
    assert_eq!(outcome.diverged, None, "a run that diverged measures nothing here");
    (last.iter().zip(a).map(|(e, a)| (e / a - 1.0).powi(2)).sum::<f64>() / 10.0).sqrt()
}

/// Started on the trajectory with the true parameters, 100 s of a random `‖d‖ ≤ 10`:
/// nothing is left to learn, so any estimate error is drift.
fn drift(controller: LawKind, leakage: Leakage, sigma: f64) -> f64 {
    estimate_error(
        &ExperimentArgs {
            controller: Some(controller),
            disturbance: Some(10.0),
            profile: Some(Profile::Random),
            initial_estimate: Some(EstimateSpec::Fraction(1.0)),
            start: Some(Start::OnTrajectory),
            gains: Some(GainPreset::Excitation),
            leakage: Some(leakage),
            sigma: Some(sigma),
            duration: Some(100.0),
            ..Default::default()
        }
        .resolve()
        .unwrap(),
    )
}

/// Measured: IV.A drifts to 0.70 % RMS, σ = 0.1 holds it at 0.13 %, e-modification
/// (σ = 1) at 0.52 %, IV.B's dead zone at 0.13 %.
#[test]
fn leakage_and_the_dead_zone_hold_the_drift_of_iv_a() {
    let iv_a = drift(LawKind::MultiInput, Leakage::None, 0.0);
    let sigma = drift(LawKind::MultiInput, Leakage::Sigma, 0.1);
    let e_mod = drift(LawKind::MultiInput, Leakage::E, 1.0);
    let iv_b = drift(LawKind::Robust, Leakage::None, 0.0);
    assert!(iv_a > 0.005, "IV.A should drift here ({iv_a})");
    assert!(sigma < 0.5 * iv_a, "σ-modification {sigma} against IV.A {iv_a}");
    assert!(e_mod < iv_a, "e-modification {e_mod} against IV.A {iv_a}");
    assert!(iv_b < 0.5 * iv_a, "IV.B {iv_b} against IV.A {iv_a}");
    // A larger σ pulls harder.
    assert!(drift(LawKind::MultiInput, Leakage::Sigma, 0.01) > sigma);
}

/// σ-modification with the excitation preset's large Γ (Γ_8 σ T ≈ 180 at σ = 0.1), which
/// explicit Euler would blow up within a few ticks, stays bounded with the exact leak
/// step, and its bias is what the averaged law predicts: with `M = mean(Yᵀ K_d⁻¹ Y)`
/// along q_d (computed here apart), `M ã + σ (â − a₀) = 0` gives, per parameter,
/// `ã_i ≈ −σ (a_i − a0_i) / (M_ii + σ)`, whatever Γ is. Compared in units of each
/// parameter, the measured mean bias over 30–60 s is within 20 % of the prediction
/// (measured: 11 %; per parameter within 3 % except a9 9 % and a10, 56 %, the x3
/// axis whose bandwidth κ Ĥ₀ / H = 10/s is near the trajectory's 6.1 rad/s).
#[test]
fn sigma_modification_with_the_preset_is_bounded_and_biased_as_predicted() {
    let exp = ExperimentArgs {
        controller: Some(LawKind::MultiInput),
        trajectory: Some(Trajectory::Exciting),
        gains: Some(GainPreset::Excitation),
        leakage: Some(Leakage::Sigma),
        sigma: Some(0.1),
        duration: Some(60.0),
        ..Default::default()
    }
    .resolve()
    .unwrap();
    let sigma = exp.sigma;
    let (a, a0) = (exp.params().a, exp.initial_estimate.clone());
    let gamma_sigma_t = exp.gamma.iter().fold(0.0f64, |m, g| m.max(g * sigma * exp.period()));
    assert!(gamma_sigma_t > 2.0, "explicit Euler would be stable here ({gamma_sigma_t}): the test could not fail");
    let m = support::mean_gram_diagonal(Trajectory::Exciting, &exp.kd, 30.0, 30_000);
    let (mut bias, mut rows, mut largest) = ([0.0f64; 10], 0.0, 0.0f64);
    let outcome = common::sim::run(&exp, |r| {
        largest = largest.max(r.estimates[..10].iter().zip(a).map(|(e, a)| (e / a).abs()).fold(0.0, f64::max));
        if r.t >= 30.0 {
            for i in 0..10 {
                bias[i] += (r.estimates[i] - a[i]) / a[i];
            }
            rows += 1.0;
        }
    });
    assert_eq!(outcome.diverged, None, "σ = 0.1 with the preset stays bounded");
    assert!(largest < 5.0, "every estimate within 5× the truth (largest |â/a| = {largest})");
    let predicted: Vec<f64> = (0..10).map(|i| -sigma * (a[i] - a0[i]) / (m[i] + sigma) / a[i]).collect();
    let (mut off, mut size) = (0.0, 0.0);
    for i in 0..10 {
        off += (bias[i] / rows - predicted[i]).powi(2);
        size += predicted[i].powi(2);
    }
    let relative = (off / size).sqrt();
    assert!(relative < 0.2, "bias {:?} against {predicted:?}: {relative}", bias.map(|b| b / rows));
    // At σ = 0.1 most of the predicted bias is "stays at a₀", which frozen estimates
    // would match too. What the adaptation adds is the move from a₀ toward a, by the
    // fraction M_ii / (M_ii + σ) of a − a₀: every parameter predicted to move by more
    // than 1 % of it has moved toward a by at least a tenth of the prediction
    // (measured: 0.24 of it for a10, 0.67–0.88 for a2, a3, a5, a9).
    for i in 0..10 {
        let predicted_move = m[i] / (m[i] + sigma);
        if predicted_move > 0.01 {
            let moved = (bias[i] / rows * a[i] + a[i] - a0[i]) / (a[i] - a0[i]);
            assert!(moved > 0.1 * predicted_move, "a{}: moved {moved} of a − a₀, predicted {predicted_move}", i + 1);
        }
    }
}

#[test]
fn leakage_is_refused_where_nothing_adapts_and_sigma_is_checked() {
    for (controller, leakage) in [(LawKind::SingleInput, Leakage::Sigma), (LawKind::Pd, Leakage::E)] {
        let e = ExperimentArgs { controller: Some(controller), leakage: Some(leakage), ..Default::default() }
            .resolve()
            .unwrap_err();
        assert_eq!(e.field, "--leakage");
    }
    let e = ExperimentArgs { leakage: Some(Leakage::Sigma), sigma: Some(-1.0), ..Default::default() }
        .resolve()
        .unwrap_err();
    assert_eq!(e.field, "--sigma");
}
