//! The identifiability monitor names what a trajectory cannot teach the adaptation.
//!
//! On the paper's trajectory `θ_d ≡ 0`, so along `q_d` the columns of `a1` (θ''), `a4`
//! (θ') and `a8` (θ) of the regressor vanish: three directions are not excited. In
//! closed loop θ moves a little and `θ''_r = −λ θ'` makes a1's column −λ times a4's: the
//! direction `ã1 = 1, ã4 = λ` (named `a4 + 0.02 a1` with λ = 50) is still not excited.
//! On `exciting` with the excitation preset every direction has a time constant of
//! seconds; with the paper's gains the slowest is hours.

use common::config::{Experiment, ExperimentArgs};
use common::control::multi_input::GainPreset;
use common::control::LawKind;
use common::identifiability::IdentifiabilityReport;
use common::metrics::Metrics;
use common::trajectory::Trajectory;

fn monitored(trajectory: Trajectory, gains: GainPreset, duration: f64) -> (Experiment, IdentifiabilityReport) {
    let exp = ExperimentArgs {
        controller: Some(LawKind::MultiInput),
        trajectory: Some(trajectory),
        gains: Some(gains),
        duration: Some(duration),
        ..Default::default()
    }
    .resolve()
    .unwrap();
    let mut m = Metrics::new(&exp);
    common::sim::run(&exp, |r| {
        m.add(r);
    });
    let report = m.summary().identifiability.expect("IV.A is monitored");
    (exp, report)
}

#[test]
fn on_the_papers_trajectory_it_names_a1_a4_and_a8() {
    let (exp, r) = monitored(Trajectory::Paper, GainPreset::Paper, 20.0);
    let expected: Vec<&str> = r.expected.unlearned.iter().map(|u| u.combination.as_str()).collect();
    let mut sorted = expected.clone();
    sorted.sort();
    assert_eq!(sorted, ["a1", "a4", "a8"], "{}", r.expected.line);
    assert!(r.expected.unlearned.iter().all(|u| u.not_excited), "{}", r.expected.line);
    // The other seven are excited: no other direction is reported as not excited.
    assert!(r.expected.rates[3] > 0.0);
    // Measured in closed loop: the combination with ã4 = λ ã1 stays unexcited.
    let measured = r.measured.expect("the run had ticks");
    let null = measured.unlearned.iter().find(|u| u.not_excited).expect("one direction is not excited");
    assert_eq!(null.combination, format!("a4 + {:.2} a1", 1.0 / exp.lambda), "{}", measured.line);
    assert_eq!(r.window_slowest_rates.len(), 4, "four whole 5 s windows in 20 s: {:?}", r.window_slowest_rates);
}

#[test]
fn on_exciting_with_the_preset_every_direction_is_learnable() {
    let (_, r) = monitored(Trajectory::Exciting, GainPreset::Excitation, 30.0);
    assert!(r.expected.unlearned.is_empty(), "{}", r.expected.line);
    assert!(r.expected.rates[0] > 0.1, "slowest rate {} s⁻¹", r.expected.rates[0]);
    let measured = r.measured.unwrap();
    assert!(measured.unlearned.is_empty(), "{}", measured.line);
    assert_eq!(r.window_slowest_rates.len(), 6);
}

/// The paper's gains on `exciting`: the trajectory excites every direction, but the
/// slowest decays over hours, reported as too slow for the run, with its time constant.
#[test]
fn with_the_papers_gains_on_exciting_it_reports_the_slow_direction() {
    let (_, r) = monitored(Trajectory::Exciting, GainPreset::Paper, 30.0);
    assert!(!r.expected.unlearned.is_empty(), "{}", r.expected.line);
    let slow = &r.expected.unlearned[0];
    assert!(!slow.not_excited, "{}", r.expected.line);
    assert!(1.0 / slow.rate > 3600.0, "time constant {} s: {}", 1.0 / slow.rate, r.expected.line);
    assert!(r.expected.line.contains("time constant"), "{}", r.expected.line);
}

/// The other laws carry no monitor.
#[test]
fn only_the_laws_that_adapt_a_are_monitored() {
    for controller in [LawKind::SingleInput, LawKind::Pd, LawKind::ComputedTorque] {
        let exp = ExperimentArgs { controller: Some(controller), duration: Some(0.1), ..Default::default() }
            .resolve()
            .unwrap();
        assert_eq!(Metrics::new(&exp).summary().identifiability, None, "{controller:?}");
    }
}
