//! The three adaptive laws in closed loop with the simulated machine (`common::sim`),
//! checked against what the theory of Section IV promises.

use common::config::{EstimateSpec, Experiment, ExperimentArgs, Start};
use common::control::LawKind;
use common::disturbance::Profile;
use common::trace::TraceRow;

fn experiment(args: ExperimentArgs) -> Experiment {
    args.resolve().expect("valid experiment")
}

/// `args` started from the truth: â(0) = a and the machine on the trajectory, so what
/// is left of the error is the disturbance's and the sampling's.
fn from_the_truth(args: ExperimentArgs) -> Experiment {
    experiment(ExperimentArgs {
        initial_estimate: Some(EstimateSpec::Fraction(1.0)),
        start: Some(Start::OnTrajectory),
        ..args
    })
}

fn rows(exp: &Experiment) -> Vec<TraceRow> {
    let mut out = Vec::with_capacity(exp.ticks() as usize);
    common::sim::run(exp, |r| out.push(*r));
    out
}

fn max_rise(rows: &[TraceRow]) -> f64 {
    rows.windows(2).map(|w| w[1].v - w[0].v).fold(f64::NEG_INFINITY, f64::max)
}

/// IV.A from the paper's rest start with â(0) = 0.5 a: V' = −sᵀ K_d s ≤ 0 (eq 12), so V
/// may rise only by integration error, which shrinks as the step does.
#[test]
fn iv_a_lyapunov_never_increases_beyond_integration_error() {
    let run = |rate: f64| {
        let exp = experiment(ExperimentArgs {
            controller: Some(LawKind::MultiInput),
            rate: Some(rate),
            duration: Some(2.0),
            ..Default::default()
        });
        rows(&exp)
    };
    let fine = run(10_000.0);
    let v0 = fine[0].v;
    let rise = max_rise(&fine);
    assert!(rise <= 1e-5 * v0, "V rose by {rise} (V0 = {v0})");
    // Overall V decreases, and by about ∫ sᵀ K_d s dt.
    let dt = 1e-4;
    let dissipated: f64 = fine.iter().map(|r| 20.0 * r.s.norm_squared() * dt).sum();
    let drop = v0 - fine.last().unwrap().v;
    assert!(drop > 0.0);
    assert!((drop - dissipated).abs() < 0.05 * dissipated, "ΔV = {drop}, ∫ sᵀK_d s = {dissipated}");
}

/// The discrete loop satisfies eq (12) per tick up to its discretisation: the residual
/// `r_k = V_{k+1} − V_k + T s_kᵀ K_d s_k` (zero for the continuous law) is O(T²) per
/// tick, so its largest value over the run shrinks about 4× per halving of T (1, 2,
/// 4 kHz; at 1 kHz V itself does rise, so a test of "V never rises" would be vacuous at
/// fine rates and false at 1 kHz).
#[test]
fn iv_a_per_tick_lyapunov_residual_scales_with_t_squared() {
    let residual = |rate: f64| {
        let exp = experiment(ExperimentArgs {
            controller: Some(LawKind::MultiInput),
            rate: Some(rate),
            duration: Some(2.0),
            ..Default::default()
        });
        let dt = exp.period();
        let kd = common::model::V3::from(exp.kd);
        let rows = rows(&exp);
        let r: Vec<f64> =
            rows.windows(2).map(|w| w[1].v - w[0].v + dt * w[0].s.dot(&kd.component_mul(&w[0].s))).collect();
        // (largest per-tick residual, the summed one: V_N − V_0 + Σ T sᵀK_d s)
        (r.iter().map(|x| x.abs()).fold(0.0, f64::max), r.iter().sum::<f64>().abs())
    };
    let (r1, r2, r4) = (residual(1_000.0), residual(2_000.0), residual(4_000.0));
    for (coarse, fine, at) in [(r1, r2, "1 → 2 kHz"), (r2, r4, "2 → 4 kHz")] {
        let ratio = coarse.0 / fine.0;
        assert!(
            (3.0..5.5).contains(&ratio),
            "{at}: per-tick residual {} → {} (×{ratio}), expected ≈ 4",
            coarse.0,
            fine.0
        );
        // Summed over the run (N ∝ 1/T ticks) the residual is O(T): a law whose V' is not
        // −sᵀK_d s (a wrong gain, a wrong sign) leaves an O(1) sum that does not shrink.
        let ratio = coarse.1 / fine.1;
        assert!(ratio > 1.6, "{at}: summed residual {} → {} (×{ratio}), expected ≈ 2", coarse.1, fine.1);
    }
}

