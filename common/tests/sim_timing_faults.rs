//! Timing faults as experiment flags of `sim` (and so of `sweep`): `--miss-rate P` loses
//! each control with probability P through the live plant's own policy (the same as
//! scripting those ticks with `--lose-controls`), `--delay-ticks N` applies the control
//! computed from x_k at tick k + N.

use common::config::{EstimateSpec, Experiment, ExperimentArgs, Start};
use common::control::LawKind;
use common::timing_faults::{lost_at_random, TickSet, TimingFaults};
use common::trace::TraceRow;

fn rows(exp: &Experiment, faults: &TimingFaults) -> (Vec<TraceRow>, common::sim::Outcome) {
    let mut v = Vec::new();
    let o = common::sim::run_with_faults(exp, faults, |r| v.push(*r));
    (v, o)
}

#[test]
fn a_random_miss_rate_is_the_same_as_losing_those_ticks() {
    let base = ExperimentArgs { disturbance: Some(10.0), duration: Some(5.0), seed: Some(4), ..Default::default() };
    let random = ExperimentArgs { miss_rate: Some(0.05), ..base.clone() }.resolve().unwrap();
    let exp = base.resolve().unwrap();
    let lost: Vec<String> = (0..exp.ticks()).filter(|&k| lost_at_random(4, k, 0.05)).map(|k| k.to_string()).collect();
    let scripted =
        TimingFaults { lost_controls: TickSet::parse("t", &lost.join(",")).unwrap(), ..TimingFaults::none() };
    let (a, oa) = rows(&random, &TimingFaults::none());
    let (b, ob) = rows(&exp, &scripted);
    assert!(a == b, "the random misses and the scripted ones differ");
    assert_eq!(oa.counters, ob.counters);
    let n = exp.ticks() as f64;
    let misses = oa.counters.misses as f64;
    assert!((misses - 0.05 * n).abs() < 5.0 * (n * 0.05 * 0.95).sqrt(), "{misses} misses of {n}");
}

/// On the trajectory with the true parameters: the first N ticks apply no force, the
/// error grows with the delay, and a long enough delay destabilises the loop (measured:
/// stable up to 10 ticks at 1 kHz, diverged at 20; `supervisor sweep --vary
/// delay-ticks=0,1,2,5,10,20,50`).
#[test]
fn a_delay_holds_the_pipeline_then_costs_tracking_then_stability() {
    let run = |delay: u64| {
        let exp = ExperimentArgs {
            controller: Some(LawKind::MultiInput),
            start: Some(Start::OnTrajectory),
            initial_estimate: Some(EstimateSpec::Fraction(1.0)),
            delay_ticks: Some(delay),
            duration: Some(10.0),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        rows(&exp, &TimingFaults::none())
    };
    let (r0, o0) = run(0);
    let (r5, _) = run(5);
    assert!(r5[..5].iter().all(|r| r.tau == common::model::V3::zeros()), "the pipeline is filling");
    assert!(r5[5].tau != common::model::V3::zeros());
    let rms =
        |rows: &[TraceRow]| (rows.iter().map(|r| r.error().norm_squared()).sum::<f64>() / rows.len() as f64).sqrt();
    let errors: Vec<f64> = [0, 1, 2, 5].into_iter().map(|d| rms(&run(d).0)).collect();
    assert!(errors.windows(2).all(|w| w[1] > w[0]), "error against delay: {errors:?}");
    assert!(o0.diverged.is_none() && rms(&r0) < 1e-2);
    assert!(run(50).1.diverged.is_some(), "a 50 ms delay should destabilise IV.A here");
}

#[test]
fn timing_fault_flags_are_validated() {
    for args in [
        ExperimentArgs { miss_rate: Some(1.5), ..Default::default() },
        ExperimentArgs { miss_rate: Some(f64::NAN), ..Default::default() },
        ExperimentArgs { delay_ticks: Some(1_000_000), ..Default::default() },
    ] {
        let e = args.resolve().unwrap_err();
        assert!(e.field == "--miss-rate" || e.field == "--delay-ticks", "{e}");
    }
}
