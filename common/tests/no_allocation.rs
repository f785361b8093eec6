//! The real-time path allocates nothing: a counting global allocator around one tick of
//! each law, of the machine, and of the plant policy (open, arrivals, wait, close).
//! Construction happens before counting; only the per-tick calls are measured.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use common::config::ExperimentArgs;
use common::control::{ControlLaw, LawKind};
use common::machine::Machine;
use common::model::V3;
use common::plant_policy::{PlantPolicy, PolicyConfig, Wait};

/// Counts allocations and reallocations of this thread's test (tests here run one at a
/// time: `counting` is the only test).
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on as is.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_in(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    f();
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

#[test]
fn a_tick_of_every_law_the_machine_and_the_plant_policy_allocates_nothing() {
    // The counter must see allocations at all, or the test proves nothing.
    assert!(allocations_in(|| drop(std::hint::black_box(vec![1u8; 64]))) >= 1);
    for kind in [LawKind::MultiInput, LawKind::Robust, LawKind::SingleInput] {
        let exp =
            ExperimentArgs { controller: Some(kind), disturbance: Some(10.0), ..Default::default() }.resolve().unwrap();
        let mut law = exp.law();
        let mut machine = Machine::new(exp.params(), exp.initial_state(), exp.period(), exp.substeps);
        let disturbance = exp.disturbance().unwrap();
        let truth = exp.params();
        let n = allocations_in(|| {
            for k in 0..1000 {
                let t = exp.time_of(k);
                let x = machine.measurement();
                let out = law.step(t, &x, exp.period());
                let d = disturbance.eval(&x.q, &x.dq, t);
                std::hint::black_box(law.lyapunov(&truth, &out));
                machine.step(&out.tau, &d);
            }
        });
        assert_eq!(n, 0, "{kind:?}: {n} allocations in 1000 ticks");
    }
    let mut policy =
        PlantPolicy::new(PolicyConfig { miss_limit: 3, max_force: 1e7, disturbance_bound: 10.0, lockstep: false });
    let n = allocations_in(|| {
        for k in 0..1000u64 {
            let publish = k * 1_000_000;
            policy.open(k, publish, publish + 800_000, (k % 7) as i64 * 400_000, 1_000_000);
            if k % 5 != 0 {
                policy.control(k, [1.0, 2.0, 3.0], publish + 1_000);
            }
            policy.disturbance(k, [0.1, 0.0, 0.0], publish + 2_000);
            std::hint::black_box(policy.wait(publish + 3_000) == Wait::Close);
            let a = policy.close(false).unwrap();
            std::hint::black_box((a.tau + a.d, V3::zeros(), policy.flags(), policy.counters()));
        }
    });
    assert_eq!(n, 0, "plant policy: {n} allocations in 1000 ticks");
}