/// IV.B on the trajectory with â(0) = a under the profiles that push hardest: `axis`
/// puts all of D on the axis of the largest |s_i|, `aligned` is `D s_Δ/‖s_Δ‖`, the
/// maximiser of `s_Δᵀ d` in eq (17). Each pushes some axis until `k_d |s_i| ≈ D`, the
/// edge of the layer `φ = D / k_d`, and the ultimate bound `|s_i| ≤ φ + O(T)` holds
/// with no margin: the excess over φ is the discretisation's and shrinks with T. The
/// `worst-case` profile (D/√3 on every axis) stays well inside.
#[test]
fn iv_b_ultimate_bound_holds_at_its_limit_under_the_hardest_profiles() {
    let worst = |profile: Profile, rate: f64| {
        let exp = from_the_truth(ExperimentArgs {
            controller: Some(LawKind::Robust),
            disturbance: Some(10.0),
            profile: Some(profile),
            rate: Some(rate),
            duration: Some(10.0),
            ..Default::default()
        });
        let rows = rows(&exp);
        rows.iter().map(|r| r.s.amax()).fold(0.0, f64::max) / exp.phi
    };
    for profile in [Profile::Axis, Profile::Aligned] {
        let excess = |rate: f64| {
            let w = worst(profile, rate);
            assert!(w > 0.9, "{profile:?} is not at the limit: max |s| = {w} φ");
            w - 1.0
        };
        // Measured: about 15 % over φ at 1 kHz (the sampled loop lags the switching d), 1 %
        // at 4 kHz: at least O(T).
        let (e1, e2, e4) = (excess(1_000.0), excess(2_000.0), excess(4_000.0));
        assert!(e4 < 0.05, "{profile:?}: max |s_i| exceeds φ by {:.2} % at 4 kHz", 100.0 * e4);
        assert!(
            e1 > e2 && e2 > e4 && e1 > 4.0 * e4.max(0.0),
            "{profile:?}: the excess must shrink with T: {e1}, {e2}, {e4}"
        );
    }
    let spread = worst(Profile::WorstCase, 1_000.0);
    assert!(spread < 0.9, "worst-case reaches {spread} φ: it was never the worst");
}

/// IV.A with the true parameters and the machine started on the trajectory: only the
/// sampling separates it from perfect tracking, so the error is tiny and shrinks ~T.
#[test]
fn iv_a_with_true_parameters_on_the_trajectory_tracks_almost_perfectly() {
    let max_err = |rate: f64| {
        let exp = from_the_truth(ExperimentArgs {
            controller: Some(LawKind::MultiInput),
            rate: Some(rate),
            duration: Some(3.0),
            ..Default::default()
        });
        rows(&exp).iter().map(|r| r.error().amax()).fold(0.0, f64::max)
    };
    let (e1k, e10k) = (max_err(1_000.0), max_err(10_000.0));
    assert!(e10k < 1e-3, "max error {e10k} m at 10 kHz (amplitude 1 m)");
    let ratio = e1k / e10k;
    assert!((5.0..20.0).contains(&ratio), "error should scale with T: {e1k} vs {e10k}");
}

/// IV.B with â(0) = a under the worst-case disturbance (D = 10, k_d φ = D): the dead
/// zone freezes the estimates while every |s_i| ≤ φ, V never increases, and the error
/// settles below φ/λ.
#[test]
fn iv_b_dead_zone_freezes_estimates_and_bounds_the_error() {
    let exp = experiment(ExperimentArgs {
        controller: Some(LawKind::Robust),
        disturbance: Some(10.0),
        profile: Some(Profile::WorstCase),
        initial_estimate: Some(EstimateSpec::Fraction(1.0)),
        duration: Some(100.0),
        ..Default::default()
    });
    assert_eq!(exp.phi, 0.5);
    let rows = rows(&exp);
    let mut frozen_ticks = 0;
    for w in rows.windows(2) {
        if w[0].s.iter().all(|s| s.abs() <= exp.phi) {
            assert_eq!(w[0].estimates, w[1].estimates, "estimates moved inside the layer at tick {}", w[0].tick);
            frozen_ticks += 1;
        }
    }
    // From rest, s_x decays with H/k_d = 15 s: the layer is reached after ~30 s, and
    // the test must have seen many ticks inside it to mean anything.
    assert!(frozen_ticks > 10_000, "only {frozen_ticks} ticks inside the layer");
    // Eq (18): V' ≤ −k_d s_Δᵀ s_Δ ≤ 0; sampled at 1 kHz against a switching d, only
    // integration error may show.
    assert!(max_rise(&rows) <= 1e-5 * rows[0].v, "V rose by {}", max_rise(&rows));
    // The disturbance is really there, at the bound (once no component of s is exactly
    // zero, which at rest only θ's is at tick 0).
    assert!(rows.iter().skip(1).all(|r| (r.d.norm() - 10.0).abs() < 1e-9));
}

