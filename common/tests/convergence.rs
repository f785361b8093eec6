//! Parameter convergence (not in the paper) and the baselines the adaptive laws are
//! compared with. On a persistently exciting trajectory the estimates of IV.A converge
//! to a neighbourhood of the truth with gains derived from what the controller knows
//! (`--gains excitation`: the initial estimate and the desired trajectory); with the
//! paper's gains they do not get there in the same time, so the test can tell.

mod support;

use common::config::{EstimateSpec, Experiment, ExperimentArgs};
use common::control::multi_input::{GainPreset, Gains, EXCITATION_BANDWIDTH, EXCITATION_RATE, EXCITATION_WINDOW};
use common::control::LawKind;
use common::model::Physical;
use common::trajectory::Trajectory;

fn exciting(gains: GainPreset, seconds: f64, rate: f64, start: f64) -> Experiment {
    ExperimentArgs {
        controller: Some(LawKind::MultiInput),
        trajectory: Some(Trajectory::Exciting),
        gains: Some(gains),
        duration: Some(seconds),
        rate: Some(rate),
        initial_estimate: Some(EstimateSpec::Fraction(start)),
        ..Default::default()
    }
    .resolve()
    .unwrap()
}

/// Largest `|â_i / a_i − 1|` at the end of the run, and the largest over its second half.
fn worst_ratio_error(exp: &Experiment) -> (f64, f64) {
    let truth = exp.params().a;
    let worst = |e: &[f64]| e.iter().zip(truth).map(|(e, a)| (e / a - 1.0).abs()).fold(0.0, f64::max);
    let (mut last, mut tail) = (0.0, 0.0f64);
    let from = exp.duration / 2.0;
    let outcome = common::sim::run(exp, |r| {
        last = worst(&r.estimates[..10]);
        if r.t >= from {
            tail = tail.max(last);
        }
    });
    assert_eq!(outcome.diverged, None);
    (last, tail)
}

/// From a fifth, half or twice the truth, the estimates settle within 3 % of it over
/// the second half of a 60 s run at 1 kHz (measured: 2.2 % at most). The neighbourhood
/// is the sampled law's own: started at the truth the estimates leave it by as much,
/// and at 4 kHz it is several times smaller (first order in T). The paper's gains stay
/// tens of percent off.
#[test]
fn with_the_excitation_gains_every_estimate_settles_near_the_truth() {
    let mut at_1k = 0.0f64;
    for start in [0.2, 0.5, 2.0] {
        let (_, tail) = worst_ratio_error(&exciting(GainPreset::Excitation, 60.0, 1000.0, start));
        assert!(tail < 0.03, "from {start} a: worst |â/a − 1| over 30–60 s = {tail}");
        at_1k = at_1k.max(tail);
    }
    let (_, from_truth) = worst_ratio_error(&exciting(GainPreset::Excitation, 60.0, 1000.0, 1.0));
    assert!(from_truth > 0.002, "started at the truth the sampled law leaves it ({from_truth})");
    let (_, fine) = worst_ratio_error(&exciting(GainPreset::Excitation, 60.0, 4000.0, 0.5));
    assert!(fine < at_1k / 2.0, "the neighbourhood shrinks with T: {at_1k} at 1 kHz, {fine} at 4 kHz");
    let (paper, _) = worst_ratio_error(&exciting(GainPreset::Paper, 60.0, 1000.0, 0.5));
    assert!(paper > 0.1, "the paper's gains get there too ({paper}): the test could not fail");
}

/// The preset is its formula, computed here apart: `K_d = κ Ĥ₀` from the initial
/// estimate and `Γ_i M_ii = γ₀` with `M = mean(Yᵀ K_d⁻¹ Y)` along the desired trajectory.
#[test]
fn the_excitation_preset_is_its_formula() {
    let exp = exciting(GainPreset::Excitation, 1.0, 1000.0, 0.5);
    let prior = &exp.initial_estimate;
    let h0 = [prior[8], prior[0], prior[9]];
    assert_eq!(exp.kd, h0.map(|m| EXCITATION_BANDWIDTH * m));
    let (window, n) = EXCITATION_WINDOW;
    let m = support::mean_gram_diagonal(Trajectory::Exciting, &exp.kd, window, n);
    for (i, (mi, gamma)) in m.iter().zip(&exp.gamma).enumerate() {
        assert!(*mi > 0.0, "exciting excites a{}", i + 1);
        let rate = gamma * mi;
        assert!((rate / EXCITATION_RATE - 1.0).abs() < 1e-9, "a{}: Γ M = {rate}", i + 1);
    }
    assert_eq!(exp.lambda, Gains::PAPER.lambda);
    // Flags override the preset's entries.
    let exp = ExperimentArgs { gains: Some(GainPreset::Excitation), kd: Some(vec![7.0]), ..Default::default() }
        .resolve()
        .unwrap();
    assert_eq!(exp.kd, [7.0; 3]);
}

