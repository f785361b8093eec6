//! What a modelled sensor (`--encoder-resolution`, `--noise-q`, `--noise-ddq`) does to
//! each law in closed loop. The laws' structure decides: IV.A and IV.B never read the
//! acceleration, IV.C feeds it back through its sliding variable.

use common::config::{EstimateSpec, ExperimentArgs, Start};
use common::control::LawKind;
use common::trace::TraceRow;

fn run(args: ExperimentArgs) -> Vec<TraceRow> {
    let exp = args.resolve().unwrap();
    let mut rows = Vec::new();
    common::sim::run(&exp, |r| rows.push(*r));
    rows
}

fn rms(rows: &[TraceRow], axis: usize) -> f64 {
    (rows.iter().map(|r| r.error()[axis].powi(2)).sum::<f64>() / rows.len() as f64).sqrt()
}

#[test]
fn iv_a_and_iv_b_do_not_read_the_acceleration() {
    for controller in [LawKind::MultiInput, LawKind::Robust] {
        let base = ExperimentArgs {
            controller: Some(controller),
            disturbance: Some(10.0),
            duration: Some(2.0),
            ..Default::default()
        };
        let noisy = ExperimentArgs { noise_ddq: Some(1.0), ..base.clone() };
        assert!(run(base) == run(noisy), "{controller:?}: noise on q'' changed the run");
    }
}

/// IV.C's sliding variable contains the measured acceleration: noise on it reaches the
/// force directly (measured: x error RMS 1.1e-4 m → 3.8e-4 m at σ = 0.1 m/s²).
#[test]
fn iv_c_is_sensitive_to_acceleration_noise() {
    let base = ExperimentArgs { controller: Some(LawKind::SingleInput), duration: Some(10.0), ..Default::default() };
    let clean = rms(&run(base.clone()), 0);
    let noisy = rms(&run(ExperimentArgs { noise_ddq: Some(0.1), ..base }), 0);
    assert!(noisy > 2.0 * clean, "IV.C x error {clean} → {noisy} with σ(q'') = 0.1");
}

/// On the trajectory with the true parameters, noise on q is what is left to track
/// against on the lightly loaded θ axis (measured: 7.9e-6 → 1.4e-5 rad at σ = 1e-3).
#[test]
fn position_noise_degrades_tracking_of_iv_a_and_is_seeded() {
    let base = ExperimentArgs {
        controller: Some(LawKind::MultiInput),
        start: Some(Start::OnTrajectory),
        initial_estimate: Some(EstimateSpec::Fraction(1.0)),
        duration: Some(10.0),
        ..Default::default()
    };
    let clean = run(base.clone());
    let noisy = run(ExperimentArgs { noise_q: Some(1e-3), ..base.clone() });
    assert!(rms(&noisy, 1) > 1.3 * rms(&clean, 1), "θ error {} → {}", rms(&clean, 1), rms(&noisy, 1));
    assert!(noisy == run(ExperimentArgs { noise_q: Some(1e-3), ..base.clone() }), "same seed, same run");
    assert!(noisy != run(ExperimentArgs { noise_q: Some(1e-3), seed: Some(2), ..base }), "the seed matters");
}