/// IV.B started on the trajectory with â(0) = a: the worst-case disturbance can push s
/// only to D/(√3 k_d) < φ, so s never leaves the layer, the estimates never move and
/// |q̃_i| ≤ φ/λ at every tick (q̃ is s filtered by 1/(p + λ), from q̃(0) = 0).
#[test]
fn iv_b_from_the_trajectory_stays_in_the_layer_and_within_phi_over_lambda() {
    let exp = from_the_truth(ExperimentArgs {
        controller: Some(LawKind::Robust),
        disturbance: Some(10.0),
        profile: Some(Profile::WorstCase),
        duration: Some(20.0),
        ..Default::default()
    });
    let rows = rows(&exp);
    let bound = exp.phi / exp.lambda;
    for r in &rows {
        assert!(r.s.iter().all(|s| s.abs() <= exp.phi), "s = {} left the layer at tick {}", r.s, r.tick);
        assert_eq!(r.estimates, rows[0].estimates, "estimates moved at tick {}", r.tick);
        assert!(r.error().amax() <= bound, "|q̃| = {} > φ/λ = {bound} at tick {}", r.error().amax(), r.tick);
    }
    // Not vacuous: the disturbance drives the error well away from zero.
    let worst = rows.iter().map(|r| r.error().amax()).fold(0.0, f64::max);
    assert!(worst > 0.2 * bound, "the disturbance had no visible effect ({worst})");
}

/// IV.C tracks x_d = sin² t through the one actuator force, V' = −k s² holds up to
/// integration error, and the internal dynamics (θ, belt stretch x − x3) stay bounded.
#[test]
fn iv_c_tracks_sin_squared_with_bounded_internal_dynamics() {
    let exp = experiment(ExperimentArgs {
        controller: Some(LawKind::SingleInput),
        duration: Some(40.0),
        ..Default::default()
    });
    let rows = rows(&exp);
    assert!(rows.iter().all(|r| r.tau[0] == 0.0 && r.tau[1] == 0.0), "only F = τ3 acts");
    let after = |t0: f64| rows.iter().filter(move |r| r.t >= t0);
    let max_e = after(2.0).map(|r| r.error()[0].abs()).fold(0.0, f64::max);
    assert!(max_e < 1e-2, "max |x − sin² t| = {max_e} m after 2 s (amplitude 1 m)");
    assert!(max_rise(&rows) <= 1e-8 * rows[0].v, "V rose by {}", max_rise(&rows));
    let half = rows.len() / 2;
    let peak = |rs: &[TraceRow], f: fn(&TraceRow) -> f64| rs.iter().map(f).fold(0.0, f64::max);
    let theta = |r: &TraceRow| r.q[1].abs();
    let stretch = |r: &TraceRow| (r.q[0] - r.q[2]).abs();
    for (name, f) in [("θ", theta as fn(&TraceRow) -> f64), ("x − x3", stretch)] {
        let (first, second) = (peak(&rows[..half], f), peak(&rows[half..], f));
        assert!(first.is_finite() && second <= 1.2 * first, "{name} grows: {first} then {second}");
    }
    assert!(peak(&rows, theta) < 0.05, "θ peak {}", peak(&rows, theta));
}

