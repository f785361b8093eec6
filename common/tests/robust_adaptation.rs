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

/// σ-modification with the excitation preset's large Γ is unstable as the law
/// integrates it (explicit Euler: the leak multiplies `â_i − a0_i` by `1 − Γ_i σ T` each
/// tick, and Γ_8 σ T ≈ 400 at σ = 0.1, far beyond 2). Such a run is an outcome of its
/// own: it diverges, within a few ticks (each multiplies the error by about 400, and
/// the bound is 1e3 times the largest initial estimate), on an estimate, instead of
/// running on with estimates of 1e9 and a plant in its safe state.
#[test]
fn an_unstable_leak_is_caught_as_a_divergence_of_the_estimates() {
    let exp = ExperimentArgs {
        controller: Some(LawKind::MultiInput),
        trajectory: Some(Trajectory::Exciting),
        gains: Some(GainPreset::Excitation),
        leakage: Some(Leakage::Sigma),
        sigma: Some(0.1),
        duration: Some(30.0),
        ..Default::default()
    }
    .resolve()
    .unwrap();
    let mut rows = 0u64;
    let outcome = common::sim::run(&exp, |_| rows += 1);
    let (k, d) = outcome.diverged.expect("σ = 0.1 with the preset's Γ diverges");
    assert!(d.what.starts_with("ahat"), "an estimate diverges first: {d}");
    assert!(k < 10, "within a few ticks: tick {k}, {d}");
    assert_eq!(rows, k, "the rows end before the divergence");
    // Without the leak the same run stays bounded for its 30 s.
    let plain = ExperimentArgs { leakage: Some(Leakage::None), ..exp.to_args() }.resolve().unwrap();
    assert_eq!(common::sim::run(&plain, |_| {}).diverged, None);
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
