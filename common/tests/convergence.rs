//! Parameter convergence (not in the paper) and the baselines the adaptive laws are
//! compared with. On a persistently exciting trajectory the estimates of IV.A converge
//! to the truth with gains matched to the excitation (`--gains excitation`); with the
//! paper's gains they do not get there in the same time, so the test can tell.

use common::config::{Experiment, ExperimentArgs};
use common::control::multi_input::{GainPreset, Gains, EXCITATION_GAMMA0, EXCITATION_KD_PER_MASS, EXCITATION_WINDOW};
use common::control::LawKind;
use common::model::regressor;
use common::trajectory::Trajectory;

fn exciting(gains: GainPreset, controller: LawKind, seconds: f64) -> Experiment {
    exciting_at(gains, controller, seconds, 1000.0)
}

fn exciting_at(gains: GainPreset, controller: LawKind, seconds: f64, rate: f64) -> Experiment {
    ExperimentArgs {
        controller: Some(controller),
        trajectory: Some(Trajectory::Exciting),
        gains: Some(gains),
        duration: Some(seconds),
        rate: Some(rate),
        ..Default::default()
    }
    .resolve()
    .unwrap()
}

/// Largest `|â_i / a_i − 1|` at the end of the run, and the largest over its last third.
fn worst_ratio_error(exp: &Experiment) -> (f64, f64) {
    let truth = exp.params().a;
    let worst = |e: &[f64]| e.iter().zip(truth).map(|(e, a)| (e / a - 1.0).abs()).fold(0.0, f64::max);
    let (mut last, mut tail) = (0.0, 0.0f64);
    let from = 2.0 * exp.duration / 3.0;
    common::sim::run(exp, |r| {
        last = worst(&r.estimates[..10]);
        if r.t >= from {
            tail = tail.max(last);
        }
    });
    (last, tail)
}

/// At 1 kHz the estimates reach a neighbourhood of the truth set by the sampling (they
/// hover at 1–5 % from 15 s on, docs/convergence.svg); at 4 kHz the neighbourhood is
/// several times smaller. The paper's gains stay hundreds of percent off.
#[test]
fn with_the_excitation_gains_every_estimate_is_within_2_percent_after_30_s() {
    let (tuned, tail) = worst_ratio_error(&exciting(GainPreset::Excitation, LawKind::MultiInput, 30.0));
    assert!(tuned < 0.02, "excitation gains: worst |â/a − 1| = {tuned} at 30 s");
    assert!(tail < 0.06, "excitation gains: up to {tail} over the last 10 s (measured 4.9 %)");
    let (fine_end, _) = worst_ratio_error(&exciting_at(GainPreset::Excitation, LawKind::MultiInput, 30.0, 4000.0));
    assert!(fine_end < tuned / 2.0, "the neighbourhood shrinks with T: {tuned} at 1 kHz, {fine_end} at 4 kHz");
    let (paper, _) = worst_ratio_error(&exciting(GainPreset::Paper, LawKind::MultiInput, 30.0));
    assert!(paper > 0.02, "the paper's gains get there too ({paper}): the test could not fail");
}

/// The preset is its formula: `Γ_i G_ii = γ₀` for the trajectory's own excitation (the
/// mean of `YᵀY` over the window, computed here apart), `K_d = κ H`.
#[test]
fn the_excitation_preset_is_its_formula() {
    let exp = exciting(GainPreset::Excitation, LawKind::Robust, 1.0);
    let (window, n) = EXCITATION_WINDOW;
    let mut g = [0.0f64; 10];
    for j in 0..n {
        let d = Trajectory::Exciting.at(window * j as f64 / n as f64);
        let y = regressor(&d.q, &d.dq, &d.ddq);
        for (i, gi) in g.iter_mut().enumerate() {
            *gi += (0..3).map(|r| y[(r, i)] * y[(r, i)]).sum::<f64>() / n as f64;
        }
    }
    for (i, (gi, gamma)) in g.iter().zip(&exp.gamma).enumerate() {
        assert!(*gi > 0.0, "exciting excites a{}", i + 1);
        let rate = gamma * gi;
        assert!((rate / EXCITATION_GAMMA0 - 1.0).abs() < 1e-9, "a{}: Γ G = {rate}", i + 1);
    }
    let a = exp.params().a;
    let h = [a[8], a[0], a[9]];
    assert_eq!(exp.kd, h.map(|m| EXCITATION_KD_PER_MASS * m));
    assert_eq!(exp.lambda, Gains::PAPER.lambda);
    // Flags override the preset's entries.
    let exp = ExperimentArgs { gains: Some(GainPreset::Excitation), kd: Some(vec![7.0]), ..Default::default() }
        .resolve()
        .unwrap();
    assert_eq!(exp.kd, [7.0; 3]);
}

/// Computed torque with the true model tracks better than with a mis-set one, and PD
/// (no model) worst of the three on the paper's run; the adaptive law beats computed
/// torque with the same mis-set model once it has adapted.
#[test]
fn the_baselines_order_as_their_models_do() {
    let rms = |controller: LawKind, initial: Option<f64>| {
        let exp = ExperimentArgs {
            controller: Some(controller),
            initial_estimate: initial.map(common::config::EstimateSpec::Fraction),
            duration: Some(20.0),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        let mut m = common::metrics::Metrics::new(&exp);
        common::sim::run(&exp, |r| m.add(r));
        let s = m.summary();
        s.rms_error.iter().map(|e| e * e).sum::<f64>().sqrt()
    };
    let (pd, ct_half, ct_true, adaptive_half) = (
        rms(LawKind::Pd, None),
        rms(LawKind::ComputedTorque, Some(0.5)),
        rms(LawKind::ComputedTorque, Some(1.0)),
        rms(LawKind::MultiInput, Some(0.5)),
    );
    assert!(ct_true < ct_half && ct_half < pd, "PD {pd}, CT(0.5 a) {ct_half}, CT(a) {ct_true}");
    assert!(adaptive_half < ct_half, "IV.A from 0.5 a {adaptive_half} against CT(0.5 a) {ct_half}");
}