/// No preset reads the plant: two plants that differ only in the truth (every mass,
/// damping and stiffness changed) give the same gains from the same initial estimate,
/// and a different initial estimate gives different ones.
#[test]
fn the_presets_do_not_know_the_plant() {
    let other = Physical {
        big_m: 80.0,
        m: 12.0,
        m_a: 35.0,
        c: 900.0,
        c1: 450.0,
        c2: 700.0,
        k1: 9e4,
        k2: 7e4,
        ..Physical::default()
    };
    assert_ne!(other.params().a, Physical::default().params().a);
    let prior: Vec<f64> = (1..=10).map(|i| 10.0 * i as f64).collect();
    for gains in [GainPreset::Paper, GainPreset::Excitation] {
        for controller in [LawKind::MultiInput, LawKind::Robust] {
            let exp = |plant: Physical, prior: &[f64]| {
                ExperimentArgs {
                    controller: Some(controller),
                    trajectory: Some(Trajectory::Exciting),
                    gains: Some(gains),
                    disturbance: Some(10.0),
                    initial_estimate: Some(EstimateSpec::Explicit(prior.to_vec())),
                    plant: Some(plant),
                    ..Default::default()
                }
                .resolve()
                .unwrap()
            };
            let (a, b) = (exp(Physical::default(), &prior), exp(other, &prior));
            assert_eq!(
                (a.kd, &a.gamma, a.lambda, a.phi),
                (b.kd, &b.gamma, b.lambda, b.phi),
                "{gains:?} {controller:?}"
            );
            if gains == GainPreset::Excitation {
                let moved: Vec<f64> = prior.iter().map(|v| 2.0 * v).collect();
                assert_ne!(exp(Physical::default(), &moved).kd, a.kd, "the preset follows the estimate");
            }
        }
    }
}

/// The preset needs positive masses in the estimate; without them it is refused, naming
/// the flag.
#[test]
fn the_excitation_preset_refuses_an_estimate_without_masses() {
    let mut prior = vec![1.0; 10];
    prior[8] = 0.0;
    let e = ExperimentArgs {
        controller: Some(LawKind::MultiInput),
        gains: Some(GainPreset::Excitation),
        initial_estimate: Some(EstimateSpec::Explicit(prior)),
        ..Default::default()
    }
    .resolve()
    .unwrap_err();
    assert_eq!(e.field, "--gains");
}

/// Computed torque with the true model tracks better than with a mis-set one, and PD
/// (no model) worst of the three on the paper's run, on each translation axis (in
/// metres; θ is in radians and not added to them). Against computed torque with the same
/// mis-set model, IV.A from 0.5 a tracks x3 better once it has adapted and x worse (with
/// several times the force): no law wins on every axis.
#[test]
fn the_baselines_order_as_their_models_do() {
    let run = |controller: LawKind, initial: Option<f64>| {
        let exp = ExperimentArgs {
            controller: Some(controller),
            initial_estimate: initial.map(EstimateSpec::Fraction),
            duration: Some(20.0),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        let mut m = common::metrics::Metrics::new(&exp);
        common::sim::run(&exp, |r| {
            m.add(r);
        });
        let s = m.summary();
        (s.rms_error, s.max_abs_tau)
    };
    let (pd, _) = run(LawKind::Pd, None);
    let (ct_half, ct_half_tau) = run(LawKind::ComputedTorque, Some(0.5));
    let (ct_true, _) = run(LawKind::ComputedTorque, Some(1.0));
    let (adaptive_half, adaptive_tau) = run(LawKind::MultiInput, Some(0.5));
    for (axis, i) in [("x", 0), ("x3", 2)] {
        assert!(
            ct_true[i] < ct_half[i] && ct_half[i] < pd[i],
            "{axis}: PD {}, CT(0.5 a) {}, CT(a) {}",
            pd[i],
            ct_half[i],
            ct_true[i]
        );
    }
    assert!(adaptive_half[2] < ct_half[2], "x3: IV.A from 0.5 a {adaptive_half:?} against CT(0.5 a) {ct_half:?}");
    assert!(
        adaptive_half[0] > ct_half[0] && adaptive_tau[0] > ct_half_tau[0],
        "x: IV.A {adaptive_half:?} {adaptive_tau:?}"
    );
}
