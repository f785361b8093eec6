//! The position-only observer (common/src/observer.rs) asserted from its theory.
//!
//! - On a motion the chain model holds exactly (a ramp for the second-order observer, a
//!   parabola for the third), the estimation error obeys `e_k = (I − K C) A e_{k−1}`,
//!   so by Cayley–Hamilton its velocity component satisfies the recurrence of
//!   `(λ − μ)ᴺ`, `μ = e^{−ωT}`, tick by tick, and decays geometrically.
//! - On a smooth motion the error is driven by the first derivative the model leaves
//!   out: the velocity error is first order in 1/ω for N = 2 (`≈ 2 q''/ω`) and second
//!   order for N = 3, so doubling ω halves or quarters it.

use common::control::Measurement;
use common::model::V3;
use common::observer::Observer;

/// Velocity errors of `observer` fed the exact positions of `motion` at `dt`.
fn velocity_errors(observer: &mut Observer, motion: impl Fn(f64) -> (f64, f64), dt: f64, ticks: u64) -> Vec<f64> {
    (0..ticks)
        .map(|k| {
            let t = k as f64 * dt;
            let (q, dq) = motion(t);
            let est: Measurement = observer.update(k, &V3::new(q, -q, 2.0 * q));
            assert_eq!((est.dq[1], est.dq[2]), (-est.dq[0], 2.0 * est.dq[0]), "the axes are independent and linear");
            est.dq[0] - dq
        })
        .collect()
}

/// Binomial coefficients of `(λ − μ)ᴺ`, highest power first.
fn characteristic(mu: f64, n: usize) -> Vec<f64> {
    let mut c = vec![1.0];
    for _ in 0..n {
        let mut next = vec![0.0; c.len() + 1];
        for (i, v) in c.iter().enumerate() {
            next[i] += v;
            next[i + 1] -= mu * v;
        }
        c = next;
    }
    c
}

#[test]
fn on_a_motion_the_model_holds_the_error_follows_its_characteristic_polynomial() {
    let dt = 1e-3;
    for (third, omega) in [(false, 200.0f64), (true, 200.0), (false, 30.0), (true, 800.0)] {
        let n = if third { 3 } else { 2 };
        let mu = (-omega * dt).exp();
        let mut o = Observer::new(third, omega, dt).unwrap();
        // A ramp for N = 2, a parabola for N = 3: no derivative the model leaves out.
        let motion = |t: f64| if third { (0.3 + 0.7 * t - 2.5 * t * t, 0.7 - 5.0 * t) } else { (0.3 + 0.7 * t, 0.7) };
        let e = velocity_errors(&mut o, motion, dt, 400);
        let c = characteristic(mu, n);
        let scale = e.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(scale > 0.1, "the observer starts at rest: an error to watch ({scale})");
        for k in 1..(e.len() - n) {
            let residual: f64 = (0..=n).map(|j| c[j] * e[k + n - j]).sum();
            assert!(residual.abs() <= 1e-9 * scale, "N = {n}, ω = {omega}, tick {k}: residual {residual}");
        }
        if omega >= 200.0 {
            assert!(e[399].abs() < 1e-9 * scale, "N = {n}: no geometric decay: {}", e[399]);
        }
    }
}

#[test]
fn on_a_smooth_motion_the_velocity_error_has_the_order_of_the_observer() {
    let dt = 1e-4;
    let motion = |t: f64| ((3.0 * t).sin(), 3.0 * (3.0 * t).cos());
    let steady = |third: bool, omega: f64| {
        let mut o = Observer::new(third, omega, dt).unwrap();
        let e = velocity_errors(&mut o, motion, dt, 40_000);
        (e[20_000..].iter().map(|v| v * v).sum::<f64>() / 20_000.0).sqrt()
    };
    for (third, order) in [(false, 1), (true, 2)] {
        let (coarse, fine) = (steady(third, 100.0), steady(third, 200.0));
        let ratio = coarse / fine;
        let want = 2f64.powi(order);
        assert!((ratio / want - 1.0).abs() < 0.1, "N = {}: error ratio {ratio} for 2× ω, expected {want}", order + 1);
    }
    // N = 2: the steady velocity error is about 2 q''/ω (RMS of q'' = 9/√2).
    let predicted = 2.0 * 9.0 / 2f64.sqrt() / 200.0;
    let measured = steady(false, 200.0);
    assert!((measured / predicted - 1.0).abs() < 0.1, "{measured} against {predicted}");
}