/// IV.B's integrated Lyapunov inequality (eq 18 integrated): with `k_d φ ≥ D`,
/// `V(t_N) − V(0) + Σ T s_Δᵀ K_d s_Δ ≤ 0` up to the discretisation, for the paper's run
/// from rest under the worst-case disturbance at its bound. The left side shrinks with T
/// and is within round-off of ≤ 0 at 16 kHz; the dissipation it subtracts is substantial
/// (V really falls by about that much, so the inequality is not vacuous).
#[test]
fn iv_b_integrated_lyapunov_inequality_holds_up_to_discretisation() {
    let lhs = |rate: f64| {
        let exp = experiment(ExperimentArgs {
            controller: Some(LawKind::Robust),
            disturbance: Some(10.0),
            profile: Some(Profile::WorstCase),
            rate: Some(rate),
            duration: Some(20.0),
            ..Default::default()
        });
        let dt = exp.period();
        let kd = common::model::V3::from(exp.kd);
        let rows = rows(&exp);
        let dissipated: f64 = rows
            .iter()
            .map(|r| {
                let sd = common::control::robust::boundary_layer(&r.s, exp.phi);
                dt * sd.dot(&kd.component_mul(&sd))
            })
            .sum();
        let dv = rows.last().unwrap().v - rows[0].v;
        (dv + dissipated, dissipated, -dv)
    };
    // Measured: +20 536 at 1 kHz (42 % of the 49 136 dissipated: the sampled loop loses
    // that much of the guarantee against a d that switches with sgn s), +2 887 at 4 kHz,
    // −239 at 16 kHz (the inequality itself).
    let (l1, _, _) = lhs(1_000.0);
    let (l4, _, _) = lhs(4_000.0);
    let (l16, d16, fall16) = lhs(16_000.0);
    assert!(fall16 > 0.5 * d16 && d16 > 0.0, "V fell by {fall16}, dissipation {d16}: vacuous");
    assert!(l16 <= 1e-3 * d16, "at 16 kHz V(T) − V(0) + Σ T s_Δᵀ K_d s_Δ = {l16} (dissipation {d16})");
    assert!(l1 > l4 && l4 < l1 / 3.0 && l16 < l4, "the residual must shrink with T: {l1}, {l4}, {l16}");
}

/// IV.C from the truth on the trajectory: what is left of the x error at 1 kHz is the
/// continuous law's own transient (from the machine's inconsistent initial θ, x3) plus
/// the discretisation, which is O(T): the RMS error decreases with T and its successive
/// differences halve with T (a first-order method converging: ratio ≈ 2).
#[test]
fn iv_c_error_converges_first_order_in_t() {
    let rms_x = |rate: f64| {
        let exp = from_the_truth(ExperimentArgs {
            controller: Some(LawKind::SingleInput),
            rate: Some(rate),
            duration: Some(10.0),
            ..Default::default()
        });
        let rows = rows(&exp);
        (rows.iter().map(|r| r.error()[0].powi(2)).sum::<f64>() / rows.len() as f64).sqrt()
    };
    let e: Vec<f64> = [1_000.0, 2_000.0, 4_000.0, 8_000.0].into_iter().map(rms_x).collect();
    assert!(e.windows(2).all(|w| w[1] < w[0]), "the error must shrink with T: {e:?}");
    for w in e.windows(3) {
        let order = (w[0] - w[1]) / (w[1] - w[2]);
        assert!((1.5..3.0).contains(&order), "differences {e:?}: ratio {order}, expected ≈ 2 (O(T))");
    }
}

/// φ = 0 makes the robust law IV.A exactly, bit for bit.
#[test]
fn robust_with_zero_layer_is_iv_a_bit_for_bit() {
    let base = ExperimentArgs { duration: Some(1.0), disturbance: Some(3.0), phi: Some(0.0), ..Default::default() };
    let a = rows(&experiment(ExperimentArgs { controller: Some(LawKind::Robust), ..base.clone() }));
    let b = rows(&experiment(ExperimentArgs { controller: Some(LawKind::MultiInput), ..base }));
    assert_eq!(a, b);
}

/// The same experiment twice gives the same bits (no hidden state, no time dependence).
#[test]
fn simulation_is_deterministic() {
    let exp = experiment(ExperimentArgs {
        disturbance: Some(5.0),
        profile: Some(Profile::Random),
        duration: Some(0.5),
        ..Default::default()
    });
    assert_eq!(rows(&exp), rows(&exp));
}

