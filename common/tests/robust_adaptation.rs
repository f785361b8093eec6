//! Leakage (σ- and e-modification, not in the paper) against IV.A's parameter drift
//! under a bounded disturbance, and what it costs: the estimates are pulled toward the
//! prior `a₀`, so with σ > 0 they no longer converge to `a` exactly.

use common::config::{EstimateSpec, Experiment, ExperimentArgs, Start};
use common::control::multi_input::{GainPreset, Leakage};
use common::control::LawKind;
use common::disturbance::Profile;
use common::trajectory::Trajectory;

/// RMS over the ten parameters of `â_i / a_i − 1` at the end of the run.
fn estimate_error(exp: &Experiment) -> f64 {
    let a = exp.params().a;
    let mut last = [0.0; 10];
    common::sim::run(exp, |r| last.copy_from_slice(&r.estimates[..10]));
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

/// Measured: IV.A drifts to about 1.1 % RMS, σ = 0.1 holds it near 0.2 %, IV.B's dead
/// zone near 0.1 %.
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

/// The price: σ-modification biases the estimates toward `a₀`, so from `a₀ = 0.5 a` on the
/// exciting trajectory they converge less far than without it (e-modification's leak
/// vanishes with the error: unit test in `multi_input`).
#[test]
fn sigma_modification_biases_the_estimates_toward_the_prior() {
    let converge = |leakage: Leakage| {
        estimate_error(
            &ExperimentArgs {
                controller: Some(LawKind::MultiInput),
                trajectory: Some(Trajectory::Exciting),
                gains: Some(GainPreset::Excitation),
                leakage: Some(leakage),
                sigma: Some(0.1),
                duration: Some(30.0),
                ..Default::default()
            }
            .resolve()
            .unwrap(),
        )
    };
    let (none, sigma) = (converge(Leakage::None), converge(Leakage::Sigma));
    assert!(sigma > 2.0 * none, "σ-modification should leave a bias: {sigma} against {none}");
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