/// Lost ticks are predicted across: converged on a ramp, an observer that misses ticks
/// 1001–1003 is exact again at tick 1004, the first it sees (the chain model holds
/// across the gap; restarting or stepping once would be off by the ramp's slope). A
/// stale tick changes nothing.
#[test]
fn a_gap_is_predicted_across_and_a_stale_tick_ignored() {
    let dt = 1e-3;
    let mut o = Observer::new(true, 1000.0, dt).unwrap();
    let ramp = |k: u64| V3::from_element(0.1 + 0.5 * k as f64 * dt);
    for k in 0..=1000 {
        o.update(k, &ramp(k));
    }
    let after = o.update(1004, &ramp(1004));
    assert!((after.q - ramp(1004)).norm() < 1e-9 && (after.dq[0] - 0.5).abs() < 1e-6, "{after:?}");
    assert_eq!(o.update(1002, &V3::from_element(9.0)), after, "a stale tick");
    let restarted = o.update(1004 + common::observer::MAX_GAP + 1, &ramp(2000));
    assert_eq!(restarted.dq, V3::zeros(), "beyond the longest gap it restarts at rest");
}

/// RMS error per axis `[x, θ, x3]` of a `sim` run with `flags` (and whether it diverged).
fn rms(args: common::config::ExperimentArgs) -> [f64; 3] {
    let exp = args.resolve().unwrap();
    let mut m = common::metrics::Metrics::new(&exp);
    let outcome = common::sim::run(&exp, |r| {
        m.add(r);
    });
    assert_eq!(outcome.diverged, None, "{:?}", exp.measurement);
    m.summary().rms_error
}

/// The target: position-only with a 1 µm encoder at 1 kHz tracks within 2× of
/// the full-state law on every axis, for IV.A and IV.B on the paper's run (measured:
/// 1.06× at most). IV.C, which feeds back `q''`, needs 4 kHz for that (measured 1.8×;
/// at 1 kHz it is 3.6×, the quantisation amplified in `q̂''`).
#[test]
fn position_only_with_a_micron_encoder_tracks_within_twice_the_full_state_law() {
    use common::config::ExperimentArgs;
    use common::control::LawKind;
    use common::observer::MeasurementMode;
    let cases = [
        ExperimentArgs { controller: Some(LawKind::MultiInput), ..Default::default() },
        ExperimentArgs { controller: Some(LawKind::Robust), disturbance: Some(10.0), ..Default::default() },
        ExperimentArgs { controller: Some(LawKind::SingleInput), rate: Some(4000.0), ..Default::default() },
    ];
    for full in cases {
        let position = ExperimentArgs {
            measurement: Some(MeasurementMode::Position),
            encoder_resolution: Some(1e-6),
            ..full.clone()
        };
        let (f, p) = (rms(full.clone()), rms(position));
        let axes = if full.controller == Some(LawKind::SingleInput) { 0..1 } else { 0..3 };
        for i in axes {
            assert!(
                p[i] < 2.0 * f[i],
                "{:?} axis {i}: position-only {} against full state {}",
                full.controller,
                p[i],
                f[i]
            );
        }
        // Not vacuous: the observer changes the run.
        assert_ne!(p, f);
    }
}

/// Each flag is validated in one line naming it: a bandwidth without position-only
/// measurement, one that is not positive or beyond 10 rad per tick, and noise on a q''
/// that is not measured.
#[test]
fn the_observer_flags_are_validated() {
    use common::config::ExperimentArgs;
    use common::observer::MeasurementMode::{Full, Position};
    let with = |measurement, bandwidth: Option<f64>, noise_ddq: Option<f64>| ExperimentArgs {
        measurement: Some(measurement),
        observer_bandwidth: bandwidth,
        noise_ddq,
        ..Default::default()
    };
    for (args, field) in [
        (with(Full, Some(500.0), None), "--observer-bandwidth"),
        (with(Position, Some(0.0), None), "--observer-bandwidth"),
        (with(Position, Some(f64::NAN), None), "--observer-bandwidth"),
        (with(Position, Some(10_001.0), None), "--observer-bandwidth"),
        (with(Position, None, Some(0.1)), "--noise-ddq"),
    ] {
        assert_eq!(args.resolve().unwrap_err().field, field);
    }
    let exp = with(Position, None, None).resolve().unwrap();
    assert_eq!(exp.observer_bandwidth, 1000.0);
    let slow = ExperimentArgs { rate: Some(100.0), ..with(Position, None, None) }.resolve().unwrap();
    assert_eq!(slow.observer_bandwidth, 100.0, "one radian per tick below 1 kHz");
    // The experiment a child process gets back resolves to the same one.
    let chosen = with(Position, Some(500.0), None).resolve().unwrap();
    assert_eq!(chosen.to_args().resolve().unwrap(), chosen);
    let full = with(Full, None, None).resolve().unwrap();
    assert_eq!(full.to_args().resolve().unwrap(), full);
}