/// The optional projection (not in the paper) keeps the physically non-negative
/// estimates ≥ 0, where the paper's law lets them go negative, and V still never rises
/// beyond integration error (the clamp is the Γ⁻¹-weighted projection onto a box that
/// holds the truth).
#[test]
fn projection_keeps_estimates_physical_and_v_decreasing() {
    use common::control::multi_input::NON_NEGATIVE;
    let run = |projection: bool, rate: f64, duration: f64| {
        rows(&experiment(ExperimentArgs {
            controller: Some(LawKind::MultiInput),
            projection: Some(projection),
            rate: Some(rate),
            duration: Some(duration),
            ..Default::default()
        }))
    };
    let negative = |rows: &[TraceRow]| rows.iter().any(|r| (0..10).any(|i| NON_NEGATIVE[i] && r.estimates[i] < 0.0));
    assert!(negative(&run(false, 1000.0, 10.0)), "the paper's law should drive some estimate negative here");
    let projected = run(true, 1000.0, 10.0);
    assert!(!negative(&projected), "projection let an estimate go negative");
    // Masses and inertia stay at or above a tenth of their prior (0.5 a), not only ≥ 0;
    // without projection the paper's law takes a mass estimate below that.
    use common::control::multi_input::{MASS_FLOOR_FRACTION, MASS_INERTIA};
    let below_floor = |rows: &[TraceRow]| {
        rows.iter().any(|r| MASS_INERTIA.iter().any(|&i| r.estimates[i] < MASS_FLOOR_FRACTION * rows[0].estimates[i]))
    };
    assert!(below_floor(&run(false, 1000.0, 10.0)), "the paper's law should take a mass below the floor here");
    assert!(!below_floor(&projected), "projection let a mass or the inertia below its floor");
    let fine = run(true, 10_000.0, 2.0);
    let rise = max_rise(&fine);
    assert!(rise <= 1e-5 * fine[0].v, "V rose by {rise} with projection");
}

/// What a kind says of its law is what the law carries, as the trace and the recording
/// read it: one name per estimate, the truth and every estimate zero past them, IV.C's
/// scalar s in one column and the others' three, and a law started from the truth
/// (â(0) = 1·a) holding exactly the kind's truth: a1..a10 of eq (2), or for IV.C h and
/// α1..α5 of the companion form (eq 22).
#[test]
fn each_kind_describes_the_law_it_makes() {
    use common::control::{ControlLaw, Measurement, MAX_ESTIMATES};
    use common::model::V3;
    for kind in [LawKind::MultiInput, LawKind::Robust, LawKind::SingleInput, LawKind::Pd, LawKind::ComputedTorque] {
        let fraction = if kind == LawKind::Pd { 0.0 } else { 1.0 };
        let exp = experiment(ExperimentArgs {
            controller: Some(kind),
            duration: Some(0.01),
            initial_estimate: Some(EstimateSpec::Fraction(fraction)),
            ..Default::default()
        });
        let mut law = exp.law();
        assert_eq!(law.kind(), kind);
        let n = kind.n_estimates();
        let single = kind == LawKind::SingleInput;
        assert_eq!(n, if single { 6 } else { 10 }, "{kind:?}");
        assert_eq!(kind.estimate_names().len(), n, "{kind:?}: one name per estimate");
        assert_eq!(kind.sliding_names().len(), if single { 1 } else { 3 }, "{kind:?}");
        let truth = kind.truth(&exp.params());
        if single {
            assert_eq!(truth[n..], [0.0; MAX_ESTIMATES - 6], "IV.C's truth past its six");
        }
        let want = if single { exp.params().companion().as_vector().to_vec() } else { exp.params().a.to_vec() };
        assert_eq!(&truth[..n], &want[..], "{kind:?}");
        if kind == LawKind::Pd {
            assert_eq!(law.estimates(), [0.0; MAX_ESTIMATES], "PD carries no model");
        } else {
            assert_eq!(law.estimates(), truth, "{kind:?}: started from the truth");
            // A restarted controller resumes from what it published.
            let mut resumed = [0.0; MAX_ESTIMATES];
            resumed[..n].iter_mut().enumerate().for_each(|(i, v)| *v = 1.5 + i as f64);
            law.set_estimates(&resumed);
            // Computed torque's model is fixed: nothing resumes it.
            let want = if kind == LawKind::ComputedTorque { truth } else { resumed };
            assert_eq!(law.estimates(), want, "{kind:?}: set_estimates");
            law.set_estimates(&truth);
        }
        let x = Measurement { q: V3::new(0.1, 0.01, 0.05), dq: V3::zeros(), ddq: V3::zeros() };
        // Off the trajectory on every axis (q_d(0) = 0): each of s's components is live.
        let out = law.step(0.0, &x, exp.period());
        if single {
            assert_eq!(out.estimates[n..], [0.0; MAX_ESTIMATES - 6], "IV.C's estimates past its six");
            assert!(out.s[0] != 0.0 && (out.s[1], out.s[2]) == (0.0, 0.0), "IV.C's s is a scalar: {}", out.s);
        } else {
            assert!(out.s.iter().all(|&si| si != 0.0), "{kind:?}: three sliding variables: {}", out.s);
        }
    }
}
