//! The plant policy fed arbitrary samples: any tick (stale, future, out of order), any
//! bits as forces and disturbances (NaN, ±∞, subnormal, huge), any arrival time. What
//! the plant applies is always a force within `max_force` and a disturbance within D,
//! taken from a valid on-time sample for the tick or held from before (zero in the safe
//! state); everything else is classified, counted and never applied; nothing panics.

use common::model::V3;
use common::plant_policy::{Arrival, PlantPolicy, PolicyConfig, Wait, DISTURBANCE_BOUND_SLACK, NO_CONTROL};
use proptest::prelude::*;

const T: u64 = 1_000_000;
const BUDGET: u64 = 800_000;
const MAX_FORCE: f64 = 1e3;
const D: f64 = 10.0;

/// Which tick a sample claims, relative to the open tick `k`.
#[derive(Debug, Clone)]
enum Claim {
    Open,
    Previous,
    Next,
    Any(u64),
}

/// Any bits as an f64, or one of the interesting values.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<u64>().prop_map(f64::from_bits),
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MIN_POSITIVE / 2.0),
        Just(MAX_FORCE),
        Just(-MAX_FORCE),
        -20.0..20.0f64,
    ]
}

#[derive(Debug, Clone)]
struct Sample {
    disturbance: bool,
    claim: Claim,
    value: [f64; 3],
    /// Arrival after the state [ns] (beyond the budget is late).
    after: u64,
}

fn sample() -> impl Strategy<Value = Sample> {
    let claim = prop_oneof![
        4 => Just(Claim::Open),
        1 => Just(Claim::Previous),
        1 => Just(Claim::Next),
        1 => any::<u64>().prop_map(Claim::Any),
    ];
    (any::<bool>(), claim, [any_f64(), any_f64(), any_f64()], 0..2 * BUDGET)
        .prop_map(|(disturbance, claim, value, after)| Sample { disturbance, claim, value, after })
}

fn force_ok(v: [f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite() && x.abs() <= MAX_FORCE)
}

fn disturbance_ok(v: [f64; 3]) -> bool {
    let n = V3::from(v).norm();
    n.is_finite() && n <= D * (1.0 + DISTURBANCE_BOUND_SLACK)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_samples_are_classified_and_only_valid_ones_applied(
        ticks in prop::collection::vec(prop::collection::vec(sample(), 0..6), 1..40),
        lateness in prop::collection::vec(any::<i64>(), 40),
        miss_limit in 1u32..5,
    ) {
        let mut p = PlantPolicy::new(PolicyConfig { miss_limit, max_force: MAX_FORCE, disturbance_bound: D, lockstep: false });
        let (mut held_tau, mut held_d) = (V3::zeros(), V3::zeros());
        let (mut rejected_ticks, mut fresh_ticks, mut rejected_d_ticks) = (0u64, 0u64, 0u64);
        // A disturbance for the tick after the open one is kept for it (answered ahead):
        // `(valid, value)` of the first such sample.
        let mut ahead: Option<(bool, [f64; 3])> = None;
        for (k, samples) in ticks.iter().enumerate() {
            let k = k as u64 + 1;
            let publish = k * T;
            p.open(k, publish, publish + BUDGET, lateness[k as usize % lateness.len()], T);
            let (mut first_tau, mut first_d, mut rejected, mut rejected_d) = (None, None, false, false);
            match ahead.take() {
                Some((true, v)) => first_d = Some(V3::from(v)),
                Some((false, _)) => rejected_d = true,
                None => {}
            }
            for s in samples {
                let tick = match s.claim {
                    Claim::Open => k,
                    Claim::Previous => k - 1,
                    Claim::Next => k + 1,
                    Claim::Any(t) => t,
                };
                let at = publish + s.after;
                let arrival = if s.disturbance { p.disturbance(tick, s.value, at) } else { p.control(tick, s.value, at) };
                let valid = if s.disturbance { disturbance_ok(s.value) } else { force_ok(s.value) };
                let first = if s.disturbance { &mut first_d } else { &mut first_tau };
                let expected = if s.disturbance && tick == k + 1 {
                    if ahead.is_some() {
                        Arrival::Duplicate
                    } else {
                        ahead = Some((valid, s.value));
                        Arrival::Ahead
                    }
                } else if tick != k {
                    Arrival::Stale
                } else if s.after > BUDGET {
                    Arrival::Late
                } else if !valid {
                    Arrival::Rejected
                } else if first.is_some() {
                    Arrival::Duplicate
                } else {
                    Arrival::Fresh
                };
                prop_assert_eq!(arrival, expected, "{:?} at tick {}", s, k);
                match arrival {
                    Arrival::Fresh => *first = Some(V3::from(s.value)),
                    Arrival::Rejected if s.disturbance => rejected_d = true,
                    Arrival::Rejected => rejected = true,
                    _ => {}
                }
            }
            if first_tau.is_none() && !rejected && first_d.is_none() && !rejected_d {
                prop_assert!(matches!(p.wait(publish), Wait::Until(_)), "nothing in yet: keep waiting");
            }
            let a = p.close(false).expect("realtime never faults");
            rejected_ticks += u64::from(rejected);
            rejected_d_ticks += u64::from(rejected_d && first_d.is_none());
            fresh_ticks += u64::from(first_tau.is_some());
            // What is applied: valid, and from this tick's first valid sample or held.
            prop_assert!(force_ok(a.tau.into()), "applied τ {:?}", a.tau);
            prop_assert!(disturbance_ok(a.d.into()), "applied d {:?}", a.d);
            prop_assert_eq!(a.rejected, rejected);
            if p.safe() {
                prop_assert_eq!(a.tau, V3::zeros());
                prop_assert_eq!(a.control_tick, NO_CONTROL);
            } else if let Some(tau) = first_tau {
                prop_assert_eq!(a.tau, tau);
                prop_assert_eq!(a.control_tick, k);
            } else {
                prop_assert_eq!(a.tau, held_tau, "a tick without a fresh control holds");
                prop_assert!(a.control_tick == NO_CONTROL || a.control_tick < k);
            }
            prop_assert_eq!(a.d, first_d.unwrap_or(held_d));
            held_tau = a.tau;
            held_d = a.d;
        }
        let c = p.counters();
        let n = ticks.len() as u64;
        prop_assert_eq!(c.rejected, rejected_ticks);
        prop_assert_eq!(c.misses + fresh_ticks, n, "every tick is fresh or a miss");
        prop_assert_eq!(c.rejected_disturbances, rejected_d_ticks);
        prop_assert!(c.disturbance_misses >= c.rejected_disturbances);
        prop_assert!(c.longest_miss_run <= c.misses);
    }
}
